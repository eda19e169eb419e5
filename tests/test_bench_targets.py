"""The benchmarks' own bookkeeping. bench_realtime.py's verdict on a set of runs: which runs met
issue 12's and 21's targets, with the drive's CPU judged against what the drive has (a core, or
under --cpu-share F that fraction of one); made-up run rows, so the judgement, not the machine, is
under test. drive_split.py over a real drive and host: its counters see each window once."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import HANG_S

from hil.sysinfo import netns_problem

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("bench_realtime", ROOT / "benchmarks" / "bench_realtime.py")
bench_realtime = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_realtime)


def _row(drive_cpu_pct: float, misses: int = 0) -> dict:
    return {"deadline_misses": misses, "late_effects": 0, "late_effects_pct": 0.0, "unacked": 0, "frames_lost": 0,
            "cycle_us": {"p50": 150.0, "p99": 250.0}, "cpu_steal_ms": 0.0,
            "drive": {"lag_ms": {"p50": 0.0, "p99": 0.2, "max": 0.9}, "overruns": 0, "cpu_pct": drive_cpu_pct},
            "host": {"cpu_pct": 14.0}}


def test_the_drive_cpu_target_is_a_quarter_of_the_share():
    rows = [_row(9.9), _row(12.0), _row(24.0), _row(9.0, misses=1)]
    free, shared = bench_realtime.summary(rows), bench_realtime.summary(rows, 0.4)
    assert free["targets"]["drive_cpu_pct"] == 25.0 and free["runs_meeting_targets"] == 3
    assert shared["targets"]["drive_cpu_pct"] == 10.0 and shared["runs_meeting_targets"] == 1   # (9.9 only)
    assert {k: v for k, v in shared["targets"].items() if k != "drive_cpu_pct"} == \
        {k: v for k, v in free["targets"].items() if k != "drive_cpu_pct"}


def test_a_paired_summary_judges_both_sides_by_the_share():
    out = bench_realtime.paired_summary([_row(9.0), _row(11.0)], [_row(9.5), _row(30.0)], 0.4)
    assert out["without_summary"]["runs_meeting_targets"] == 1 and out["summary"]["runs_meeting_targets"] == 1
    assert out["summary"]["targets"]["drive_cpu_pct"] == 10.0


def test_drive_split_counts_each_window_of_a_real_run_once():
    """benchmarks/drive_split.py over a real drive process and hil bench on the netns bus, 1 s: the
    wrapped parts see each of the run's 200 windows once, and the drive's CPU is reported."""
    reason = netns_problem()
    if reason:
        pytest.skip(reason)
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks/drive_split.py"), "--seconds", "1", "--runs", "1"],
                       capture_output=True, text=True, timeout=HANG_S, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    run = json.loads(r.stdout)["runs"][0]
    parts = run["parts"]
    assert parts["window"]["calls"] == 200 and parts["gains_applied"]["calls"] > 0
    assert parts["plant"]["calls"] >= 200 and parts["sleep"]["calls"] >= 200 and parts["poll"]["calls"] >= 200
    assert run["drive_cpu_pct"] > 0 and run["loop_s"] > parts["window"]["s"] > 0


def test_drive_floor_times_a_burst_against_each_receiver_and_as_one_sendmmsg():
    """benchmarks/drive_floor.py, 0.2 s loops: real datagrams on a netns bus of its own, each burst
    variant timed (a sleeping and a never-sleeping receiver, sendto and sendmmsg), and the floor
    is at least the plant's share of a core."""
    reason = netns_problem()
    if reason:
        pytest.skip(reason)
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks/drive_floor.py"), "--seconds", "0.2"],
                       capture_output=True, text=True, timeout=HANG_S, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    dg = out["datagram_us"]
    assert dg["burst"] == 13 and dg["loop_us"] > 0
    for key in ("in_burst_us", "alone_us", "in_burst_busy_receiver_us", "in_burst_sendmmsg_us",
                "in_burst_sendmmsg_busy_receiver_us"):
        assert key in dg and dg[key] == dg[key], key   # (a number, not NaN)
    assert out["floor_pct_of_a_core"] > out["plant_pct_of_a_core"] > 0


def _axes_row(late: list[int], host_cpu_pct: float = 50.0, misses: int = 0) -> dict:
    row = _row(60.0, misses)   # (the drive of six axes: far above the one axis' 25 %)
    row.update(late_effects=sum(late), late_effects_pct=round(100.0 * sum(late) / (600 * len(late)), 3),
               axes=[{"node_id": i + 1, "deadline_misses": 0, "late_effects": n, "frames_lost": 0, "cycles": 600}
                     for i, n in enumerate(late)])
    row["host"] = {"cpu_pct": host_cpu_pct}
    return row


def test_several_axes_are_judged_by_the_six_axis_targets_late_effects_per_axis():
    """arm6-realtime-netns-fd.yaml's targets: no drive CPU target, late effects at most 1 % on every
    axis (not pooled), host CPU at most 70 %."""
    rows = [_axes_row([5, 5, 0, 5, 0, 1]),             # per axis <= 0.83 %: met
            _axes_row([0, 9, 0, 0, 0, 0]),             # 1.5 % on axis 2 (0.25 % pooled): not met
            _axes_row([1, 1, 1, 1, 1, 1], host_cpu_pct=71.0),
            _axes_row([0] * 6, misses=1)]
    out = bench_realtime.summary(rows)
    assert out["targets"] == bench_realtime.AXES_TARGETS and "drive_cpu_pct" not in out["targets"]
    assert out["max_axis_late_effects_pct"] == 1.5 and out["max_late_effects_pct"] < 1.0   # (pooled, all would pass)
    assert out["runs_meeting_targets"] == 1
    assert bench_realtime.summary([_row(20.0)])["targets"] == bench_realtime.TARGETS   # (one axis: as before)
