"""Plant integration kernels of the drive: true motor, scenario, PI loop, measurement.

One call advances the closed loop by n steps of dt from global step index k0, so the result is
the same however the run is cut into chunks (time t = k * dt exactly, measurement noise a pure
function of (seed, k, channel)). Each step, at t_k:
  1. measure y_k = x_k + noise (theta, w, i_a, i_b),
  2. u_k = PI(kp, ki) on the measured speed, saturated to +-u_limit; with a control vector
     (ctrl, the drive's Set_Controller_Mode / Set_Input_Torque / Set_Limits) the current stage
     follows (current_stage),
  3. record y_k, the controller integral, u_k, the true speed and the reference in `trace`,
  4. add dt * (ref_k - w_k)^2 to the ISE (true speed),
  5. forward-Euler step of the true motor with the scenario's parameters at t_k:
     p(t) = p_nom (1 + a cos(w t)) * step(t) * ramp(t) (eq. 33's drift, then the scenario's
     parameter steps and ramps; see firmware_sim.scenario.pack_shape for the layout).

The current stage, as an ODrive's controller ahead of its current loop, in the current whose
torque is km times it (the BLDC's hil.models.bldc.torque_current, the DC's armature current):
torque mode bypasses the speed PI (its integral held) for a current loop on ctrl's reference, which
is first reduced past the velocity limit (ODrive's enable_torque_mode_vel_limit) and clamped to
+-the current limit; in velocity mode a finite current limit bounds the PI's voltage to what the
current loop would apply at +-the limit (the integral held while it binds). The current loop is
hil.models.pi.current_voltage, predictive on the motor's nominal parameters (what an ODrive
measures at calibration) from the measured state, bandwidth CURRENT_BANDWIDTH: on NOC's motor it
holds the limit to 1e-4; DOC's drift takes it up to about 10 % past (docs/protocol.md), and no loop
holds it once u is saturated at +-u_limit (past the speed the DC link can drive). With the default ctrl (velocity
mode, no limit) the loop is the speed PI alone, bit for bit.
"""

import math

import numba as nb
import numpy as np

from hil.models import bldc, dc
from hil.models.pi import current_voltage, pi_control
from hil.models.reference import reference_at
from hil.rng import hash_uniform

TRACE_COLUMNS = ("theta_meas", "w_meas", "ia_meas", "ib_meas", "integral", "u", "w_true", "ref")
N_TRACE = len(TRACE_COLUMNS)
# scenario vector layout (see Scenario.pack): load torque, load on, load off, noise x4
_LOAD_TQ, _LOAD_ON, _LOAD_OFF, _NOISE0 = 0, 1, 2, 3
# control vector (PlantRunner.ctrl): torque mode (1.0) or velocity (0.0), current reference (A),
# current limit (A; inf: none), velocity limit of torque mode (rad/s; inf: none)
CTRL_TORQUE_MODE, CTRL_I_REF, CTRL_I_LIMIT, CTRL_W_LIMIT = 0, 1, 2, 3
N_CTRL = 4
CURRENT_BANDWIDTH = 2.0 * math.pi * 5000.0   # rad/s: the current loop's (hil.models.pi.current_voltage)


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


@nb.njit(cache=True)
def cos_sources(amp, omega):
    """For each parameter i, the first parameter j <= i that drifts at the same omega (-1: i does not
    drift): a step evaluates one cos per distinct frequency (DOC: 3 for 6 drifting parameters)."""
    src = np.full(amp.shape[0], -1, dtype=np.int64)
    for i in range(amp.shape[0]):
        if amp[i] != 0.0:
            src[i] = i
            for j in range(i):
                if amp[j] != 0.0 and omega[j] == omega[i]:
                    src[i] = j
                    break
    return src


