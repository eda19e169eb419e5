"""Records that survive their run, with real processes over the netns bus (udp_multicast in a
network namespace of this module's own): the host, the drive or the host with its writer
SIGKILLed in the middle of a recorded real-time run; `hil tune --record` split into files.

Every kill is followed by `hil recover` and by the standard readers (the `mcap` package's
make_reader, python-can's can.LogReader). Timeouts are hang guards (HANG_S), never speed checks.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
from helpers import HANG_S, stop, wait_for_line
from helpers import netns_popen as _popen
from mcap.reader import make_reader

from hil.record.audit import audit
from hil.record.reader import read_log

BIN = Path(sys.executable).parent
REALTIME = "configs/bench/realtime-netns.yaml"
LOCKSTEP = "configs/bench/lockstep-netns.yaml"
MAGIC = b"\x89MCAP0\r\n"
CRASH_LOSS_S = 0.5      # what a crash may cost the record, at most (s of run time)


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _wait_whole(path: Path) -> None:
    """Until the writer, orphaned by the kill, has closed the file with its footer."""
    t_end = time.monotonic() + HANG_S
    while time.monotonic() < t_end and not path.read_bytes().endswith(MAGIC):
        time.sleep(0.05)


def _recovered(path: Path, tmp_path: Path) -> Path:
    """`hil recover` of the record: exit 0 or 3; the output opens in make_reader, whole."""
    out = tmp_path / f"{path.stem}-whole.mcap"
    r = subprocess.run([str(BIN / "hil"), "recover", str(path), "-o", str(out), "--json"], capture_output=True,
                       text=True, timeout=HANG_S)
    assert r.returncode in (0, 3), r.stderr
    said = json.loads(r.stdout)
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages())
    assert summary is not None and summary.statistics.message_count == n == said["messages"] > 0
    frames = read_log(out).topic("/can/frames")
    assert len(list(can.LogReader(str(out)))) == len(frames)
    return out


def _run_with_kill(netns: str, tmp_path: Path, victim: str, after_s: float = 1.5):
    """A recorded real-time run (firmware-sim and `hil bench --record`, two processes); SIGKILL
    of the victim ("host", "drive", "host+writer") after_s after the drive's start. Returns
    (record path, the kill's wall time (s since the epoch), the host's (stdout, stderr))."""
    log, path = tmp_path / "drive.log", tmp_path / "run.mcap"
    drive = _popen(netns, str(BIN / "firmware-sim"), "--config", REALTIME, "--log", str(log))
    host = _popen(netns, str(BIN / "hil"), "bench", "--config", REALTIME, "--record", str(path), "--json",
                  "--set", "link.drive_timeout_s=1.0")
    try:
        wait_for_line(log, "start: real-time", procs=(host, drive))
        time.sleep(after_s)
        writer = _children(host.pid)
        killed = {"host": [host.pid], "drive": [drive.pid], "host+writer": [host.pid, *writer]}[victim]
        t_kill = time.time()
        for pid in killed:
            os.kill(pid, signal.SIGKILL)
        out = host.communicate(timeout=HANG_S)
        drive.communicate(timeout=HANG_S)
    finally:
        stop(host, drive)
    return path, t_kill, out


def _up_to_the_kill(log, t_kill: float) -> None:
    """The record holds the run's frames up to at most CRASH_LOSS_S before the kill, gap-free."""
    frames = log.topic("/can/frames")
    assert frames and frames[-1]["timestamp"] >= t_kill - CRASH_LOSS_S, (frames[-1]["timestamp"], t_kill)
    for d in ("tx", "rx"):
        counters = [f["counter"] for f in frames if f["direction"] == d]
        assert counters == list(range(len(counters)))


