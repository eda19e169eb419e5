"""Motor, controller and plant kernels against hand-derived values (papers 000 and 001).

Expected values are derived in the comments from the papers' equations, or recomputed here by an
independent plain-Python implementation of those equations; none is copied from a run.
"""

import math

import numpy as np
import pytest

from firmware_sim.plant import N_TRACE, TRACE_COLUMNS, advance_bldc, measure_bldc
from firmware_sim.scenario import Plant
from hil.config import load_section
from hil.models import bldc, dc
from hil.models.pi import pi_control

TWO_PI = 2.0 * math.pi

# ---------------------------------------------------------------------------------------------
# DC motor (paper 001, eq. 22, Table 16)
# ---------------------------------------------------------------------------------------------

# Table 16: Ra (ohm), La (H), Bm (N m s/rad), J (kg m^2), K (V s/rad), TL (N m)
TABLE16 = [0.6, 0.03, 0.1, 0.6, 1.85, 15.0]


def _dc_equilibrium(p, v):
    """Steady state of eq. 22 solved as a linear system (independent of dc.steady_state).

    di/dt = 0:  Ra i + K w = v;   dw/dt = 0:  K i - Bm w = TL.
    """
    ra, _la, bm, _j, k, tl = p
    a = np.array([[ra, k], [k, -bm]])
    return np.linalg.solve(a, np.array([v, tl]))


def test_dc_steady_state_at_240V_matches_paper_001():
    # Section 3.2 of paper 001: "the velocity ... reaches the steady-state value of 124.9103 rad/s,
    # while the armature current ... stabilizes at a value of 14.8600 A" (240 V step).
    # By hand: w = (v - Ra TL / K) / (K + Ra Bm / K) = (240 - 4.86486) / 1.882432 = 124.9103,
    #          i = (Bm w + TL) / K = (12.49103 + 15) / 1.85 = 14.8600.
    ia, w = dc.steady_state(TABLE16, 240.0)
    assert w == pytest.approx(124.9103, abs=5e-4)
    assert ia == pytest.approx(14.8600, abs=5e-4)
    i_ref, w_ref = _dc_equilibrium(TABLE16, 240.0)
    assert ia == pytest.approx(i_ref, rel=1e-12)
    assert w == pytest.approx(w_ref, rel=1e-12)
    # rates vanish there
    dia, dw = dc.rates(ia, w, 240.0, np.array(TABLE16))
    assert abs(dia) < 1e-9 and abs(dw) < 1e-9


def test_dc_steady_state_other_voltages_is_linear_system_solution():
    for v in (0.0, 24.0, 120.0, 300.0):
        ia, w = dc.steady_state(TABLE16, v)
        i_ref, w_ref = _dc_equilibrium(TABLE16, v)
        assert ia == pytest.approx(i_ref, rel=1e-12, abs=1e-12)
        assert w == pytest.approx(w_ref, rel=1e-12, abs=1e-12)


def test_dc_euler_step_response_converges_to_steady_state():
    # From the initial state of paper 001 section 3.2 (22.8284 A, 122.3259 rad/s). The linearised
    # system [[-Ra/La, -K/La], [K/J, -Bm/J]] = [[-20, -61.67], [3.083, -0.1667]] has eigenvalues
    # -10.08 +- 9.6j: the transient decays as exp(-10.08 t), so after 3 s it is ~1e-13 of its
    # start (~2.6 rad/s) and forward Euler with dt = 1e-4 (|lambda| dt = 1.4e-3) is stable and has
    # the same fixed point as the ODE.
    p = np.array(TABLE16)
    n, dt = 30000, 1e-4
    out = np.empty((n + 1, 2))
    dc.step_response(p, 22.8284, 122.3259, 240.0, dt, n, out)
    assert out[0, 0] == 22.8284 and out[0, 1] == 122.3259
    ia_ss, w_ss = dc.steady_state(p, 240.0)
    assert out[-1, 0] == pytest.approx(ia_ss, abs=1e-6)
    assert out[-1, 1] == pytest.approx(w_ss, abs=1e-6)
    # "The transient lasts approximately 0.5 second": within 1 % of the final speed change by then
    k05 = round(0.5 / dt)
    assert abs(out[k05, 1] - w_ss) < 0.01 * abs(122.3259 - w_ss) + 0.05
    # the current decreases towards 14.86 A, as the paper describes
    assert out[-1, 0] < out[0, 0]


