"""The record's schemas are strict (Foxglove's parser rules, JSON Schema itself) and its messages
validate against them; the rule checker itself catches what Foxglove rejects."""

from __future__ import annotations

import json
from pathlib import Path

import cantools
import numpy as np
import pytest
from helpers import assert_strict_record, foxglove_schema_problems

from hil.cli import main
from hil.models import bldc, dc
from hil.record.reader import read_log
from hil.record.replay import replay
from hil.record.schemas import CHANNELS, LOG, LOG_LEVELS, THETA_FIELDS, dbc_signal_names

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("topic", sorted(CHANNELS))
def test_every_channel_schema_passes_foxglove_rules_and_json_schema(topic):
    import jsonschema

    schema = CHANNELS[topic]
    assert foxglove_schema_problems(schema) == []
    jsonschema.validators.validator_for(schema).check_schema(schema)


@pytest.mark.parametrize("bad, why", [
    ({"type": "object", "properties": {"a": {"type": ["integer", "null"]}}}, "a: type ['integer', 'null']"),
    ({"type": "object", "properties": {"a": {"type": "array"}}}, "a: an array without items"),
    ({"type": "object", "properties": {"a": {"type": "object"}}}, "a: an object without properties"),
    ({"type": "object"}, "the root: an object without properties"),
    ({"type": "object", "properties": {"a": {"type": "array", "items": {"type": "array"}}}},
     "a[]: items of type 'array'"),
    ({"type": "object", "properties": {"a": {"description": "no type"}}}, "a: type None"),
])
def test_the_rule_checker_names_what_foxglove_rejects(bad, why):
    assert foxglove_schema_problems(bad) == [why]


def test_signals_schema_lists_every_signal_of_the_dbcs_cantools_reads():
    names = {s.name for p in (ROOT / "hil/protocol").glob("*.dbc")
             for m in cantools.database.load_file(str(p)).messages for s in m.signals}
    assert set(dbc_signal_names()) == names
    assert set(CHANNELS["/can/signals"]["properties"]["signals"]["properties"]) == names


def test_theta_fields_name_each_models_theta_in_order():
    def field(name):
        return name.replace("1/", "inv_").replace("/", "_")

    assert THETA_FIELDS[bldc.N_THETA] == tuple(map(field, bldc.THETA_NAMES))
    assert THETA_FIELDS[len(dc.THETA_NAMES)] == tuple(map(field, dc.THETA_NAMES))


def test_log_schema_is_foxgloves_own():
    """foxglove.Log's fields and level numbers, as the SDK defines them (its protobuf twin)."""
    from foxglove.messages import LogLevel

    assert LOG["title"] == "foxglove.Log"
    assert set(LOG["properties"]) == {"timestamp", "level", "message", "name", "file", "line"}
    assert LOG_LEVELS == {k: int(getattr(LogLevel, k.capitalize()).value) for k in LOG_LEVELS}
    assert int(LogLevel.Unknown.value) == 0 == LOG["properties"]["level"]["oneOf"][0]["const"]


