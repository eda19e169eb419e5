"""Scenarios (NOC, DOC and the others under configs/scenarios) packed into the arrays the plant kernels take."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BLDC_PARAMS = ("b0", "J", "L", "R", "km", "ke", "tau_L")
DC_PARAMS = ("Ra", "La", "Bm", "J", "K", "TL")


@dataclass
class Plant:
    """Everything the plant kernel of one motor kind needs, as numpy arrays."""

    kind: str                 # "bldc" | "dc"
    p_nom: np.ndarray         # physical parameters, in BLDC_PARAMS or DC_PARAMS order
    pole_pairs: int
    u_limit: float            # V (inf when unsaturated)
    ref_t: np.ndarray         # s
    ref_v: np.ndarray         # rad/s
    scen: np.ndarray          # [load N m, load on s, load off s, noise theta, w, ia, ib]
    drift_amp: np.ndarray
    drift_omega: np.ndarray   # rad/s
    shape: np.ndarray         # (n_params, 4 + 2 S): each parameter's steps and ramp (pack_shape)
    noise_seed: np.uint64
    x0: np.ndarray            # initial true state

    @classmethod
    def from_config(cls, motor: dict, scenario: dict, seed: int) -> Plant:
        names = BLDC_PARAMS if motor["kind"] == "bldc" else DC_PARAMS
        p_nom = np.array([motor[n] for n in names], dtype=np.float64)
        amp = np.zeros(len(names))
        omega = np.zeros(len(names))
        for name, d in scenario["drift"].items():
            if name not in names:
                raise ValueError(f"scenario.drift.{name}: not a parameter of a {motor['kind']} motor "
                                 f"({', '.join(names)})")
            amp[names.index(name)] = d["amplitude"]
            omega[names.index(name)] = d["omega_rad_s"]
        load, noise = scenario["load"], scenario["noise"]
        scen = np.array([load["torque_Nm"], load["start_s"], load["end_s"], noise["theta_rad"],
                         noise["speed_rad_s"], noise["current_A"], noise["current_A"]])
        if motor["kind"] == "bldc":
            x0 = np.zeros(5)
        else:
            x0 = np.array([motor["initial_state"]["ia_A"], motor["initial_state"]["w_rad_s"], 0.0])
        ref = scenario["reference"]
        return cls(
            kind=motor["kind"], p_nom=p_nom, pole_pairs=int(motor.get("pole_pairs", 1)),
            u_limit=float(motor["u_limit_V"]) if motor["u_limit_V"] is not None else float("inf"),
            ref_t=np.array(ref["times_s"], dtype=np.float64), ref_v=np.array(ref["speeds_rad_s"], dtype=np.float64),
            scen=scen, drift_amp=amp, drift_omega=omega,
            shape=pack_shape(names, scenario.get("steps") or {}, scenario.get("ramps") or {}),
            noise_seed=np.uint64((seed * 0x2545F4914F6CDD1D + 0x5851F42D4C957F2D) % 2**64), x0=x0,
        )

    def reference(self, t: np.ndarray) -> np.ndarray:
        """Reference speed (rad/s) at times t (s)."""
        idx = np.searchsorted(self.ref_t, t, side="right") - 1
        return self.ref_v[np.clip(idx, 0, None)]


def pack_shape(names: tuple[str, ...], steps: dict, ramps: dict) -> np.ndarray:
    """Each parameter's steps and ramp as one row: [on, ramp from_s, ramp to_s, ramp factor, then
    (at_s, factor) per step, padded with (inf, 1)]; on = 0 and factor 1 where the scenario has none.

    steps: {name: [{at_s, factor}, ...]} (at_s increasing: each factor holds from its at_s on);
    ramps: {name: {from_s, to_s, factor}} (1 up to from_s, linear to factor at to_s, then held).
    """
    width = max((len(v) for v in steps.values()), default=0)
    out = np.zeros((len(names), 4 + 2 * width))
    out[:, 1:4] = (np.inf, np.inf, 1.0)
    out[:, 4::2] = np.inf
    out[:, 5::2] = 1.0
    for name in set(steps) | set(ramps):
        if name not in names:
            raise ValueError(f"scenario steps/ramps name {name!r}: not a parameter of this motor ({', '.join(names)})")
        i = names.index(name)
        out[i, 0] = 1.0
        if name in ramps:
            r = ramps[name]
            out[i, 1:4] = (r["from_s"], r["to_s"], r["factor"])
        for j, s in enumerate(steps.get(name, ())):
            out[i, 4 + 2 * j:6 + 2 * j] = (s["at_s"], s["factor"])
    return out
