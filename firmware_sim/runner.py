"""The drive's closed loop as an object: advance to a step, capture the window, switch gains.

Shared by the emulator (firmware_sim.drive) and the in-process simulation (hil.runs.simulate), so
both integrate the same plant through the same calls.
"""

from __future__ import annotations

import numpy as np

from firmware_sim import plant as K
from firmware_sim.plant import N_TRACE, advance_bldc, advance_dc, measure_bldc, measure_dc
from firmware_sim.scenario import Plant
from hil.models.reference import reference_ahead

FIRST_SECONDS = 5e-3  # the ISE of the first 5 ms is kept on its own (it is mostly start-up)


class PlantRunner:
    """True motor + PI loop of one run, advanced in steps of dt (s) from sample 0."""

    def __init__(self, motor: dict, scenario: dict, tuner: dict, seed: int, *, window_steps: int,
                 decimate: int = 0, max_chunk: int = 1000, fine_spans: tuple = (), fine_every: int = 1):
        self.plant = Plant.from_config(motor, scenario, seed)
        self.dt = tuner["dt_s"]
        self.n_steps = round(scenario["duration_s"] / self.dt)
        self.n_first = min(round(FIRST_SECONDS / self.dt), self.n_steps)
        # the end of the first tuning period (first_tuning_s + period_s): what the tuner controls
        # is the ISE from there on (before it, the start-up under the initial and first gains)
        self.n_startup = min(round((tuner["first_tuning_s"] + tuner["period_s"]) / self.dt), self.n_steps)
        self.gains = np.array([tuner["initial_gains"]["kp"], tuner["initial_gains"]["ki"]], dtype=np.float64)
        self.open_loop_v = np.nan
        # the control vector (firmware_sim.plant's CTRL_*; the drive's firmware_sim.axis_state.AxisControl
        # sets it): velocity mode, no current limit
        self.ctrl = np.zeros(K.N_CTRL)
        self.ctrl[[K.CTRL_I_LIMIT, K.CTRL_W_LIMIT]] = np.inf
        self.x = self.plant.x0.copy()
        self.k = 0
        self.ise = 0.0
        self.ise_first = 0.0
        self.ise_startup = 0.0   # ISE (rad^2/s) of the samples k < n_startup
        self.n_w = window_steps
        self.hist = np.zeros((0, N_TRACE))
        # samples whose trace rows are kept (plots): every decimate-th, and every fine_every-th
        # inside the (t0, t1) spans (s) of fine_spans (full-rate plots); one sorted index array
        self._keep = np.zeros(0, dtype=np.int64)
        if decimate:
            mask = np.zeros(self.n_steps, dtype=bool)
            mask[::decimate] = True
            for a, b in fine_spans:
                k0 = round(a / self.dt)
                mask[k0 + (-k0) % fine_every:round(b / self.dt):fine_every] = True
            self._keep = np.flatnonzero(mask)
        self._kept = np.empty((self._keep.size, N_TRACE))
        self._next_keep = 0   # rows of _kept filled so far
        self._trace = np.empty((max_chunk, N_TRACE))
        self._meas = np.empty(5)
        self.tap = None   # optional callable(k0, trace rows from sample k0): the drive's record
        self._advance(0)  # load the kernel now, not inside a timed run

    def _advance(self, n: int) -> float:
        """n steps on; the run's ISE so far (rad^2/s), summed on sample by sample."""
        p = self.plant
        if p.kind == "bldc":
            return advance_bldc(self.x, self.k, n, self.dt, p.p_nom, p.pole_pairs, self.gains, p.u_limit, p.ref_t,
                                p.ref_v, p.scen, p.drift_amp, p.drift_omega, p.shape, p.noise_seed, self._trace,
                                self.ise, self.ctrl)
        return advance_dc(self.x, self.k, n, self.dt, p.p_nom, self.gains, p.u_limit, self.open_loop_v, p.ref_t,
                          p.ref_v, p.scen, p.drift_amp, p.drift_omega, p.shape, p.noise_seed, self._trace, self.ise,
                          self.ctrl)

    def advance_to(self, k_target: int) -> None:
        """Integrate up to (not including) sample k_target under the current gains."""
        k_target = min(k_target, self.n_steps)
        while self.k < k_target:
            n = min(k_target - self.k, self._trace.shape[0])
            for cut in (self.n_first, self.n_startup):   # (the ISE is summed on: cuts change nothing of it)
                if self.k < cut:
                    n = min(n, cut - self.k)
            self.ise = self._advance(n)
            if self.k + n == self.n_first:
                self.ise_first = self.ise
            if self.k + n == self.n_startup:
                self.ise_startup = self.ise
            tr = self._trace[:n]
            if self.tap is not None:
                self.tap(self.k, tr)
            if self._next_keep < self._keep.size:
                i0 = self._next_keep
                i1 = int(np.searchsorted(self._keep, self.k + n))
                if i1 > i0:
                    self._kept[i0:i1] = tr[self._keep[i0:i1] - self.k]
                self._next_keep = i1
            if self.n_w:
                self.hist = np.concatenate([self.hist, tr])[-self.n_w:]
            self.k += n

    def window(self) -> tuple[np.ndarray, np.ndarray]:
        """Capture window ending at the current sample, measured, and u (n_w,) in V.

        bldc: states (n_w+1, 5) [theta, w, ia, ib, integral]; dc: (n_w+1, 3) [ia, w, integral].
        """
        p = self.plant
        if p.kind == "bldc":
            measure_bldc(self.x, self.k, p.scen, p.noise_seed, self._meas)
            states = np.vstack([self.hist[:, :5], self._meas])
        else:
            measure_dc(self.x, self.k, p.scen, p.noise_seed, self._meas)
            states = np.vstack([self.hist[:, [2, 1, 4]], self._meas[:3]])
        return states, np.ascontiguousarray(self.hist[:, 5])

    def reference_ahead(self, n: int, step_s: float) -> np.ndarray:
        """Reference (rad/s) at the current time and n - 1 later points spaced step_s."""
        return reference_ahead(self.plant.ref_t, self.plant.ref_v, self.k * self.dt, step_s, n)

    def set_reference_from_now(self, speed: float) -> None:
        """A reference step to `speed` (rad/s) now, keeping the scenario's later steps."""
        t = self.k * self.dt
        p = self.plant
        before, after = p.ref_t < t, p.ref_t > t
        p.ref_t = np.concatenate([p.ref_t[before], [t], p.ref_t[after]])
        p.ref_v = np.concatenate([p.ref_v[before], [speed], p.ref_v[after]])

    @property
    def ise_after_startup(self) -> float:
        """ISE (rad^2/s) of the samples from first_tuning_s + period_s on (0 before that instant)."""
        return self.ise - self.ise_startup if self.k > self.n_startup else 0.0

    @property
    def done(self) -> bool:
        return self.k >= self.n_steps

    def trace(self) -> np.ndarray | None:
        """Kept rows so far: time (s), then firmware_sim.plant.TRACE_COLUMNS; None if none kept."""
        n = self._next_keep
        if n == 0:
            return None
        return np.column_stack([self._keep[:n] * self.dt, self._kept[:n]])

    def kept_rows(self, k0: int, k1: int, every: int = 1) -> np.ndarray:
        """Kept rows (as trace()) of the samples k0 <= k < k1 that are multiples of `every`."""
        i0, i1 = np.searchsorted(self._keep[:self._next_keep], [k0, k1])
        ks = self._keep[i0:i1]
        sel = ks % every == 0
        return np.column_stack([ks[sel] * self.dt, self._kept[i0:i1][sel]])