def test_dc_step_response_is_forward_euler():
    # Three steps by hand of x_{k+1} = x_k + dt f(x_k) with eq. 22 written out here.
    ra, la, bm, j, k, tl = TABLE16
    dt, v = 1e-3, 240.0
    ia, w = 22.8284, 122.3259
    expected = [(ia, w)]
    for _ in range(3):
        dia = (v - ra * ia - k * w) / la
        dw = (k * ia - bm * w - tl) / j
        ia, w = ia + dt * dia, w + dt * dw
        expected.append((ia, w))
    out = np.empty((4, 2))
    dc.step_response(np.array(TABLE16), 22.8284, 122.3259, v, dt, 3, out)
    np.testing.assert_allclose(out, np.array(expected), rtol=1e-13)


def test_dc_theta_form_equals_physical_form():
    th = dc.theta_of(TABLE16)
    ra, la, bm, j, k, tl = TABLE16
    np.testing.assert_allclose(th, [ra / la, k / la, 1 / la, bm / j, k / j, tl / j], rtol=1e-15)
    rng = np.random.default_rng(3)
    for _ in range(20):
        ia, w, v = rng.uniform(-30, 30), rng.uniform(-200, 200), rng.uniform(-250, 250)
        a = dc.rates(ia, w, v, np.array(TABLE16))
        b = dc.rates_theta(ia, w, v, th)
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# BLDC commutation and back-EMF (paper 000, eqs. 4, 8, Table 2)
# ---------------------------------------------------------------------------------------------

def _wrap(theta):
    """Angle reduced into [-pi/6, 11 pi/6), the domain on which eqs. 4 and 8 are written."""
    return (theta + math.pi / 6) % TWO_PI - math.pi / 6


def eta_ref(theta):
    """Eq. 4 written out literally."""
    t = _wrap(theta)
    if t < math.pi / 6:
        return 0.0
    if t < 5 * math.pi / 6:
        return 1.0
    if t < 7 * math.pi / 6:
        return 0.0
    return -1.0


def ebar_ref(theta):
    """Eq. 8 written out literally."""
    t = _wrap(theta)
    if t < math.pi / 6:
        return 6 * t / math.pi
    if t < 5 * math.pi / 6:
        return 1.0
    if t < 7 * math.pi / 6:
        return -6 * (t - math.pi) / math.pi
    return -1.0


# Table 2 of paper 000 (120-degree conduction): (interval start, end in units of pi/6,
# V_aN, V_bN, V_cN) with + = +Vs/2, - = -Vs/2, off = 0.
SIGN = {"+": 1.0, "-": -1.0, "off": 0.0}
TABLE2 = [
    (0, 1, "off", "-", "+"),
    (1, 3, "+", "-", "off"),
    (3, 5, "+", "off", "-"),
    (5, 7, "off", "+", "-"),
    (7, 9, "-", "+", "off"),
    (9, 11, "-", "off", "+"),
    (11, 12, "off", "-", "+"),
]


def _interior_points(start, end, m=7):
    """m angles strictly inside (start, end) pi/6, away from the switching instants."""
    a, b = start * math.pi / 6, end * math.pi / 6
    return [a + (b - a) * (i + 0.5) / m for i in range(m)]


@pytest.mark.parametrize("row", TABLE2, ids=[f"{r[0]}-{r[1]}pi/6" for r in TABLE2])
def test_commutation_matches_table2(row):
    start, end, a, b, c = row
    for th in _interior_points(start, end):
        assert bldc.commutation(th) == SIGN[a]
        assert bldc.commutation(th - 2 * math.pi / 3) == SIGN[b]
        assert bldc.commutation(th - 4 * math.pi / 3) == SIGN[c]


