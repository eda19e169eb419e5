"""COA, R-COA and generic R-COA: chaos optimisation by carrier waves (paper 001, sections 2.1, 2.4, 2.6).

n chaotic variables x_{i,k} in [0, 1] (one orbit per variable, started at x0, x0 + s, x0 + 2s, ...)
drive up to three carrier waves:

  wave 1 (rough search):   x'_i   = c_i + d_i x_{i,k},           c_i = lo_i, d_i = hi_i - lo_i
  wave 2 (fine search):    x''_i  = xbar'_i + e_i + f_i x_{i,k}   (eq. 12, or eq. 15 for the generic R-COA)
  wave 3 (refined search): x'''_i = xbar''_i + g_i + h_i x_{i,k}  (eq. 14, or eq. 16)

Each wave keeps the best point (ties replace it, as the paper's f <= fbar) and stops when the best
has not strictly improved for K_w evaluations. COA is waves 1-2, R-COA waves 1-3.

Interpretation choices (docs/paper001.md):
- amplifiers "centred" (default): e_i = -eps |hi_i - lo_i|, f_i = 2 eps |hi_i - lo_i|, a window of
  half-width eps (hi - lo) around the previous best. Eq. 12 prints e_i = -eps |lo_i| (alpha = lower
  bound), which makes the window one-sided whenever |lo_i| != (hi_i - lo_i) / 2 (and purely upward
  for lo_i = 0); "printed" keeps that reading. "generic" is eqs. 15-16 (already centred).
- candidates are clipped into [lo, hi] (the paper does not say what happens at the bounds);
- a wave with the same map as the previous one continues its orbits; a different map restarts
  the orbits at x0 + i s.

Hyper-parameter vector (HYPER): waves, K1, K2, K3, map1, map2, map3 (ids of hil.optim.chaos.MAPS),
eps, delta, amplifiers (0 centred, 1 printed, 2 generic), x0 (NaN or <= 0: drawn from the rng
in [0.05, 0.95)), spacing s, max_evals (0: no cap; the run stops at the cap, whatever the wave),
follow (0: the window of waves 2-3 stays centred on the previous wave's best, as eqs. 12/14 are
printed; 1: it is re-centred on the current best after every improvement, as the second carrier
wave of Li and Jiang 1998 searches around the current optimum x*), raw_start (0: the rough search
starts at the mapped point c + d x_{i,0}; 1: at x_{i,0} itself, clipped into the box, as printed
"let xbar'_i = x_{i,0}" - which puts the start of F2 and F7 at 2 % of their optimum).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from hil.objectives.dispatch import KINDS, evaluate
from hil.optim.chaos import MAPS, chaos01, chaos_init, map_id
from hil.optim.common import NO_ELITE
from hil.rng import uniform

HYPER = ("waves", "K1", "K2", "K3", "map1", "map2", "map3", "eps", "delta", "amplifiers", "x0", "spacing",
         "max_evals", "follow", "raw_start")
AMPLIFIERS = {"centred": 0, "printed": 1, "generic": 2}
_GEN2 = math.sqrt(0.025 / math.pi)     # eq. 15: |e_i| = sqrt(0.025 d_i^2 / pi)
_GEN3 = math.sqrt(0.00015 / math.pi)   # eq. 16: |g_i| = sqrt(0.00015 d_i^2 / pi)


@nb.njit(cache=True, inline="always")
def _better_or_equal(f, v, fb, vb):
    return v < vb or (v == vb and f <= fb)


@nb.njit(cache=True, inline="always")
def _strictly_better(f, v, fb, vb):
    return v < vb or (v == vb and f < fb)


@nb.njit(cache=True, inline="always")
def _start_value(x0, spacing, i):
    """Normalised initial value x_{i,0} = x0 + i s of variable i, wrapped into (0, 1)."""
    s = x0 + i * spacing
    s = s - math.floor(s)
    return s if s > 0.0 else 0.5


@nb.njit(cache=True)
def _start_orbits(mid, states, x0, spacing):
    for i in range(states.shape[0]):
        chaos_init(mid, states[i], _start_value(x0, spacing, i))


@nb.njit(cache=True)
def coa_stages(kind, ctx, lo, hi, elite, hyper, rng, stage_x, stage_f, stage_v, loops):
    """Run the carrier waves; fill stage_x[w] (best after wave w), stage_f, stage_v and loops[w]
    (evaluations of wave w, the initial point counted in wave 1). Returns the total evaluations."""
    waves = int(hyper[0])
    d = lo.shape[0]
    x0 = hyper[10]
    if not (x0 > 0.0 and x0 < 1.0):
        x0 = 0.05 + 0.9 * uniform(rng)
    spacing = hyper[11]
    cap = int(hyper[12])
    amp = int(hyper[9])
    follow = hyper[13] != 0.0
    raw_start = hyper[14] != 0.0
    states = np.zeros((d, 2))
    prev_map = -1
    best = np.empty(d)
    cand = np.empty(d)
    centre = np.empty(d)
    off = np.empty(d)
    scale = np.empty(d)
    evals = 0
    fb = math.inf
    vb = math.inf
    for w in range(3):
        loops[w] = 0
    for w in range(waves):
        mid = int(hyper[4 + w])
        if mid != prev_map:
            _start_orbits(mid, states, x0, spacing)
            prev_map = mid
        kmax = int(hyper[1 + w])
        for i in range(d):
            width = hi[i] - lo[i]
            if w == 0:
                centre[i] = 0.0
                off[i] = lo[i]
                scale[i] = width
            else:
                centre[i] = best[i]
                if amp == 2:
                    r = (_GEN2 if w == 1 else _GEN3) * width
                    off[i] = -r
                    scale[i] = 2.0 * r
                else:
                    eps = hyper[7] if w == 1 else hyper[8]
                    off[i] = -eps * (abs(lo[i]) if amp == 1 else width)
                    scale[i] = 2.0 * eps * width
        if w == 0:
            # the initial state x_{i,0} of the rough search, then the elite when one is given
            for i in range(d):
                s0 = _start_value(x0, spacing, i)
                best[i] = min(max(s0, lo[i]), hi[i]) if raw_start else lo[i] + (hi[i] - lo[i]) * s0
            fb, vb = evaluate(kind, best, ctx)
            evals += 1
            loops[0] += 1
            if not np.isnan(elite[0]):
                for i in range(d):
                    cand[i] = min(max(elite[i], lo[i]), hi[i])
                f, v = evaluate(kind, cand, ctx)
                evals += 1
                loops[0] += 1
                if _better_or_equal(f, v, fb, vb):
                    best[:] = cand
                    fb = f
                    vb = v
        stall = 0
        while stall < kmax and (cap <= 0 or evals < cap):
            for i in range(d):
                c = centre[i] + off[i] + scale[i] * chaos01(mid, states[i])
                cand[i] = min(max(c, lo[i]), hi[i])
            f, v = evaluate(kind, cand, ctx)
            evals += 1
            loops[w] += 1
            if _strictly_better(f, v, fb, vb):
                stall = 0
            else:
                stall += 1
            if _better_or_equal(f, v, fb, vb):
                best[:] = cand
                fb = f
                vb = v
                if follow and w > 0:
                    centre[:] = best
        stage_x[w, :] = best
        stage_f[w] = fb
        stage_v[w] = vb
    for w in range(waves, 3):
        stage_x[w, :] = best
        stage_f[w] = fb
        stage_v[w] = vb
    return evals


@nb.njit(cache=True)
def chaos_optimization(kind, ctx, lo, hi, elite, hyper, rng, lozi):
    """The registered kernel: (best x, best cost, best violations, evaluations) of COA/R-COA.

    `lozi` is not used: every chaotic variable has its own orbit (started from x0 + i s).
    """
    d = lo.shape[0]
    sx = np.empty((3, d))
    sf = np.empty(3)
    sv = np.empty(3)
    loops = np.zeros(3, dtype=np.int64)
    n = coa_stages(kind, ctx, lo, hi, elite, hyper, rng, sx, sf, sv, loops)
    return sx[2].copy(), sf[2], sv[2], n


# --- Python edge: settings -> hyper vector, and the staged result ---------------------------------

DEFAULTS = {
    # COA (section 2.1): logistic rough search, logistic fine search (section 2.3)
    "coa": {"waves": 2, "K1": 400, "K2": 1000, "K3": 1, "maps": ["logistic", "logistic", "logistic"],
            "eps": 0.03, "delta": 0.005, "amplifiers": "centred"},
    # R-COA (section 2.4): a lower K2 and a third wave of 0.5 % half-width
    "rcoa": {"waves": 3, "K1": 400, "K2": 300, "K3": 600, "maps": ["logistic", "logistic", "logistic"],
             "eps": 0.03, "delta": 0.005, "amplifiers": "centred"},
    # generic R-COA (section 2.6): eqs. 15-17, K1 = 400, K2 = 500; K3 is not given: K2 is used
    "grcoa": {"waves": 3, "K1": 400, "K2": 500, "K3": 500, "maps": ["logistic", "logistic", "logistic"],
              "eps": 0.0, "delta": 0.0, "amplifiers": "generic"},
}
SETTING_KEYS = ("waves", "K1", "K2", "K3", "maps", "eps", "delta", "amplifiers", "x0", "spacing", "max_evals",
                "follow", "raw_start")


def coa_hyper(variant: str = "rcoa", **settings) -> np.ndarray:
    """Hyper vector of a COA `variant` (coa, rcoa, grcoa) with overrides; ValueError on bad values.

    settings: waves (1-3), K1, K2, K3 (integers >= 1), maps (one name for all waves or a list of
    1-3 names from hil.optim.chaos.MAPS), eps, delta (> 0 shrink fractions of eqs. 12/14),
    amplifiers (centred, printed, generic), x0 (initial chaotic value in (0, 1); None: from the
    rng), spacing (between the variables' initial values, default 1e-4), max_evals (0: no cap),
    follow (re-centre the windows of waves 2-3 on every improvement; default False, the printed
    reading), raw_start (start the rough search at the raw x_{i,0} instead of c + d x_{i,0}).
    """
    if variant not in DEFAULTS:
        raise ValueError(f"unknown COA variant {variant!r}; known: {', '.join(DEFAULTS)}")
    for k in settings:
        if k not in SETTING_KEYS:
            raise ValueError(f"unknown COA setting {k!r}; known: {', '.join(SETTING_KEYS)}")
    s = {**DEFAULTS[variant], "x0": None, "spacing": 1e-4, "max_evals": 0, "follow": False,
         "raw_start": False}
    s.update({k: v for k, v in settings.items() if v is not None or k == "x0"})
    waves = s["waves"]
    if waves not in (1, 2, 3):
        raise ValueError(f"waves must be 1, 2 or 3, got {waves!r}")
    ks = []
    for key in ("K1", "K2", "K3"):
        k = s[key]
        if isinstance(k, bool) or not isinstance(k, (int, np.integer, float)) or k != int(k) or k < 1:
            raise ValueError(f"{key} must be an integer >= 1, got {k!r}")
        ks.append(int(k))
    maps = s["maps"]
    if isinstance(maps, (str, int)):
        maps = [maps]
    maps = list(maps)
    if not 1 <= len(maps) <= 3:
        raise ValueError(f"maps must name 1 to 3 maps, got {maps!r}")
    ids = [map_id(m) for m in maps]
    ids += [ids[-1]] * (3 - len(ids))
    amp = s["amplifiers"]
    if amp not in AMPLIFIERS:
        raise ValueError(f"amplifiers must be one of {', '.join(AMPLIFIERS)}, got {amp!r}")
    if amp != "generic":
        for key, need in (("eps", waves >= 2), ("delta", waves >= 3)):
            v = s[key]
            if need and not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
                raise ValueError(f"{key} must be in (0, 1], got {v!r}")
    x0 = s["x0"]
    if x0 is not None and not 0.0 < float(x0) < 1.0:
        raise ValueError(f"x0 must be in (0, 1), got {x0!r}")
    spacing = float(s["spacing"])
    if not 0.0 < spacing < 0.1:
        raise ValueError(f"spacing must be in (0, 0.1), got {spacing!r}")
    cap = s["max_evals"]
    if cap is None or cap < 0 or int(cap) != cap:
        raise ValueError(f"max_evals must be an integer >= 0, got {cap!r}")
    return np.array([waves, *ks, *ids, float(s["eps"]), float(s["delta"]), AMPLIFIERS[amp],
                     np.nan if x0 is None else float(x0), spacing, int(cap), 1.0 if s["follow"] else 0.0,
                     1.0 if s["raw_start"] else 0.0],
                    dtype=np.float64)


def hyper_from_settings(variant: str):
    """settings mapping -> hyper vector for the OPTIMIZERS registry (keys under settings['coa'])."""
    def hyper(s: dict) -> np.ndarray:
        return coa_hyper(variant, **(s.get("coa") or {}))
    return hyper


@dataclass
class StagedResult:
    """Best point after each carrier wave, and evaluations ("loops") per wave.

    x, cost, violations, evaluations are those of the last wave, as in hil.optim.Result;
    stage_x[w], stage_cost[w] after wave w; loops[w] evaluations of wave w; total_loops[w] the
    cumulative count (the paper's "Total Loops" column).
    """

    x: np.ndarray
    cost: float
    violations: float
    evaluations: int
    waves: int
    stage_x: np.ndarray
    stage_cost: np.ndarray
    loops: list[int] = field(default_factory=list)

    @property
    def total_loops(self) -> list[int]:
        return list(np.cumsum(self.loops[: self.waves]).astype(int))


def minimize_staged(problem, ctx, lo, hi, hyper: np.ndarray, state, elite=None) -> StagedResult:
    """COA/R-COA with per-wave results; same arguments as hil.optim.minimize (state: OptimizerState)."""
    kind = KINDS[problem] if isinstance(problem, str) else int(problem)
    lo = np.ascontiguousarray(lo, dtype=np.float64)
    hi = np.ascontiguousarray(hi, dtype=np.float64)
    if lo.shape != hi.shape or lo.ndim != 1 or np.any(~(lo <= hi)):
        raise ValueError("bounds must have the same shape with lo <= hi")
    el = NO_ELITE if elite is None else np.ascontiguousarray(elite, dtype=np.float64)
    d = lo.shape[0]
    sx = np.empty((3, d))
    sf = np.empty(3)
    sv = np.empty(3)
    loops = np.zeros(3, dtype=np.int64)
    n = coa_stages(kind, np.ascontiguousarray(ctx, dtype=np.float64), lo, hi, el,
                   np.ascontiguousarray(hyper, dtype=np.float64), state.rng, sx, sf, sv, loops)
    waves = int(hyper[0])
    return StagedResult(x=sx[2].copy(), cost=float(sf[2]), violations=float(sv[2]), evaluations=int(n),
                        waves=waves, stage_x=sx, stage_cost=sf.copy(), loops=[int(v) for v in loops])


__all__ = ["AMPLIFIERS", "DEFAULTS", "HYPER", "MAPS", "StagedResult", "chaos_optimization", "coa_hyper",
           "coa_stages", "minimize_staged"]
