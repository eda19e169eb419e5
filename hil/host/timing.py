"""The host's view of a run's timing: the scenario's reference profile (rad/s over s), the answer
latency the drive models (samples), and the lead the tuner predicts over (s). Imported by
hil.host.axis (which re-exports them), the replay and the report."""

from __future__ import annotations

import numpy as np

from hil.models.reference import reference_ahead
from hil.protocol.budget import answer_latency_steps


class ReferenceProfile:
    """The scenario's piecewise-constant reference (rad/s): speeds_rad_s[i] from times_s[i] on
    (before the first time: the first speed), as the drive's plant reads it."""

    def __init__(self, scenario: dict):
        self.times = np.array(scenario["reference"]["times_s"], dtype=np.float64)
        self.speeds = np.array(scenario["reference"]["speeds_rad_s"], dtype=np.float64)
        self.ahead(0.0, 1.0, 1)   # (the kernel loaded now, not in the first cycle)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """The reference at the times t (s, array)."""
        return self.speeds[np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, None)]

    def ahead(self, t0: float, step_s: float, n: int) -> np.ndarray:
        """The reference at t0 + k step_s (s) for k = 0..n-1: self(t0 + np.arange(n) * step_s) to
        the bit, in one pass (a tuning cycle's reference, on the host's critical path)."""
        return reference_ahead(self.times, self.speeds, t0, step_s, n)


def reference_profile(scenario: dict) -> ReferenceProfile:
    """The scenario's reference profile: ref(t) for times t (s, array), ref.ahead(t0, step_s, n)."""
    return ReferenceProfile(scenario)


def modelled_latency_steps(bench: dict) -> int:
    """Samples from a window's capture to its gains' effect, as the drive models them (0 without
    link.model_latency)."""
    link, tuner = bench["link"], bench["run"]["tuner"]
    if not link["model_latency"]:
        return 0
    return answer_latency_steps(link, round(tuner["window_s"] / tuner["dt_s"]) + 1, tuner["dt_s"],
                                bench.get("contention_s", 0.0))


def tuner_lead(bench: dict) -> tuple[float, str]:
    """(lead_s, lead_when) of the host's tuner (see Catscg): the modelled answer latency, when
    link.latency_compensation is not "none" and model_latency is on; else (0, "always"), the paper's loop."""
    mode = bench["link"].get("latency_compensation", "none")   # .get: logs from before the option
    steps = modelled_latency_steps(bench)
    if mode == "none" or not steps:
        return 0.0, "always"
    return steps * bench["run"]["tuner"]["dt_s"], mode
