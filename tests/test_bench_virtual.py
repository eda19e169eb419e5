"""The CAN bench in one process: the real drive emulator and the real host on python-can's virtual
bus, lockstep. Each 3 s run takes about a second."""

from __future__ import annotations

import json
import math
import os
import threading
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from firmware_sim.drive import Drive
from hil.cli import main
from hil.config import load_bench
from hil.host.axes import run_one
from hil.host.axis import Host
from hil.protocol import codec as P
from hil.runs.simulate import run_closed_loop
from hil.sysinfo import cpu_steal_s

ROOT = Path(__file__).resolve().parents[1]
CONFIG = str(ROOT / "configs/bench/lockstep-virtual.yaml")
EXACT = ["link.quantization=exact", "link.model_latency=false"]
HANG_S = 300.0   # guards against a hung drive or host, never a speed check


def _channel() -> str:
    return f"bench-{uuid.uuid4().hex[:8]}"


def _bench_cli(capsys, *sets: str) -> dict:
    args = ["bench", "--config", CONFIG, "--spawn-drive", "--json", "--set", f"bus.channel={_channel()}"]
    for s in sets:
        args += ["--set", s]
    rc = main(args)
    out, err = capsys.readouterr()
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    return json.loads(lines[0])


@pytest.mark.parametrize("scenario", ["noc", "doc"])
def test_exact_unlatched_bench_equals_in_process_simulation(capsys, scenario):
    """No quantisation either way (float64 windows and gains) and no modelled latency: the bench
    is the in-process closed loop, bar the summation order of the ISE over integration chunks."""
    bench = load_bench(CONFIG, [f"run.scenario={scenario}", *EXACT])
    sim = run_closed_loop(bench["run"])
    out = _bench_cli(capsys, f"run.scenario={scenario}", *EXACT)
    assert out["quantization"] == "exact" and out["cycles"] == len(sim.cycles) == 600
    assert abs(out["ise"] - sim.ise) / sim.ise < 1e-9, (out["ise"], sim.ise)
    # the drive's own account of the ISE after start-up is the in-process loop's
    assert abs(out["ise_after_startup"] - sim.ise_after_startup) / sim.ise_after_startup < 1e-9


def test_repeated_runs_give_identical_ise(capsys):
    a = _bench_cli(capsys)
    b = _bench_cli(capsys)
    assert a["ise"] == b["ise"] and a["ise_wire_f32"] == b["ise_wire_f32"]
    assert a["cycles"] == b["cycles"] == 600 and a["frames"]["tx"] == b["frames"]["tx"]


def test_wire_with_latency_report(capsys):
    out = _bench_cli(capsys)
    for key in ("ise", "ise_after_startup", "ise_wire_f32", "wall_s", "sim_s", "cycles", "windows", "deadline_misses",
                "unacked", "clipped_windows", "frames", "bus_load_pct", "cycle_us", "time_mode", "quantization", "done",
                "cpu_steal_ms"):
        assert key in out, key
    assert set(out["frames"]) == {"tx", "rx", "rejected", "lost"}
    assert set(out["cycle_us"]) >= {"p50", "p99", "max"}
    # an answer holds its tuner cycle and more (the reference, the frames out): each percentile too
    assert all(out["answer_us"][k] > out["cycle_us"][k] for k in ("p50", "p99", "max"))
    assert (out["time_mode"], out["quantization"], out["done"]) == ("lockstep", "wire", True)
    assert out["sim_s"] == 3.0 and out["cycles"] == out["windows"] == 600
    assert out["frames"]["lost"] == 0 and out["frames"]["rejected"] == 0
    assert out["deadline_misses"] == 0 and out["unacked"] == 0 and out["clipped_windows"] == 0
    # each cycle: Gains_Seq + Set_Vel_Gains + Cycle_Done, plus the start command, the Gains_Seq
    # that announces numbered gains and attach's three Get_Version requests (a 0.5 drive answers none)
    assert out["version_requests"] == 3 and out["frames"]["tx"] == 3 * 600 + 2 + 3
    assert math.isfinite(out["ise"]) and out["ise"] > 0
    assert 0 < out["ise_after_startup"] < out["ise"]
    assert 0 < out["bus_load_pct"] <= 50.0
    # steal is CPU time: at most every CPU's for the run's wall time (+ one 10 ms /proc/stat tick each)
    cpus = os.cpu_count() or 1
    assert out["cpu_steal_ms"] is None or 0 <= out["cpu_steal_ms"] <= cpus * (1e3 * out["wall_s"] + 10)


