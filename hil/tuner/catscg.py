"""CATSCG (paper 000, Algorithm 2): identification then prediction, every tuning period.

`Catscg.cycle` is a pure function of its inputs and of the tuner's memory (elite Theta, elite
gains, generator states), all of which it reports, so any cycle can be re-run from a record.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from hil import slower
from hil.models import bldc, dc
from hil.objectives.catscg_bldc import ID_HEADER, PRED_HEADER, PRED_MODES, prediction_lead, steady_load
from hil.objectives.catscg_dc import dc_prediction_lead, dc_steady_load
from hil.objectives.dispatch import KINDS, evaluate
from hil.optim import OptimizerState, hyper_vector, prepare

# strategy -> (identification optimiser, prediction optimiser)
STRATEGY_OPTIMIZERS = {"catscg": "code", "ode": "ode", "oga": "oga", "opso": "opso"}
LEAD_WHEN = ("always", "reference_changes", "transients")
# "transients": a speed error (rad/s) beyond this at the window's end means the drive is still
# moving after a step: 10x the DOC speed noise (+-0.1 rad/s), 1 % of the smallest reference
TRANSIENT_ERROR_RAD_S = 1.0
TUNER_STREAM = 1


@dataclass
class Cycle:
    """What one tuning cycle took in and gave out."""

    step: int                      # sample index of the tuning instant
    state_before: dict             # generator states at entry (for replay)
    theta_before: list[float]
    gains_before: list[float]
    theta: list[float]             # identified Theta*
    id_cost: float
    gains: list[float]             # K* = [kp, ki]
    pred_cost: float
    pred_violations: float
    evaluations: int
    id_us: float
    pred_us: float
    extra: dict = field(default_factory=dict)

    @property
    def total_us(self) -> float:
        return self.id_us + self.pred_us


# motor kind -> (model module, state columns, identification kind, prediction kind, lead kernel,
# steady-load kernel, index of the load in Theta)
MODELS = {"bldc": (bldc, 5, "bldc_identification", "bldc_prediction", prediction_lead, steady_load, 6),
          "dc": (dc, 3, "dc_tuner_identification", "dc_tuner_prediction", dc_prediction_lead, dc_steady_load, 5)}


def theta_bounds(motor: dict, ident: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(nominal Theta, lower, upper) from the motor config: bound_scale times the nominal Theta
    (section 4.1); for the BLDC, tau_L in [0, tau_L_max_Nm] as in the paper."""
    model = MODELS[motor["kind"]][0]
    nominal = model.theta_of(np.array([motor[n] for n in model.PARAM_NAMES], dtype=np.float64))
    lo_s, hi_s = ident["bound_scale"]
    lo, hi = nominal * lo_s, nominal * hi_s
    if motor["kind"] == "bldc":
        lo[6], hi[6] = 0.0, ident["tau_L_max_Nm"]
        nominal[6] = min(max(nominal[6], lo[6]), hi[6])
    return nominal, lo, hi


