"""The drive's own record (firmware-sim --record, hil bench --drive-record) and `hil audit
HOST.mcap --against DRIVE.mcap`: every gains the host sent received and applied once, at the
sample the host's record says, or named with its reason; real bench runs, real records."""

from __future__ import annotations

import json
import signal
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from helpers import HANG_S, rewrite_record, stop, wait_for_line
from helpers import netns_popen as _popen
from mcap.reader import make_reader

from firmware_sim.plant import TRACE_COLUMNS
from hil.cli import main
from hil.record.against import against
from hil.record.reader import read_log

BIN = Path(sys.executable).parent
LOCKSTEP = "configs/bench/lockstep-virtual.yaml"
REALTIME = "configs/bench/realtime-netns.yaml"


def _bench(tmp_path: Path, *sets: str) -> tuple[Path, Path, dict]:
    host, drive = tmp_path / "host.mcap", tmp_path / "drive.mcap"
    args = ["bench", "--config", LOCKSTEP, "--spawn-drive", "--json", "--record", str(host), "--drive-record",
            str(drive)]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0
    return host, drive, read_log(host).first("/summary")


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return _bench(tmp_path_factory.mktemp("clean"))


def test_the_drive_record_holds_what_the_drive_saw_and_did(clean):
    host, drive, summary = clean
    with drive.open("rb") as f:                                   # whole, for any MCAP reader
        reader = make_reader(f)
        topics = {ch.topic for ch in reader.get_summary().channels.values()}
        counted = sum(1 for _ in reader.iter_messages())
    log = read_log(drive)
    assert {"/can/frames", "/drive/gains", "/plant/trace", "/config", "/summary"} <= topics
    assert counted == sum(len(v) for v in log.messages.values())
    gains = log.topic("/drive/gains")
    assert len(gains) == summary["cycles"] and all(g["outcome"] == "applied" for g in gains)
    def frames(lg, direction):
        return Counter((f["id"], tuple(f["data"])) for f in lg.topic("/can/frames") if f["direction"] == direction)

    host_tx = frames(read_log(host), "tx")
    assert sum(host_tx.values()) == summary["frames"]["tx"]
    assert not host_tx - frames(log, "rx")        # every host frame, as the drive received it (and its heartbeats)
    traces = log.topic("/plant/trace")
    assert traces[0]["columns"] == ["node", "t", *TRACE_COLUMNS]
    rows = sum(t["rows"]["shape"][0] for t in traces)
    assert rows == pytest.approx(summary["sim_s"] / 1e-3, abs=1)   # 1 kHz truth over the whole run


def test_a_clean_run_accounts_for_every_gains(clean, capsys):
    host, drive, summary = clean
    vs = against(read_log(host), read_log(drive))
    assert vs["ok"], vs["problems"]
    assert vs["gains_sent"] == vs["applied_once"] == vs["on_time"] == summary["cycles"]
    assert vs["lost"] == [] and vs["refused"] == [] and vs["late"] == []
    assert main(["audit", str(host), "--against", str(drive), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["against"]["applied_once"] == summary["cycles"]


def test_dropped_host_frames_are_named_lost_not_problems(tmp_path):
    host, drive, summary = _bench(tmp_path, "faults.host_to_drive.drop_rate=0.01", "faults.seed=3")
    vs = against(read_log(host), read_log(drive))
    assert vs["ok"], vs["problems"]
    assert summary["unacked"] > 0 and len(vs["lost"]) == summary["unacked"]   # each drop of a gains frame
    assert all(x["injected"] and x["reason"] == "lost: dropped by the fault layer" for x in vs["lost"])
    assert vs["applied_once"] == vs["gains_sent"] - len(vs["lost"])


def test_a_drive_record_that_disagrees_is_named(clean, tmp_path):
    host, drive, _s = clean
    gains = read_log(drive).topic("/drive/gains")
    gone, twice, other = gains[3]["seq"], gains[7]["seq"], gains[11]["seq"]

    def edit(topic, obj):
        if topic != "/drive/gains":
            return obj
        if obj["seq"] == gone:
            return None
        if obj["seq"] == other:
            return {**obj, "kp": obj["kp"] + 1.0, "sample": obj["sample"] + 1}
        return obj

    bad = tmp_path / "drive-bad.mcap"
    rewrite_record(drive, bad, edit)
    dup = tmp_path / "drive-dup.mcap"
    rewrite_record(bad, dup, lambda topic, obj: obj)
    log = read_log(dup)
    log.messages["/drive/gains"].append(next(m for m in log.messages["/drive/gains"] if m[2]["seq"] == twice))
    vs = against(read_log(host), log)
    assert not vs["ok"]
    text = "\n".join(vs["problems"])
    assert f"gains seq {gone} of node 0 (window at sample" in text and "no fault was injected" in text
    assert f"gains seq {twice} of node 0 applied 2 times" in text
    assert f"gains seq {other} of node 0: the host sent kp=" in text
    assert f"gains seq {other} of node 0: the host's record has it acknowledged" in text
    assert len(vs["problems"]) == 4


def test_real_time_processes_firmware_sim_record_against_hil_tune_record(netns, tmp_path):
    drive_rec, host_rec, log = tmp_path / "drive.mcap", tmp_path / "host.mcap", tmp_path / "drive.log"
    drive = _popen(netns, str(BIN / "firmware-sim"), "--config", REALTIME, "--log", str(log), "--record",
                   str(drive_rec), "--set", "scenario.duration_s=2")
    tune = _popen(netns, str(BIN / "hil"), "tune", "--config", REALTIME, "--json", "--record", str(host_rec))
    try:
        out, err = tune.communicate(timeout=HANG_S)
        drive.communicate(timeout=HANG_S)
    finally:
        stop(tune, drive)
    assert tune.returncode == 0 and drive.returncode == 0, err
    s = json.loads(out)
    vs = against(read_log(host_rec), read_log(drive_rec))
    assert vs["ok"], vs["problems"]
    assert vs["gains_sent"] == s["cycles"] and vs["lost"] == []
    assert vs["applied_once"] + len(vs["refused"]) == vs["gains_sent"]
    assert len(vs["late"]) <= s["deadline_misses"]      # a late one is a miss the host counted too
    print(f"real time: {vs['gains_sent']} gains, {vs['on_time']} on time, {len(vs['late'])} late, "
          f"{vs['late_effects']} late effects")


def test_a_killed_drive_leaves_a_whole_record(netns, tmp_path):
    drive_rec, log = tmp_path / "drive.mcap", tmp_path / "drive.log"
    drive = _popen(netns, str(BIN / "firmware-sim"), "--config", REALTIME, "--log", str(log), "--record",
                   str(drive_rec), "--set", "scenario.duration_s=30")
    tune = _popen(netns, str(BIN / "hil"), "tune", "--config", REALTIME, "--json")
    try:
        wait_for_line(log, "start: real-time")
        time.sleep(1.0)
        drive.send_signal(signal.SIGKILL)
        drive.communicate(timeout=HANG_S)
        time.sleep(0.5)                                 # the writer closes the file when the drive's pipe closes
    finally:
        stop(tune, drive)
    with drive_rec.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        gains = sum(1 for _ in reader.iter_messages(topics=["/drive/gains"]))
    assert gains > 100                                  # about 1 s of 5 ms cycles, less the last 0.5 s at most
