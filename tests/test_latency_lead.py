"""Latency: when the gains take effect, and the tuner predicting from where the drive will be then."""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import pytest

from hil.config import ConfigError, build_run, load_bench
from hil.host.axis import tuner_lead
from hil.models import bldc
from hil.objectives.catscg_bldc import prediction_lead, steady_load
from hil.objectives.catscg_dc import dc_steady_load
from hil.protocol.budget import answer_latency_steps
from hil.protocol.schedule import cycle_schedule, tuning_steps
from hil.runs.simulate import run_closed_loop
from hil.tuner.catscg import TRANSIENT_ERROR_RAD_S, Catscg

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
    cfg = build_run(None, tuner="catscg")
    plain = Catscg(cfg["motor"], cfg["tuner"], 1)
    led = Catscg(cfg["motor"], cfg["tuner"], 1, lead_s=2.5e-3)
    # the reference reaches over the transient horizon (20 ms at 125 us: 800 points spaced 25 us),
    # after the lead (2.5 ms: 100 points)
    assert plain.n_ref == plain.n_f_transient * plain.transient_every == 800 and led.n_ref == 900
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
    cfg = build_run(None, tuner="catscg", seed=2)
    late = run_closed_loop(cfg, latency_steps=500)
    comp = run_closed_loop(cfg, latency_steps=500, compensate="always")
    gated = run_closed_loop(cfg, latency_steps=500, compensate="reference_changes")
    assert len(late.cycles) == len(comp.cycles) == len(gated.cycles) == 600
    assert len({late.ise, comp.ise, gated.ise}) == 3
    # gated: the steady-state cycles decide as the uncompensated tuner does, those near a step differ
    same = [a.gains == b.gains for a, b in zip(late.cycles, gated.cycles, strict=True)]
    assert same[100] and not all(same)


# ------------------------------------------------------------------ when the gains take effect

def _bench(sets: list[str]):
    """Drive (thread) and host on a private virtual bus; returns (host, instants)."""
    from hil.host.axes import run_one
    from hil.host.axis import Host
    from hil.host.drive_process import open_bus
    from hil.runs.bench import spawn_drive

    bench = load_bench(CONFIG, [f"bus.channel=lead-{uuid.uuid4().hex[:8]}", "scenario.duration_s=0.3", *sets])
    bus = open_bus(bench)
    try:
        host = Host(bench, bus)
        drive, _ = spawn_drive(bench, CONFIG, [], None)
        host.attach()
        host.start()
        run_one(host)
        drive.join(10)
    finally:
        bus.shutdown()
    tuner = bench["run"]["tuner"]
    return host, [int(k) for k in tuning_steps(tuner, round(0.3 / tuner["dt_s"]))]


def _ends_and_effects(host) -> tuple[list[int], list[int]]:
    seqs = sorted(host.result.sent)
    return [host.result.sent[s][0] for s in seqs], [host.result.acks[s][1] for s in seqs]


def test_at_instant_takes_each_window_the_latency_early_and_applies_at_the_instant():
    host, instants = _bench(["link.gains_take_effect=at_instant"])
    n = host.latency_steps
    ends, effects = _ends_and_effects(host)
    assert n > 500 and len(ends) == len(instants) == 60
    # no window exists before the first instant: its gains act n samples after it, and the second
    # window waits for them (a window is taken under the gains in force)
    assert ends[:2] == [instants[0], instants[0] + n] and effects[:2] == [instants[0] + n, instants[0] + 2 * n]
    assert ends[2:] == [k - n for k in instants[2:]] and effects[2:] == instants[2:]
    assert host.summary()["late_effects"] == 0 and host.summary()["deadline_misses"] == 0


def test_on_arrival_takes_each_window_at_the_instant_and_applies_the_latency_later():
    host, instants = _bench(["link.gains_take_effect=on_arrival"])
    n = host.latency_steps
    ends, effects = _ends_and_effects(host)
    assert ends == instants and effects == [k + n for k in instants]


def test_real_time_never_applies_gains_before_their_instant():
    """Real time over the virtual bus, host and drive in one process: whatever the machine's speed,
    no gains take effect before their tuning instant, those on time take it at the instant, and
    the host's late_effects counts the others. (That early gains are held for their instant, late
    ones applied on arrival, and that a run with no late answer is the lockstep run, is shown with
    known delays in tests/test_realtime_protocol.py; how many come late is a benchmark's question.)"""
    host, instants = _bench(["link.gains_take_effect=at_instant", "time_mode=realtime"])
    n = host.latency_steps
    sent, acks = host.result.sent, host.result.acks
    assert sorted(sent) == list(range(len(instants)))     # the drive sent every window, each was tuned on
    acked = sorted(set(sent) & set(acks))
    ends = [sent[s][0] for s in acked]
    effects = [acks[s][1] for s in acked]
    assert acked and all(e - w >= n for w, e in zip(ends, effects, strict=True))   # never before the instant
    on_time = [e for w, e in zip(ends, effects, strict=True) if e - w == n]
    first_two = {instants[0] + n, instants[0] + 2 * n}
    assert set(on_time) - first_two <= set(instants)
    assert host.summary()["late_effects"] == len(acked) - len(on_time)