class Catscg:
    """The host tuner of one drive (BLDC or DC model): window in, gains out."""

    def __init__(self, motor: dict, tuner: dict, seed: int, lead_s: float = 0.0, lead_when: str = "always"):
        """lead_s: time (s) from a tuning instant to the arrival of its gains at the drive; the
        prediction then starts from the model's state at that arrival, under the gains in force
        (0: the paper's loop, gains act at the tuning instant). lead_when: "always";
        "reference_changes": only when the reference changes within the lead or the horizon;
        "transients": then, and also while the speed error at the window's end exceeds
        TRANSIENT_ERROR_RAD_S (the settling after a step); a lead that starts in steady state
        runs with the load that makes the model's mean acceleration over the window zero (the
        load the drive holds, which the identification, tau_L <= tau_L_max_Nm, cannot see). In
        steady state the drive hardly moves during the lead, and the model's error in predicting
        it would only add noise."""
        if lead_when not in LEAD_WHEN:
            raise ValueError(f"lead_when must be one of {LEAD_WHEN}, got {lead_when!r}")
        self.lead_when = lead_when
        if tuner["strategy"] == "fixed":
            raise ValueError("strategy 'fixed' has no tuner")
        self.dt = tuner["dt_s"]
        self.n_w = round(tuner["window_s"] / self.dt)
        self.pred_dt = tuner["prediction"]["dt_s"] or self.dt
        self.n_f = round(tuner["horizon_s"] / self.pred_dt)
        # the horizon is integrated every step_every-th reference point (prediction.step_s)
        self.step_every = round((tuner["prediction"].get("step_s") or self.pred_dt) / self.pred_dt)
        self.n_f_steps = round(self.n_f / self.step_every)
        self.n_lead = round(lead_s / self.pred_dt)
        default = STRATEGY_OPTIMIZERS[tuner["strategy"]]
        self.identifier = tuner["identifier"] or default
        self.predictor = tuner["predictor"] or default
        opt = tuner["optimizer"]
        self.hyper_id = hyper_vector(self.identifier, opt)
        # the prediction's population and generations may differ from the identification's
        # (prediction.NP, prediction.Gmax; null: the optimizer's)
        budget = {k: tuner["prediction"][k] for k in ("NP", "Gmax") if tuner["prediction"].get(k) is not None}
        self.hyper_pred = hyper_vector(self.predictor, {**opt, **budget})
        ident, pred = tuner["identification"], tuner["prediction"]
        # through a step (the reference changes within transient_horizon_s, or the speed still
        # settles) the prediction looks transient_horizon_s ahead, integrated every
        # transient_every-th reference point: the 5 ms horizon sees only the saturated part of a
        # ~10 ms step (docs/adaptation.md). 0: the horizon is always horizon_s (the paper's loop)
        self.transient_every = round((pred.get("transient_dt_s") or self.pred_dt) / self.pred_dt)
        th_s = pred.get("transient_horizon_s")
        self.n_f_transient = round(th_s / (self.transient_every * self.pred_dt)) if th_s else 0
        # reference points a cycle takes, spaced pred_dt: the lead, then the longer horizon
        self.n_ref = self.n_lead + max(self.n_f, self.n_f_transient * self.transient_every)
        # with transient_integrator exponential, the transient horizon is integrated in steps of
        # transient_step_s (null: transient_dt_s), each the loop of transient_dt_s Euler steps
        self.tstep_every = round((pred.get("transient_step_s") or pred.get("transient_dt_s") or self.pred_dt)
                                 / self.pred_dt)
        self.n_t_steps = round(self.n_f_transient * self.transient_every / self.tstep_every)
        # a cycle that only settles after a step (the reference constant ahead, the speed still
        # off) looks settling_horizon_s ahead on the transient horizon's steps (null: as far as
        # through a step): 20 ms from a settling state fitted each time to a noisy window
        # is more wrong for longer (docs/adaptation.md)
        s_s = pred.get("settling_horizon_s")
        self.n_settle_f = round(s_s / (self.transient_every * self.pred_dt)) if s_s else self.n_f_transient
        self.n_settle_t = round(s_s / (self.tstep_every * self.pred_dt)) if s_s else self.n_t_steps
        # each cycle the gains move this fraction of the way from those in force to the
        # optimiser's (1: the paper's loop, take them); below 1 they follow the last few cycles'
        # choices, not the scatter of one cycle's model fitted on 50 us of noisy samples
        self.gain_move = float(pred.get("gain_move_fraction", 1.0))
        nominal, self.id_lo, self.id_hi = theta_bounds(motor, ident)
        self.theta = nominal if ident["initial"] == "nominal" else 0.5 * (self.id_lo + self.id_hi)
        self.gains = np.array([tuner["initial_gains"]["kp"], tuner["initial_gains"]["ki"]], dtype=np.float64)
        self.k_lo = np.array([pred["kp"][0], pred["ki"][0]])
        self.k_hi = np.array([pred["kp"][1], pred["ki"][1]])
        self.state = OptimizerState.from_seed(seed, TUNER_STREAM)
        _model, self.n_state, self.id_kind, self.pred_kind, self._lead, self._steady_load, self._load_index = \
            MODELS[motor["kind"]]
        # each horizon's kernel (prediction.integrator, transient_integrator): the Euler
        # prediction, or the same cost in long exponential steps (hil.objectives.bldc_exponential,
        # BLDC only) whose loop is that of the horizon's Euler steps (exponential_loop "euler") or
        # the continuous one ("continuous"); mode: the value of its context's last header slot
        self.exp_kind = "bldc_prediction_exponential"
        self.steady_mode = self.transient_mode = None
        loop_euler = pred.get("exponential_loop", "euler") == "euler"
        for key in ("integrator", "transient_integrator"):
            if pred.get(key, "euler") != "exponential":
                continue
            if motor["kind"] != "bldc":
                raise ValueError(f"prediction.{key} exponential is for the BLDC motor, not {motor['kind']!r}")
            if key == "integrator":
                self.steady_mode = self.pred_dt if loop_euler else 0.0
            else:
                self.transient_mode = self.pred_dt * self.transient_every if loop_euler else 0.0
        self.n_theta = self.id_lo.size
        pp = float(motor.get("pole_pairs", 1))
        mode = 0.0 if ident["integration"] == "backward" else 1.0
        self._ctx_id = np.zeros(ID_HEADER + self.n_state * (self.n_w + 1) + self.n_w)
        self._ctx_id[:ID_HEADER] = [pp, self.dt, self.n_w, mode]
        cmode = PRED_MODES[pred["constraint"]]
        # keep the gains in force unless the optimiser's predict a cost lower by this fraction
        # (0: the paper's loop, always take the optimiser's gains; see keeps())
        self.keep_unless_better = float(pred.get("keep_unless_better", 0.0))
        self.keep_margin = float(pred.get("keep_margin", 0.0))   # and by this much (rad^2 s)
        self._kind_ids = {k: KINDS[k] for k in (self.pred_kind, self.exp_kind)}
        # minimize's checks made once (hil.optim.prepare): each cycle only runs the kernels
        self._identify = prepare(self.identifier, self.id_kind, self.id_lo, self.id_hi, self.hyper_id)
        self._predict = {k: prepare(self.predictor, k, self.k_lo, self.k_hi, self.hyper_pred)
                         for k in (self.pred_kind, self.exp_kind)}
        # prediction.load "steady": in steady state the prediction's load is the window's steady load
        self.steady_load = pred.get("load", "identified") in ("steady", "steady-elite")
        # "steady-elite": that load also becomes the identification's elite (clipped to its bounds)
        self.steady_elite = pred.get("load", "identified") == "steady-elite"
        self._ctx_pred = np.zeros(PRED_HEADER + self.n_theta + self.n_state
                                  + max(self.n_f_steps, self.n_f_transient, self.n_t_steps))
        self._ctx_pred[:PRED_HEADER] = [pp, self.pred_dt, self.n_f, pred["u_min_V"], pred["u_max_V"], cmode]
        self._cmode = cmode
        self._warm_up()

    def set_lead(self, lead_s: float) -> None:
        """A new lead (s), from the next cycle on (link.host_allowance_s auto: the host raised its
        allowance, so its windows are taken earlier); the reference a cycle takes grows with it."""
        self.n_ref += round(lead_s / self.pred_dt) - self.n_lead
        self.n_lead = round(lead_s / self.pred_dt)

    def synthetic_cycle_us(self, transient: bool) -> float:
        """The time (us) of one cycle on a synthetic window (a still motor; a reference step ahead
        when transient), the tuner's memory left exactly as it was: the host's measure of itself
        before a run (hil.host.allowance)."""
        memory = (self.state, self.theta.copy(), self.gains.copy())
        self.state = OptimizerState.from_seed(0, TUNER_STREAM)
        ref = np.zeros(self.n_ref)
        if transient:
            ref[-1] = 1.0
        t0 = time.perf_counter_ns()
        self.cycle(0, np.zeros((self.n_w + 1, self.n_state)), np.zeros(self.n_w), ref)
        us = (time.perf_counter_ns() - t0) / 1e3
        self.state, self.theta, self.gains = memory
        return us

    def _warm_up(self) -> None:
        """Load (or compile) both stages' kernels now, so the first real cycle meets its deadline.

        Runs one cycle on a still motor with a scratch generator state, with a reference step
        ahead so that a lead (and its steady load) runs too; the tuner's memory is left exactly
        as it was.
        """
        memory = (self.state, self.theta.copy(), self.gains.copy())
        self.state = OptimizerState.from_seed(0, TUNER_STREAM)
        ref = np.zeros(self.n_ref)
        ref[-1] = 1.0
        self.cycle(0, np.zeros((self.n_w + 1, self.n_state)), np.zeros(self.n_w), ref)
        self.state, self.theta, self.gains = memory

    def cycle(self, step: int, states: np.ndarray, u: np.ndarray, ref: np.ndarray) -> Cycle:
        """One tuning cycle at sample `step`.

        states: (n_w+1, n_state) measured, ending at the tuning instant: bldc [theta, w, ia, ib,
        integral], dc [ia, w, integral];
        u: (n_w,) voltage (V) applied over each window step; ref: (n_ref,) reference (rad/s) at
        the tuning instant and the points after it, spaced pred_dt (the lead, then the longer of
        horizon_s and transient_horizon_s).
        """
        ns = self.n_state
        if states.shape != (self.n_w + 1, ns) or u.shape != (self.n_w,) or ref.shape != (self.n_ref,):
            raise ValueError(f"window shapes {states.shape}, {u.shape}, {ref.shape}; expected "
                             f"({self.n_w + 1}, {ns}), ({self.n_w},), ({self.n_ref},)")
        before = self.state.snapshot()
        theta_before, gains_before = self.theta.tolist(), self.gains.tolist()
        slower.pay()   # (HIL_SLOWER: the work before the cycle, outside its timing; then each phase within)
        t0 = time.perf_counter_ns()
        c = self._ctx_id
        c[ID_HEADER:ID_HEADER + ns * (self.n_w + 1)] = states.ravel()
        c[ID_HEADER + ns * (self.n_w + 1):] = u
        ident = self._identify(c, self.state, self.theta)
        slower.pay()
        t1 = time.perf_counter_ns()
        p = self._ctx_pred
        nt = self.n_theta
        x0 = states[-1]
        th_pred = ident.x
        if self.steady_load and not _settling(ref, x0):
            # settled: the prediction holds the load that the drive holds (mean acceleration zero
            # over the window), which the identification (tau_L <= tau_L_max_Nm) cannot see
            th_pred = ident.x.copy()
            th_pred[self._load_index] = self._steady_load(th_pred, states, p[0])
        p[PRED_HEADER:PRED_HEADER + nt] = th_pred
        if self.n_lead and self._needs_lead(ref, x0):
            h = p[:PRED_HEADER]
            th = ident.x
            if self.lead_when == "transients" and not _settling(ref, x0):
                th = th.copy()   # steady before a step: the lead holds the load the drive holds
                th[self._load_index] = self._steady_load(th, states, h[0])
            x0 = self._lead(th, np.ascontiguousarray(x0), self.gains, np.ascontiguousarray(ref[:self.n_lead]),
                            h[0], self.pred_dt, h[3], h[4], h[5])
        p[PRED_HEADER + nt:PRED_HEADER + nt + ns] = x0
        ahead = ref[self.n_lead:]   # (lead skipped: the reference is constant anyway)
        step_ahead = self.n_f_transient > 0 and varies(ahead)
        transient = step_ahead or (self.n_f_transient > 0 and _settling(ref, x0))
        kind, p[5] = self.pred_kind, self._cmode
        if transient and self.transient_mode is not None:
            n = self.n_t_steps if step_ahead else self.n_settle_t
            ahead, p[1], p[2] = ahead[::self.tstep_every][:n], self.pred_dt * self.tstep_every, n
            kind, p[5] = self.exp_kind, self.transient_mode
        elif transient:
            n = self.n_f_transient if step_ahead else self.n_settle_f
            ahead, p[1], p[2] = ahead[::self.transient_every][:n], self.pred_dt * self.transient_every, n
        elif self.step_every == 1:
            ahead, p[1], p[2] = ahead[:self.n_f], self.pred_dt, self.n_f
        else:
            ahead, p[1], p[2] = ahead[::self.step_every][:self.n_f_steps], self.pred_dt * self.step_every, \
                self.n_f_steps
        if not transient and self.steady_mode is not None:
            kind, p[5] = self.exp_kind, self.steady_mode   # the exponential kernel's header slot 5
        p[PRED_HEADER + nt + ns:PRED_HEADER + nt + ns + ahead.size] = ahead
        pred = self._predict[kind](p, self.state, self.gains)
        gains, extra = pred.x, ({"transient": transient} if self.n_f_transient else {})
        if self.gain_move < 1.0:
            extra["proposed"] = x = gains.tolist()   # the optimiser's, before the move
            g, m = self.gains.tolist(), self.gain_move   # (Python floats: the same doubles, sooner)
            gains = np.array([g[0] + m * (x[0] - g[0]), g[1] + m * (x[1] - g[1])])
        if self.keep_unless_better > 0.0 or self.keep_margin > 0.0:
            # the gains in force, predicted over the same horizon with the same identified model:
            # the optimiser's elite, whose cost its initial population gave (else evaluated here)
            cur_cost, cur_viol = pred.elite or evaluate(self._kind_ids[kind], self.gains, p)
            kept = keeps(pred.cost, pred.violations, cur_cost, cur_viol, self.keep_unless_better, self.keep_margin)
            if kept:
                gains = self.gains.copy()
            extra.update(current_cost=float(cur_cost), current_violations=float(cur_viol), kept=kept)
        slower.pay()
        t2 = time.perf_counter_ns()
        self.theta = ident.x
        if self.steady_elite and th_pred is not ident.x:
            self.theta = th_pred.copy()
            li = self._load_index
            self.theta[li] = min(max(self.theta[li], self.id_lo[li]), self.id_hi[li])
        self.gains = gains
        return Cycle(
            step=step, state_before=before, theta_before=theta_before, gains_before=gains_before,
            theta=ident.x.tolist(), id_cost=ident.cost, gains=gains.tolist(), pred_cost=pred.cost,
            pred_violations=pred.violations, evaluations=ident.evaluations + pred.evaluations,
            id_us=(t1 - t0) / 1e3, pred_us=(t2 - t1) / 1e3, extra=extra,
        )

    def _needs_lead(self, ref: np.ndarray, x0: np.ndarray) -> bool:
        """Whether the drive moves during the lead enough for predicting it to pay (see lead_when)."""
        if self.lead_when == "always" or varies(ref):   # (one pass in numba: ref.max() != ref.min() took two)
            return True
        return self.lead_when == "transients" and _settling(ref, x0)

    def restore(self, state_before: dict, theta_before, gains_before) -> None:
        """Put the tuner's memory back to what it was on entry to a cycle (a Cycle's or a record's
        state_before, theta_before, gains_before), for replay."""
        self.state = OptimizerState.restore(state_before)
        self.theta = np.array(theta_before, dtype=np.float64)
        self.gains = np.array(gains_before, dtype=np.float64)


