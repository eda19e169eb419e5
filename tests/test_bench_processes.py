"""The bench across processes: the drive emulator (`firmware-sim`) and the host (`hil bench`,
`hil tune`) as separate processes over python-can's udp_multicast, inside a network namespace this
module creates (scripts/netns-bus.sh) and deletes, so that no multicast reaches a real interface.

Needs root and `ip netns`; skipped otherwise. About 45 s.

No test here judges the machine's speed: a run must complete and its counters agree, whatever the
load; timeouts are hang guards (HANG_S), never speed checks. How well real time holds (deadline
misses, late effects, lag) is measured by benchmarks/bench_realtime.py; the real-time protocol
itself (held, late and missing answers, the watchdog) is tested with known delays in
tests/test_realtime_protocol.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from helpers import HANG_S, kill_mid_run, stop, wait_for_line
from helpers import netns_popen as _popen
from helpers import netns_run as _run

from hil.config import load_bench

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
LOCKSTEP = "configs/bench/lockstep-netns.yaml"
REALTIME = "configs/bench/realtime-netns.yaml"
DT = 5e-6


def _json(out: str) -> dict:
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    return json.loads(lines[0])


def _bench(netns: str, config: str, *sets: str) -> dict:
    args = [str(BIN / "hil"), "bench", "--config", config, "--spawn-drive", "--json"]
    for s in sets:
        args += ["--set", s]
    r = _run(netns, *args)
    assert r.returncode == 0, r.stderr
    return _json(r.stdout)


def _firmware_sim(netns: str, config: str, log: Path, *sets: str) -> subprocess.Popen:
    args = [str(BIN / "firmware-sim"), "--config", config, "--log", str(log)]
    for s in sets:
        args += ["--set", s]
    return _popen(netns, *args)


# ------------------------------------------------------------------------------------------ lockstep

@pytest.mark.parametrize("scenario", ["noc", "doc"])
def test_lockstep_end_to_end_is_repeatable(netns, scenario):
    # lockstep waits for every answer: however slow the machine, all 600 cycles, no miss, same ISE
    # (how fast lockstep runs against real time is benchmarks/bench_wire_vs_simulate.py's question)
    a = _bench(netns, LOCKSTEP, f"run.scenario={scenario}")
    b = _bench(netns, LOCKSTEP, f"run.scenario={scenario}")
    for out in (a, b):
        assert out["done"] and out["cycles"] == 600 and out["sim_s"] == 3.0
        assert out["frames"]["lost"] == 0 and out["deadline_misses"] == 0
    assert a["ise"] == b["ise"]


def test_lockstep_across_processes_equals_in_process(netns):
    """The same lockstep run over udp_multicast between processes and over the virtual bus in one."""
    a = _bench(netns, LOCKSTEP, "run.scenario=doc")
    r = subprocess.run([str(BIN / "hil"), "bench", "--config", "configs/bench/lockstep-virtual.yaml", "--spawn-drive",
                        "--json", "--set", "run.scenario=doc", "--set", f"bus.channel=procs-{os.getpid()}"],
                       capture_output=True, text=True, timeout=HANG_S, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert _json(r.stdout)["ise"] == a["ise"]


# ------------------------------------------------------------------------------------------ real time

def test_realtime_run_over_the_netns_bus_completes_with_consistent_counters(netns, tmp_path):
    """One real-time DOC run, drive and host as two processes: what holds whatever the machine's
    speed. The drive never waits in real time, so it runs the whole scenario and sends every
    window; each window the host received is answered (tuned, or kept when clipped), and each set
    of gains the host sent is either acknowledged or counted as a deadline miss; a late one is
    counted as a late effect, one past the period as a miss too. No gains outside the drive's
    limits are ever applied. (The watchdog, on the wall clock in real time, gets a timeout no
    stall can reach: its behaviour is tests/test_realtime_protocol.py's.)"""
    sets = ["link.watchdog_timeout_s=60"]
    drive = _firmware_sim(netns, REALTIME, tmp_path / "drive.log", *sets)
    try:
        r = _run(netns, str(BIN / "hil"), "bench", "--config", REALTIME, "--json",
                 *(a for x in sets for a in ("--set", x)))
        d_out, d_err = drive.communicate(timeout=HANG_S)
    finally:
        stop(drive)
    assert r.returncode == 0, r.stderr
    assert drive.returncode == 0, d_err
    out, d = _json(r.stdout), _json(d_out)
    # the drive: the whole scenario, every window, nothing it had to reject, gains inside its limits
    assert d["started"] and d["samples"] == 600_000 and d["windows"] == 600 and not d["fallback"]
    assert d["rejected"] == 0 and d["unknown"] == 0
    limits = load_bench(ROOT / REALTIME, sets)["drive"]
    (klo, khi), (ilo, ihi) = limits["kp"], limits["ki"]
    assert klo <= d["final_gains"][0] <= khi and ilo <= d["final_gains"][1] <= ihi
    # the host: to the end, in real time; every window it got answered
    assert out["time_mode"] == "realtime" and out["done"] and out["sim_s"] == 3.0
    assert out["windows"] <= 600 and (out["windows"] == 600 or out["frames"]["lost"] > 0), out
    assert out["cycles"] == out["windows"] - out["clipped_windows"], out
    # each set of gains sent: acknowledged by the drive, or unacked (and then a deadline miss)
    assert d["acks"] <= out["cycles"] and out["unacked"] >= out["cycles"] - d["acks"]
    assert out["unacked"] <= out["deadline_misses"] <= out["cycles"]
    # a miss that was acknowledged took effect after the period, so after the modelled arrival too
    assert out["deadline_misses"] - out["unacked"] <= out["late_effects"] <= out["cycles"] - out["unacked"]
    assert len(out["cycle_us"]) >= 3 and 0 < out["cycle_us"]["p50"] <= out["cycle_us"]["p99"] <= out["cycle_us"]["max"]
    assert 0 < out["bus_load_pct"] <= 50.0
    assert out["cpu_steal_ms"] is None or out["cpu_steal_ms"] >= 0


# ------------------------------------------------------------------------------------------ failures

WATCHDOG_S = 0.2


def test_host_killed_mid_run_drive_falls_back_and_keeps_regulating(netns, tmp_path):
    # when, after the kill, the drive falls back is the watchdog's timing, tested with known
    # silences in tests/test_realtime_protocol.py; here: that a real host's death is noticed at
    # all and the drive regulates on, to the end of its scenario
    log = tmp_path / "drive.log"
    drive = _firmware_sim(netns, REALTIME, log, f"link.watchdog_timeout_s={WATCHDOG_S}")
    host = _popen(netns, str(BIN / "hil"), "bench", "--config", REALTIME, "--json")
    out, err = kill_mid_run(log, drive, host, "host", 1.0)
    assert drive.returncode == 0, err
    s = _json(out)
    assert s["started"] and s["fallback"] is True and s["samples"] == 600_000
    assert 0 < s["fallback_step"] < s["samples"]
    assert "watchdog: no host frame" in log.read_text()
    # still regulating on the held gains over what is left of DOC after the fallback (load 1 N m
    # until 2.5 s, noise, drift, the reference step 100 -> 125 rad/s at 2 s): a working PI loop
    # stays within a few rad/s, a drive that had stopped would be off by ~100 rad/s
    assert s["rms_error_after_fallback"] is not None and s["rms_error_after_fallback"] < 5.0


def test_drive_killed_mid_run_host_names_the_silence(netns, tmp_path):
    log = tmp_path / "drive.log"
    drive = _firmware_sim(netns, REALTIME, log)
    host = _popen(netns, str(BIN / "hil"), "bench", "--config", REALTIME, "--json", "--set", "link.drive_timeout_s=1.0")
    out, err = kill_mid_run(log, drive, host, "drive", 0.5)
    assert host.returncode == 1, (out, err)
    assert out == ""
    # one line names the silence, the last; before it the run may have logged a slow answer (a
    # real-time answer over the allowance is logged with its split, hil.host.axis)
    lines = err.strip().splitlines()
    errors = [line for line in lines if line.startswith("hil bench: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], err
    assert all(line.startswith("window ") and "over the" in line for line in lines[:-1]), err
    assert "Traceback" not in err
    assert "silent for more than 1.0 s" in errors[0]


# ------------------------------------------------------------------------------------------ hil tune

def test_tune_stopped_with_sigint_prints_its_summary(netns, tmp_path):
    log = tmp_path / "drive.log"
    drive = _firmware_sim(netns, REALTIME, log)
    tune = _popen(netns, str(BIN / "hil"), "tune", "--config", REALTIME, "--json")
    try:
        wait_for_line(log, "start: real-time")
        time.sleep(1.0)
        tune.send_signal(signal.SIGINT)
        out, err = tune.communicate(timeout=HANG_S)
        drive.communicate(timeout=HANG_S)     # the drive runs out its scenario (in fallback once the host is gone)
    finally:
        stop(tune, drive)
    assert tune.returncode == 0, err
    s = _json(out)
    assert s["stopped_by"] == "SIGINT"
    # how many cycles it served in the second it ran is the machine's speed; that they add up is not
    assert s["cycles"] <= s["windows"] <= 600 and s["cycles"] == s["windows"] - s["clipped_windows"]
    assert "Traceback" not in err


FAKE_STOCK_ODRIVE = r'''
# FakeStockODrive: a fake of hardware we do not have here, a stock ODrive (firmware 0.5.6) at node 0:
# it sends ODrive Heartbeat frames every 50 ms (and follows Set_Axis_State), nothing else, and knows
# none of the bench's extensions. Written with struct from ODrive's CAN Simple layout, not our DBC.
import json, struct, sys, time
import can

class FakeStockODrive:
    def __init__(self, bus, node=0):
        self.bus, self.node, self.state = bus, node, 1

    def heartbeat(self):
        data = struct.pack("<IBBBB", 0, self.state, 0, 0, 0)
        self.bus.send(can.Message(arbitration_id=self.node << 5 | 0x001, data=data, is_extended_id=False))

    def serve(self, seconds):
        t_end = time.monotonic() + seconds
        nxt = time.monotonic()
        while time.monotonic() < t_end:
            if time.monotonic() >= nxt:
                self.heartbeat()
                nxt += 0.05
            m = self.bus.recv(0.01)
            if m is not None and not m.is_extended_id and m.arbitration_id == (self.node << 5 | 0x007) \
                    and len(m.data) >= 4:
                self.state = struct.unpack_from("<I", m.data)[0] & 0xFF

bus = can.Bus(**json.loads(sys.argv[2]))   # the bench's udp_multicast bus (configs/bus/netns-udp.yaml)
print("ready", flush=True)
FakeStockODrive(bus).serve(float(sys.argv[1]))
bus.shutdown()
'''


def test_tune_refuses_a_stock_odrive(netns):
    bus = yaml.safe_load((ROOT / "configs/bus/netns-udp.yaml").read_text())
    fake = _popen(netns, sys.executable, "-c", FAKE_STOCK_ODRIVE, "15", json.dumps(bus))
    try:
        assert fake.stdout.readline().strip() == "ready"
        r = _run(netns, str(BIN / "hil"), "tune", "--config", REALTIME, "--json")
    finally:
        stop(fake)
    assert r.returncode == 3, (r.stdout, r.stderr)
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert lines[0].startswith("hil tune: ") and "sent no capture window" in lines[0] and "stock ODrive" in lines[0]


def test_cross_process_record_audits_and_replays(netns, tmp_path):
    """Recorded over the cross-process bus, where the host writes the record itself in the time
    it waits for the drive: the audit passes and every decision replays."""
    from hil.record.audit import audit
    from hil.record.reader import read_log
    from hil.record.replay import replay

    path = tmp_path / "netns.mcap"
    args = [str(BIN / "hil"), "bench", "--config", LOCKSTEP, "--spawn-drive", "--json", "--set", "run.scenario=doc",
            "--record", str(path)]
    r = _run(netns, *args)
    assert r.returncode == 0, r.stderr
    out = _json(r.stdout)
    assert out["log"] == str(path) and out["frames"]["lost"] == 0
    log = read_log(path)
    assert not log.truncated
    a = audit(log)
    assert a["ok"], a["problems"]
    assert a["frames"] == len(log.topic("/can/frames")) > 600 * 13
    assert replay(log) == {"cycles": 600, "mismatches": 0, "first_mismatch": None}