def test_in_process_loop_follows_the_same_schedule():
    cfg = build_run(None, tuner="catscg", seed=2, sets=["scenario.duration_s=0.1"])
    at = run_closed_loop(cfg, latency_steps=500, compensate="transients")
    late = run_closed_loop(cfg, latency_steps=500, compensate="transients", gains_take_effect="on_arrival")
    instants = [int(k) for k in tuning_steps(cfg["tuner"], 20_000)]
    assert [c.step for c in at.cycles] == [instants[0], instants[0] + 500] + [k - 500 for k in instants[2:]]
    assert [c.step for c in late.cycles] == instants
    assert at.ise != late.ise
    assert cycle_schedule(instants, 0, True) == cycle_schedule(instants, 0, False) == [(k, k) for k in instants]


def test_at_instant_needs_the_latency_under_the_period():
    with pytest.raises(ConfigError, match="link.gains_take_effect") as e:
        load_bench(CONFIG, ["link.host_allowance_s=4e-3"])
    assert "under the tuning period" in str(e.value)
    assert load_bench(CONFIG, ["link.host_allowance_s=4e-3", "link.gains_take_effect=on_arrival"])
    assert load_bench(CONFIG, ["link.host_allowance_s=4e-3", "link.model_latency=false"])


def test_transients_lead_also_while_the_speed_still_settles():
    """reference_changes skips the lead once the reference is flat; transients keeps it while the
    speed error exceeds TRANSIENT_ERROR_RAD_S (the settling after a step), and not in steady state."""
    cfg = build_run(None, tuner="catscg")
    flat = np.full(100 + 200, 100.0)
    settling = np.array([0.0, 111.0, 4.0, -2.0, 0.05])
    steady = np.array([0.0, 100.0 + 0.5 * TRANSIENT_ERROR_RAD_S, 4.0, -2.0, 0.05])
    gated = Catscg(cfg["motor"], cfg["tuner"], 1, lead_s=2.5e-3, lead_when="reference_changes")
    tr = Catscg(cfg["motor"], cfg["tuner"], 1, lead_s=2.5e-3, lead_when="transients")
    assert not gated._needs_lead(flat, settling) and tr._needs_lead(flat, settling)
    assert not tr._needs_lead(flat, steady)
    step = flat.copy()
    step[150:] = 125.0
    assert gated._needs_lead(step, steady) and tr._needs_lead(step, steady)


def _balanced_window(th, load_nm, pp=11.0, n=11):
    """BLDC window states whose model acceleration is zero at every sample under `load_nm`:
    ib solved per sample (dw is linear in ib)."""
    rng = np.random.default_rng(3)
    loaded = th.copy()
    loaded[6] = load_nm
    states = np.zeros((n, 5))
    states[:, 0] = 0.4 + 0.008 * np.arange(n)      # inside one 60-degree sector
    states[:, 1] = 100.0
    states[:, 2] = rng.uniform(2.0, 3.0, n)
    for k in range(n):
        d0 = bldc.rates(states[k, 0], 100.0, states[k, 2], 0.0, 0.0, loaded, pp)[1]
        d1 = bldc.rates(states[k, 0], 100.0, states[k, 2], 1.0, 0.0, loaded, pp)[1]
        states[k, 3] = -d0 / (d1 - d0)
    return states


def test_steady_load_is_the_load_a_balanced_window_holds():
    motor = build_run(None)["motor"]
    th = bldc.theta_of([motor[n] for n in bldc.PARAM_NAMES])
    for load in (0.0, 0.8, 1.3):
        assert steady_load(th, _balanced_window(th, load), 11.0) == pytest.approx(load, abs=1e-9)
    dc_th = np.array([2.0, 0.5, 10.0, 0.1, 3.0, 0.0])
    ia = np.linspace(1.0, 1.2, 11)
    w = (dc_th[4] * ia - 0.7) / dc_th[3]          # K/J ia - Bm/J w - TL/J = 0 with TL/J = 0.7
    dc_states = np.column_stack([ia, w, np.zeros(11)])
    assert dc_steady_load(dc_th, dc_states, 1.0) == pytest.approx(0.7, abs=1e-12)


def test_a_lead_from_steady_state_with_the_steady_load_follows_the_loaded_drive():
    """A drive holding 1 N m: the identified model (tau_L at its 0.05 N m bound) mispredicts the
    3.75 ms lead (its currents by amperes); with the steady load from the window the lead is the
    loaded drive's."""
    motor = build_run(None)["motor"]
    th = bldc.theta_of([motor[n] for n in bldc.PARAM_NAMES])
    states = _balanced_window(th, 1.0)
    x0 = states[-1].copy()
    x0[4] = 0.2                                     # integral: the PI holds ki * 0.2 = 40 V
    ref = np.full(150, 100.0)
    gains = np.array([50.0, 200.0])
    loaded, bounded, held = th.copy(), th.copy(), th.copy()
    loaded[6], bounded[6] = 1.0, 0.05
    held[6] = steady_load(bounded, states, 11.0)
    lead = [prediction_lead(t, x0, gains, ref, 11.0, 2.5e-5, -250.0, 250.0, 2.0) for t in (loaded, bounded, held)]
    truth, drift, hold = lead
    assert np.abs(drift[2:4] - truth[2:4]).max() > 1.0          # A
    assert np.allclose(hold, truth, rtol=0, atol=1e-9)
