"""Scenario parameter steps and ramps beside eq. 33's drift: the config, the packed arrays and the
plant kernels that apply them (p(t) = p (1 + a cos(w t)) * step(t) * ramp(t))."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from firmware_sim.plant import cos_sources, drifted_all
from firmware_sim.scenario import BLDC_PARAMS, Plant
from hil.cli import main
from hil.config import CONFIG_DIR, build_run, load_section
from hil.runs.simulate import run_closed_loop

SCENARIOS = sorted(p.stem for p in (CONFIG_DIR / "scenarios").glob("*.yaml"))


@pytest.mark.parametrize("name", SCENARIOS)
def test_shipped_scenarios_load_and_state_their_physics(name):
    s, source = load_section("scenario", name)
    assert s["name"] == name
    assert open(source).readline().startswith("# "), "each scenario's file opens with a comment"


def _factor(t: float, steps: list, ramp: dict | None) -> float:
    """The step and ramp factor at t (s), written out from the schema's definition."""
    f = 1.0
    for s in steps:
        if t >= s["at_s"]:
            f = s["factor"]
    if ramp is not None:
        a, b, r = ramp["from_s"], ramp["to_s"], ramp["factor"]
        f *= 1.0 if t <= a else r if t >= b else 1.0 + (r - 1.0) * (t - a) / (b - a)
    return f


def _kernel_params(plant: Plant, t: float) -> np.ndarray:
    """The parameters the kernels integrate with at t (s)."""
    p = np.full(plant.p_nom.size, np.nan)
    src = cos_sources(plant.drift_amp, plant.drift_omega)
    drifted_all(plant.p_nom, plant.drift_amp, plant.drift_omega, plant.shape, t, src, np.empty(p.size), p)
    return p


@pytest.mark.parametrize("name", ["payload", "thermal", "strong-drift"])
def test_kernel_parameters_follow_the_scenario(name):
    cfg = build_run(scenario=name)
    s, m = cfg["scenario"], cfg["motor"]
    plant = Plant.from_config(m, s, 1)
    for t in (0.0, 0.7, 1.4999, 1.5, 2.0, 2.4999, 2.5, 2.9999):
        got = _kernel_params(plant, t)
        for i, p in enumerate(BLDC_PARAMS):
            d = s["drift"].get(p)
            want = m[p] * (1.0 + d["amplitude"] * math.cos(d["omega_rad_s"] * t)) if d else m[p]
            want *= _factor(t, s["steps"].get(p, []), s["ramps"].get(p))
            assert got[i] == pytest.approx(want, rel=1e-14, abs=0.0), (name, p, t)


def test_payload_triples_j_from_1_5_s_to_2_5_s_and_thermal_ramps():
    payload = Plant.from_config(build_run()["motor"], build_run(scenario="payload")["scenario"], 1)
    j = BLDC_PARAMS.index("J")
    J = payload.p_nom[j]
    assert [_kernel_params(payload, t)[j] / J for t in (1.4999, 1.5, 2.4999, 2.5)] == [1.0, 3.0, 3.0, 1.0]
    thermal = Plant.from_config(build_run()["motor"], build_run(scenario="thermal")["scenario"], 1)
    r, k = BLDC_PARAMS.index("R"), BLDC_PARAMS.index("km")
    at = {t: _kernel_params(thermal, t)[:6] / thermal.p_nom[:6] for t in (0.0, 1.5, 3.0)}   # tau_L nominal 0
    assert at[0.0][r] == 1.0 and at[1.5][r] == pytest.approx(1.2) and at[3.0][r] == pytest.approx(1.4)
    assert at[3.0][k] == pytest.approx(0.95) and at[3.0][BLDC_PARAMS.index("b0")] == 1.0


def test_factors_compose_with_the_drift_on_one_parameter():
    cfg = build_run(scenario="doc", sets=["scenario.steps={J: [{at_s: 0.5, factor: 2.0}]}",
                                          "scenario.ramps={J: {from_s: 1.0, to_s: 2.0, factor: 0.5}}"])
    plant = Plant.from_config(cfg["motor"], cfg["scenario"], 1)
    j = BLDC_PARAMS.index("J")
    d = cfg["scenario"]["drift"]["J"]
    for t, f in ((0.25, 1.0), (0.75, 2.0), (1.5, 2.0 * 0.75), (2.5, 2.0 * 0.5)):
        want = cfg["motor"]["J"] * (1.0 + d["amplitude"] * math.cos(d["omega_rad_s"] * t)) * f
        assert _kernel_params(plant, t)[j] == pytest.approx(want, rel=1e-14)


def test_noc_and_doc_pack_no_shape_and_keep_eq_33_to_the_bit():
    for name in ("noc", "doc"):
        cfg = build_run(scenario=name)
        plant = Plant.from_config(cfg["motor"], cfg["scenario"], 1)
        assert not plant.shape[:, 0].any()
        for t in (0.1, 1.3, 2.9):
            want = [p if a == 0.0 else p * (1.0 + a * math.cos(w * t))
                    for p, a, w in zip(plant.p_nom, plant.drift_amp, plant.drift_omega, strict=True)]
            assert _kernel_params(plant, t).tolist() == want
    doc = Plant.from_config(cfg["motor"], cfg["scenario"], 1)   # (the last: doc)
    src = cos_sources(doc.drift_amp, doc.drift_omega)
    assert sorted(set(src.tolist())) == [-1, 0, 1, 4], "DOC's six drifts share three frequencies: three cos a step"


def test_a_step_changes_the_run_from_its_instant_on_and_not_before():
    """The same fixed-gain run with and without J's step at 0.2 s: equal to the bit before it, not after."""
    sets = ["scenario.duration_s=0.3"]
    base = build_run(scenario="doc", sets=sets)
    stepped = build_run(scenario="doc", sets=[*sets, "scenario.steps={J: [{at_s: 0.2, factor: 3.0}]}"])
    a = run_closed_loop(base, strategy="fixed", gains=(50.0, 200.0), decimate=1).trace
    b = run_closed_loop(stepped, strategy="fixed", gains=(50.0, 200.0), decimate=1).trace
    k = round(0.2 / base["tuner"]["dt_s"])
    assert np.array_equal(a[:k + 1], b[:k + 1])   # the step acts in the Euler step from sample k on
    assert not np.array_equal(a[k + 1:k + 2, 7], b[k + 1:k + 2, 7])   # true speed from sample k + 1


def test_simulate_condition_payload(capsys):
    rc = main(["simulate", "--json", "--condition", "payload", "--strategy", "fixed", "--kp", "50", "--ki", "200",
               "--set", "scenario.duration_s=1.6"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    r = json.loads(out)
    assert r["condition"] == "payload" and r["sim_s"] == pytest.approx(1.6)
    assert 0 < r["ise_after_startup"] < r["ise"]
