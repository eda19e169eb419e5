"""`hil simulate`: the closed loop in one process, through the CLI (in process, and once as a child).

Every 3 s run takes ~0.3 s once the kernels are compiled; the module runs about eight.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_sim.plant import N_TRACE, advance_bldc
from firmware_sim.scenario import Plant
from hil.cli import main
from hil.config import build_run

ROOT = Path(__file__).resolve().parents[1]
HIL = Path(sys.executable).with_name("hil")


def _simulate(capsys, *args) -> dict:
    rc = main(["simulate", "--json", *args])
    out, err = capsys.readouterr()
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1, f"--json must print one object, got {len(lines)} lines"
    return json.loads(lines[0])


@pytest.fixture(scope="module")
def runs():
    """Results cached across the module's tests: {args tuple: output}."""
    return {}


def _cached(runs, capsys, *args) -> dict:
    if args not in runs:
        runs[args] = _simulate(capsys, *args)
    return runs[args]


def test_json_keys_and_cycle_count(runs, capsys):
    out = _cached(runs, capsys, "--seed", "1")
    for key in ("ise", "ise_first_5ms", "ise_after_startup", "wall_s", "sim_s", "cycles", "cycle_us",
                "evaluations_per_cycle", "final_gains"):
        assert key in out, key
    assert set(out["cycle_us"]) >= {"p50", "p99", "max"}
    assert (out["motor"], out["condition"], out["strategy"], out["seed"]) == ("bldc", "noc", "catscg", 1)
    # 3 s at dt = 5 us is 600,000 steps; tuning at k = 10 (first_tuning_s = 50 us) then every
    # 1000 steps (5 ms): k = 10, 1010, ..., 599010, i.e. 600 cycles
    assert out["sim_s"] == pytest.approx(3.0)
    assert out["cycles"] == 600
    # NP (Gmax + 1) = 25 * 11 evaluations per stage, two stages
    assert out["evaluations_per_cycle"] == 2 * 25 * 11
    cu = out["cycle_us"]
    assert 0 < cu["p50"] <= cu["p99"] <= cu["max"]
    assert math.isfinite(out["ise"]) and out["ise"] > 0
    assert 0 < out["ise_first_5ms"] <= out["ise"]
    # what the tuner controls: a small part of the whole (the saturated start-up is most of it)
    assert 0 < out["ise_after_startup"] < out["ise"] - out["ise_first_5ms"]
    assert out["wall_s"] > 0
    # gains stay inside the bounds of eq. 25 (kp, ki in [0, 200])
    assert 0 <= out["final_gains"]["kp"] <= 200 and 0 <= out["final_gains"]["ki"] <= 200


def test_same_seed_same_result(runs, capsys):
    a = _cached(runs, capsys, "--seed", "1")
    b = _simulate(capsys, "--seed", "1")
    assert a["ise"] == b["ise"] and a["ise_first_5ms"] == b["ise_first_5ms"]
    assert a["final_gains"] == b["final_gains"]


def test_doc_differs_from_noc(runs, capsys):
    noc = _cached(runs, capsys, "--seed", "1")
    doc = _cached(runs, capsys, "--seed", "1", "--condition", "doc")
    assert doc["condition"] == "doc" and doc["cycles"] == 600
    assert doc["ise"] != noc["ise"]
    assert doc["final_gains"] != noc["final_gains"]


def test_fixed_strategy_has_no_cycles_and_matches_the_plant_kernel(capsys):
    kp, ki = 0.8, 40.0
    out = _simulate(capsys, "--strategy", "fixed", "--kp", str(kp), "--ki", str(ki))
    assert out["strategy"] == "fixed"
    assert out["cycles"] == 0 and out["evaluations_per_cycle"] == 0
    assert out["final_gains"] == {"kp": kp, "ki": ki}
    # Independent recomputation: the same closed loop advanced in one call of the plant kernel
    cfg = build_run(seed=1)
    plant = Plant.from_config(cfg["motor"], cfg["scenario"], cfg["seed"])
    dt = cfg["tuner"]["dt_s"]
    n = round(cfg["scenario"]["duration_s"] / dt)
    x = plant.x0.copy()
    trace = np.empty((n, N_TRACE))
    ise = advance_bldc(x, 0, n, dt, plant.p_nom, plant.pole_pairs, np.array([kp, ki]), plant.u_limit,
                       plant.ref_t, plant.ref_v, plant.scen, plant.drift_amp, plant.drift_omega,
                       plant.shape, plant.noise_seed, trace)
    assert out["ise"] == pytest.approx(ise, rel=1e-9)
    n5 = round(5e-3 / dt)
    ise5 = math.fsum(dt * (r - w) ** 2 for r, w in zip(trace[:n5, 7], trace[:n5, 6], strict=True))
    assert out["ise_first_5ms"] == pytest.approx(ise5, rel=1e-9)
    # after start-up: from the end of the first tuning period on (50 us + 5 ms: sample 1010)
    k_s = round((cfg["tuner"]["first_tuning_s"] + cfg["tuner"]["period_s"]) / dt)
    assert k_s == 1010
    after = math.fsum(dt * (r - w) ** 2 for r, w in zip(trace[k_s:, 7], trace[k_s:, 6], strict=True))
    assert out["ise_after_startup"] == pytest.approx(after, rel=1e-9)


