"""Issue 13: gain changes that earn their keep (prediction.keep_unless_better / keep_margin,
prediction.load steady | steady-elite) and the adaptation campaign's fixed baselines, on real runs."""

from __future__ import annotations

import numpy as np
import pytest

from hil.config import build_run
from hil.runs.simulate import run_closed_loop
from hil.tuner.catscg import keeps


def test_keeps_rule():
    # feasible pair: the new set must predict below (1 - fraction) cur - margin
    assert keeps(0.96, 0.0, 1.0, 0.0, 0.05)          # 4 % better: below the 5 % threshold, kept
    assert not keeps(0.94, 0.0, 1.0, 0.0, 0.05)      # 6 % better: taken
    assert keeps(0.5, 0.0, 1.0, 0.0, 0.0, margin=0.6)
    assert not keeps(0.3, 0.0, 1.0, 0.0, 0.0, margin=0.6)
    assert keeps(1.0, 0.0, 1.0, 0.0, 0.0)            # no improvement at all: kept even at 0
    # feasibility rules: a feasible set beats infeasible gains in force, never the reverse
    assert not keeps(5.0, 0.0, 1.0, 2.0, 0.5)
    assert keeps(0.1, 1.0, 1.0, 0.0, 0.0)
    assert not keeps(1.0, 1.0, 1.0, 3.0, 0.0) and keeps(1.0, 3.0, 1.0, 3.0, 0.0)


def _run(sets, scenario="doc", seed=1):
    return run_closed_loop(build_run(scenario=scenario, seed=seed, tuner="catscg-euler", sets=sets))


OPTIONS_OFF = ["tuner.prediction.keep_margin=0", "tuner.prediction.keep_unless_better=0",
               "tuner.prediction.load=identified", "tuner.identification.tau_L_max_Nm=0.05",
               "tuner.prediction.gain_move_fraction=1", "tuner.prediction.transient_horizon_s=null",
               "tuner.prediction.transient_dt_s=null"]


def test_options_off_reproduce_the_old_default_bit_for_bit():
    """keep_unless_better 0, keep_margin 0, load identified, tau_L <= 0.05 N m, gain_move_fraction 1,
    no transient horizon: the default tuner as it was before these options (commit 815b41c: doc
    seed 1 ISE 28.094365131882142, summed chunk by chunk; 28.09436513188381 since the plant sums its
    ISE on sample by sample across calls, 044fd04: the same run), every cycle's gains the
    optimiser's, nothing evaluated beside them."""
    r = _run(OPTIONS_OFF)
    assert r.ise == 28.09436513188381
    assert all(c.extra == {} for c in r.cycles)


def test_keep_margin_keeps_gains_below_the_threshold():
    r = _run(["tuner.prediction.keep_margin=1e-4"])
    kept = [c for c in r.cycles if c.extra["kept"]]
    taken = [c for c in r.cycles if not c.extra["kept"]]
    assert kept and taken
    for c in kept:
        assert c.gains == c.gains_before
        assert c.pred_cost >= c.extra["current_cost"] - 1e-4
    for c in taken:
        assert c.pred_cost < c.extra["current_cost"] - 1e-4
        assert c.gains != c.gains_before
    # the gains in force are the elite of the optimiser: it never predicts them worse than its best
    assert all(c.pred_cost <= c.extra["current_cost"] for c in r.cycles)


def test_fraction_one_never_moves_the_gains():
    r = _run(["tuner.prediction.keep_unless_better=1.0"], scenario="noc")
    assert all(c.gains == [50.0, 50.0] for c in r.cycles)
    assert r.final_gains == [50.0, 50.0]


def test_steady_elite_carries_the_load_the_drive_holds():
    """doc: 1 N m from 0.5 to 2.5 s, which the paper's tau_L <= 0.05 N m cannot see; with
    steady-elite the elite's tau_L (Theta_7) follows the held load in steady state; while the speed
    settles after a step the identified Theta is handed on unchanged."""
    r = _run([])
    t = np.array([c.step for c in r.cycles[:-1]]) * 5e-6
    handed = np.array([c.theta_before[6] for c in r.cycles[1:]])
    assert abs(np.median(handed[(t > 0.6) & (t < 2.4)]) - 1.0) < 0.2
    assert np.median(handed[(t > 0.1) & (t < 0.45)]) < 0.2
    unchanged = sum(n.theta_before == c.theta for c, n in zip(r.cycles, r.cycles[1:], strict=False))
    assert 0 < unchanged < len(r.cycles) // 2


