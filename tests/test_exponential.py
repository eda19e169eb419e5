"""The exponential prediction kernel (hil.objectives.bldc_exponential, the default tuner's) against
references of the same model, and catscg-euler (the Euler prediction, today's default until issue
21) bit for bit. No test here times anything: the speed is benchmarks/bench_simulate.py --against."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import pytest
from scipy.linalg import expm

from hil.config import ConfigError, build_run
from hil.models import bldc
from hil.objectives import bldc_exponential as be
from hil.objectives.catscg_bldc import PRED_MODES, prediction_costs
from hil.runs.simulate import run_closed_loop

MOTOR = build_run(None)["motor"]
THETA = bldc.theta_of([MOTOR[n] for n in bldc.PARAM_NAMES])
B0J, KMJ, KEL, RL, INVL = THETA[0], THETA[1], THETA[2], THETA[3], THETA[4]
# representative gains over the bounds [0, 200]^2: low, the commissioned (50, 200), high
GAINS = np.array([[0.0, 100.0], [5.0, 200.0], [20.0, 200.0], [50.0, 200.0], [50.0, 50.0], [100.0, 100.0],
                  [150.0, 150.0], [200.0, 200.0], [200.0, 20.0]])
# steady contexts: (theta, w, ia, ib, x5) near a reference held over the 5 ms horizon
STEADY = [([0.3, 149.6, 3.0, -1.5, 0.4], 150.0), ([1.3, 100.4, -1.0, 2.5, 0.6], 100.0)]


def _exp(gains, x0, ref, h, euler_dt, bound=None):
    ctx = np.concatenate([[11.0, h, len(ref), -250.0, 250.0, euler_dt], THETA, x0, ref])
    m = len(gains)
    c, v = np.empty(m), np.empty(m)
    be.prediction_costs_exponential(gains, ctx, c, v, np.full(m, math.inf) if bound is None else bound)
    return c, v


def _euler(gains, x0, ref, h, dt):
    """The Euler kernel (catscg_bldc) at dt, each of the exponential's reference points held over its step h."""
    e = round(h / dt)
    ctx = np.concatenate([[11.0, dt, len(ref) * e, -250.0, 250.0, PRED_MODES["saturate"]], THETA, x0,
                          np.repeat(ref, e)])
    c, v = np.empty(len(gains)), np.empty(len(gains))
    prediction_costs(gains, ctx, c, v, np.full(len(gains), math.inf))
    return c


@nb.njit
def frozen(theta):
    """The step's frozen coefficients (c, d, g_a, g_b, k_q - KQ0, k_p) from the phases' shapes and
    switch states (bldc.phases): c = e_a - e_c, d = e_b - e_c; g_a, g_b how u reaches ia, ib (per
    1/L, Table 2's line voltages); k_a, k_b the back-EMF's (per ke/L); k_q = c k_a + d k_b; k_p =
    g_b k_a - g_a k_b."""
    ea, eb, ec, na, nb_, nc = bldc.phases(theta)
    ka, kb = (eb - 2.0 * ea + ec) / 3.0, (ea - 2.0 * eb + ec) / 3.0
    vab, vbc = 0.5 * (na - nb_), 0.5 * (nb_ - nc)
    ga, gb = (2.0 * vab + vbc) / 3.0, (vbc - vab) / 3.0
    c, d = ea - ec, eb - ec
    return c, d, ga, gb, c * ka + d * kb - be.KQ0, gb * ka - ga * kb


def test_frozen_coefficients_in_closed_form_are_the_phases():
    """frozen32 (the kernel's, per sector in closed form, float32) against frozen (from
    bldc.phases, float64) on a dense grid of angles and on every sector boundary; in every sector
    u reaches the torque current with the same gain (c g_a + d g_b = 1)."""
    f64 = frozen
    f32 = nb.njit(lambda t: be.frozen32(np.float32(t)))
    angles = np.concatenate([np.linspace(-20.0, 20.0, 40001), [math.pi / 6.0 * k + 1e-4 for k in range(-30, 30)]])
    for t in angles:
        c, d, ga, gb, _, _ = ref = f64(t)
        assert np.allclose(f32(t), ref, atol=2e-5), t
        assert c * ga + d * gb == 1.0