def test_cpu_steal_is_the_steal_column_of_proc_stat():
    def column() -> float:
        return int(Path("/proc/stat").read_text().split("\n")[0].split()[8]) / 100.0
    if not Path("/proc/stat").exists():
        assert cpu_steal_s() is None
        return
    before = column()
    now = cpu_steal_s()
    assert before <= now <= column()


# ------------------------------------------------------------------------------------------ watchdog

class DriveThread:
    """The real emulator in a thread on its own virtual bus (as `hil bench --spawn-drive` runs it)."""

    def __init__(self, bench: dict):
        self.bus = can.Bus(**bench["bus"])
        self.drive = Drive(bench, self.bus)
        self.summary: dict | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        try:
            self.summary = self.drive.run(start_timeout_s=HANG_S)
        finally:
            self.bus.shutdown()

    def join(self, timeout: float = HANG_S) -> dict:
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "the drive did not finish"
        return self.summary


def _serve(host: Host, until, timeout: float = HANG_S) -> None:
    """Drive the host by hand, frame by frame, until until() holds."""
    t_end = time.monotonic() + timeout
    while not until():
        assert time.monotonic() < t_end, "host loop timed out"
        f = host.link.recv(1.0)
        if f is not None:
            host._on_frame(f)


def _watch(host: Host, until, timeout: float = HANG_S) -> list[P.Frame]:
    """Read (and send nothing) until until(frame) holds; the frames read."""
    seen = []
    t_end = time.monotonic() + timeout
    while True:
        assert time.monotonic() < t_end, "nothing matching within the timeout"
        f = host.link.recv(1.0)
        if f is not None:
            seen.append(f)
            if until(f):
                return seen


def _fallback_heartbeat(f: P.Frame) -> bool:
    return f.name == "Heartbeat" and bool(f.signals["Axis_Error"] & P.ERROR_WATCHDOG_TIMER_EXPIRED)


ANSWERED = 40    # windows the host answers before it falls silent (the drive is then at t = 0.2 s)


@pytest.fixture
def watchdog_bench():
    # lockstep waits answer_timeout_s (wall) for each answer before it falls back: the default 2 s,
    # not less, so that a host stopped for a while by a busy machine is not taken for a silent one
    return load_bench(CONFIG, [f"bus.channel={_channel()}"])


def _silent_after(bench: dict, answered: int):
    drive = DriveThread(bench)
    bus = can.Bus(**bench["bus"])
    host = Host(bench, bus)
    host.attach()
    host.start()
    _serve(host, lambda: host.result.windows == answered)
    host.link.stop_heartbeat()       # from here the host sends nothing
    return drive, host, bus