@pytest.mark.parametrize("row", TABLE2, ids=[f"{r[0]}-{r[1]}pi/6" for r in TABLE2])
def test_line_voltages_match_table2(row):
    # V_ab = V_aN - V_bN, V_bc = V_bN - V_cN with the phase voltages +-Vs/2 or 0 of Table 2
    start, end, a, b, c = row
    u = 48.0
    for th in _interior_points(start, end):
        vab, vbc = bldc.line_voltages(th, u)
        assert vab == pytest.approx(u / 2 * (SIGN[a] - SIGN[b]), abs=1e-12)
        assert vbc == pytest.approx(u / 2 * (SIGN[b] - SIGN[c]), abs=1e-12)
        # V_ca = -(V_ab + V_bc) = V_cN - V_aN closes the loop
        assert -(vab + vbc) == pytest.approx(u / 2 * (SIGN[c] - SIGN[a]), abs=1e-12)


def test_table2_two_phases_conduct_in_every_sector():
    # 120-degree conduction: exactly one phase + and one phase - at any angle, so V_ab and V_bc
    # take only the values {0, +-Vs/2, +-Vs}
    for th in np.linspace(-3 * TWO_PI, 3 * TWO_PI, 2001):
        etas = sorted(bldc.commutation(th - k * 2 * math.pi / 3) for k in range(3))
        if min(abs(_wrap(th) - k * math.pi / 6) for k in range(-1, 13, 2)) < 1e-9:
            continue  # switching instant
        assert etas == [-1.0, 0.0, 1.0]


def test_back_emf_shape_eq8_over_one_turn():
    thetas = np.linspace(-math.pi / 6, 11 * math.pi / 6, 1201, endpoint=False)
    for th in thetas:
        assert bldc.back_emf_shape(th) == pytest.approx(ebar_ref(th), abs=1e-12)
    # hand values: ramps through 0 at 0 and pi, flat tops at +-1
    assert bldc.back_emf_shape(0.0) == pytest.approx(0.0, abs=1e-15)
    assert bldc.back_emf_shape(math.pi / 12) == pytest.approx(0.5)
    assert bldc.back_emf_shape(math.pi / 2) == 1.0
    assert bldc.back_emf_shape(math.pi) == pytest.approx(0.0, abs=1e-12)
    assert bldc.back_emf_shape(13 * math.pi / 12) == pytest.approx(-0.5)
    assert bldc.back_emf_shape(3 * math.pi / 2) == -1.0


def test_back_emf_shape_is_continuous_and_bounded():
    # eq. 8 is continuous (the ramps meet the flats at +-1): no jumps at the sector edges
    for k in range(-1, 13, 2):
        edge = k * math.pi / 6
        lo, hi = bldc.back_emf_shape(edge - 1e-9), bldc.back_emf_shape(edge + 1e-9)
        assert abs(lo - hi) < 1e-7
    for th in np.linspace(-20, 20, 4001):
        assert -1.0 <= bldc.back_emf_shape(th) <= 1.0


@pytest.mark.parametrize("turns", [-5, -3, -2, -1, 1, 2, 3, 7])
def test_shapes_are_2pi_periodic_including_negative_angles(turns):
    for th in np.linspace(-math.pi / 6 + 1e-6, 11 * math.pi / 6 - 1e-6, 97):
        shifted = th + turns * TWO_PI
        assert bldc.back_emf_shape(shifted) == pytest.approx(ebar_ref(th), abs=1e-9)
        if min(abs(th - k * math.pi / 6) for k in range(-1, 13, 2)) > 1e-6:
            assert bldc.commutation(shifted) == eta_ref(th)


def test_phases_b_and_c_lag_a_by_120_and_240_degrees():
    # eqs. 6-7 and the phase voltages of section 2: phase b is phase a at theta - 2 pi / 3
    for th in np.linspace(-7.0, 7.0, 301):
        _check_three_phase_emf(th)


