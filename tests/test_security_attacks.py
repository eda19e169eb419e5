"""Attacks on authenticated gains with real processes (issue 25): a drive (firmware-sim) and its
host (hil bench) over udp_multicast in a network namespace of this module's own, security.mode
cmac, and beside them an attacker process (tests/attacker.py: python-can, the public DBC, and one
stolen key of another node; none of the bench's code).

- Lockstep, the attacker sending one unit after each capture window (unauthenticated gains,
  random tags, another node's key, every bit of a sniffed pair flipped, a recorded log replayed
  as recorded and backwards, splices): every unit is counted at the drive under the reason the
  protocol gives it, no gain the attacker chose is applied, and the run is the one without an
  attacker, bit for bit (ISE, every gains decision of the drive's own record).
- Then a restarted drive (a new process, its last accepted value back from its state file) is
  replayed the whole recorded log: all refused, the run unchanged again.
- Real time, 10,000 random forgeries at 2,000 frames/s: each counted once (to the frames a loaded
  machine's bus may lose), the intrusion alarm latches, the gains applied are the host's, and from
  the alarm on the drive holds them.

Needs root and `ip netns` (skipped otherwise).
"""

from __future__ import annotations

import json
import struct
import sys
from collections import Counter
from pathlib import Path

import pytest
import yaml
from attacker import Model
from helpers import HANG_S, stop
from helpers import netns_popen as _popen
from helpers import netns_run as _run

from hil.config import load_bench
from hil.record.reader import read_log
from hil.record.reverify import reverify
from hil.security.keys import load_key_file, new_ring, write_key_file
from hil.security.mac import Authenticator

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ATTACKER = ROOT / "tests" / "attacker.py"
LOCKSTEP = "configs/bench/lockstep-netns.yaml"
REALTIME = "configs/bench/realtime-netns.yaml"
REASONS = ("mac_fail", "freshness_fail", "malformed", "unpaired")
BUS = json.dumps(yaml.safe_load((ROOT / "configs/bus/netns-udp.yaml").read_text()))
# The lockstep attack's run: long enough that the attacker finds a quiet window end for each of its
# ~280 units (it skips an end with the host's answer already behind it), one tuning cycle a period.
LOCKSTEP_S = 10.0
LOCKSTEP_CYCLES = round(LOCKSTEP_S / load_bench(ROOT / LOCKSTEP)["run"]["tuner"]["period_s"])


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("keys") / "keys.json"
    write_key_file(path, new_ring([0, 1]))
    return path


def _bench(netns: str, config: str, sets: list[str], *args: str) -> dict:
    cmd = [str(BIN / "hil"), "bench", "--config", config, "--spawn-drive", "--json", *args]
    for s in sets:
        cmd += ["--set", s]
    r = _run(netns, *cmd)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def _attacker(netns: str, plan: str, out: Path, *args: str):
    return _popen(netns, sys.executable, str(ATTACKER), plan, BUS, str(out), *args)


def _finish(p, out: Path) -> dict:
    stdout, stderr = p.communicate(timeout=HANG_S)
    assert p.returncode == 0, stderr
    return json.loads(out.read_text())


def _decisions(path: Path) -> list[tuple]:
    return [(g["seq"], g["sample"], g["result"], g.get("kp"), g.get("ki"))
            for g in read_log(path).topic("/drive/gains")]


def _same_run(clean: dict, run: dict, clean_drive: Path, drive: Path) -> None:
    assert run["done"] and run["cycles"] == clean["cycles"] == LOCKSTEP_CYCLES
    assert run["ise"] == clean["ise"] and run["ise_after_startup"] == clean["ise_after_startup"]
    assert _decisions(drive) == _decisions(clean_drive)        # every gains decision: same seq, sample, gains