@nb.njit(cache=True, inline="always")
def drifted_all(p_nom, amp, omega, shape, t, src, cs, p):
    """Each parameter at time t (s) into p: p_nom * (1 + amp * cos(omega * t)) (eq. 33), times its
    steps and ramp when shape[i, 0] is set (p_nom itself, to the bit, when neither applies); cos(omega
    t) evaluated once per distinct omega (src: cos_sources; cs: scratch). Returns whether p changed."""
    changed = False
    for i in range(p.shape[0]):
        j = src[i]
        if j < 0:
            v = p_nom[i]
        else:
            if j == i:
                cs[i] = math.cos(omega[i] * t)
            v = p_nom[i] * (1.0 + amp[i] * cs[j])
        if shape[i, 0] != 0.0:
            v *= shape_factor(shape, t, i)
        if v != p[i]:
            p[i] = v
            changed = True
    return changed


@nb.njit(cache=True, inline="always")
def torque_reference(ctrl, w, kp, r):
    """Torque mode's current reference (A) at speed w (rad/s): ctrl's, within (+-w_limit - w) kp / r
    (ODrive's limitVel with the speed PI's kp, V s/rad, as the current it drives through r, ohm),
    then within +-the current limit."""
    i = ctrl[CTRL_I_REF]
    w_lim = ctrl[CTRL_W_LIMIT]
    if w_lim < math.inf:
        i = min(max(i, (-w_lim - w) * kp / r), (w_lim - w) * kp / r)
    lim = ctrl[CTRL_I_LIMIT]
    return min(max(i, -lim), lim)


@nb.njit(cache=True, inline="always")
def current_stage(ctrl, u, err, i, w, q0, q1, kp, r, alpha, u_limit):
    """(u in V, the speed integral's rate in rad/s) after the current stage: torque mode's current
    loop, or the speed PI's u (V) within the current limit. i: the measured torque current (A);
    q0 + q1 u: its value after this step (A; the nominal model's); w: the measured speed (rad/s);
    err: the speed error (rad/s); r: the nominal resistance (ohm)."""
    if ctrl[CTRL_TORQUE_MODE] != 0.0:
        v = current_voltage(q0, q1, i, torque_reference(ctrl, w, kp, r), alpha)
        return min(max(v, -u_limit), u_limit), 0.0
    hi = current_voltage(q0, q1, i, ctrl[CTRL_I_LIMIT], alpha)
    lo = current_voltage(q0, q1, i, -ctrl[CTRL_I_LIMIT], alpha)
    if u > hi:
        return max(hi, -u_limit), 0.0
    if u < lo:
        return min(lo, u_limit), 0.0
    return u, err


@nb.njit(cache=True, inline="always")
def _staged(ctrl):
    """Whether ctrl asks for the current stage (torque mode, or a finite current limit)."""
    return ctrl[CTRL_TORQUE_MODE] != 0.0 or ctrl[CTRL_I_LIMIT] < math.inf


@nb.njit(cache=True)
def advance_bldc(x, k0, n, dt, p_nom, pole_pairs, gains, u_limit, ref_t, ref_v, scen,
                 drift_amp, drift_omega, shape, seed, trace, ise0=0.0, ctrl=None):
    """Advance the BLDC closed loop n steps from step k0; x = [theta, w, ia, ib, integral].

    gains = [kp, ki]; p_nom = [b0, J, L, R, km, ke, tau_L]; shape: the parameters' steps and ramps
    (firmware_sim.scenario.pack_shape); returns ise0 plus the ISE of these steps (rad^2/s), summed
    on from ise0 so that a run's ISE is the same however it is cut into calls. trace must have
    at least n rows of N_TRACE columns. ctrl: the control vector (N_CTRL; None: the speed PI alone).
    """
    kp, ki = gains[0], gains[1]
    alpha = 1.0 - math.exp(-CURRENT_BANDWIDTH * dt)   # the current loop's, on the nominal model th_n
    p = np.full(7, np.nan)   # (NaN: the first step computes Theta whatever p is)
    th = np.empty(7)
    th_n = np.empty(7)
    bldc.theta_from_physical(p_nom, th_n)
    src = cos_sources(drift_amp, drift_omega)
    cs = np.empty(7)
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
        rate = err
        if ctrl is not None and _staged(ctrl):
            iq = bldc.torque_current(ym0, ym2, ym3)
            q0, q1 = bldc.torque_current_step(ym0, ym1, ym2, ym3, th_n, pole_pairs, dt)
            u, rate = current_stage(ctrl, u, err, iq, ym1, q0, q1, kp, p_nom[3], alpha, u_limit)
        trace[j, 0] = ym0
        trace[j, 1] = ym1
        trace[j, 2] = ym2
        trace[j, 3] = ym3
        trace[j, 4] = x[4]
        trace[j, 5] = u
        trace[j, 6] = x[1]
        trace[j, 7] = ref
        ise += dt * (ref - x[1]) ** 2
        # Theta of the parameters at t, recomputed only when one changed (the same values)
        if drifted_all(p_nom, drift_amp, drift_omega, shape, t, src, cs, p):
            bldc.theta_from_physical(p, th)
        th[6] = p[6] + scen[_LOAD_TQ] if scen[_LOAD_ON] <= t <= scen[_LOAD_OFF] else p[6]
        d0, d1, d2, d3 = bldc.rates(x[0], x[1], x[2], x[3], u, th, pole_pairs)
        x[0] += dt * d0
        x[1] += dt * d1
        x[2] += dt * d2
        x[3] += dt * d3
        x[4] += dt * rate
    return ise


