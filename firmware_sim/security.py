"""The drive's side of authenticated gains (security.mode cmac, issue 25): only gains whose
AES-128-CMAC verifies under the drive's host_to_drive key, with a fresh freshness value, reach
the gains gate.

Classic CAN. A Gains_Auth frame (the low 24 bits of a freshness value and a 40-bit tag) arms the
drive; a data frame after it (Set_Vel_Gains, Exact_Gains, Freshness_Sync) is tried against the
authenticators armed since the last one that verified, newest first (at most four; the rules are
hil.security.pairing's, shared with the audit):
the freshness value is rebuilt from the 24 bits (Freshness_Sync: its own full value), refused
when at or below the last accepted one (a replay) or beyond security.freshness_window (a jump),
and its MAC checked. The first that verifies pairs with the frame: the value is persisted
(hil.security.slots) and becomes the last accepted, and the gains go to the gate numbered by the
value (hil.protocol.secure.gains_number). A failed try consumes nothing, so that a frame slipped
between an authenticator and its gains frame does not cost the host its gains.

CAN FD. Answer_FD_Auth carries its full value and a 64-bit tag: verified on its own.

Every frame refused is counted once, by reason (a forged pair is two frames: two counts; a
verified pair counts once, in verified), whatever frames of others came between:
- freshness_fail / mac_fail: a data frame none of the armed authenticators verified, by what the
  newest one no frame had tried before failed; an authenticator that leaves the armed list (pushed
  out, or older than one that verified) without having verified a frame, by what it failed when
  a data frame first tried it;
- unpaired: a data frame with no such authenticator to try (alone, or after authenticators that
  other frames had tried already), an authenticator no data frame ever tried, a Gains_Seq (it
  pairs with nothing under authentication), an Answer_FD with gains;
- malformed: a gains-related frame of the wrong length or format (a remote frame, FD or 29-bit
  where the DBC has none), counted by hil.protocol's decode errors too.
It is dropped (never raised), logged (the first LOG_FIRST, then one line per LOG_EVERY_S), and
answered by a Sync_Request (classic CAN, at most one per REQUEST_EVERY_S of the drive's clock).
More than security.alarm_per_s refusals within one second of the drive's clock latch the
intrusion alarm: Axis_Error 0x80000000 in every heartbeat until the drive restarts (Clear_Errors,
unauthenticated, does not clear it), and the gains in force are held (later gains, verified or
not, are acknowledged HELD_INTRUSION_ALARM and never applied).
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from pathlib import Path

import can

from hil.protocol import codec as P
from hil.protocol import secure as S
from hil.security.freshness import LOW_BITS_CLASSIC, Receiver, split
from hil.security.keys import load_key_file
from hil.security.mac import TAG_BITS_CLASSIC, TAG_BITS_FD, Authenticator
from hil.security.pairing import Pairing
from hil.security.slots import SlotState

log = logging.getLogger("firmware_sim")

REQUEST_EVERY_S = 0.1    # Sync_Request at most this often (s of the drive's clock)
LOG_FIRST = 5            # refusals logged one by one, then
LOG_EVERY_S = 1.0        # one line per this many wall-clock seconds
ALARM_WINDOW_S = 1.0
# the frames whose faults are the security's: (29-bit id, command)
_CLAIMED = {(False, 0x1B), (True, 0x1B)} | {(True, P.layout(n).frame_id & P.CMD_MASK)
                                           for n in ("Exact_Gains", "Answer_FD", "Gains_Auth", "Freshness_Sync",
                                                     "Answer_FD_Auth")}


def state_path(security: dict, node: int) -> Path:
    """The drive's freshness state file for node's key: beside the key file, or in state_dir."""
    key_file = Path(security["key_file"])
    directory = Path(security["state_dir"]) if security.get("state_dir") else key_file.parent
    return directory / f"{key_file.name}.host_to_drive.{node}.accepted.slots"


class DriveSecurity:
    """One drive's verifier, counts, alarm and freshness state (module docstring)."""

    def __init__(self, drive, security: dict):
        self.drive = drive
        key = load_key_file(security["key_file"]).get(drive.codec.node, "host_to_drive")
        self.classic = Authenticator(key, TAG_BITS_CLASSIC)
        self.fd = Authenticator(key, TAG_BITS_FD)
        self.state = SlotState(state_path(security, drive.codec.node), key.fingerprint, security["state_fsync"])
        self.receiver = Receiver(LOW_BITS_CLASSIC, security["freshness_window"], last=self.state.last)
        self.pairing = Pairing(self.receiver, self.classic, self._refused, accept=self.state.write)
        self.initial_accepted = self.state.last      # (for the audit: hil audit --key-file)
        self.requests_syncs = drive.link["frames"] != "fd"   # (CAN FD: every answer carries its whole value)
        self.alarm_per_s = security["alarm_per_s"]
        self.counts = dict.fromkeys(("verified", *S.REASONS), 0)
        self.syncs = 0            # Freshness_Sync frames verified
        self.held = 0             # verified gains held by the alarm
        self.sync_requests = 0
        self.alarm = False
        self.alarm_sample: int | None = None
        self._recent: deque[int] = deque(maxlen=int(min(self.alarm_per_s, 1e7)) + 1)   # samples of refusals
        self._last_request: int | None = None
        self._logged = 0
        self._log_at = 0.0
        self._quiet: Counter = Counter()     # refusals not logged since the last line

    # ------------------------------------------------------------------ frames
    @staticmethod
    def claims(frame: can.Message) -> bool:
        """Whether a frame the codec refused (wrong length, unknown 29-bit id) is gains-related."""
        return (bool(frame.is_extended_id), frame.arbitration_id & P.CMD_MASK) in _CLAIMED

    def malformed(self, frame: can.Message, why: str) -> None:
        self.fail("malformed", frame, why)

    def _format_ok(self, f: P.Frame) -> bool:
        """A frame in its DBC format (classic or FD, not a remote frame); else counted malformed."""
        lay = P.layout(f.name)
        if f.raw.is_remote_frame or bool(f.raw.is_fd) != lay.fd:
            kind = "a remote" if f.raw.is_remote_frame else "an FD" if f.raw.is_fd else "a classic"
            self.malformed(f.raw, f"{f.name} as {kind} frame")
            return False
        return True

    def on_auth(self, f: P.Frame) -> None:
        """A Gains_Auth: armed for the data frame that follows it."""
        if not self._format_ok(f):
            return
        bits, tag = S.auth_of(f.signals)
        self.pairing.auth(bits, tag, f.raw)

    def on_gains(self, f: P.Frame, kp: float, ki: float) -> None:
        """Set_Vel_Gains or Exact_Gains: to the gate when it verifies, numbered by its value."""
        value = self._paired(f)
        if value is not None:
            self.counts["verified"] += 1
            self.drive.gate.on_verified(f, S.gains_number(value), kp, ki)

    def on_sync(self, f: P.Frame) -> None:
        """Freshness_Sync: its value becomes the last accepted when it verifies."""
        if self._paired(f) is not None:
            self.syncs += 1

    def on_fd_answer(self, f: P.Frame) -> bool:
        """Answer_FD_Auth: whether it verified (then its gains, unless it keeps them, go to the gate)."""
        if not self._format_ok(f):
            return False
        value, covered, tag = S.fd_answer_parts(bytes(f.raw.data))
        _, why = self.receiver.check(value, full=True)
        if why is not None:
            self.fail("freshness_fail", f.raw, f"Answer_FD_Auth value {value:#x} at or below the last accepted")
            return False
        if not self.fd.verify(S.DATA_ID["Answer_FD_Auth"], covered, value, tag):
            self.fail("mac_fail", f.raw, "Answer_FD_Auth tag does not verify")
            return False
        self._accept(value)
        self._note("verified", f.raw, value=value)
        self.counts["verified"] += 1
        s = f.signals
        if not s["Sec_Keep_Gains"]:
            self.drive.gate.on_verified(f, int(s["Sec_Gains_Seq"]), s["Sec_Kp"], s["Sec_Ki"])
        return True

    def unauthenticated(self, f: P.Frame) -> None:
        """Gains that came with no authentication at all (an Answer_FD with gains): unpaired."""
        self.fail("unpaired", f.raw, f"{f.name} gains carry no authenticator")

    def _paired(self, f: P.Frame) -> int | None:
        """The freshness value a data frame verified with (hil.security.pairing); None when it
        did not (counted)."""
        if not self._format_ok(f):
            return None
        full = S.sync_value(f.signals) if f.name == "Freshness_Sync" else None
        got = self.pairing.data(S.DATA_ID[f.name], bytes(f.raw.data), f.raw, full)
        if got is None:
            return None
        value, auth = got
        self._note("verified", f.raw, auth=bytes(auth.data), value=value)
        return value

    def _refused(self, reason: str, frame: can.Message, auth: can.Message | None) -> None:
        """A verdict of the pairing: why, for the log."""
        if frame.arbitration_id & P.CMD_MASK == P.layout("Gains_Auth").frame_id & P.CMD_MASK and frame.is_extended_id:
            why = "an authenticator that verified no frame" if reason != "unpaired" else \
                "an authenticator no data frame followed"
        elif reason == "unpaired":
            why = "a data frame without an authenticator"
        elif reason == "freshness_fail":
            why = f"freshness: a replay or a jump (last accepted {self.receiver.last:#x})"
        else:
            why = "the tag does not verify"
        self.fail(reason, frame, why, auth=None if auth is None else bytes(auth.data))

    def _accept(self, value: int) -> None:
        """The last accepted value: persisted first (a drive's non-volatile memory), then kept."""
        self.state.write(value)
        self.receiver.accept(value)

    # ------------------------------------------------------------------ refusals
    def _note(self, verdict: str, frame: can.Message, why: str = "", auth: bytes | None = None,
              value: int | None = None) -> None:
        """The verdict into the drive's record (firmware-sim --record), when it keeps one."""
        rec = self.drive.recorder
        if rec is not None and hasattr(rec, "security"):
            rec.security(self.drive, verdict, frame, why, auth, value)

    def fail(self, reason: str, frame: can.Message, why: str, auth: bytes | None = None) -> None:
        """Count, log (rate-limited), ask for a sync, and latch the alarm past the threshold."""
        d = self.drive
        self.counts[reason] += 1
        self._note(reason, frame, why, auth)
        self._log(reason, frame, why)
        k = d.runner.k
        if not self.alarm:
            self._recent.append(k)
            if len(self._recent) == self._recent.maxlen and (k - self._recent[0]) * d.dt < ALARM_WINDOW_S:
                self._latch(k)
        if self.requests_syncs and (self._last_request is None or (k - self._last_request) * d.dt >= REQUEST_EVERY_S):
            self._last_request = k
            self.sync_requests += 1
            d.send("Sync_Request", {"Req_Reason": S.REQ_REASON[reason], "Req_Failures": self.failures() & 0xFFFF,
                                    "Req_Alarm": int(self.alarm)})

    def _latch(self, k: int) -> None:
        d = self.drive
        self.alarm = True
        self.alarm_sample = k
        d.axis_error |= S.ERROR_INTRUSION_ALARM
        log.error("security: intrusion alarm at sample %d: more than %g refused frames in %g s (%s); holding "
                  "kp=%.4g ki=%.4g until the drive restarts", k, self.alarm_per_s, ALARM_WINDOW_S,
                  self._totals(), *d.runner.gains)
        if d.recorder is not None:
            d.recorder.event(d, "intrusion_alarm", why=self._totals(), kp=float(d.runner.gains[0]),
                             ki=float(d.runner.gains[1]))
        d.send_heartbeat(encoder=False)

    def _log(self, reason: str, frame: can.Message, why: str) -> None:
        if self._logged < LOG_FIRST:
            self._logged += 1
            log.warning("security: %s: frame 0x%X [%s] dropped: %s", reason, frame.arbitration_id,
                        bytes(frame.data).hex(), why)
            self._log_at = time.monotonic()
            return
        self._quiet[reason] += 1
        now = time.monotonic()
        if now - self._log_at >= LOG_EVERY_S:
            log.warning("security: %d more frames dropped in %.1f s (%s); so far %s", sum(self._quiet.values()),
                        now - self._log_at, ", ".join(f"{k} {v}" for k, v in sorted(self._quiet.items())),
                        self._totals())
            self._quiet.clear()
            self._log_at = now

    def failures(self) -> int:
        return sum(self.counts[r] for r in S.REASONS)

    def _totals(self) -> str:
        return ", ".join(f"{r} {self.counts[r]}" for r in S.REASONS)

    def summary(self) -> dict:
        """{verified, mac_fail, freshness_fail, malformed, unpaired, alarm} and the rest: syncs,
        held, sync_requests, the alarm's sample and the last accepted value (epoch, counter).
        Authenticators still armed count as they would leaving (by what they failed, or unpaired)."""
        counts = dict(self.counts)
        for reason, _frame in self.pairing.pending():
            counts[reason] += 1
        epoch, counter = split(self.receiver.last)
        e0, c0 = split(self.initial_accepted)
        return {"mode": "cmac", **counts, "alarm": self.alarm,
                "alarm_sample": self.alarm_sample, "syncs": self.syncs, "held": self.held,
                "sync_requests": self.sync_requests, "last_accepted": {"epoch": epoch, "counter": counter},
                "initial_accepted": {"epoch": e0, "counter": c0}}

    def close(self) -> None:
        self.state.close()


NONE_SUMMARY = {"mode": "none", "verified": 0, **dict.fromkeys(S.REASONS, 0), "alarm": False}
