"""Plant integration kernels of the drive: true motor, scenario, PI loop, measurement.

One call advances the closed loop by n steps of dt from global step index k0, so the result is
the same however the run is cut into chunks (time t = k * dt exactly, measurement noise a pure
function of (seed, k, channel)). Each step, at t_k:
  1. measure y_k = x_k + noise (theta, w, i_a, i_b),
  2. u_k = PI(kp, ki) on the measured speed, saturated to +-u_limit,
  3. record y_k, the controller integral, u_k, the true speed and the reference in `trace`,
  4. add dt * (ref_k - w_k)^2 to the ISE (true speed),
  5. forward-Euler step of the true motor with the scenario's parameters at t_k:
     p(t) = p_nom (1 + a cos(w t)) * step(t) * ramp(t) (eq. 33's drift, then the scenario's
     parameter steps and ramps; see firmware_sim.scenario.pack_shape for the layout).
"""

import math

import numba as nb
import numpy as np

from hil.models import bldc, dc
from hil.models.pi import pi_control
from hil.rng import hash_uniform

TRACE_COLUMNS = ("theta_meas", "w_meas", "ia_meas", "ib_meas", "integral", "u", "w_true", "ref")
N_TRACE = len(TRACE_COLUMNS)
# scenario vector layout (see Scenario.pack): load torque, load on, load off, noise x4
_LOAD_TQ, _LOAD_ON, _LOAD_OFF, _NOISE0 = 0, 1, 2, 3


@nb.njit(cache=True, inline="always")
def reference_at(t, ref_t, ref_v):
    """Piecewise-constant reference (rad/s): ref_v[i] from ref_t[i] on (ref_t strictly
    increasing; before ref_t[0]: ref_v[0]). A binary search: a day-long profile costs no more."""
    lo, hi = 0, ref_t.shape[0]   # the last i with ref_t[i] <= t is in [lo - 1, hi)
    while lo < hi:
        mid = (lo + hi) // 2
        if t >= ref_t[mid]:
            lo = mid + 1
        else:
            hi = mid
    return ref_v[max(lo - 1, 0)]


@nb.njit(cache=True, inline="always")
def noise(seed, k, channel, amplitude):
    """Uniform noise in [-amplitude, amplitude], a pure function of (seed, step, channel)."""
    if amplitude == 0.0:
        return 0.0
    c = np.uint64(k) * np.uint64(8) + np.uint64(channel)
    return amplitude * (2.0 * hash_uniform(seed, c) - 1.0)


@nb.njit(cache=True, inline="always")
def shape_factor(shape, t, i):
    """Step factor times ramp factor of parameter i at time t (s); shape row i as pack_shape lays it:
    [on, ramp from_s, ramp to_s, ramp factor, step at_s, step factor, ...] (steps padded with at_s inf)."""
    row = shape[i]
    f = 1.0
    for j in range(4, row.shape[0], 2):   # piecewise constant: the last step reached holds
        if t >= row[j]:
            f = row[j + 1]
    t0, t1, fr = row[1], row[2], row[3]
    if t >= t1:
        f *= fr
    elif t > t0:
        f *= 1.0 + (fr - 1.0) * (t - t0) / (t1 - t0)
    return f


@nb.njit(cache=True, inline="always")
def drifted(p_nom, amp, omega, shape, t, i):
    """Parameter i at time t (s): p * (1 + amp * cos(omega * t)) (eq. 33), times its steps and ramp
    when shape[i, 0] is set (p itself, to the bit, when neither applies)."""
    if amp[i] == 0.0:
        v = p_nom[i]
    else:
        v = p_nom[i] * (1.0 + amp[i] * math.cos(omega[i] * t))
    if shape[i, 0] != 0.0:
        v *= shape_factor(shape, t, i)
    return v


