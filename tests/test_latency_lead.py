"""Latency compensation: the tuner predicts from where the drive will be when its gains arrive."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.bench import tuner_lead
from hil.config import build_run, load_bench
from hil.models import bldc
from hil.protocol.budget import answer_latency_steps
from hil.simulate import run_closed_loop
from hil.tuner.catscg import Catscg
from hil.tuner.costs import prediction_lead

CONFIG = str(Path(__file__).resolve().parents[1] / "configs/bench/lockstep-virtual.yaml")


def _lead_by_hand(th, x, gains, ref, pp, dt, u_lim):
    """Forward Euler of the model under the saturated PI law, one step at a time in Python."""
    x = [float(v) for v in x]
    for r in ref:
        err = r - x[1]
        u = min(max(gains[0] * err + gains[1] * x[4], -u_lim), u_lim)
        d = bldc.rates(x[0], x[1], x[2], x[3], u, th, pp)
        x = [x[0] + dt * d[0], x[1] + dt * d[1], x[2] + dt * d[2], x[3] + dt * d[3], x[4] + dt * err]
    return np.array(x)


def test_lead_kernel_matches_a_step_by_step_euler_loop():
    cfg = build_run(None)
    motor = cfg["motor"]
    th = bldc.theta_of([motor[n] for n in bldc.PARAM_NAMES])
    x0 = np.array([0.3, 20.0, 1.5, -0.7, 0.01])
    ref = np.full(120, 150.0)        # a big error: the first steps saturate at 250 V, later ones do not
    got = prediction_lead(th, x0, np.array([50.0, 200.0]), ref, 11.0, 2.5e-5, -250.0, 250.0, 2.0)
    want = _lead_by_hand(th, x0, (50.0, 200.0), ref, 11.0, 2.5e-5, 250.0)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12)
    assert got[1] > x0[1] + 1.0     # the motor did accelerate over the lead
    none = prediction_lead(th, x0, np.array([50.0, 200.0]), ref[:0], 11.0, 2.5e-5, -250.0, 250.0, 2.0)
    assert np.array_equal(none, x0)


def test_tuner_takes_lead_plus_horizon_reference_and_its_gains_depend_on_the_lead():
    cfg = build_run(None, tuner="catscg-period-horizon")
    plain = Catscg(cfg["motor"], cfg["tuner"], 1)
    led = Catscg(cfg["motor"], cfg["tuner"], 1, lead_s=2.5e-3)
    assert plain.n_ref == plain.n_f and led.n_ref == led.n_f + 100
    states = np.tile([0.0, 100.0, 2.0, -1.0, 0.05], (plain.n_w + 1, 1))
    states[:, 0] = np.linspace(0, 0.05, plain.n_w + 1)
    u = np.full(plain.n_w, 30.0)
    a = plain.cycle(1000, states, u, np.full(plain.n_ref, 150.0))
    b = led.cycle(1000, states, u, np.full(led.n_ref, 150.0))
    assert a.theta == b.theta          # same identification: the lead acts on the prediction only
    assert a.gains != b.gains


def test_host_lead_is_the_drives_modelled_latency():
    on = load_bench(CONFIG, ["link.latency_compensation=reference_changes"])
    n_w = round(on["run"]["tuner"]["window_s"] / on["run"]["tuner"]["dt_s"])
    steps = answer_latency_steps(on["link"], n_w + 1, on["run"]["tuner"]["dt_s"])
    assert steps > 100
    assert tuner_lead(on) == (steps * on["run"]["tuner"]["dt_s"], "reference_changes")
    off = load_bench(CONFIG, ["link.latency_compensation=none"])
    assert tuner_lead(off) == (0.0, "always")
    assert tuner_lead(load_bench(CONFIG, ["link.latency_compensation=always", "link.model_latency=false"]))[0] == 0.0


def test_in_process_latency_with_and_without_compensation_runs_600_cycles():
    cfg = build_run(None, tuner="catscg-period-horizon", seed=2)
    late = run_closed_loop(cfg, latency_steps=500)
    comp = run_closed_loop(cfg, latency_steps=500, compensate="always")
    gated = run_closed_loop(cfg, latency_steps=500, compensate="reference_changes")
    assert len(late.cycles) == len(comp.cycles) == len(gated.cycles) == 600
    assert len({late.ise, comp.ise, gated.ise}) == 3
    # gated: the steady-state cycles decide as the uncompensated tuner does, those near a step differ
    same = [a.gains == b.gains for a, b in zip(late.cycles, gated.cycles, strict=True)]
    assert same[100] and not all(same)
