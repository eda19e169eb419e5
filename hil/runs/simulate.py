"""`hil simulate`: the closed loop in one process, plant (firmware_sim) and tuner (hil) side by side.

Tuning instants are k_l = first + l * period (in samples). At k_l the tuner sees the window of
the n_w steps before it and the measurement at k_l, and its gains take effect at once. With a
modelled latency (latency_steps, as the CAN bench has) each window is taken at its capture sample
and its gains take effect latency_steps later (hil.protocol.schedule.cycle_schedule).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from firmware_sim.record import truth_rows
from firmware_sim.runner import PlantRunner
from hil.protocol.schedule import cycle_schedule, tuning_steps
from hil.tuner.catscg import Catscg, Cycle, cycle_stats


@dataclass
class RunResult:
    ise: float
    ise_first_5ms: float
    ise_after_startup: float   # rad^2/s, from the end of the first tuning period on (first_tuning_s + period_s)
    sim_s: float
    wall_s: float
    cycles: list[Cycle] = field(default_factory=list)
    final_gains: list[float] = field(default_factory=list)
    trace: np.ndarray | None = None   # decimated rows: time (s), then firmware_sim.plant.TRACE_COLUMNS

    def summary(self) -> dict:
        return {
            "ise": self.ise,
            "ise_first_5ms": self.ise_first_5ms,
            "ise_after_startup": self.ise_after_startup,
            "sim_s": self.sim_s,
            "wall_s": self.wall_s,
            "cycles": len(self.cycles),
            "cycle_us": cycle_stats([c.total_us for c in self.cycles]),
            "evaluations_per_cycle": self.cycles[0].evaluations if self.cycles else 0,
            "final_gains": {"kp": self.final_gains[0], "ki": self.final_gains[1]},
        }


def run_closed_loop(cfg: dict, *, strategy: str | None = None, gains: tuple[float, float] | None = None,
                    decimate: int = 0, latency_steps: int = 0, compensate: str = "none",
                    gains_take_effect: str = "at_instant", recorder=None, truth_every_s: float = 1e-3) -> RunResult:
    """Run the scenario of `cfg` (a validated run config) in process.

    strategy overrides tuner.strategy; gains sets the initial (for 'fixed', the only) gains;
    decimate > 0 keeps every decimate-th trace row for plots; latency_steps delays each new set
    of gains after its window, taken latency_steps before the tuning instant (gains_take_effect
    "at_instant") or at it ("on_arrival"), as the bench's link options say; compensate "always",
    "reference_changes" or "transients": the tuner predicts over that lead (Catscg's lead_s);
    recorder (hil.record.writer.Recorder) records every cycle, the plant's truth at full rate
    over the 50 ms after t = 0, 1 and 2 s, and /plant/truth every truth_every_s (s) over the run.
    """
    motor, scen, tcfg = cfg["motor"], cfg["scenario"], dict(cfg["tuner"])
    if strategy is not None:
        tcfg["strategy"] = strategy
    if gains is not None:
        tcfg["initial_gains"] = {"kp": float(gains[0]), "ki": float(gains[1])}
    lead_s = latency_steps * tcfg["dt_s"] if compensate != "none" else 0.0
    when = compensate if compensate != "none" else "always"
    tuner = None if tcfg["strategy"] == "fixed" else Catscg(motor, tcfg, cfg["seed"], lead_s=lead_s, lead_when=when)
    spans, fine = (), 1
    if recorder is not None and not decimate:
        decimate = max(1, round(truth_every_s / tcfg["dt_s"]))
        spans, fine = TRACE_WINDOWS_S, TRACE_DECIMATE
    runner = PlantRunner(motor, scen, tcfg, cfg["seed"], window_steps=tuner.n_w if tuner else 0, decimate=decimate,
                         fine_spans=spans, fine_every=fine)
    instants = tuning_steps(tcfg, runner.n_steps) if tuner else []
    schedule = cycle_schedule(instants, latency_steps, gains_take_effect == "at_instant")
    pending: list[tuple[int, np.ndarray]] = []
    applied = [(0, runner.gains.copy())]   # (sample, gains from it on), for /plant/truth
    cycles: list[Cycle] = []
    spans_due = list(spans)   # recorded as each span completes, so the writer works while we run
    t_wall = time.perf_counter()
    if recorder is not None:
        recorder.run_start_ns = time.time_ns()
    for k_l, k_effect in schedule:
        _advance_applying(runner, k_l, pending, applied)
        if spans_due and runner.k * runner.dt >= spans_due[0][1]:
            record_truth(recorder, runner, [spans_due.pop(0)], overview=False)
        states, u = runner.window()
        ref = runner.reference_ahead(tuner.n_ref, tuner.pred_dt)
        c = tuner.cycle(int(k_l), states, u, ref)
        cycles.append(c)
        if recorder is not None:
            recorder.cycle(_Window(states, u), c, None, dt=runner.dt)
        pending.append((k_effect, np.array(c.gains)))
    _advance_applying(runner, runner.n_steps, pending, applied)
    wall = time.perf_counter() - t_wall
    if recorder is not None:
        record_truth(recorder, runner, spans_due, overview_every=decimate)
        record_plant_truth(recorder, runner, applied, decimate)
    return RunResult(ise=runner.ise, ise_first_5ms=runner.ise_first, ise_after_startup=runner.ise_after_startup,
                     sim_s=round(runner.n_steps * runner.dt, 9),
                     wall_s=wall, cycles=cycles, final_gains=runner.gains.tolist(), trace=runner.trace())


TRACE_DECIMATE = 2                       # the recorded truth: every 2nd sample (10 us) ...
TRACE_WINDOWS_S = ((0.0, 0.05), (1.0, 1.05), (2.0, 2.05))   # ... over these spans (paper's Figs. 10-11)
TRACE_OVERVIEW_S = 1e-3                  # and every 1 ms over the whole run
TRUTH_COLUMNS = ["t", "theta", "w_true", "ref", "u"]


def record_truth(recorder, runner: PlantRunner, spans=TRACE_WINDOWS_S, overview: bool = True,
                 overview_every: int = 0) -> None:
    """The emulator's truth for the report: the full-rate spans (t0, t1) (s) and an overview every
    overview_every samples (0: TRACE_OVERVIEW_S)."""
    cols = [0, 1, 7, 8, 6]    # t, theta (measured), w_true, ref, u
    dt = runner.dt
    for lo, hi in spans:
        rows = runner.kept_rows(round(lo / dt), round(hi / dt), TRACE_DECIMATE)
        if rows.size:
            recorder.trace(lo, TRUTH_COLUMNS, rows[:, cols])
    if overview:
        rows = runner.kept_rows(0, runner.n_steps, overview_every or round(TRACE_OVERVIEW_S / dt))
        recorder.trace(-1.0, TRUTH_COLUMNS, rows[:, cols])


def record_plant_truth(recorder, runner: PlantRunner, applied: list, every: int) -> None:
    """/plant/truth: every `every`-th sample with the gains in force at it (applied: (sample,
    gains from it on), in order)."""
    rows = runner.kept_rows(0, runner.n_steps, every)
    if rows.size:
        starts = np.array([k for k, _g in applied])
        idx = np.searchsorted(starts, np.rint(rows[:, 0] / runner.dt), side="right") - 1
        recorder.truth(truth_rows(rows, np.array([g for _k, g in applied])[idx]))


@dataclass
class _Window:
    states: np.ndarray
    u: np.ndarray


def _advance_applying(runner: PlantRunner, k_target: int, pending: list, applied: list | None = None) -> None:
    """Advance to k_target, switching to each pending gain set at its step (noted in applied)."""
    while pending and pending[0][0] <= k_target:
        k_apply, g = pending.pop(0)
        runner.advance_to(k_apply)
        runner.gains = g
        if applied is not None:
            applied.append((k_apply, g))
    runner.advance_to(k_target)
