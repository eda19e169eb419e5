"""hil audit --key-file F (hil/record/reverify.py): a cmac run's records verified again offline with
the drive's keys, by the drive's own rules. The host's record and the drive's own audit ok; with
other keys every frame the drive verified is named; a verdict or a gains frame altered in a
record is named; the CLI exits 1 then. (The attack tests run it on a drive's record full of an
attacker's frames: tests/test_security_attacks.py.)"""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
from helpers import rewrite_record

from hil.config import load_bench
from hil.record.reader import read_log
from hil.record.reverify import reverify
from hil.runs.bench import run_bench
from hil.security.keys import load_key_file, new_ring, write_key_file

ROOT = Path(__file__).resolve().parents[1]
CONFIG = "configs/bench/lockstep-virtual.yaml"
HIL = Path(sys.executable).with_name("hil")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("audit")
    keys = tmp / "keys.json"
    write_key_file(keys, new_ring([0]))
    sets = [f"bus.channel=aud-{uuid.uuid4().hex[:8]}", "security.mode=cmac", f"security.key_file={keys}"]
    out = run_bench(load_bench(ROOT / CONFIG, sets), str(ROOT / CONFIG), sets, spawn=True,
                    record=str(tmp / "host.mcap"), drive_record=str(tmp / "drive.mcap"))
    return {"keys": keys, "host": tmp / "host.mcap", "drive": tmp / "drive.mcap", "out": out, "tmp": tmp}


def _audit(path: Path, keys: Path) -> tuple[int, dict]:
    r = subprocess.run([str(HIL), "audit", str(path), "--key-file", str(keys), "--json"], capture_output=True,
                       text=True, cwd=ROOT, timeout=300)
    return r.returncode, json.loads(r.stdout)


@pytest.mark.parametrize("which", ["host", "drive"])
def test_both_records_verify_again(run, which):
    code, out = _audit(run[which], run["keys"])
    sec = out["security"]
    assert code == 0 and sec["ok"] and sec["mismatches"] == []
    assert sec["verified"] == run["out"]["cycles"] == 600 and sec["syncs"] >= 1
    assert all(sec[r] == 0 for r in ("mac_fail", "freshness_fail", "malformed", "unpaired"))
    assert sec["compared_with"] == ("the drive's verdicts" if which == "drive" else "acknowledgements")


def test_other_keys_name_every_frame_the_drive_verified(run, tmp_path):
    other = tmp_path / "other.json"
    write_key_file(other, new_ring([0]))
    code, out = _audit(run["drive"], other)
    sec = out["security"]
    assert code == 1 and not sec["ok"] and sec["verified"] == 0
    assert sec["mismatch_count"] == 600 + run["out"]["drive"]["security"]["syncs"]
    assert "verified on the bus (the drive's record) but not here" in sec["mismatches"][0]
    code, out = _audit(run["host"], other)
    assert code == 1 and out["security"]["mismatch_count"] == 600
    assert "acknowledged applied" in out["security"]["mismatches"][0]


def test_an_altered_verdict_or_gains_frame_is_named(run, tmp_path):
    ring = load_key_file(run["keys"])
    flipped = {"done": False}

    def refuse_one(topic, obj):       # the drive's record says it refused a frame it had verified
        if topic == "/drive/security" and obj["verdict"] == "verified" and not flipped["done"] and obj["id"] == 0x1B:
            flipped["done"] = True
            return {**obj, "verdict": "mac_fail"}
        return obj

    edited = tmp_path / "drive_edited.mcap"
    rewrite_record(run["drive"], edited, refuse_one)
    sec = reverify(read_log(edited), ring)
    assert not sec["ok"] and sec["mismatch_count"] == 1
    assert "verifies here but did not on the bus" in sec["mismatches"][0]

    altered = {"done": False}

    def alter_gains(topic, obj):      # one Set_Vel_Gains the host sent, its bytes changed in the record
        if topic == "/can/frames" and obj["id"] == 0x1B and obj["direction"] == "tx" and not altered["done"]:
            altered["done"] = True
            return {**obj, "data": [obj["data"][0] ^ 1, *obj["data"][1:]]}
        return obj

    edited = tmp_path / "host_edited.mcap"
    rewrite_record(run["host"], edited, alter_gains)
    sec = reverify(read_log(edited), ring)
    assert not sec["ok"] and sec["mismatch_count"] == 1 and sec["mac_fail"] == 2   # the frame and its authenticator
    assert "gains seq 0 verified on the bus" in sec["mismatches"][0]