def keeps(new_cost: float, new_viol: float, cur_cost: float, cur_viol: float, fraction: float,
          margin: float = 0.0) -> bool:
    """Whether the tuner keeps the gains in force (predicted cost cur_cost, violation cur_viol)
    rather than the optimiser's (new_cost, new_viol): a feasible new set must predict a cost
    lower than (1 - fraction) * cur_cost - margin; against infeasible gains in force a feasible set always
    wins, and between infeasible sets the lower violation does (the feasibility rules)."""
    if cur_viol > 0.0 or new_viol > 0.0:
        if new_viol == 0.0:
            return False
        if cur_viol == 0.0:
            return True
        return not new_viol < cur_viol
    return not new_cost < (1.0 - fraction) * cur_cost - margin


@nb.njit(cache=True)
def varies(a):
    """Whether the values of a (1-D) are not all the same (a.max() != a.min(), in one pass)."""
    for v in a:
        if v != a[0]:
            return True
    return False


def _settling(ref: np.ndarray, x0: np.ndarray) -> bool:
    """The speed (x0[1], rad/s) still settles: its error to the reference exceeds TRANSIENT_ERROR_RAD_S."""
    return abs(float(ref[0]) - float(x0[1])) > TRANSIENT_ERROR_RAD_S


def cycle_stats(us: list[float]) -> dict:
    """p50, p99 and max of tuning-cycle times (us); zeros when there were none."""
    a = np.asarray(us, dtype=np.float64) if len(us) else np.zeros(1)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}
