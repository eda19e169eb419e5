"""The prediction kernels' early stop: a trial sure to lose to its feasible rival stops, and the
selection by the feasibility rules is the same as with full costs (DE keeps a trial's cost only
when it wins, and a winner always runs to the end)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.config import build_run
from hil.models import bldc, dc
from hil.objectives.catscg_bldc import PRED_MODES, prediction_costs
from hil.objectives.catscg_dc import dc_prediction_costs

N_F = 200


def _bldc_ctx(mode):
    motor = build_run(None)["motor"]
    th = bldc.theta_of([motor[n] for n in bldc.PARAM_NAMES])
    head = [11.0, 2.5e-5, N_F, -250.0, 250.0, PRED_MODES[mode]]
    return np.concatenate([head, th, [0.2, 135.0, 2.0, -1.0, 0.0], np.full(N_F, 150.0)])


def _dc_ctx(mode):
    motor = build_run(None, motor="dc", scenario="dc-steps")["motor"]
    th = dc.theta_of([motor[n] for n in dc.PARAM_NAMES])
    head = [1.0, 1e-4, N_F, -240.0, 240.0, PRED_MODES[mode]]
    return np.concatenate([head, th, [0.0, 80.0, 0.0], np.full(N_F, 100.0)])


KERNELS = [(prediction_costs, _bldc_ctx), (dc_prediction_costs, _dc_ctx)]


@pytest.mark.parametrize("mode", ["saturate", "count", "amount"])
@pytest.mark.parametrize("kernel,make", KERNELS, ids=["bldc", "dc"])
def test_bounded_rows_finish_equal_or_stop_sure_to_lose(kernel, make, mode):
    ctx = make(mode)
    rng = np.random.default_rng(7)
    gains = rng.uniform(0.0, 200.0, (64, 2))
    full_c, full_v = np.empty(64), np.empty(64)
    kernel(gains, ctx, full_c, full_v, np.full(64, math.inf))
    # each row's rival: another row's full result, feasible or not
    rival = np.roll(np.arange(64), 1)
    bound = np.where(full_v[rival] == 0.0, full_c[rival], math.inf)
    c, v = np.empty(64), np.empty(64)
    kernel(gains, ctx, c, v, bound)
    stopped = 0
    for i in range(64):
        kept_full = full_v[i] == 0.0 and full_c[i] <= bound[i] if math.isfinite(bound[i]) else True
        if math.isinf(bound[i]):
            assert (c[i], v[i]) == (full_c[i], full_v[i])
        if c[i] != full_c[i] or v[i] != full_v[i]:
            stopped += 1
            assert c[i] <= full_c[i] and v[i] <= full_v[i]            # a partial integral
            assert c[i] > bound[i] or (v[i] > 0.0 and mode != "saturate")
        # the selection of the feasibility rules (rival feasible): the trial wins iff feasible and cheaper
        if math.isfinite(bound[i]):
            wins = (v[i] == 0.0) and c[i] <= bound[i]
            assert wins == kept_full
            if wins:                                   # a winner ran to the end: its cost is exact
                assert (c[i], v[i]) == (full_c[i], full_v[i])
    assert stopped > 0, "no row stopped early: the bound is not used"



def test_batched_prediction_equals_one_candidate_at_a_time_bit_for_bit():
    """The vectorised kernel (candidates side by side, Theta in registers) against a plain
    Python loop over bldc.rates for each candidate: the same float operations, the same bits."""
    ctx = _bldc_ctx("count")
    pp, dt, n, u_min, u_max = ctx[0], ctx[1], int(ctx[2]), ctx[3], ctx[4]
    th, x0, ref = ctx[6:13], ctx[13:18], ctx[18:]
    gains = np.random.default_rng(3).uniform(0.0, 200.0, (9, 2))
    gains[:4] /= 100.0          # gentle gains: u stays within +-250 V
    cost, viol = np.empty(9), np.empty(9)
    prediction_costs(gains, ctx, cost, viol, np.full(9, math.inf))
    for i, (kp, ki) in enumerate(gains):
        x, c, v = [float(e) for e in x0], 0.0, 0.0
        for k in range(n):
            err = ref[k] - x[1]
            u = kp * err + ki * x[4]
            v += u > u_max or u < u_min
            d = bldc.rates(x[0], x[1], x[2], x[3], u, th, pp)
            x = [x[0] + dt * d[0], x[1] + dt * d[1], x[2] + dt * d[2], x[3] + dt * d[3], x[4] + dt * err]
            c += dt * (ref[k] - x[1]) ** 2
        assert (cost[i], viol[i]) == (c, v), i
    assert viol.max() > 0 and viol.min() == 0      # both kinds of candidate were checked
