"""DC motor parameter identification from a voltage step (paper 001, section 3).

The DC drive in open-loop voltage mode receives a 240 V armature step from the initial state of
section 3.2 (i_a0 = 22.8284 A, w0 = 122.3259 rad/s). Its armature current and speed, sampled
every `sample_dt_s` over `horizon_s`, form the record; an optimiser fits the free parameters of
[Ra, La, Bm, J, K, TL] in the box of Table 17 (or Table 24, `range_scale` 2 or 4) by minimising
the absolute criterion C of eq. 23 (hil.objectives.dc_identification). The record comes from the true plant
(forward Euler at `plant_dt_s`), the candidates are integrated at `model_dt_s`.

Cases (Tables 18-19, 22): "electrical" fits Ra, La; "mechanical" fits Bm, J; "full" all six.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from hil.config import CONFIG_DIR, ConfigError, load_section
from hil.config.schema import Choice, Fields, Nullable, Number, Sequence, Spec
from hil.models.dc import PARAM_NAMES, step_response
from hil.objectives.dc_identification import HEADER, add_gaussian, criterion_of_params, sampled_response
from hil.optim.chaos import MAPS

# free parameters per case; the others are held at the motor's true values
CASES = {"electrical": ("Ra", "La"), "mechanical": ("Bm", "J"), "joint": ("Ra", "La", "Bm", "J", "K"),
         "full": PARAM_NAMES}
MIN_SAMPLES = 10
# eq. 24: |Ra - Ras| + |Bm - Bms| + 10 |J - Js| + 100 |La - Las| + 1/10 |TL - TLs| (no K term)
PARAM_ERROR_WEIGHTS = {"Ra": 1.0, "La": 100.0, "Bm": 1.0, "J": 10.0, "K": 0.0, "TL": 0.1}
OPTIMIZER_NAMES = ("rcoa", "coa", "grcoa", "ga", "sa")



class _Name(Spec):
    """A non-empty string (a config name or path)."""

    def check(self, value, path, file):
        if not isinstance(value, str) or not value:
            raise ConfigError(file, path, f"must be a non-empty string, got {value!r}")
        return value


POS = Number(gt=0)
NONNEG = Number(min=0)
_INT1 = Number(min=1, integer=True)
COA_SETTINGS = Fields({
    "waves": Nullable(Number(min=1, max=3, integer=True)), "K1": Nullable(_INT1), "K2": Nullable(_INT1),
    "K3": Nullable(_INT1), "maps": Nullable(Sequence(Choice(*MAPS))), "eps": Nullable(Number(gt=0, max=1)),
    "delta": Nullable(Number(gt=0, max=1)), "amplifiers": Nullable(Choice("centred", "printed", "generic")),
    "x0": Nullable(Number(gt=0, max=0.999999)), "max_evals": Nullable(NONNEG), "follow": Nullable(Choice(True, False)),
    "raw_start": Nullable(Choice(True, False)),
}, defaults={k: None for k in ("waves", "K1", "K2", "K3", "maps", "eps", "delta", "amplifiers", "x0", "max_evals",
                                "follow", "raw_start")})
GA_SETTINGS = Fields({
    "pop": Nullable(Number(min=0, integer=True)), "elite_frac": Nullable(Number(min=0, max=0.99)),
    "crossover_fraction": Nullable(Number(min=0, max=1)), "max_gens": Nullable(Number(min=0, integer=True)),
    "stall_gens": Nullable(_INT1), "ftol": Nullable(NONNEG), "max_evals": Nullable(Number(min=0, integer=True)),
}, defaults={k: None for k in ("pop", "elite_frac", "crossover_fraction", "max_gens", "stall_gens", "ftol",
                                "max_evals")})
SA_SETTINGS = Fields({
    "T0": Nullable(POS), "max_evals": Nullable(Number(min=0, integer=True)),
    "stall_iters": Nullable(Number(min=0, integer=True)), "ftol": Nullable(NONNEG),
    "reanneal": Nullable(Number(min=0, integer=True)), "step": Nullable(Choice("sqrt", "fast")),
}, defaults={k: None for k in ("T0", "max_evals", "stall_iters", "ftol", "reanneal", "step")})
IDENTIFY = Fields({
    "motor": _Name(),
    "voltage_V": Number(),
    "horizon_s": POS, "sample_dt_s": POS, "model_dt_s": POS, "plant_dt_s": POS,
    "weights": Fields({"ka": POS, "kb": POS}, defaults={"ka": 1.0, "kb": 1.0}),
    "noise": Fields({"speed_std_rad_s": NONNEG}, defaults={"speed_std_rad_s": 0.0}),
    "range_scale": POS,
    "optimizers": Fields({"rcoa": COA_SETTINGS, "coa": COA_SETTINGS, "grcoa": COA_SETTINGS, "ga": GA_SETTINGS,
                          "sa": SA_SETTINGS}, defaults={k: None for k in OPTIMIZER_NAMES}),
}, defaults={"weights": None, "noise": None, "range_scale": 1.0, "optimizers": None})

DEFAULT_CONFIG = CONFIG_DIR / "identify" / "dc-step.yaml"


def _whole(file, path, value, step, what):
    n = value / step
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise ConfigError(file, path, f"{what} ({value} s) must be a whole number >= 1 of {step} s")
    return int(round(n))


def validate_settings(raw, file: str = "") -> dict:
    """Validated identification settings (configs/identify/*.yaml); ConfigError names file, field, reason."""
    s = IDENTIFY.check(raw, "identify", file)
    _whole(file, "identify.sample_dt_s", s["sample_dt_s"], s["model_dt_s"], "sample_dt_s")
    _whole(file, "identify.sample_dt_s", s["sample_dt_s"], s["plant_dt_s"], "sample_dt_s")
    d = _whole(file, "identify.horizon_s", s["horizon_s"], s["sample_dt_s"], "horizon_s")
    if d < MIN_SAMPLES:
        raise ConfigError(file, "identify.horizon_s", f"gives {d} samples; at least {MIN_SAMPLES} are needed")
    for name, opt in s["optimizers"].items():
        s["optimizers"][name] = {k: v for k, v in opt.items() if v is not None}
    return s


def load_settings(path: str | Path | None = None) -> dict:
    """Load and validate an identification config (default configs/identify/dc-step.yaml)."""
    from hil.config import read_yaml

    p = Path(path) if path is not None else DEFAULT_CONFIG
    return validate_settings(read_yaml(p), str(p))


def load_motor(name: str) -> dict:
    """A validated DC motor config (configs/motors/<name>.yaml or a path) with its Table 17 ranges."""
    motor, source = load_section("motor", name)
    if motor["kind"] != "dc":
        raise ConfigError(source, "motor.kind", f"identification needs a dc motor, got {motor['kind']!r}")
    if set(motor["ranges"]) != set(PARAM_NAMES):
        raise ConfigError(source, "motor.ranges", f"must give a range for each of {', '.join(PARAM_NAMES)}")
    return motor


def true_params(motor: dict) -> np.ndarray:
    return np.array([motor[k] for k in PARAM_NAMES], dtype=np.float64)


def search_box(motor: dict, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of the six parameters: Table 17, widened as Table 24 (hi' = lo + scale (hi - lo))."""
    if not scale >= 1.0:
        raise ValueError(f"range scale must be >= 1, got {scale}")
    lo = np.array([motor["ranges"][k][0] for k in PARAM_NAMES])
    hi = np.array([motor["ranges"][k][1] for k in PARAM_NAMES])
    return lo, lo + scale * (hi - lo)


def initial_state(motor: dict) -> tuple[float, float]:
    st = motor.get("initial_state") or {"ia_A": 0.0, "w_rad_s": 0.0}
    return float(st["ia_A"]), float(st["w_rad_s"])


def make_record(motor: dict, settings: dict, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, i_a, w) of the true plant's step response, sampled at t = j sample_dt_s, j = 1..D.

    Forward Euler at plant_dt_s (hil.models.dc.step_response); Gaussian noise of
    noise.speed_std_rad_s on the speed samples from the SplitMix64 stream (seed, 7).
    """
    from hil.rng import new_state

    p = true_params(motor)
    ia0, w0 = initial_state(motor)
    every = int(round(settings["sample_dt_s"] / settings["plant_dt_s"]))
    d = int(round(settings["horizon_s"] / settings["sample_dt_s"]))
    out = np.empty((d * every + 1, 2))
    step_response(p, ia0, w0, float(settings["voltage_V"]), float(settings["plant_dt_s"]), d * every, out)
    ia = out[every::every, 0].copy()
    w = out[every::every, 1].copy()
    std = settings["noise"]["speed_std_rad_s"]
    if std > 0:
        add_gaussian(w, float(std), new_state(seed, 7))
    t = settings["sample_dt_s"] * np.arange(1, d + 1)
    return t, ia, w


def read_record(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float] | None]:
    """(t, i_a, w, initial state or None) from a CSV of t_s, ia_A, w_rad_s (a header line is allowed).

    A first row at t = 0 is the initial state of the step; the rest are the samples.
    """
    p = Path(path)
    try:
        data = np.genfromtxt(p, delimiter=",", comments="#", skip_header=0, dtype=np.float64)
    except OSError as e:
        raise ValueError(f"{p}: cannot read the record: {e}") from None
    data = np.atleast_2d(data)
    if data.size and np.all(np.isnan(data[0])):
        data = data[1:]  # header line
    if data.ndim != 2 or data.shape[1] != 3:
        raise ValueError(f"{p}: a record needs 3 columns t_s, ia_A, w_rad_s; got shape {data.shape}")
    x0 = None
    if data.shape[0] and data[0, 0] == 0.0:
        x0 = (float(data[0, 1]), float(data[0, 2]))
        data = data[1:]
    return data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy(), x0


def check_record(t, ia, w, model_dt: float) -> int:
    """Validate a step record; returns the model steps per sample. ValueError with one clear reason."""
    t, ia, w = (np.asarray(a, dtype=np.float64) for a in (t, ia, w))
    if not (t.ndim == ia.ndim == w.ndim == 1) or not (t.shape == ia.shape == w.shape):
        raise ValueError(f"record columns must be 1-D of one length, got {t.shape}, {ia.shape}, {w.shape}")
    if t.shape[0] < MIN_SAMPLES:
        raise ValueError(f"record has {t.shape[0]} samples; at least {MIN_SAMPLES} are needed")
    for name, a in (("t", t), ("ia", ia), ("w", w)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"record column {name} has {bad.size} non-finite value(s), first at sample {bad[0]}")
    dt = t[0]
    if not dt > 0 or np.any(np.abs(np.diff(t) - dt) > 1e-9 * max(1.0, t[-1])) or abs(t[0] - dt) > 1e-12:
        raise ValueError("record times must be t_j = j * T (j = 1..D) with a constant sample step T > 0")
    m = dt / model_dt
    if abs(m - round(m)) > 1e-6 * max(1.0, m) or round(m) < 1:
        raise ValueError(f"sample step {dt} s must be a whole multiple of the model step {model_dt} s")
    return int(round(m))


def pack_context(ia, w, v: float, ia0: float, w0: float, model_dt: float, steps_per_sample: int,
                 p_fixed, free: tuple[str, ...], ka: float = 1.0, kb: float = 1.0) -> np.ndarray:
    """The float64 context of hil.objectives.dc_identification (kind "dc_identification") for a record."""
    d = len(ia)
    ctx = np.empty(HEADER + 2 * d)
    ctx[0:8] = [ka, kb, model_dt, steps_per_sample, d, v, ia0, w0]
    ctx[8:14] = p_fixed
    ctx[14:20] = [free.index(k) if k in free else -1 for k in PARAM_NAMES]
    ctx[HEADER:HEADER + d] = ia
    ctx[HEADER + d:] = w
    return ctx


def param_error(p, p_true) -> float:
    """Parameters Error of eq. 24 (as printed: no K term)."""
    return float(sum(PARAM_ERROR_WEIGHTS[k] * abs(float(p[i]) - float(p_true[i])) for i, k in enumerate(PARAM_NAMES)))


def optimizer_hyper(name: str, settings: dict, overrides: dict | None = None) -> np.ndarray:
    from hil.optim import coa, matlab_ga, sa

    opts = {**(settings.get("optimizers", {}).get(name) or {}), **(overrides or {})}
    if name in ("rcoa", "coa", "grcoa"):
        return coa.coa_hyper(name, **opts)
    if name == "ga":
        return matlab_ga.ga_hyper(**opts)
    if name == "sa":
        return sa.sa_hyper(**opts)
    raise ValueError(f"unknown optimizer {name!r}; known: {', '.join(OPTIMIZER_NAMES)}")


def identify(optimizer: str = "rcoa", case: str = "full", seed: int = 1, settings: dict | None = None,
             motor: dict | None = None, record: tuple | None = None, overrides: dict | None = None) -> dict:
    """Fit the DC motor parameters of `case` with `optimizer`; returns a JSON-able summary.

    record: (t, i_a, w) or (t, i_a, w, (ia0, w0)) instead of the simulated true plant.
    """
    from hil.optim import OPTIMIZERS, OptimizerState, minimize
    from hil.optim.coa import minimize_staged

    if case not in CASES:
        raise ValueError(f"unknown case {case!r}; known: {', '.join(CASES)}")
    if optimizer not in OPTIMIZER_NAMES or optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; known: {', '.join(OPTIMIZER_NAMES)}")
    settings = settings if settings is not None else load_settings()
    motor = motor if motor is not None else load_motor(settings["motor"])
    hyper = optimizer_hyper(optimizer, settings, overrides)
    p_true = true_params(motor)
    ia0, w0 = initial_state(motor)
    if record is None:
        t, ia, w = make_record(motor, settings, seed)
    else:
        t, ia, w = record[:3]
        if len(record) > 3 and record[3] is not None:
            ia0, w0 = record[3]
    m = check_record(t, ia, w, settings["model_dt_s"])
    free = CASES[case]
    lo6, hi6 = search_box(motor, settings["range_scale"])
    idx = [PARAM_NAMES.index(k) for k in free]
    ka, kb = settings["weights"]["ka"], settings["weights"]["kb"]
    ctx = pack_context(ia, w, float(settings["voltage_V"]), ia0, w0, float(settings["model_dt_s"]), m, p_true,
                       free, ka, kb)
    state = OptimizerState.from_seed(seed)
    t0 = time.perf_counter()
    if optimizer in ("rcoa", "coa", "grcoa"):
        r = minimize_staged("dc_identification", ctx, lo6[idx], hi6[idx], hyper, state)
    else:
        r = minimize(optimizer, "dc_identification", ctx, lo6[idx], hi6[idx], hyper, state)
    wall = time.perf_counter() - t0

    def full(x):
        p = p_true.copy()
        p[idx] = x
        return p

    d = len(ia)
    p_hat = full(r.x)
    out = {
        "optimizer": optimizer, "case": case, "seed": seed, "free": list(free),
        "params": {k: float(p_hat[i]) for i, k in enumerate(PARAM_NAMES)},
        "total_error": float(r.cost),
        "total_error_per_sample": float(r.cost) / d,
        "param_error": param_error(p_hat, p_true),
        "abs_error": {k: abs(float(p_hat[i] - p_true[i])) for i, k in enumerate(PARAM_NAMES) if k in free},
        "loops": int(r.evaluations),
        "wall_s": wall,
        "samples": d, "sample_dt_s": float(t[0]),
        "true_params_total_error": float(criterion_of_params(p_true, ctx)),
        "search_box": {k: [float(lo6[i]), float(hi6[i])] for i, k in enumerate(PARAM_NAMES) if k in free},
    }
    if hasattr(r, "stage_x"):
        out["wave_loops"] = r.loops[: r.waves]
        out["stages"] = [{"wave": wv + 1, "total_loops": int(r.total_loops[wv]),
                          "params": {k: float(v) for k, v in zip(PARAM_NAMES, full(r.stage_x[wv]), strict=True)},
                          "total_error": float(r.stage_cost[wv]),
                          "param_error": param_error(full(r.stage_x[wv]), p_true)} for wv in range(r.waves)]
    return out


def model_response(p, motor: dict, settings: dict) -> np.ndarray:
    """(D, 2) sampled model response (i_a, w) of parameters p under the step of `settings`."""
    ia0, w0 = initial_state(motor)
    m = int(round(settings["sample_dt_s"] / settings["model_dt_s"]))
    d = int(round(settings["horizon_s"] / settings["sample_dt_s"]))
    out = np.empty((d, 2))
    sampled_response(np.asarray(p, dtype=np.float64), ia0, w0, float(settings["voltage_V"]),
                     float(settings["model_dt_s"]), m, d, out)
    return out


__all__ = ["CASES", "PARAM_ERROR_WEIGHTS", "check_record", "identify", "load_motor", "load_settings",
           "make_record", "model_response", "pack_context", "param_error", "read_record", "search_box",
           "validate_settings"]


def bench_record(config: str, sets: list[str], voltage: float, spawn: bool = False):
    """The step record captured from a drive over the bus (`hil identify --bench`): ((t, ia, w, x0),
    what the bus carried). spawn: start the drive emulator too."""
    from hil.config import load_bench
    from hil.host.drive_process import open_bus
    from hil.host.step_test import capture_step
    from hil.runs.bench import spawn_drive

    bench = load_bench(config, sets)
    if bench["run"]["motor"]["kind"] != "dc":
        raise ValueError(f"{config}: the step test needs a dc motor, got {bench['run']['motor']['kind']}")
    bus = open_bus(bench)
    drive = None
    try:
        if spawn:
            drive, _ = spawn_drive(bench, config, sets, None)
        cap = capture_step(bench, bus, voltage)
    finally:
        bus.shutdown()
        if drive is not None and hasattr(drive, "join"):
            drive.join(10)
        elif drive is not None:
            drive.wait(10)
    info = {"config": config, "quantization": bench["link"]["quantization"], "windows": cap["windows"],
            "lost_frames": cap["lost_frames"], "frames": cap["frames"], "x0": list(cap["x0"])}
    return (cap["t"], cap["ia"], cap["w"], cap["x0"]), info