@nb.njit(cache=True)
def measure_bldc(x, k, scen, seed, out):
    """Measured [theta, w, ia, ib, integral] at step k (same noise as advance_bldc's step k)."""
    for c in range(4):
        out[c] = x[c] + noise(seed, k, c, scen[_NOISE0 + c])
    out[4] = x[4]


@nb.njit(cache=True)
def advance_dc(x, k0, n, dt, p_nom, gains, u_limit, open_loop_v, ref_t, ref_v, scen,
               drift_amp, drift_omega, shape, seed, trace, ise0=0.0, ctrl=None):
    """Advance the DC drive n steps from step k0; x = [ia, w, integral].

    Speed control (PI on measured speed, then ctrl's current stage as advance_bldc's) when
    open_loop_v is NaN, else the constant armature voltage open_loop_v (V). p_nom = [Ra, La, Bm,
    J, K, TL]. Trace columns as TRACE_COLUMNS, with theta and i_b unused (0). Returns ise0 plus
    the ISE of these steps (rad^2/s).
    """
    kp, ki = gains[0], gains[1]
    alpha = 1.0 - math.exp(-CURRENT_BANDWIDTH * dt)
    p = np.empty(6)
    src = cos_sources(drift_amp, drift_omega)
    cs = np.empty(6)
    ise = ise0
    for j in range(n):
        k = k0 + j
        t = k * dt
        ref = reference_at(t, ref_t, ref_v)
        ym_i = x[0] + noise(seed, k, 2, scen[_NOISE0 + 2])
        ym_w = x[1] + noise(seed, k, 1, scen[_NOISE0 + 1])
        err = ref - ym_w
        rate = err
        if math.isnan(open_loop_v):
            u = pi_control(kp, ki, err, x[2], -u_limit, u_limit)
            if ctrl is not None and _staged(ctrl):
                q0 = ym_i - dt * (p_nom[0] * ym_i + p_nom[4] * ym_w) / p_nom[1]   # eq. 22 at u = 0, nominal
                u, rate = current_stage(ctrl, u, err, ym_i, ym_w, q0, dt / p_nom[1], kp, p_nom[0], alpha, u_limit)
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
        drifted_all(p_nom, drift_amp, drift_omega, shape, t, src, cs, p)
        if scen[_LOAD_ON] <= t <= scen[_LOAD_OFF]:
            p[5] += scen[_LOAD_TQ]
        dia, dw = dc.rates(x[0], x[1], u, p)
        x[0] += dt * dia
        x[1] += dt * dw
        x[2] += dt * rate
    return ise


@nb.njit(cache=True)
def measure_dc(x, k, scen, seed, out):
    """Measured [ia, w, integral] at step k (same noise as advance_dc's step k)."""
    out[0] = x[0] + noise(seed, k, 2, scen[_NOISE0 + 2])
    out[1] = x[1] + noise(seed, k, 1, scen[_NOISE0 + 1])
    out[2] = x[2]
