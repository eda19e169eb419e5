"""The drive's host watchdog and its fallback. The host's frames feed it; when the host falls
silent for longer than link.watchdog_timeout_s (simulated samples in lockstep, wall-clock s in
real time) in closed loop, the drive holds its last good gains, flags the fault (Axis_Error
WATCHDOG_TIMER_EXPIRED: 0x800 in 0.5, 0x1000000 in 0.6; Controller_Error_Flag in 0.5) and, with
link.watchdog_action hold (the bench's fallback, 0.5's default), keeps regulating until
Clear_Errors. With disarm (0.6's default, as ODrive 0.6 firmware) it also disarms: idle, u = 0,
the Disarm_Reason WATCHDOG_TIMER_EXPIRED, until Clear_Errors and a Set_Axis_State 8. An SDO
write of axis0.config.enable_watchdog false switches it off."""

from __future__ import annotations

import logging
import time

from hil.protocol import codec as P
from hil.protocol.secure import ERROR_INTRUSION_ALARM

log = logging.getLogger("firmware_sim")


class Watchdog:
    """One drive's watchdog: when the host was last heard, and the fallback it trips."""

    def __init__(self, drive):
        self.drive = drive
        self.last_host_step = 0                   # sample of the last host frame that fed the watchdog
        self.last_host_wall = time.monotonic()    # ... and its wall time (s, time.monotonic)
        self.fallback = False
        self.fallback_step: int | None = None
        self.fallback_lag_s: float | None = None   # the drive's lag_s when it entered fallback
        self.ise_at_fallback = 0.0

    def heard(self, f: P.Frame) -> None:
        """A host frame received: feed the watchdog with it (most do)."""
        d = self.drive
        # the watchdog is fed by the host's frames; in lockstep not by its heartbeat (sent on the
        # wall clock, it means nothing in simulated time) nor by a Lockstep_Sync (sent by the bench)
        if not (f.name == "Lockstep_Sync" or (d.lockstep and f.name == "Bench_Host"
                                              and f.signals.get("Host_Mux") == P.HOST_HEARTBEAT)):
            self.last_host_step = d.runner.k
            self.last_host_wall = time.monotonic()

    def due(self) -> bool:
        """Whether the host has been silent for more than watchdog_timeout_s in closed loop, the
        fallback not yet entered (check() enters it)."""
        d = self.drive
        if self.fallback or d.state != P.CLOSED_LOOP or not d.axis.enable_watchdog:
            return False
        timeout = d.link["watchdog_timeout_s"]
        if d.lockstep:
            return (d.runner.k - self.last_host_step) * d.dt > timeout
        return time.monotonic() - self.last_host_wall > timeout

    def check(self) -> None:
        """Fall back (through Drive.enter_fallback) after more than watchdog_timeout_s of host
        silence in closed loop."""
        if self.due():
            self.drive.enter_fallback(f"no host frame for more than {self.drive.link['watchdog_timeout_s']} s")

    def enter_fallback(self, why: str) -> None:
        """Hold the gains in use (gains awaiting their effect sample are dropped), flag the fault
        and tell the host at once (a heartbeat)."""
        d = self.drive
        if not self.fallback:
            self.fallback = True
            self.fallback_step = d.runner.k
            self.fallback_lag_s = d.lag_s
            self.ise_at_fallback = d.runner.ise
            d.axis_error |= d.watchdog_bit
            d.pending = None
            if d.link.get("watchdog_action") == "disarm":
                d.axis.disarm(d.watchdog_bit)
            kp, ki = d.axis.gains
            log.warning("watchdog: %s; %s kp=%.4g ki=%.4g from sample %d", why,
                        "disarmed (idle), keeping" if d.axis.parked is not None else "holding", kp, ki, d.runner.k)
            if d.recorder is not None:
                d.recorder.event(d, "fallback", why=why, kp=kp, ki=ki)
            d.send_heartbeat()

    def clear_errors(self) -> None:
        """Clear_Errors: the axis errors (all but the intrusion alarm's) and the fallback."""
        d = self.drive
        d.axis_error &= ERROR_INTRUSION_ALARM   # (the intrusion alarm stays latched: Clear_Errors is not authenticated)
        if self.fallback:
            log.info("fallback cleared at sample %d", d.runner.k)
            if d.recorder is not None:
                d.recorder.event(d, "cleared")
        self.fallback = False
