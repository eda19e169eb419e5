"""Optimisers behind one call shape.

    result = minimize("code", "bldc_identification", ctx, lo, hi, hyper, state, elite=prev)

Every optimiser is a numba kernel `(kind, ctx, lo, hi, elite, hyper, rng, lozi) -> (x, f, v,
evaluations)` (DE's adds the elite's cost and violations as its initial population gave them);
`state` holds the explicit generator states (SplitMix64 and Lozi) that the kernels advance, so a
call is repeated exactly from a recorded state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.objectives.dispatch import KINDS
from hil.optim import coa, de, ga, matlab_ga, pso, sa
from hil.optim.chaos import new_lozi_state
from hil.optim.common import NO_ELITE
from hil.rng import new_state


@dataclass
class OptimizerState:
    """Generator states advanced by the kernels: rng uint64[1], lozi float64[2]."""

    rng: np.ndarray
    lozi: np.ndarray

    @classmethod
    def from_seed(cls, seed: int, stream: int = 0) -> OptimizerState:
        rng = new_state(seed, stream)
        return cls(rng=rng, lozi=new_lozi_state(rng))

    def snapshot(self) -> dict:
        """JSON-able copy: rng as an integer, lozi as two floats (exact in JSON)."""
        return {"rng": int(self.rng[0]), "lozi": [float(self.lozi[0]), float(self.lozi[1])]}

    @classmethod
    def restore(cls, snap: dict) -> OptimizerState:
        """From a snapshot; rng an integer or its decimal text (as records write it)."""
        return cls(rng=np.array([int(snap["rng"])], dtype=np.uint64), lozi=np.array(snap["lozi"], dtype=np.float64))


@dataclass
class Result:
    x: np.ndarray
    cost: float
    violations: float
    evaluations: int
    # the elite's (cost, violations) as evaluated among the initial population, when the optimiser
    # reports it (DE) and the bounds left the elite as given; None otherwise
    elite: tuple[float, float] | None = None


def _de(chaotic: float):
    def hyper(s: dict) -> np.ndarray:
        return np.array([s["NP"], s["Gmax"], s["CR"], s["F"], chaotic], dtype=np.float64)

    return de.differential_evolution, hyper


def _ga_hyper(s: dict) -> np.ndarray:
    g = s.get("ga", {})
    return np.array([s["NP"], s["Gmax"], g.get("pc", 1.0), g.get("eta_c", 20.0), g.get("eta_m", 20.0),
                     g.get("pm", 0.0)], dtype=np.float64)


def _pso_hyper(s: dict) -> np.ndarray:
    p = s.get("pso", {})
    return np.array([s["NP"], s["Gmax"], p.get("w_max", 0.9), p.get("w_min", 0.4), p.get("c1", 2.0),
                     p.get("c2", 2.0)], dtype=np.float64)


# name -> (kernel, settings -> hyper-parameter vector)
OPTIMIZERS = {
    "code": _de(1.0),
    "ode": _de(0.0),
    "oga": (ga.genetic_algorithm, _ga_hyper),
    "opso": (pso.particle_swarm, _pso_hyper),
    # paper 001: chaos optimisation (settings["coa"]) and the MATLAB-default GA / SA baselines
    "coa": (coa.chaos_optimization, coa.hyper_from_settings("coa")),
    "rcoa": (coa.chaos_optimization, coa.hyper_from_settings("rcoa")),
    "grcoa": (coa.chaos_optimization, coa.hyper_from_settings("grcoa")),
    "ga": (matlab_ga.matlab_ga, lambda s: matlab_ga.ga_hyper(**(s.get("matlab_ga") or {}))),
    "sa": (sa.simulated_annealing, lambda s: sa.sa_hyper(**(s.get("sa") or {}))),
}

def hyper_vector(method: str, settings: dict) -> np.ndarray:
    """Hyper-parameter vector of `method` from a settings mapping (NP, Gmax, CR, F, ga, pso)."""
    if method not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {method!r}; known: {', '.join(OPTIMIZERS)}")
    try:
        return OPTIMIZERS[method][1](settings)
    except KeyError as e:
        raise ValueError(f"optimizer {method!r}: missing setting {e.args[0]!r}") from None


# DE/rand/1 draws three partners distinct from the target: it needs NP >= 4
MIN_POPULATION = {"code": 4, "ode": 4}


def minimize(method: str, problem: str | int, ctx: np.ndarray, lo, hi, hyper: np.ndarray,
             state: OptimizerState, elite=None) -> Result:
    """Minimise `problem` over the box [lo, hi] with `method`, advancing `state`."""
    return prepare(method, problem, lo, hi, hyper)(ctx, state, elite)


def prepare(method: str, problem: str | int, lo, hi, hyper: np.ndarray):
    """minimize with its checks made once: a function run(ctx, state, elite) -> Result for a caller
    that minimises the same problem over the same bounds again and again (the tuner, each cycle),
    (the same results as minimize; the tuner's ctx and elite are float64 and contiguous)."""
    if method not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {method!r}; known: {', '.join(OPTIMIZERS)}")
    kind = KINDS[problem] if isinstance(problem, str) else int(problem)
    lo = np.ascontiguousarray(lo, dtype=np.float64)
    hi = np.ascontiguousarray(hi, dtype=np.float64)
    if lo.shape != hi.shape or np.any(lo > hi):
        raise ValueError("bounds must have the same shape with lo <= hi")
    if method in MIN_POPULATION and hyper[0] < MIN_POPULATION[method]:
        raise ValueError(f"optimizer {method!r} needs NP >= {MIN_POPULATION[method]}, got {hyper[0]:g}")
    kernel = OPTIMIZERS[method][0]

    def run(ctx: np.ndarray, state: OptimizerState, elite=None) -> Result:
        el = NO_ELITE if elite is None else np.ascontiguousarray(elite, dtype=np.float64)
        if elite is not None and el.shape != lo.shape:
            raise ValueError(f"elite has shape {el.shape}, the bounds {lo.shape}")
        out = kernel(kind, np.ascontiguousarray(ctx, dtype=np.float64), lo, hi, el, hyper, state.rng, state.lozi)
        elite_cv = (float(out[4]), float(out[5])) if len(out) > 4 and out[4] == out[4] else None
        return Result(x=out[0], cost=float(out[1]), violations=float(out[2]), evaluations=int(out[3]), elite=elite_cv)

    return run