def test_host_killed_its_writer_closes_the_record_whole(netns, tmp_path):
    path, t_kill, _ = _run_with_kill(netns, tmp_path, "host")
    _wait_whole(path)
    log = read_log(path)
    assert not log.truncated and log.first("/summary") is None
    _up_to_the_kill(log, t_kill)
    whole = _recovered(path, tmp_path)
    r = subprocess.run([str(BIN / "hil"), "audit", str(path)], capture_output=True, text=True, timeout=HANG_S)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ok, cut" in r.stdout and "cut: no /summary" in r.stdout
    assert audit(read_log(whole))["ok"]


def test_host_and_writer_killed_the_cut_file_is_recovered(netns, tmp_path):
    path, t_kill, _ = _run_with_kill(netns, tmp_path, "host+writer")
    log = read_log(path)
    assert log.truncated          # no footer: the writer died too
    _up_to_the_kill(log, t_kill)
    whole = _recovered(path, tmp_path)
    assert read_log(whole).topic("/can/frames") == log.topic("/can/frames")
    a = audit(log)
    assert a["ok"], a["problems"]
    assert a["cut"]["why"].startswith("no footer") and a["cut"]["last_cycle_step"] is not None
    r = subprocess.run([str(BIN / "hil"), "audit", str(path), "--strict"], capture_output=True, text=True,
                       timeout=HANG_S)
    assert r.returncode == 1 and "cut: no footer" in r.stdout


def test_drive_killed_the_host_closes_its_record_and_names_the_cut(netns, tmp_path):
    path, t_kill, (out, err) = _run_with_kill(netns, tmp_path, "drive")
    assert "silent for more than 1.0 s" in err
    log = read_log(path)
    assert not log.truncated and log.first("/summary") is None    # the host ended with the drive lost
    _up_to_the_kill(log, t_kill)
    _recovered(path, tmp_path)
    a = audit(log)
    assert a["ok"], a["problems"]
    assert a["cut"] is not None and a["unacked"] == 0


def test_tune_record_split_into_whole_files(netns, tmp_path):
    """`hil tune --record --record-split-s 1` for about 3.5 s, then SIGINT: each file is whole
    on its own (make_reader, hil audit), links to the previous, and together they hold every
    frame the host saw, once. Lockstep, so that no deadline the machine misses enters the audit."""
    log, path = tmp_path / "drive.log", tmp_path / "tune.mcap"
    drive = _popen(netns, str(BIN / "firmware-sim"), "--config", LOCKSTEP, "--log", str(log),
                   "--set", "scenario.duration_s=30")
    tune = _popen(netns, str(BIN / "hil"), "tune", "--config", LOCKSTEP, "--record", str(path),
                  "--record-split-s", "1", "--json")
    try:
        wait_for_line(log, "start: lockstep")
        time.sleep(3.5)
        tune.send_signal(signal.SIGINT)
        out, err = tune.communicate(timeout=HANG_S)
    finally:
        stop(tune, drive)
    assert tune.returncode == 0, err
    s = json.loads(out)
    files = [Path(f) for f in s["log"]]
    assert s["stopped_by"] == "SIGINT" and len(files) >= 3 and files[0] == path
    total = {"tx": 0, "rx": 0}
    cycles = 0
    for i, f in enumerate(files):
        with open(f, "rb") as fh:
            reader = make_reader(fh)
            assert reader.get_summary().statistics.message_count > 0
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
        if i:
            assert meta["hil-bench split"] == {"index": str(i), "previous": files[i - 1].name}
        rec = read_log(f)
        summ = rec.first("/summary")
        assert summ["split"]["index"] == i and summ["split"]["next"] == (files[i + 1].name if i + 1 < len(files)
                                                                         else None)
        r = subprocess.run([str(BIN / "hil"), "audit", str(f)], capture_output=True, text=True, timeout=HANG_S)
        assert r.returncode == 0, r.stdout + r.stderr
        for d in total:
            total[d] += sum(1 for fr in rec.topic("/can/frames") if fr["direction"] == d)
        cycles += len(rec.topic("/tuner/cycles"))
    last = read_log(files[-1]).first("/summary")["run"]
    assert total == {"tx": last["frames"]["tx"], "rx": last["frames"]["rx"]}
    assert cycles == last["cycles"] > 0