@pytest.mark.parametrize("duration_s", [0.02, 0.0032])
def test_ise_after_startup_is_the_ise_less_the_start_up_from_the_trace(duration_s):
    """An adaptive run (the default tuner): the ISE before first_tuning_s + period_s, summed from
    the full-rate trace, plus ise_after_startup is the run's ISE; a run shorter than the first
    tuning period has nothing after start-up."""
    from hil.runs.simulate import run_closed_loop

    cfg = build_run(seed=2, scenario="doc", sets=[f"scenario.duration_s={duration_s}"])
    r = run_closed_loop(cfg, decimate=1)
    tr = r.trace                      # time, then TRACE_COLUMNS: w_true at 7, ref at 8
    dt = cfg["tuner"]["dt_s"]
    assert tr.shape[0] == round(duration_s / dt)
    k_s = round((cfg["tuner"]["first_tuning_s"] + cfg["tuner"]["period_s"]) / dt)
    sq = [dt * (ref - w) ** 2 for ref, w in zip(tr[:, 8], tr[:, 7], strict=True)]
    before, after = math.fsum(sq[:k_s]), math.fsum(sq[k_s:])
    assert r.ise == pytest.approx(before + after, rel=1e-12)
    assert r.ise_after_startup == pytest.approx(after, rel=1e-9, abs=1e-15)
    assert r.ise - r.ise_after_startup == pytest.approx(before, rel=1e-12)
    if duration_s * 1e3 < 5.05:
        assert r.ise_after_startup == 0.0 and len(r.cycles) == 1
    else:
        assert r.ise_after_startup > 0 and len(r.cycles) == 4


def test_runs_statistics_match_per_seed_values(runs, capsys):
    out = _simulate(capsys, "--runs", "3")
    assert out["runs"] == 3 and out["seeds"] == [1, 2, 3]
    per = np.array(out["ise_per_seed"])
    assert per.shape == (3,)
    s = out["ise"]
    assert s["mean"] == pytest.approx(per.mean(), rel=1e-12)
    assert s["std"] == pytest.approx(per.std(ddof=1), rel=1e-12)   # sample standard deviation
    assert s["min"] == per.min() and s["max"] == per.max()
    after = np.array(out["ise_after_startup_per_seed"])
    a = out["ise_after_startup"]
    assert a["mean"] == pytest.approx(after.mean(), rel=1e-12)
    assert a["std"] == pytest.approx(after.std(ddof=1), rel=1e-12)
    assert a["min"] == after.min() and a["max"] == after.max()
    assert after[0] == _cached(runs, capsys, "--seed", "1")["ise_after_startup"]
    assert np.all((after > 0) & (after < per))
    # seed 1 of the batch is the single run of seed 1; the seeds give different runs
    assert per[0] == _cached(runs, capsys, "--seed", "1")["ise"]
    assert len(set(per.tolist())) == 3


def test_runs_must_be_positive(capsys):
    rc = main(["simulate", "--runs", "0"])
    _, err = capsys.readouterr()
    assert rc == 2 and "--runs" in err


def test_subprocess_cli_reproduces_in_process_run(runs, capsys):
    res = subprocess.run([str(HIL), "simulate", "--json", "--seed", "1"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    child = json.loads(res.stdout)
    here = _cached(runs, capsys, "--seed", "1")
    assert child["ise"] == here["ise"] and child["final_gains"] == here["final_gains"]
    assert child["cycles"] == 600