@pytest.mark.parametrize("kp,ki", [(0.0, 0.0), (50.0, 200.0), (200.0, 20.0)])
def test_euler_loop_propagator_is_repeated_euler_steps(kp, ki):
    """With euler_dt > 0 a step's propagators are those of h / euler_dt Euler steps of the loop."""
    col = nb.njit(lambda a10, a12, h, sub: be._column(a10, a12, B0J, KMJ, RL, h, sub))
    a10, a12, dt, h = KEL * be.KQ0 - INVL * kp, INVL * ki, 2.5e-5, 2e-4
    E = np.eye(3) + dt * np.array([[-B0J, KMJ, 0.0], [a10, -RL, a12], [-1.0, 0.0, 0.0]])
    P, G = np.eye(3), np.zeros((3, 3))
    for k in range(8):
        P, G = E @ P, E @ G + dt * np.eye(3)
        if k == 3:
            half = (P[0].copy(), G[0].copy())
    c = np.array(col(a10, a12, h, dt))
    scale = np.r_[np.abs(P).max(1).repeat(3), np.abs(G).max(1).repeat(3)]
    assert np.allclose(c[:18], np.r_[P.ravel(), G.ravel()], rtol=1e-12, atol=1e-12 * scale.max())
    assert np.allclose(c[18:], np.r_[half[0], half[1]], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("kp,ki", [(0.0, 0.0), (50.0, 200.0), (200.0, 200.0)])
def test_continuous_loop_propagator_is_the_matrix_exponential(kp, ki):
    """With euler_dt = 0 they are e^{A h} and its integral (Pade (2, 2) over h/2, squared): within
    0.6 % of scipy's expm at 200 us, kp up to 200 (the fast mode at 9 krad/s)."""
    col = nb.njit(lambda a10, a12, h, sub: be._column(a10, a12, B0J, KMJ, RL, h, sub))
    a10, a12, h = KEL * be.KQ0 - INVL * kp, INVL * ki, 2e-4
    Z = np.zeros((6, 6))
    Z[:3, :3] = [[-B0J, KMJ, 0.0], [a10, -RL, a12], [-1.0, 0.0, 0.0]]
    Z[:3, 3:] = np.eye(3)
    X = expm(Z * h)
    c = np.array(col(a10, a12, h, 0.0))
    assert np.abs(c[:9] - X[:3, :3].ravel()).max() <= 6e-3 * np.abs(X[:3, :3]).max()
    assert np.abs(c[9:18] - X[:3, 3:].ravel()).max() <= 6e-3 * np.abs(X[:3, 3:]).max()


@pytest.mark.parametrize("x0,ref", STEADY)
def test_continuous_loop_agrees_with_a_fine_euler_reference(x0, ref):
    """The model's continuous loop in 25 steps of 200 us against the same model in Euler steps of
    1 us (5000 steps, commutation at every step): every representative gain's 5 ms cost within 25 %,
    and its best gain of them within 10 % of the best by the fine reference."""
    r = np.full(25, ref)
    fine = _euler(GAINS, x0, r, 2e-4, 1e-6)
    cont, viol = _exp(GAINS, x0, r, 2e-4, 0.0)
    assert not viol.any()
    assert np.abs(cont / fine - 1.0).max() < 0.25
    assert fine[np.argmin(cont)] <= 1.1 * fine.min()


@pytest.mark.parametrize("x0,ref", STEADY)
def test_euler_loop_reproduces_the_euler_prediction_where_it_is_stable(x0, ref):
    """The default's loop (8 Euler steps of 25 us a step) against the Euler kernel at 25 us itself:
    within 15 % for kp <= 50, where Euler at 25 us damps the fast mode (above kp ~75 it amplifies
    it, both kernels then predict large costs, and they part)."""
    r = np.full(25, ref)
    euler = _euler(GAINS, x0, r, 2e-4, 2.5e-5)
    mine, _ = _exp(GAINS, x0, r, 2e-4, 2.5e-5)
    stable = GAINS[:, 0] <= 50.0
    assert np.abs(mine[stable] / euler[stable] - 1.0).max() < 0.15
    assert np.argmin(mine) == np.argmin(euler)     # the same best of the nine


def test_bounded_rows_finish_equal_or_stop_sure_to_lose():
    """The early stop of the exponential kernel (as tests/test_prediction_bound.py for the Euler
    one): a row stops only once its cost exceeds its bound (the partial cost then loses too, the
    bound compared after rounding it up to float32), and a row that does not stop is exact."""
    rng = np.random.default_rng(7)
    gains = rng.uniform(0.0, 200.0, (64, 2))
    x0, ref = STEADY[0][0], np.full(25, STEADY[0][1])
    full, _ = _exp(gains, x0, ref, 2e-4, 2.5e-5)
    bound = full[np.roll(np.arange(64), 1)]
    c, v = _exp(gains, x0, ref, 2e-4, 2.5e-5, bound)
    stopped = 0
    for i in range(64):
        if c[i] != full[i]:
            stopped += 1
            assert c[i] <= full[i] and c[i] > bound[i]
        assert (c[i] <= bound[i]) == (full[i] <= bound[i])     # the same selection
    assert stopped > 0 and not v.any()


def test_lanes_are_independent_and_the_kernel_deterministic():
    """70 candidates (three chunks of LANES) give each candidate's cost of a call of its own, bit
    for bit, and twice the same: no lane reads another's, nothing depends on the batch."""
    rng = np.random.default_rng(11)
    gains = rng.uniform(0.0, 200.0, (70, 2))
    x0 = [0.3, 150.0, 0.5, -0.2, 0.4]
    ref = np.r_[np.full(4, 150.0), np.full(76, 100.0)]     # a step: saturated and unsaturated lanes
    c1, _ = _exp(gains, x0, ref, 2.5e-4, 1.25e-4)
    c2, _ = _exp(gains, x0, ref, 2.5e-4, 1.25e-4)
    assert np.array_equal(c1, c2)
    for i in range(70):
        assert _exp(gains[i:i + 1], x0, ref, 2.5e-4, 1.25e-4)[0][0] == c1[i]


@pytest.mark.parametrize("kind", ["bldc_prediction", "bldc_prediction_exponential"])
def test_the_elites_cost_from_de_is_the_cost_evaluate_gives(kind):
    """The tuner's keep compares the optimiser's gains with the gains in force at the cost that
    DE's initial population gave the elite (they are its row 0): the same bits as evaluating them
    alone, through a step (saturated and unsaturated lanes) and in steady state."""
    from hil.objectives.dispatch import KINDS, evaluate
    from hil.optim import OptimizerState, hyper_vector, minimize
    x0 = [0.3, 150.0, 0.5, -0.2, 0.4]
    for ref in (np.r_[np.full(4, 150.0), np.full(76, 100.0)], np.full(25, 150.0)):
        ctx = np.concatenate([[11.0, 2.5e-4, len(ref), -250.0, 250.0,
                               PRED_MODES["saturate"] if kind == "bldc_prediction" else 1.25e-4], THETA, x0, ref])
        for elite in ([50.0, 200.0], [13.7, 61.2], [200.0, 0.0]):
            r = minimize("code", kind, ctx, [0.0, 0.0], [200.0, 200.0], hyper_vector("code", {"NP": 25, "Gmax": 2,
                         "CR": 0.5, "F": 0.5}), OptimizerState.from_seed(5, 1), elite=np.array(elite))
            assert r.elite == tuple(float(v) for v in evaluate(KINDS[kind], np.array(elite), ctx))


def test_catscg_euler_is_the_old_default_bit_for_bit():
    """configs/tuner/catscg-euler.yaml: the default tuner before issue 21, the same ISE digits
    (hil simulate --condition noc|doc --seed 1 --tuner catscg-euler)."""
    assert run_closed_loop(build_run(scenario="noc", seed=1, tuner="catscg-euler")).ise == 26.136574300263096
    assert run_closed_loop(build_run(scenario="doc", seed=1, tuner="catscg-euler")).ise == 27.494331598962585


def test_default_tuner_is_deterministic_and_uses_the_exponential_kernel():
    cfg = build_run(scenario="doc", seed=1)
    assert cfg["tuner"]["prediction"]["integrator"] == "exponential"
    a, b = run_closed_loop(cfg), run_closed_loop(cfg)
    assert a.ise == b.ise and [c.gains for c in a.cycles] == [c.gains for c in b.cycles]
    assert any(c.extra["transient"] for c in a.cycles)      # both horizons were run


@pytest.mark.parametrize("sets,field", [
    (["tuner.prediction.constraint=count"], "tuner.prediction.integrator"),
    (["tuner.prediction.step_s=7.5e-5"], "tuner.prediction.step_s"),          # 3 Euler steps: not even
    (["tuner.prediction.step_s=3e-4"], "tuner.prediction.step_s"),            # 5 ms is no whole number of it
    (["tuner.prediction.transient_step_s=3.75e-4"], "tuner.prediction.transient_step_s"),
    (["tuner.prediction.settling_horizon_s=5.25e-3"], "tuner.prediction.settling_horizon_s"),   # 10.5 steps
    (["tuner.prediction.settling_horizon_s=2.5e-2"], "tuner.prediction.settling_horizon_s"),    # over 20 ms
    (["tuner.prediction.transient_horizon_s=null", "tuner.prediction.transient_dt_s=null"],
     "tuner.prediction.settling_horizon_s"),                                                    # settling what?
])
def test_config_errors_name_the_field(sets, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        build_run(sets=sets)