def test_silent_host_leaves_the_drive_in_fallback_still_regulating(watchdog_bench):
    drive, host, bus = _silent_after(watchdog_bench, ANSWERED)
    try:
        seen = _watch(host, _fallback_heartbeat)
        hb = seen[-1].signals
        assert hb["Axis_Error"] == P.ERROR_WATCHDOG_TIMER_EXPIRED and hb["Controller_Error_Flag"] == 1
        assert hb["Axis_State"] == P.CLOSED_LOOP          # still regulating, not idle
        s = drive.join()
    finally:
        bus.shutdown()
    d = drive.drive
    k_capture, k_effect = d.schedule[ANSWERED]           # the first window left unanswered
    # lockstep: the drive waits answer_timeout_s (wall) at the modelled arrival of the answer (the
    # tuning instant itself, the window having been taken the latency before) and gives up there:
    # the fallback is at that simulated sample, exactly
    assert k_effect == d.instants[ANSWERED] == k_capture + d.latency_steps
    assert s["fallback"] is True and s["fallback_step"] == k_effect
    assert s["deadline_misses"] == 1
    assert s["samples"] == d.runner.n_steps and s["sim_s"] == 3.0   # it ran the whole scenario
    # it holds the last good gains: those of the last answered window (float32 on the wire)
    seq = max(host.result.sent)
    assert s["final_gains"] == [float(np.float32(g)) for g in host.result.sent[seq][1:]]
    # Still regulating: the held gains are CATSCG's for t = 0.2 s; the rest of the NOC run has the
    # reference steps 150 -> 100 -> 125 rad/s at 1 s and 2 s. A PI loop on sane gains settles each
    # step in a few ms, so the RMS speed error over the 2.8 s left is a few rad/s at most, while a
    # drive that had stopped regulating (u = 0, the motor coasting down) would be off by about the
    # reference itself, 100 rad/s or more. 5 rad/s is 5 % of the smallest reference.
    assert s["rms_error_after_fallback"] is not None and s["rms_error_after_fallback"] < 5.0


def _held_after_fallback_heartbeat(d: Drive, go: threading.Event) -> None:
    """Hold drive `d`'s thread after its first fallback heartbeat until `go` is set. A drive in
    lockstep fallback with its host gone runs on without waiting for answers: flat out, in the
    same interpreter as the host, it once reached its 10 s scenario's last second before the host
    had read that heartbeat and sent Clear_Errors (CI, 8f52974). Held, the drive reads the
    Clear_Errors in the tick that sent the heartbeat, whatever the machine's speed."""
    send = d.send_heartbeat

    def send_then_hold(encoder: bool = True) -> None:
        send(encoder)
        if d.fallback:
            go.wait(HANG_S)

    d.send_heartbeat = send_then_hold


def test_clear_errors_leaves_fallback_and_tuning_resumes(watchdog_bench):
    drive, host, bus = _silent_after(watchdog_bench, ANSWERED)
    cleared = threading.Event()
    _held_after_fallback_heartbeat(drive.drive, cleared)
    heartbeats = []
    try:
        _watch(host, _fallback_heartbeat)
        n_sent = len(host.result.sent)
        host.link.on_frame = lambda direction, m, *_: heartbeats.append(m) if m.arbitration_id == 0x001 else None
        host.link.send("Clear_Errors")
        cleared.set()
        host.link.start_heartbeat(watchdog_bench["link"]["host_heartbeat_period_s"])
        host.asm = P.WindowAssembler()   # the windows it ignored while silent are history
        run_one(host)                       # the host tunes on to the end of the scenario
        s = drive.join()
    finally:
        bus.shutdown()
    assert s["fallback"] is False and s["fallback_step"] is not None
    decoded = [P.Codec(0).decode(m).signals for m in heartbeats]
    running = [hb for hb in decoded if hb["Axis_State"] == P.CLOSED_LOOP]
    # held, the drive read Clear_Errors in the tick of its first fallback heartbeat (the one _watch
    # saw): every later heartbeat is clear, 0.1 s apart to the scenario's end at 3 s
    assert len(running) > 10
    assert all(hb["Axis_Error"] == 0 and hb["Controller_Error_Flag"] == 0 for hb in running)
    # gains sent after the clear were applied, the last of them is the drive's final
    later = [seq for seq in host.result.sent if seq >= n_sent]
    assert len(later) > 100
    assert all(host.result.acks[seq][0] == P.ACK_APPLIED for seq in later if seq in host.result.acks)
    assert s["final_gains"] == [float(np.float32(g)) for g in host.result.sent[max(later)][1:]]
