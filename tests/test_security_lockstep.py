"""security.mode cmac changes nothing of a lockstep run but its frames: the same ISE, cycles and
gains, bit for bit, as mode none, on classic CAN (one axis, wire and exact quantisation) and on
CAN FD (the six-axis arm), every gains decision of the drive's own record equal; every gains
frame verified, none refused; the records audit; and no key in the records, the logs or the JSON.

The schedule does not depend on the mode (hil.protocol.budget.answer_frames_spec): the
authenticated answer's extra bus time comes out of the host allowance, so the lockstep drive
takes each window and applies each gains at the same sample in both modes.
"""

from __future__ import annotations

import json
import logging
import uuid
from pathlib import Path

import pytest
from mcap.reader import make_reader

from hil.config import load_bench
from hil.record.audit import audit
from hil.record.reader import read_log
from hil.runs.bench import run_bench
from hil.security.keys import load_key_file, new_ring, write_key_file

ROOT = Path(__file__).resolve().parents[1]
CLASSIC = "configs/bench/lockstep-virtual.yaml"
ARM6 = "configs/bench/arm6-lockstep-fd.yaml"
REASONS = ("mac_fail", "freshness_fail", "malformed", "unpaired")


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("keys") / "keys.json"
    write_key_file(path, new_ring(list(range(7))))
    return path


def _run(config: str, sets: list[str], out: Path) -> tuple[dict, Path, Path]:
    sets = [f"bus.channel=lock-{uuid.uuid4().hex[:8]}", *sets]
    bench = load_bench(ROOT / config, sets)
    record, drive_record = out.with_suffix(".mcap"), out.with_suffix(".drive.mcap")
    result = run_bench(bench, str(ROOT / config), sets, spawn=True, record=str(record), drive_record=str(drive_record))
    return result, record, drive_record


def _decisions(drive_record: Path) -> list[tuple]:
    return [(g["node"], g["seq"], g["sample"], g["result"], g.get("kp"), g.get("ki"))
            for g in read_log(drive_record).topic("/drive/gains")]


EXACT = ["link.quantization=exact", "link.model_latency=false"]


@pytest.mark.parametrize("config,extra", [(CLASSIC, []), (CLASSIC, EXACT), (ARM6, [])],
                         ids=["classic", "classic-exact", "arm6-fd"])
def test_cmac_gives_the_same_run_bit_for_bit(config, extra, keys, tmp_path):
    none, _rec_n, drive_n = _run(config, extra, tmp_path / "none")
    cmac, rec_c, drive_c = _run(config, [*extra, "security.mode=cmac", f"security.key_file={keys}"], tmp_path / "cmac")
    assert none["ise"] == cmac["ise"] and none["cycles"] == cmac["cycles"] > 0
    for a, b in zip(none["axes"], cmac["axes"], strict=True):
        assert (a["node_id"], a["ise"], a["ise_after_startup"], a["cycles"], a["deadline_misses"]) == \
               (b["node_id"], b["ise"], b["ise_after_startup"], b["cycles"], b["deadline_misses"])
    assert _decisions(drive_n) == _decisions(drive_c) and len(_decisions(drive_c)) == cmac["cycles"]
    # every gains frame verified, none refused; the host tagged each
    drives = [a["drive"] for a in cmac["axes"]] if len(cmac["axes"]) > 1 else [cmac["drive"]]
    for a, d in zip(cmac["axes"], drives, strict=True):
        sec = d["security"]
        assert sec["mode"] == "cmac" and sec["verified"] == a["cycles"] and not sec["alarm"]
        assert all(sec[r] == 0 for r in REASONS), sec
        assert a["security"]["tagged"] == a["cycles"]
    assert all(d["security"]["mode"] == "none" for d in ([a["drive"] for a in none["axes"]] if len(none["axes"]) > 1
                                                            else [none["drive"]]))
    assert audit(read_log(rec_c))["ok"]


def test_no_key_in_records_logs_or_json(keys, tmp_path, caplog):
    ring = load_key_file(keys)
    secrets = [ring.get(n, d).reveal() for n in ring.nodes for d in ("host_to_drive", "drive_to_host")]
    caplog.set_level(logging.DEBUG)
    out, record, drive_record = _run(CLASSIC, ["security.mode=cmac", f"security.key_file={keys}"], tmp_path / "run")
    texts = [json.dumps(out), caplog.text]
    for path in (record, drive_record):
        raw = path.read_bytes()
        assert not any(k in raw for k in secrets)
        with open(path, "rb") as f:
            texts += [m.data.decode() for _s, _c, m in make_reader(f).iter_messages()]
    blob = "\n".join(texts).lower()
    assert "security" in blob and str(keys) in blob      # the record names the key file, never a key
    for k in secrets:
        assert k.hex() not in blob
        assert str(list(k)) not in blob and str(int.from_bytes(k, "little")) not in blob


def test_an_epoch_used_up_stops_the_host_in_one_line(keys, tmp_path):
    import shutil
    import subprocess
    import sys

    mine = tmp_path / "keys.json"
    shutil.copy(keys, mine)
    Path(f"{mine}.host_to_drive.0.epoch").write_text('{"epoch": 4294967295}\n')
    r = subprocess.run([str(Path(sys.executable).with_name("hil")), "bench", "--config", CLASSIC, "--spawn-drive",
                        "--json", "--set", "security.mode=cmac", "--set", f"security.key_file={mine}",
                        "--set", f"bus.channel=lock-{uuid.uuid4().hex[:8]}"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 2 and r.stdout == ""
    assert "all 2^32 epochs of this key are used; make new keys" in r.stderr.strip().splitlines()[-1]
    assert "Traceback" not in r.stderr