def test_gains_move_half_way_to_the_optimisers_unless_kept():
    """gain_move_fraction 0.5 (the default): a set the keep rule lets through moves the gains half-way
    from those in force to the optimiser's, bit for bit; a kept set moves nothing."""
    r = _run([])
    moved = kept = 0
    for c in r.cycles:
        if c.extra["kept"]:
            assert c.gains == c.gains_before
            kept += 1
        else:
            b, p = c.gains_before, c.extra["proposed"]
            assert c.gains == [b[0] + 0.5 * (p[0] - b[0]), b[1] + 0.5 * (p[1] - b[1])]
            moved += c.gains != c.gains_before
    assert moved and kept


def _tuner_cycle(sets, t_s, tuner_name=None):
    """(the tuner, its cycle): one tuning cycle of a fresh tuner at t_s on noc (reference 150 -> 100
    rad/s at 1 s) under the initial gains, the drive settled before the step."""
    from firmware_sim.runner import PlantRunner
    from hil.tuner.catscg import Catscg

    cfg = build_run(scenario="noc", seed=1, tuner=tuner_name, sets=sets)
    t = cfg["tuner"]
    tuner = Catscg(cfg["motor"], t, cfg["seed"])
    runner = PlantRunner(cfg["motor"], cfg["scenario"], t, cfg["seed"], window_steps=tuner.n_w)
    k = round(t_s / t["dt_s"])
    runner.advance_to(k)
    states, u = runner.window()
    return tuner, tuner.cycle(k, states, u, runner.reference_ahead(tuner.n_ref, tuner.pred_dt))


def _cycle_before_step(sets, t_s=0.985):
    return _tuner_cycle(sets, t_s)[1]


def test_transient_horizon_sees_a_step_beyond_the_tuning_period():
    """15 ms before the 1 s step: the 20 ms transient horizon predicts the 50 rad/s error after it;
    the 5 ms horizon sees a settled drive and nothing of the step. No drive brakes faster than
    a = km (u_max + ke w) / (R J) = 1.54e5 rad/s^2 (Table 3, 250 V, 150 rad/s, no inductance), so
    the error costs at least e0^3 / (3 a) = 50^3 / 4.6e5 = 0.27 rad^2 s."""
    long = _cycle_before_step([])
    short = _cycle_before_step(["tuner.prediction.transient_horizon_s=null", "tuner.prediction.transient_dt_s=null",
                                "tuner.prediction.settling_horizon_s=null"])
    assert long.extra["transient"] is True and "transient" not in short.extra
    assert long.pred_cost > 0.27
    assert short.pred_cost < 0.01


@pytest.mark.parametrize("tuner_name,sets,step_s,settling_steps,transient_steps", [
    (None, [], 5e-4, 10, 40),   # the default: exponential steps of 500 us
    ("catscg-euler", ["tuner.prediction.settling_horizon_s=5e-3"], 1.25e-4, 40, 160),   # Euler steps of 125 us
])
def test_a_settling_cycle_looks_only_its_settling_horizon_ahead(tuner_name, sets, step_s, settling_steps,
                                                                 transient_steps):
    """5 ms after the 1 s step the reference is constant ahead and the speed still tens of rad/s
    off: the cycle predicts over settling_horizon_s (5 ms), on the transient horizon's steps; 15 ms
    before the step, over the whole 20 ms transient horizon."""
    tuner, after = _tuner_cycle(sets, 1.005, tuner_name)
    header = tuner._ctx_pred   # [pole pairs, step (s), steps, u_min, u_max, mode]: the last prediction's
    assert after.extra["transient"] is True and after.pred_cost > 0.0
    assert (header[1], header[2]) == (step_s, settling_steps)
    tuner, before = _tuner_cycle(sets, 0.985, tuner_name)
    assert before.extra["transient"] is True
    assert (tuner._ctx_pred[1], tuner._ctx_pred[2]) == (step_s, transient_steps)


def test_transient_cycles_are_the_steps_and_their_settling():
    """noc, default tuner: every cycle within 20 ms before a reference step predicts over the transient
    horizon, and hardly any in the steady stretches (speed within 1 rad/s: noise is +-0.1 rad/s)."""
    r = _run([], scenario="noc")
    t = np.array([c.step for c in r.cycles]) * 5e-6
    transient = np.array([c.extra["transient"] for c in r.cycles])
    for step_s in (1.0, 2.0):
        before = (t >= step_s - 0.02 + 1e-9) & (t < step_s)
        assert before.sum() == 4 and transient[before].all()
    steady = ((t > 0.3) & (t < 0.95)) | ((t > 1.3) & (t < 1.95)) | (t > 2.3)
    assert transient[steady].mean() < 0.05