def test_simulate_record_is_strict_and_carries_plottable_scalars(tmp_path, capsys):
    path = tmp_path / "sim.mcap"
    assert main(["simulate", "--condition", "noc", "--record", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    counts = assert_strict_record(path)
    assert counts["/tuner/cycles"] == 600 and counts["/config"] == counts["/summary"] == 1
    log = read_log(path)
    c = log.topic("/tuner/cycles")[-1]
    assert (c["kp"], c["ki"]) == tuple(c["gains"]) and c["cycle_us"] == c["id_us"] + c["pred_us"]
    assert list(c["theta_by_name"].values()) == c["theta"] and "window_seq" not in c
    assert isinstance(c["state_before"]["rng"], str)
    assert log.first("/summary")["ise"] == out["ise"]          # the reader gives the dict back
    assert replay(log)["mismatches"] == 0
    truth = log.topic("/plant/truth")                          # 1 kHz over the 3 s run
    assert counts["/plant/truth"] == len(truth) == 3000 and [r["t"] for r in truth[:3]] == [0.0, 1e-3, 2e-3]
    assert truth[-1]["kp"] == out["final_gains"]["kp"] and truth[-1]["ki"] == out["final_gains"]["ki"]
    gains = {(c["kp"], c["ki"]) for c in log.topic("/tuner/cycles")} | {(50.0, 50.0)}
    assert {(r["kp"], r["ki"]) for r in truth} <= gains       # only gains the tuner chose (or the initial)
    assert abs(truth[-1]["w"] - truth[-1]["ref"]) < 5.0        # it regulates


def test_bench_record_of_one_axis_is_strict(tmp_path):
    path = tmp_path / "bench.mcap"
    assert main(["bench", "--config", str(ROOT / "configs/bench/lockstep-virtual.yaml"), "--spawn-drive",
                 "--set", "scenario.duration_s=0.5", "--record", str(path), "--json"]) == 0
    counts = assert_strict_record(path)
    assert counts["/can/frames"] > 100 * 13 and counts["/can/signals"] > 100 and counts["/tuner/cycles"] == 100
    log = read_log(path)
    cycles = log.topic("/tuner/cycles")
    assert [c["window_seq"] for c in cycles] == list(range(100)) and {c["node"] for c in cycles} == {0}
    truth = log.topic("/plant/truth")   # from the drive thread of this process, 1 kHz
    assert counts["/plant/truth"] == len(truth) == 500 and {r["node"] for r in truth} == {0}
    f32 = {float(np.float32(c["kp"])) for c in cycles}       # the drive holds the wire's float32 gains
    assert truth[-1]["kp"] in f32 and len({r["kp"] for r in truth}) > 10


def test_a_record_in_the_format_before_strict_schemas_still_replays(tmp_path):
    """Before: /config and /summary as plain objects, the generator state as a JSON integer, null
    for missing numbers (rewrite_record writes what it is handed)."""
    from helpers import rewrite_record

    new, old = tmp_path / "new.mcap", tmp_path / "old.mcap"
    assert main(["simulate", "--condition", "doc", "--set", "scenario.duration_s=0.5", "--record", str(new)]) == 0

    def as_before(topic, obj):
        if topic == "/tuner/cycles":
            obj = dict(obj, state_before=dict(obj["state_before"], rng=int(obj["state_before"]["rng"])),
                       window_seq=None, gains_seq=None, node=None)
        return obj

    rewrite_record(new, old, as_before)
    log = read_log(old)
    assert isinstance(log.first("/config"), dict)
    assert isinstance(log.topic("/tuner/cycles")[0]["state_before"]["rng"], int)
    assert replay(log) == {"cycles": 100, "mismatches": 0, "first_mismatch": None}


def test_log_channel_says_why_each_decision_and_what_went_wrong(tmp_path):
    """/log (foxglove.Log): a line per tuner decision, a line per fault injected, and the
    project's log records with their levels (here the host keeping its gains on windows that
    frames lost made incomplete)."""
    path = tmp_path / "bench.mcap"
    assert main(["bench", "--config", str(ROOT / "configs/bench/lockstep-virtual.yaml"), "--spawn-drive",
                 "--set", "scenario.duration_s=0.2", "--set", "faults.drive_to_host.drop_rate=0.02",
                 "--set", "faults.seed=3", "--record", str(path), "--json"]) == 0
    counts = assert_strict_record(path)
    lines = read_log(path).topic("/log")
    decisions = [x for x in lines if x["name"] == "hil.tuner"]
    assert len(decisions) == counts["/tuner/cycles"] > 0
    assert all(x["level"] == LOG_LEVELS["debug"] for x in decisions)
    assert all(("gains kept" in x["message"]) or ("->" in x["message"]) for x in decisions)
    assert any("predicted" in x["message"] and "rad^2 s" in x["message"] for x in decisions)
    faults = [x for x in lines if x["name"] == "hil.bus.faults"]
    assert len(faults) == counts["/faults"] > 0 and all("fault injected: dropped" in x["message"] for x in faults)
    incomplete = [x for x in lines if x["name"] == "hil.host" and "incomplete" in x["message"]]
    assert incomplete and all(x["level"] == LOG_LEVELS["warning"] and x["file"] == "axis.py" for x in incomplete)
    stamps = [x["timestamp"]["sec"] + x["timestamp"]["nsec"] / 1e9 for x in lines]
    assert max(stamps) - min(stamps) < 600   # wall-clock stamps of this run