def _check_three_phase_emf(th):
    # torque(theta, ia, ib, km) with (ia, ib) = (1, 0) and (0, 1) exposes C and D of eq. 13:
    # C = e(th) - e(th - 4pi/3), D = e(th - 2pi/3) - e(th - 4pi/3)
    c = bldc.torque(th, 1.0, 0.0, 1.0)
    d = bldc.torque(th, 0.0, 1.0, 1.0)
    ea, eb, ec = ebar_ref(th), ebar_ref(th - 2 * math.pi / 3), ebar_ref(th - 4 * math.pi / 3)
    assert c == pytest.approx(ea - ec, abs=1e-9)
    assert d == pytest.approx(eb - ec, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# BLDC dynamics (eqs. 1-3, 9-11, 13)
# ---------------------------------------------------------------------------------------------

# Table 3 of paper 000: b0, J, L, R, km, ke, tau_L; P = 11
TABLE3 = [3.1288e-4, 5.0600e-4, 1.0700e-3, 0.8440, 0.2310, 0.2310, 0.0]
P = 11


def test_theta_of_is_eq13_vector():
    # Theta = [b0/J, km/J, ke/L, R/L, 1/L, 1/J, tau_L]; with these round numbers, by hand:
    p = [2.0, 4.0, 5.0, 10.0, 8.0, 15.0, 0.3]  # b0, J, L, R, km, ke, tau_L
    np.testing.assert_allclose(bldc.theta_of(p), [0.5, 2.0, 3.0, 2.0, 0.2, 0.25, 0.3], rtol=1e-15)
    # Table 3: 1/L = 934.579 1/H, 1/J = 1976.28 1/(kg m^2), R/L = 788.785 1/s
    th = bldc.theta_of(TABLE3)
    assert th[4] == pytest.approx(934.579, rel=1e-5)
    assert th[5] == pytest.approx(1976.28, rel=1e-5)
    assert th[3] == pytest.approx(788.785, rel=1e-5)
    assert th[6] == 0.0


def _random_states(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (rng.uniform(-4 * TWO_PI, 4 * TWO_PI), rng.uniform(-300, 300), rng.uniform(-20, 20),
               rng.uniform(-20, 20), rng.uniform(-250, 250))


@pytest.mark.parametrize("tau_l", [0.0, 0.7])
def test_mechanical_equation_eq9_with_torque_eq11(tau_l):
    # J dw/dt + b0 w + tau_L = tau_e, tau_e = km (ia e(th) + ib e(th-2pi/3) + ic e(th-4pi/3)),
    # ic = -ia - ib; dtheta/dt = P w (eq. 10)
    p = list(TABLE3)
    p[6] = tau_l
    b0, j, _l, _r, km, _ke, tl = p
    th = bldc.theta_of(p)
    for theta, w, ia, ib, u in _random_states(200, 1):
        ic = -ia - ib
        tau_e = km * (ia * ebar_ref(theta) + ib * ebar_ref(theta - 2 * math.pi / 3)
                      + ic * ebar_ref(theta - 4 * math.pi / 3))
        assert bldc.torque(theta, ia, ib, km) == pytest.approx(tau_e, rel=1e-9, abs=1e-12)
        d_theta, dw, _dia, _dib = bldc.rates(theta, w, ia, ib, u, th, P)
        assert d_theta == pytest.approx(P * w, rel=1e-15)
        assert j * dw + b0 * w + tl == pytest.approx(tau_e, rel=1e-9, abs=1e-9)


def test_electrical_equations_1_to_3_hold_for_the_derived_current_rates():
    # With e_gamma = ke w e(th - phase) (eqs. 5-7), i_c = -i_a - i_b, and the inverter voltages
    # of Table 2, the derivatives from eq. 13 must satisfy eqs. 1-3 of the phase-to-phase model.
    b0, j, L, R, km, ke, tl = TABLE3
    th = bldc.theta_of(TABLE3)
    for theta, w, ia, ib, u in _random_states(300, 2):
        _, _, dia, dib = bldc.rates(theta, w, ia, ib, u, th, P)
        ic, dic = -ia - ib, -dia - dib
        ea, eb, ec = (ke * w * ebar_ref(theta - k * 2 * math.pi / 3) for k in range(3))
        na, nb, nc = (eta_ref(theta - k * 2 * math.pi / 3) for k in range(3))
        if min(abs(_wrap(theta) - k * math.pi / 6) for k in range(-1, 13, 2)) < 1e-9:
            continue
        vab, vbc, vca = u / 2 * (na - nb), u / 2 * (nb - nc), u / 2 * (nc - na)
        scale = abs(u) + abs(ke * w) + R * (abs(ia) + abs(ib)) + 1.0
        assert L * (dia - dib) + R * (ia - ib) + ea - eb == pytest.approx(vab, abs=1e-9 * scale)
        assert L * (dib - dic) + R * (ib - ic) + eb - ec == pytest.approx(vbc, abs=1e-9 * scale)
        assert L * (dic - dia) + R * (ic - ia) + ec - ea == pytest.approx(vca, abs=1e-9 * scale)


def test_steady_conduction_in_sector_a_plus_b_minus():
    # At theta = pi/3 (Table 2 row pi/6..pi/2: a +, b -, c off):
    #   e(pi/3) = 1, e(pi/3 - 2pi/3) = e(-pi/3 = 5pi/3) = -1, e(pi/3 - 4pi/3) = e(-pi = pi) = 0,
    #   V_ab = u, V_bc = -u/2.
    # With i_b = -i_a (c carries nothing), eq. 1 reads  u = 2 L di_a/dt + 2 R i_a + 2 ke w, so the
    # conduction current is steady at i_a = (u - 2 ke w) / (2 R), where eq. 13 must give
    # di_a/dt = di_b/dt = 0, and the torque is tau_e = km (i_a - i_b) = 2 km i_a.
    b0, j, L, R, km, ke, tl = TABLE3
    th = bldc.theta_of(TABLE3)
    theta, w, u = math.pi / 3, 100.0, 80.0
    assert bldc.line_voltages(theta, u) == pytest.approx((u, -u / 2), abs=1e-12)
    ia = (u - 2 * ke * w) / (2 * R)
    d_theta, dw, dia, dib = bldc.rates(theta, w, ia, -ia, u, th, P)
    assert abs(dia) < 1e-9 * u / L and abs(dib) < 1e-9 * u / L
    assert bldc.torque(theta, ia, -ia, km) == pytest.approx(2 * km * ia, rel=1e-12)
    assert dw == pytest.approx((2 * km * ia - b0 * w - tl) / j, rel=1e-12)
    assert d_theta == pytest.approx(P * w)
    # one ampere more than steady: the current decays at the rate R/L (di_a/dt = -R/L * 1 A)
    _, _, dia1, _ = bldc.rates(theta, w, ia + 1.0, -ia - 1.0, u, th, P)
    assert dia1 == pytest.approx(-R / L, rel=1e-9)


def test_rates_use_theta_not_physical_parameters():
    # rates must depend on the parameters only through Theta (eq. 13): two physical sets with
    # the same Theta give the same derivatives; Theta_6 Theta_7 = tau_L / J enters dw/dt only.
    p1 = [2.0, 4.0, 5.0, 10.0, 8.0, 15.0, 0.3]
    th = bldc.theta_of(p1)
    th_load = th.copy()
    th_load[6] = 1.3
    for theta, w, ia, ib, u in _random_states(50, 3):
        a = bldc.rates(theta, w, ia, ib, u, th, 2.0)
        b = bldc.rates(theta, w, ia, ib, u, th_load, 2.0)
        assert a[0] == b[0] and a[2] == b[2] and a[3] == b[3]
        assert a[1] - b[1] == pytest.approx(th[5] * (1.3 - 0.3), rel=1e-9)


# ---------------------------------------------------------------------------------------------
# PI controller (eq. 12)
# ---------------------------------------------------------------------------------------------

def test_pi_unsaturated_is_eq12():
    assert pi_control(2.0, 3.0, 5.0, 7.0, -100.0, 100.0) == 2.0 * 5.0 + 3.0 * 7.0
    assert pi_control(2.0, 3.0, -5.0, -7.0, -100.0, 100.0) == -31.0


def test_pi_saturates_at_both_limits():
    assert pi_control(50.0, 50.0, 150.0, 0.0, -250.0, 250.0) == 250.0   # 7500 V asked
    assert pi_control(50.0, 50.0, -150.0, -1.0, -250.0, 250.0) == -250.0
    assert pi_control(1.0, 0.0, 250.0, 0.0, -250.0, 250.0) == 250.0     # at the limit exactly
    assert pi_control(1.0, 0.0, 249.5, 0.0, -250.0, 250.0) == 249.5     # just inside
    assert pi_control(0.0, 1.0, 0.0, -300.0, -20.0, 250.0) == -20.0     # asymmetric limits
    assert pi_control(1.0, 1.0, 1.0, 1.0, -math.inf, math.inf) == 2.0


# ---------------------------------------------------------------------------------------------
# Plant kernel (firmware_sim.plant.advance_bldc)
# ---------------------------------------------------------------------------------------------

def _plant(scenario="doc", seed=7, **noise):
    motor, _ = load_section("motor", "bldc")
    scen, _ = load_section("scenario", scenario)
    if noise:
        scen["noise"] = {**scen["noise"], **noise}
    return Plant.from_config(motor, scen, seed)


DT = 5e-6
GAINS = np.array([0.8, 40.0])


def _advance(plant, x, k0, n, gains=GAINS, trace=None):
    if trace is None:
        trace = np.empty((n, N_TRACE))
    ise = advance_bldc(x, k0, n, DT, plant.p_nom, plant.pole_pairs, gains, plant.u_limit, plant.ref_t,
                       plant.ref_v, plant.scen, plant.drift_amp, plant.drift_omega, plant.shape,
                       plant.noise_seed, trace)
    return ise, trace


def test_trace_columns():
    assert N_TRACE == len(TRACE_COLUMNS) == 8
    assert TRACE_COLUMNS[1] == "w_meas" and TRACE_COLUMNS[6] == "w_true" and TRACE_COLUMNS[7] == "ref"


@pytest.mark.parametrize("cuts", [[1, 1, 3, 995, 19000], [7000, 7000, 6000], [5] * 40 + [19800]])
def test_advance_bldc_chunking_is_bit_for_bit(cuts):
    # DOC: load step at 0.5 s is outside 0.1 s, so start at k0 = 99000 (t = 0.495 s) to cross
    # the load switch-on at k = 100000, with noise and drift active
    plant = _plant("doc")
    n = sum(cuts)
    k0 = 99000
    x_whole = np.array([0.3, 140.0, 2.0, -1.0, 0.01])
    x_parts = x_whole.copy()
    ise_whole, tr_whole = _advance(plant, x_whole, k0, n)
    rows, ise_parts, k = [], 0.0, k0
    for c in cuts:
        d, tr = _advance(plant, x_parts, k, c)
        rows.append(tr[:c].copy())
        ise_parts += d
        k += c
    tr_parts = np.vstack(rows)
    assert np.array_equal(x_whole, x_parts)
    assert np.array_equal(tr_whole, tr_parts)
    # the ISE is a sum of the same terms grouped differently: equal up to rounding
    assert ise_parts == pytest.approx(ise_whole, rel=1e-12)


def test_advance_bldc_deterministic_for_a_seed_and_seed_matters():
    runs = []
    for seed in (7, 7, 8):
        plant = _plant("doc", seed=seed)
        x = np.array([0.0, 120.0, 0.0, 0.0, 0.0])
        ise, tr = _advance(plant, x, 0, 5000)
        runs.append((ise, tr.copy(), x))
    assert runs[0][0] == runs[1][0]
    assert np.array_equal(runs[0][1], runs[1][1]) and np.array_equal(runs[0][2], runs[1][2])
    assert not np.array_equal(runs[0][1][:, 1], runs[2][1][:, 1])  # other seed, other noise


def test_noise_bounded_by_configured_amplitudes():
    # DOC amplitudes (paper 000 section 4.1): +-0.01 rad, +-0.1 rad/s, +-0.001 A.
    n = 20000
    noisy = _plant("doc")
    amp = noisy.scen[3:7]
    assert list(amp) == [0.01, 0.1, 0.001, 0.001]
    # Speed noise enters the loop (the PI sees it); theta and current noise do not. So compare a
    # run with only theta/current noise to the same run with none: the true trajectory must be
    # identical and the measured theta, i_a, i_b differ by at most the amplitudes.
    quiet = _plant("doc", speed_rad_s=0.0, theta_rad=0.0, current_A=0.0)
    meas_only = _plant("doc", speed_rad_s=0.0)
    x_q = np.array([0.0, 100.0, 1.0, -1.0, 0.0])
    x_m = x_q.copy()
    _, tq = _advance(quiet, x_q, 100000, n)
    _, tm = _advance(meas_only, x_m, 100000, n)
    assert np.array_equal(x_q, x_m)
    for col in (1, 4, 5, 6, 7):
        assert np.array_equal(tq[:, col], tm[:, col]), TRACE_COLUMNS[col]
    for col, a in ((0, amp[0]), (2, amp[2]), (3, amp[3])):
        dev = np.abs(tm[:, col] - tq[:, col])
        assert dev.max() <= a * (1 + 1e-9), TRACE_COLUMNS[col]
        assert dev.max() > 0.9 * a, TRACE_COLUMNS[col]   # uniform over the range: reaches near a
        assert abs(np.mean(tm[:, col] - tq[:, col])) < 0.05 * a  # zero mean
    # speed: measured minus true speed is the noise itself, recorded side by side in the trace
    x = np.array([0.0, 100.0, 1.0, -1.0, 0.0])
    _, tr = _advance(noisy, x, 100000, n)
    dev = tr[:, 1] - tr[:, 6]
    assert np.abs(dev).max() <= amp[1] * (1 + 1e-9)
    assert np.abs(dev).max() > 0.9 * amp[1]
    # uniform on [-a, a]: variance a^2 / 3 (20000 samples: relative error of the variance ~1 %)
    assert np.var(dev) == pytest.approx(amp[1] ** 2 / 3, rel=0.05)


def test_measure_bldc_gives_the_measurement_of_the_next_step():
    plant = _plant("doc")
    x = np.array([0.0, 100.0, 1.0, -1.0, 0.0])
    _advance(plant, x, 0, 1234)
    meas = np.empty(5)
    measure_bldc(x, 1234, plant.scen, plant.noise_seed, meas)
    _, tr = _advance(plant, x.copy(), 1234, 1)
    assert np.array_equal(meas[:5], tr[0, :5])


def test_ise_equals_integral_recomputed_from_trace():
    # ISE = sum_k dt (ref_k - w_true_k)^2 over the steps (rectangle rule at t_k), from the trace
    plant = _plant("doc")
    x = plant.x0.copy()
    n = 60000   # 0.3 s from rest: the start-up dominates
    ise, tr = _advance(plant, x, 0, n, gains=np.array([0.5, 20.0]))
    recomputed = math.fsum(DT * (r - w) ** 2 for r, w in zip(tr[:, 7], tr[:, 6], strict=True))
    assert ise > 0
    assert ise == pytest.approx(recomputed, rel=1e-10)


def test_trace_reference_is_eq32_and_load_window_applies():
    # Eq. 32: 150 rad/s for t < 1 s, 100 for 1 <= t < 2, 125 after, at t = k dt.
    plant = _plant("noc")
    ks = np.array([0, 199999, 200000, 399999, 400000, 599999])
    expected = [150.0, 150.0, 100.0, 100.0, 125.0, 125.0]
    for k, e in zip(ks, expected, strict=True):
        x = np.zeros(5)
        _, tr = _advance(plant, x, int(k), 1)
        assert tr[0, 7] == e
    # the load of DOC (1 N m for 0.5 <= t <= 2.5 s) slows a coasting motor (gains 0, u = 0):
    # dw/dt = -b0/J w - tau/J; at w = 0 exactly -1/J (J drifts by 0.1 cos(2 pi t / 3) in DOC)
    doc = _plant("doc", speed_rad_s=0.0, theta_rad=0.0, current_A=0.0)
    for k, loaded in ((99999, False), (100000, True), (500000, True), (500001, False)):
        x = np.zeros(5)
        _advance(doc, x, k, 1, gains=np.zeros(2))
        t = k * DT
        j_t = TABLE3[1] * (1 + 0.1 * math.cos(2 * math.pi * t / 3))
        expected_dw = -1.0 / j_t if loaded else 0.0
        assert x[1] / DT == pytest.approx(expected_dw, rel=1e-9, abs=1e-9), k