def _counted(sec: dict, drive: Path, sent: dict, keys: Path, allow_loss: bool = False) -> None:
    """The drive's counts are what the protocol's rules give the frames as it received them (its
    record's; the MAC checked with the drive's key), and each frame the attacker sent is among them
    once (a copy of the host's own frame that came before the host's verifies in its place: then
    the host's is the one counted); allow_loss: up to one in a thousand never reached the drive."""
    ours = Counter((i, e, d) for i, e, d in sent["sent_frames"])
    frames = [(r["id"], r["is_extended"], bytes(r["data"]).hex()) for r in read_log(drive).topic("/can/frames")
              if r["direction"] == "rx"]
    trace = []
    for key in reversed(frames):     # (a replay comes after the host's frame it copies: the last ones are ours)
        trace.append((*key, ours[key] > 0))
        ours[key] -= ours[key] > 0
    auth = Authenticator(load_key_file(keys).get(0, "host_to_drive"), 40)
    model = Model(1 << 16, verify=auth.verify).run(trace[::-1])
    want, counted_ours = model.totals()
    got = {r: sec[r] for r in REASONS}
    assert got == {r: want.get(r, 0) for r in REASONS}, (got, want)
    received = sent["frames"] - sum(+ours)        # (+ours: the attacker's frames the drive never received)
    assert counted_ours + model.ours_verified == received, (counted_ours, model.ours_verified, received)
    assert received >= sent["frames"] - (sent["frames"] // 1000 if allow_loss else 0)


def test_attacks_on_a_lockstep_run_are_counted_and_change_nothing(netns, keys, tmp_path):
    sets = ["security.mode=cmac", f"security.key_file={keys}", "security.alarm_per_s=1e9",
            f"scenario.duration_s={LOCKSTEP_S}"]
    clean_drive = tmp_path / "clean.drive.mcap"
    clean = _bench(netns, LOCKSTEP, sets, "--drive-record", str(clean_drive))
    assert clean["drive"]["security"]["verified"] == LOCKSTEP_CYCLES
    assert all(clean["drive"]["security"][r] == 0 for r in REASONS)

    other = load_key_file(keys).get(1, "host_to_drive").reveal().hex()     # another node's key, stolen
    capture, out = tmp_path / "capture.log", tmp_path / "attack.json"
    attacker = _attacker(netns, "lockstep", out, "--capture", str(capture), "--other-key", other)
    try:
        drive = tmp_path / "attacked.drive.mcap"
        attacked = _bench(netns, LOCKSTEP, sets, "--drive-record", str(drive))
        sent = _finish(attacker, out)
    finally:
        stop(attacker)
    assert sent["units"]["bit_flip"] == 128 and sent["recorded"] >= 25 and sent["sent"] > 270
    sec = attacked["drive"]["security"]
    print(f"attacker: {sent['units']}, {sent['frames']} frames; counted {({r: sec[r] for r in REASONS})}")
    _counted(sec, drive, sent, keys)
    assert sum(sec[r] for r in REASONS) == sent["frames"]
    assert sec["verified"] == LOCKSTEP_CYCLES and not sec["alarm"]
    applied = {(kp, ki) for _s, _k, result, kp, ki in _decisions(drive) if result == 0}
    assert not applied & {tuple(g) for g in sent["gains"]}   # no gain the attacker chose
    _same_run(clean, attacked, clean_drive, drive)
    # hil audit --key-file: the drive's record, attacker's frames and all, verifies again to the same verdicts
    again = reverify(read_log(drive), load_key_file(keys))
    assert again["ok"] and again["verified"] == LOCKSTEP_CYCLES and sum(again[r] for r in REASONS) == sent["frames"]

    # a new drive process (a restart: its last accepted value from its state file) and a new host
    # (epoch raised), the first run's log replayed at them
    out2 = tmp_path / "replay.json"
    attacker = _attacker(netns, "replay", out2, "--capture", str(capture))
    try:
        drive2 = tmp_path / "replayed.drive.mcap"
        replayed = _bench(netns, LOCKSTEP, sets, "--drive-record", str(drive2))
        sent2 = _finish(attacker, out2)
    finally:
        stop(attacker)
    assert sent2["sent"] == 2 * sent2["recorded"]
    sec2 = replayed["drive"]["security"]
    _counted(sec2, drive2, sent2, keys)
    assert sec2["freshness_fail"] >= sent2["frames"] - 8     # (a rebuilt value may land in the window: the MAC then)
    _same_run(clean, replayed, clean_drive, drive2)
    assert reverify(read_log(drive2), load_key_file(keys))["ok"]      # (from its restored value on)


def test_a_flood_of_forgeries_latches_the_alarm_and_sets_no_gains(netns, keys, tmp_path):
    out = tmp_path / "flood.json"
    # (no SCHED_FIFO: the attacker needs a CPU too; a run long enough for the flood at its pace; no
    # drive record: under a flood its writer falls behind and the drive, waiting on it, with it)
    sets = ["security.mode=cmac", f"security.key_file={keys}", "scenario.duration_s=12", "realtime.drive=null",
            "realtime.host=null"]
    attacker = _attacker(netns, "flood", out)
    try:
        record = tmp_path / "host.mcap"
        run = _bench(netns, REALTIME, sets, "--record", str(record))
        sent = _finish(attacker, out)
    finally:
        stop(attacker)
    sec = run["drive"]["security"]
    assert sent["sent"] == sent["frames"] == 10_000
    # each forgery counted once: lone gains and syncs unpaired (or failing the MAC against an
    # authenticator of the host's in flight), random CAN FD answers failing the MAC (a random value
    # is above the last accepted). Exactly 10,000 when the bus loses nothing; on a loaded machine
    # it may lose a frame now and then, the host's (one more count) or the attacker's (one less):
    # the exact count over what the drive received is the lockstep test's
    total = sum(sec[r] for r in REASONS)
    print(f"flood: {total} counted of 10,000 sent: {({r: sec[r] for r in REASONS})}")
    assert abs(total - 10_000) <= 20
    assert sec["freshness_fail"] == sec["malformed"] == 0 and sec["mac_fail"] >= 2_000
    assert sec["alarm"] and sec["held"] > 0
    # no gains but the host's: every acknowledgement names a gains number the host sent, and the
    # drive's last gains are the host's of the last one applied; from the alarm on all are held
    log = read_log(record)
    host_gains = {c["gains_seq"]: [_f32(x) for x in c["gains"]] for c in log.topic("/tuner/cycles")}
    acks = [f["signals"] for f in log.topic("/can/signals")
            if f["message"] == "Bench_Drive" and f["signals"].get("Drive_Mux") == 13]
    assert acks and {a["Ack_Seq"] for a in acks} <= set(host_gains)
    applied = [a["Ack_Seq"] for a in acks if a["Ack_Result"] == 0]
    assert applied and run["drive"]["final_gains"] == host_gains[applied[-1]]
    first_held = next(i for i, a in enumerate(acks) if a["Ack_Result"] == 4)
    assert all(a["Ack_Result"] == 4 for a in acks[first_held:])
    assert len(acks) <= sec["verified"] <= run["cycles"]


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def test_a_drive_killed_and_started_again_keeps_its_value_and_is_tuned_on(netns, keys, tmp_path):
    """SIGKILL, then a new firmware-sim for the same node: it takes its last accepted value back from
    its state file, the host (hil tune, attaching again) goes on in the same epoch with a sync, and
    every authenticated frame of the new drive verifies."""
    from helpers import drive_restarted_under_tune

    sets = ["--set", "security.mode=cmac", "--set", f"security.key_file={keys}", "--set", "scenario.duration_s=30"]
    log1, log2, rec = tmp_path / "drive1.log", tmp_path / "drive2.log", tmp_path / "tune.mcap"

    def drive(log):
        return _popen(netns, str(BIN / "firmware-sim"), "--config", REALTIME, "--log", str(log), *sets)

    code, out, err = drive_restarted_under_tune(
        netns, drive, [str(BIN / "hil"), "tune", "--config", REALTIME, "--json", "--record", str(rec),
                       "--drive-timeout", "60", "--set", "link.drive_timeout_s=0.5", *sets], log1, log2)
    assert code == 0, err
    s = json.loads(out)
    assert [r["node"] for r in s["drive_restarts"]] == [0]
    assert s["security"]["mode"] == "cmac" and s["security"]["syncs"] >= 2      # its start's, and the new drive's
    log = read_log(rec)
    acks = [f["signals"] for f in log.topic("/can/signals")
            if f["message"] == "Bench_Drive" and f["signals"].get("Drive_Mux") == 13]
    restart = next(i for i in range(1, len(acks)) if acks[i]["Effect_Sample"] < acks[i - 1]["Effect_Sample"])
    assert any(a["Ack_Result"] == 0 for a in acks[:restart]) and any(a["Ack_Result"] == 0 for a in acks[restart:])
    assert "security:" not in log2.read_text()           # the new drive refused nothing
    assert reverify(log, load_key_file(keys))["ok"]       # and every gains it applied verifies offline
