"""A rig's real-time settings (hil.host.rtsched, `realtime:` in bench configs): applied to the process
when the OS permits, else one line naming the setting and the OS error, and the run goes on."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from hil.cli import main
from hil.config import ConfigError, load_bench
from hil.host import rtsched

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
VIRTUAL = ROOT / "configs/bench/lockstep-virtual.yaml"
HANG_S = 300.0

needs_affinity = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this OS")


@needs_affinity
def test_affinity_is_applied_to_this_process():
    before = os.sched_getaffinity(0)
    cpu = max(before)
    err = io.StringIO()
    try:
        assert rtsched.apply({"cpu_affinity": [cpu]}, "host", "hil test", stream=err) == {"cpu_affinity": "applied"}
        assert os.sched_getaffinity(0) == {cpu}
    finally:
        os.sched_setaffinity(0, before)
    assert err.getvalue() == ""
    assert os.sched_getaffinity(0) == before


@needs_affinity
def test_an_impossible_cpu_gives_one_line_naming_the_setting_and_the_os_error():
    before = os.sched_getaffinity(0)
    err = io.StringIO()
    out = rtsched.apply({"cpu_affinity": [999], "sched_fifo_priority": None, "lock_memory": False}, "drive",
                        "firmware-sim", stream=err)
    assert set(out) == {"cpu_affinity"} and out["cpu_affinity"].startswith("OSError: [Errno 22]")
    lines = err.getvalue().splitlines()
    assert lines == ["firmware-sim: realtime.drive.cpu_affinity=[999] not applied: [Errno 22] Invalid argument"]
    assert os.sched_getaffinity(0) == before     # nothing changed


def test_defaults_are_off_and_apply_nothing():
    b = load_bench(VIRTUAL)
    off = {"cpu_affinity": None, "sched_fifo_priority": None, "lock_memory": False}
    assert b["realtime"] == {"drive": off, "host": off}
    err = io.StringIO()
    assert rtsched.apply(b["realtime"]["host"], "host", "hil bench", stream=err) == {}
    assert rtsched.apply(None, "host", "hil bench", stream=err) == {}
    assert err.getvalue() == ""


FIFO_AND_LOCK = r'''
import json, os, sys
from hil.host import rtsched
out = rtsched.apply({"sched_fifo_priority": 1, "lock_memory": True}, "host", "probe")
status = dict(line.split(":", 1) for line in open("/proc/self/status") if ":" in line)
print(json.dumps({"out": out, "policy": os.sched_getscheduler(0), "fifo": os.SCHED_FIFO,
                  "priority": os.sched_getparam(0).sched_priority, "vmlck_kb": int(status["VmLck"].split()[0])}))
'''


@pytest.mark.skipif(not Path("/proc/self/status").exists() or not hasattr(os, "sched_setscheduler"),
                    reason="needs Linux (/proc, sched_setscheduler)")
def test_fifo_priority_and_memory_lock_take_effect_or_are_reported():
    # in a child process: SCHED_FIFO and a locked address space are not for the test runner
    r = subprocess.run([sys.executable, "-c", FIFO_AND_LOCK], capture_output=True, text=True, timeout=HANG_S,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    lines = r.stderr.splitlines()
    assert "Traceback" not in r.stderr
    if s["out"]["sched_fifo_priority"] == "applied":
        assert s["policy"] == s["fifo"] and s["priority"] == 1
    else:     # not permitted here (no CAP_SYS_NICE, RLIMIT_RTPRIO 0): said so, on one line
        assert s["policy"] != s["fifo"]
        assert any(x.startswith("probe: realtime.host.sched_fifo_priority=1 not applied: ") for x in lines)
    if s["out"]["lock_memory"] == "applied":
        assert s["vmlck_kb"] > 0
    else:
        assert s["vmlck_kb"] == 0
        assert any(x.startswith("probe: realtime.host.lock_memory=true not applied: ") for x in lines)
    assert len(lines) == sum(v != "applied" for v in s["out"].values())


@needs_affinity
def test_hil_bench_reports_a_refused_setting_and_runs_on(capsys):
    rc = main(["bench", "--config", str(VIRTUAL), "--spawn-drive", "--json",
               "--set", f"bus.channel=rt-{uuid.uuid4().hex[:8]}", "--set", "scenario.duration_s=0.1",
               "--set", "realtime.host.cpu_affinity=[999]"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert json.loads(out)["done"] is True           # the run went on without the setting
    mine = [x for x in err.splitlines() if "realtime." in x]
    assert mine == ["hil bench: realtime.host.cpu_affinity=[999] not applied: [Errno 22] Invalid argument"]
    assert "Traceback" not in err


@needs_affinity
def test_firmware_sim_applies_its_side_and_reports_a_refused_setting(tmp_path):
    # no host on this bus: the drive waits 0.2 s for a start command and exits 1, after the setting
    r = subprocess.run([str(BIN / "firmware-sim"), "--config", str(VIRTUAL), "--start-timeout", "0.2",
                        "--log", str(tmp_path / "drive.log"), "--set", f"bus.channel=rt-{uuid.uuid4().hex[:8]}",
                        "--set", "realtime.drive.cpu_affinity=[999]", "--set", "realtime.host.cpu_affinity=[998]"],
                       capture_output=True, text=True, timeout=HANG_S, cwd=ROOT)
    assert r.returncode == 1, r.stderr
    assert r.stderr.splitlines() == ["firmware-sim: realtime.drive.cpu_affinity=[999] not applied: "
                                     "[Errno 22] Invalid argument"]   # its own side only
    assert "no start command" in (tmp_path / "drive.log").read_text()


@pytest.mark.parametrize("setting, field, reason", [
    ("realtime.host.sched_fifo_priority=0", "realtime.host.sched_fifo_priority", "integer >= 1 <= 99, got 0"),
    ("realtime.host.sched_fifo_priority=100", "realtime.host.sched_fifo_priority", "got 100"),
    ("realtime.drive.sched_fifo_priority=1.5", "realtime.drive.sched_fifo_priority", "got 1.5"),
    ("realtime.drive.cpu_affinity=[-1]", "realtime.drive.cpu_affinity[0]", "integer >= 0, got -1"),
    ("realtime.drive.cpu_affinity=[0, 1.5]", "realtime.drive.cpu_affinity[1]", "got 1.5"),
    ("realtime.drive.cpu_affinity=[]", "realtime.drive.cpu_affinity", "at least 1 item"),
    ("realtime.drive.cpu_affinity=1", "realtime.drive.cpu_affinity", "must be a list"),
    ("realtime.host.lock_memory=maybe", "realtime.host.lock_memory", "must be one of true, false; got 'maybe'"),
    ("realtime.host.nice=5", "realtime.host.nice", "unknown field"),
    ("realtime.gpu={}", "realtime.gpu", "unknown field; known fields: drive, host"),
])
def test_bad_realtime_settings_name_the_field(setting, field, reason):
    with pytest.raises(ConfigError) as e:
        load_bench(VIRTUAL, [setting])
    assert e.value.path == field and reason in str(e.value), str(e.value)


def test_each_side_runs_on_a_frozen_heap_and_thaws_it_after():
    # the host's frames are handled, and the drive thread runs, with start-up's objects in the
    # collector's permanent generation; both thaw at their ends
    import gc

    from hil.host.axes import Hosts
    from hil.host.drive_process import open_bus
    from hil.runs.bench import spawn_drive

    bench = load_bench(str(VIRTUAL), [f"bus.channel=gc-{uuid.uuid4().hex[:8]}"])
    bus = open_bus(bench, host=True)
    frozen, seen = [], [0]
    drive = None

    def on_frame(*_):   # (every 100th: get_freeze_count walks the frozen objects)
        seen[0] += 1
        if seen[0] % 100 == 0:
            frozen.append(gc.get_freeze_count())

    try:
        hosts = Hosts(bench, bus)
        hosts.hosts[bench["node_id"]].link.on_frame = on_frame
        drive, _out = spawn_drive(bench, str(VIRTUAL), [], None)
        hosts.attach()
        frozen.clear()   # (attach's frames came before the start)
        seen[0] = 0
        hosts.start()
        hosts.run()
        assert hosts.summary()["done"]
    finally:
        bus.shutdown()
        if drive is not None:
            drive.join(HANG_S)
    # numba's, numpy's and cantools' objects frozen under the run's frames (its first half: by its
    # last ones the drive thread, done, may have thawed the heap they share)
    assert len(frozen) > 10 and min(frozen[:len(frozen) // 2]) > 10_000
    assert gc.get_freeze_count() == 0