@nb.njit(cache=True)
def advance_bldc(x, k0, n, dt, p_nom, pole_pairs, gains, u_limit, ref_t, ref_v, scen,
                 drift_amp, drift_omega, shape, seed, trace, ise0=0.0):
    """Advance the BLDC closed loop n steps from step k0; x = [theta, w, ia, ib, integral].

    gains = [kp, ki]; p_nom = [b0, J, L, R, km, ke, tau_L]; shape: the parameters' steps and ramps
    (firmware_sim.scenario.pack_shape); returns ise0 plus the ISE of these steps (rad^2/s), summed
    on from ise0 so that a run's ISE is the same however it is cut into calls. trace must have
    at least n rows of N_TRACE columns.
    """
    kp, ki = gains[0], gains[1]
    p = np.empty(7)
    th = np.empty(7)
    ise = ise0
    for j in range(n):
        k = k0 + j
        t = k * dt
        ref = reference_at(t, ref_t, ref_v)
        ym0 = x[0] + noise(seed, k, 0, scen[_NOISE0])
        ym1 = x[1] + noise(seed, k, 1, scen[_NOISE0 + 1])
        ym2 = x[2] + noise(seed, k, 2, scen[_NOISE0 + 2])
        ym3 = x[3] + noise(seed, k, 3, scen[_NOISE0 + 3])
        err = ref - ym1
        u = pi_control(kp, ki, err, x[4], -u_limit, u_limit)
        trace[j, 0] = ym0
        trace[j, 1] = ym1
        trace[j, 2] = ym2
        trace[j, 3] = ym3
        trace[j, 4] = x[4]
        trace[j, 5] = u
        trace[j, 6] = x[1]
        trace[j, 7] = ref
        ise += dt * (ref - x[1]) ** 2
        for i in range(7):
            p[i] = drifted(p_nom, drift_amp, drift_omega, shape, t, i)
        if scen[_LOAD_ON] <= t <= scen[_LOAD_OFF]:
            p[6] += scen[_LOAD_TQ]
        bldc.theta_from_physical(p, th)
        d0, d1, d2, d3 = bldc.rates(x[0], x[1], x[2], x[3], u, th, pole_pairs)
        x[0] += dt * d0
        x[1] += dt * d1
        x[2] += dt * d2
        x[3] += dt * d3
        x[4] += dt * err
    return ise


@nb.njit(cache=True)
def measure_bldc(x, k, scen, seed, out):
    """Measured [theta, w, ia, ib, integral] at step k (same noise as advance_bldc's step k)."""
    for c in range(4):
        out[c] = x[c] + noise(seed, k, c, scen[_NOISE0 + c])
    out[4] = x[4]


@nb.njit(cache=True)
def advance_dc(x, k0, n, dt, p_nom, gains, u_limit, open_loop_v, ref_t, ref_v, scen,
               drift_amp, drift_omega, shape, seed, trace, ise0=0.0):
    """Advance the DC drive n steps from step k0; x = [ia, w, integral].

    Speed control (PI on measured speed) when open_loop_v is NaN, else the constant armature
    voltage open_loop_v (V). p_nom = [Ra, La, Bm, J, K, TL]. Trace columns as TRACE_COLUMNS,
    with theta and i_b unused (0). Returns ise0 plus the ISE of these steps (rad^2/s).
    """
    kp, ki = gains[0], gains[1]
    p = np.empty(6)
    ise = ise0
    for j in range(n):
        k = k0 + j
        t = k * dt
        ref = reference_at(t, ref_t, ref_v)
        ym_i = x[0] + noise(seed, k, 2, scen[_NOISE0 + 2])
        ym_w = x[1] + noise(seed, k, 1, scen[_NOISE0 + 1])
        err = ref - ym_w
        if math.isnan(open_loop_v):
            u = pi_control(kp, ki, err, x[2], -u_limit, u_limit)
        else:
            u = open_loop_v
        trace[j, 0] = 0.0
        trace[j, 1] = ym_w
        trace[j, 2] = ym_i
        trace[j, 3] = 0.0
        trace[j, 4] = x[2]
        trace[j, 5] = u
        trace[j, 6] = x[1]
        trace[j, 7] = ref
        ise += dt * (ref - x[1]) ** 2
        for i in range(6):
            p[i] = drifted(p_nom, drift_amp, drift_omega, shape, t, i)
        if scen[_LOAD_ON] <= t <= scen[_LOAD_OFF]:
            p[5] += scen[_LOAD_TQ]
        dia, dw = dc.rates(x[0], x[1], u, p)
        x[0] += dt * dia
        x[1] += dt * dw
        x[2] += dt * err
    return ise


@nb.njit(cache=True)
def measure_dc(x, k, scen, seed, out):
    """Measured [ia, w, integral] at step k (same noise as advance_dc's step k)."""
    out[0] = x[0] + noise(seed, k, 2, scen[_NOISE0 + 2])
    out[1] = x[1] + noise(seed, k, 1, scen[_NOISE0 + 1])
    out[2] = x[2]
