"""CATSCG on the DC plant (paper 001's motor with its PI speed loop), and R-COA / COA in the stages."""

from __future__ import annotations

import numpy as np
import pytest

from hil.config import build_run
from hil.models import dc
from hil.runs.simulate import run_closed_loop
from hil.tuner.catscg import Catscg, theta_bounds


def test_dc_motor_runs_its_default_scenario():
    cfg = build_run(motor="dc")
    assert cfg["scenario"]["name"] == "dc-steps"


def test_dc_theta_bounds_bracket_the_nominal_ratio_parameters():
    cfg = build_run(motor="dc")
    nominal, lo, hi = theta_bounds(cfg["motor"], cfg["tuner"]["identification"])
    p = [cfg["motor"][k] for k in dc.PARAM_NAMES]
    assert np.allclose(nominal, dc.theta_of(p))
    assert np.all(lo < nominal) and np.all(nominal < hi)


def test_dc_identification_cost_is_zero_at_the_true_model_on_a_clean_window():
    """A window cut from the noise-free plant is reproduced exactly by the forward model with the true Theta."""
    cfg = build_run(motor="dc", sets=["tuner.identification.integration=forward"])
    from firmware_sim.runner import PlantRunner

    r = PlantRunner(cfg["motor"], cfg["scenario"], cfg["tuner"], 1, window_steps=10)
    r.advance_to(20_000)
    states, u = r.window()
    tuner = Catscg(cfg["motor"], cfg["tuner"], 1)
    from hil.objectives.catscg_bldc import ID_HEADER
    from hil.objectives.dispatch import KINDS, evaluate

    ctx = np.concatenate([[1.0, tuner.dt, tuner.n_w, 1.0], states.ravel(), u])
    assert ctx.size == ID_HEADER + 3 * 11 + 10
    true = dc.theta_of([cfg["motor"][k] for k in dc.PARAM_NAMES])
    f_true, v = evaluate(KINDS["dc_tuner_identification"], true, ctx)
    f_off, _ = evaluate(KINDS["dc_tuner_identification"], true * 1.3, ctx)
    assert v == 0 and f_true < 1e-20 < f_off


@pytest.mark.parametrize("identifier", ["code", "rcoa"])
def test_dc_closed_loop_tracks_the_reference(identifier):
    """With the prediction over the whole period, the tuned DC loop holds each step within 1 %."""
    cfg = build_run(motor="dc", sets=[f"tuner.identifier={identifier}"])    # its own tuner: catscg-dc
    assert "catscg-dc.yaml" in cfg["sources"]["tuner"]
    r = run_closed_loop(cfg, decimate=100)
    assert len(r.cycles) == 600
    t, w, ref = r.trace[:, 0], r.trace[:, 7], r.trace[:, 8]
    settled = (t % 1.0) > 0.5          # the second half of each reference step
    assert np.max(np.abs(w[settled] - ref[settled])) < 0.01 * ref[settled].min()   # rad/s


@pytest.mark.parametrize("motor", ["bldc", "dc"])
def test_rcoa_stages_are_deterministic(motor):
    cfg = build_run(motor=motor, sets=["tuner.identifier=rcoa", "tuner.predictor=coa"])
    a, b = run_closed_loop(cfg), run_closed_loop(cfg)
    assert a.ise == b.ise and [c.gains for c in a.cycles] == [c.gains for c in b.cycles]
