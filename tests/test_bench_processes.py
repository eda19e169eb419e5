"""The bench across processes: the drive emulator (`firmware-sim`) and the host (`hil bench`,
`hil tune`) as separate processes over python-can's udp_multicast, inside a network namespace this
module creates (scripts/netns-bus.sh) and deletes, so that no multicast reaches a real interface.

Needs root and `ip netns`; skipped otherwise. About 45 s.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
NETNS = ROOT / "scripts" / "netns-bus.sh"
LOCKSTEP = "configs/bench/lockstep-netns.yaml"
REALTIME = "configs/bench/realtime-netns.yaml"
DT = 5e-6


def _netns_reason() -> str | None:
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add)"
    if shutil.which("ip") is None:
        return "iproute2's `ip` is not installed"
    r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    if r.returncode != 0:
        return f"`ip netns` is unavailable: {r.stderr.strip()}"
    return None


@pytest.fixture(scope="module")
def netns():
    reason = _netns_reason()
    if reason:
        pytest.skip(reason)
    name = f"hiltest{os.getpid()}"
    r = subprocess.run([str(NETNS), "up", name], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot create network namespace {name}: {r.stderr.strip()}")
    yield name
    subprocess.run([str(NETNS), "down", name], capture_output=True, text=True)
    assert name not in subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout


def _cmd(netns: str, *args: str) -> list[str]:
    return [str(NETNS), "exec", netns, *args]


def _run(netns: str, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(_cmd(netns, *args), capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _popen(netns: str, *args: str) -> subprocess.Popen:
    # `ip netns exec` execs the command: the child's pid is the command's, signals reach it
    return subprocess.Popen(_cmd(netns, *args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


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


def _log_time(line: str) -> float:
    """Unix time of a logging line ('2025-01-01 12:00:00,123 ...', local time)."""
    return datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()


def _wait_for_line(path: Path, needle: str, timeout: float = 30.0) -> str:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists():
            for line in path.read_text().splitlines():
                if needle in line:
                    return line
        time.sleep(0.02)
    raise AssertionError(f"no {needle!r} in {path} within {timeout} s:\n{path.read_text() if path.exists() else ''}")


def _firmware_sim(netns: str, config: str, log: Path, *sets: str) -> subprocess.Popen:
    args = [str(BIN / "firmware-sim"), "--config", config, "--log", str(log)]
    for s in sets:
        args += ["--set", s]
    return _popen(netns, *args)


def _stop(*procs: subprocess.Popen) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.communicate(timeout=10)


# ------------------------------------------------------------------------------------------ lockstep

@pytest.mark.parametrize("scenario", ["noc", "doc"])
def test_lockstep_end_to_end_is_fast_and_repeatable(netns, scenario):
    a = _bench(netns, LOCKSTEP, f"run.scenario={scenario}")
    b = _bench(netns, LOCKSTEP, f"run.scenario={scenario}")
    for out in (a, b):
        assert out["done"] and out["cycles"] == 600 and out["sim_s"] == 3.0
        assert out["frames"]["lost"] == 0 and out["deadline_misses"] == 0
        assert out["wall_s"] <= 3.0, f"host wall time {out['wall_s']:.2f} s for a 3 s lockstep run"
    assert a["ise"] == b["ise"]


def test_lockstep_across_processes_equals_in_process(netns):
    """The same lockstep run over udp_multicast between processes and over the virtual bus in one."""
    a = _bench(netns, LOCKSTEP, "run.scenario=doc")
    r = subprocess.run([str(BIN / "hil"), "bench", "--config", "configs/bench/lockstep-virtual.yaml", "--spawn-drive",
                        "--json", "--set", "run.scenario=doc", "--set", f"bus.channel=procs-{os.getpid()}"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert _json(r.stdout)["ise"] == a["ise"]


# ------------------------------------------------------------------------------------------ real time

def _realtime_ok(out: dict) -> bool:
    return out["deadline_misses"] == 0 and out["unacked"] == 0 and out["frames"]["lost"] == 0


REALTIME_ATTEMPTS = 3
STALL_MS = 3.0      # an answer takes ~2 ms of the 5 ms period: a longer stop of either process costs a deadline


def _machine_stalls() -> dict:
    r = subprocess.run([sys.executable, "benchmarks/machine_stalls.py", "--over-ms", str(STALL_MS)],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_realtime_doc_meets_its_deadlines(netns):
    # Real time on a shared virtual machine: the hypervisor can stop a process for milliseconds
    # (this 2-core VM stops two busy processes for up to 10 ms, 15 times in 3 s, while one runs
    # undisturbed: benchmarks/machine_stalls.py), and a run may then miss a deadline whatever the
    # bench does. So a run may be repeated; and when every run missed, the machine is probed: one
    # that stops two busy processes for longer than STALL_MS cannot judge 5 ms deadlines (skip,
    # with the numbers), one that does not fails the bench.
    tries = []
    for _ in range(REALTIME_ATTEMPTS):
        out = _bench(netns, REALTIME)
        tries.append({k: out[k] for k in ("deadline_misses", "unacked", "late_effects", "cycle_us", "cpu_steal_ms")}
                     | {"lost": out["frames"]["lost"]})
        if _realtime_ok(out):
            break
    else:
        lost_or_unacked = any(t["lost"] or t["unacked"] for t in tries)
        stalls = _machine_stalls()
        if stalls["over"] and not lost_or_unacked:
            pytest.skip(f"this machine stops busy processes for up to {stalls['max_ms']} ms ({stalls['over']} "
                        f"times over {STALL_MS} ms in {stalls['seconds']} s; hypervisor steal "
                        f"{stalls['cpu_steal_ms']} ms): real-time deadlines cannot be judged here; runs: {tries}")
        pytest.fail(f"deadline misses / lost frames in {REALTIME_ATTEMPTS} real-time runs on a machine whose "
                    f"processes run undisturbed ({stalls}): {tries}")
    assert out["time_mode"] == "realtime" and out["done"]
    # 600 tuning periods, each window answered; a window with a clipped value is answered
    # "keep the gains" rather than tuned on (DOC's current spikes at reference steps can clip)
    assert out["windows"] == 600 and out["cycles"] == 600 - out["clipped_windows"], out
    assert out["cycle_us"]["p99"] > 0 and out["cycle_us"]["p99"] < 5000.0
    assert 0 < out["bus_load_pct"] <= 50.0


# ------------------------------------------------------------------------------------------ failures

WATCHDOG_S = 0.2


def test_host_killed_mid_run_drive_falls_back_and_keeps_regulating(netns, tmp_path):
    log = tmp_path / "drive.log"
    drive = _firmware_sim(netns, REALTIME, log, f"link.watchdog_timeout_s={WATCHDOG_S}")
    host = _popen(netns, str(BIN / "hil"), "bench", "--config", REALTIME, "--json")
    try:
        t_start = _log_time(_wait_for_line(log, "start: real-time"))
        time.sleep(1.0)
        host.send_signal(signal.SIGKILL)
        t_kill = time.time()
        out, err = drive.communicate(timeout=30)
    finally:
        _stop(host, drive)
    assert drive.returncode == 0, err
    s = _json(out)
    assert s["started"] and s["fallback"] is True and s["samples"] == 600_000
    # fallback within the watchdog timeout of the kill: on the wall clock (the drive's log) ...
    t_fb = _log_time(_wait_for_line(log, "watchdog: no host frame"))
    assert WATCHDOG_S - 0.03 <= t_fb - t_kill <= WATCHDOG_S + 0.1, (t_fb - t_kill)
    # ... and in simulated time, which real time paces to the wall clock from the start, less what
    # the drive had fallen behind it by then (fallback_lag_ms: when late it shifts its schedule
    # instead of sprinting; 0.12 s by 1 s into a run, seen in CI on a VM that stops processes)
    k_kill = (t_kill - t_start - s["fallback_lag_ms"] / 1e3) / DT
    assert k_kill - 0.03 / DT <= s["fallback_step"] <= k_kill + (WATCHDOG_S + 0.1) / DT, \
        (s["fallback_step"], k_kill, s["fallback_lag_ms"])
    # still regulating on the held gains over the ~1.8 s left of DOC (load 1 N m until 2.5 s, noise,
    # drift, the reference step 100 -> 125 rad/s at 2 s): a working PI loop stays within a few rad/s,
    # a drive that had stopped would be off by ~100 rad/s
    assert s["rms_error_after_fallback"] is not None and s["rms_error_after_fallback"] < 5.0


def test_drive_killed_mid_run_host_names_the_silence(netns, tmp_path):
    log = tmp_path / "drive.log"
    drive = _firmware_sim(netns, REALTIME, log)
    host = _popen(netns, str(BIN / "hil"), "bench", "--config", REALTIME, "--json", "--set", "link.drive_timeout_s=1.0")
    try:
        _wait_for_line(log, "start: real-time")
        time.sleep(0.5)
        drive.send_signal(signal.SIGKILL)
        out, err = host.communicate(timeout=30)
    finally:
        _stop(host, drive)
    assert host.returncode == 1, (out, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("hil bench: ") and "silent for more than 1.0 s" in lines[0]


# ------------------------------------------------------------------------------------------ hil tune

def test_tune_stopped_with_sigint_prints_its_summary(netns, tmp_path):
    log = tmp_path / "drive.log"
    drive = _firmware_sim(netns, REALTIME, log)
    tune = _popen(netns, str(BIN / "hil"), "tune", "--config", REALTIME, "--json")
    try:
        _wait_for_line(log, "start: real-time")
        time.sleep(1.0)
        tune.send_signal(signal.SIGINT)
        out, err = tune.communicate(timeout=30)
        drive.communicate(timeout=30)     # the drive runs out its scenario (in fallback once the host is gone)
    finally:
        _stop(tune, drive)
    assert tune.returncode == 0, err
    s = _json(out)
    assert s["stopped_by"] == "SIGINT"
    assert 50 <= s["cycles"] <= 600 and s["frames"]["lost"] == 0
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
        r = _run(netns, str(BIN / "hil"), "tune", "--config", REALTIME, "--json", timeout=60)
    finally:
        _stop(fake)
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
