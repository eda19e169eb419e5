"""Configs: YAML files under configs/, validated on load.

A run config names a motor, a scenario and a tuner, each by name (configs/<section>/<name>.yaml),
by path (relative to the run file), or inline as a mapping, plus a seed. `load_run` returns the
resolved, validated config as plain dicts (the form recorded with every run).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import yaml

from hil.config.schema import (
    Choice,
    ConfigError,
    Fields,
    Interval,
    MapOf,
    Nullable,
    Number,
    Sequence,
    Spec,
)
from hil.protocol.budget import answer_latency_s, axes_contention_s, stagger_offsets

__all__ = ["ConfigError", "CONFIG_DIR", "axis_view", "build_run", "load_bench", "load_run", "load_section",
           "parse_nodes", "section_path", "select_nodes"]

CONFIG_DIR = Path(os.environ.get("HIL_CONFIG_DIR", Path(__file__).resolve().parents[2] / "configs"))

POS = Number(gt=0)
NONNEG = Number(min=0)
REAL = Number()

class _Str:
    """Any non-empty string."""

    def check(self, value, path, file):
        if not isinstance(value, str) or not value:
            raise ConfigError(file, path, f"must be a non-empty string, got {value!r}")
        return value


BLDC_MOTOR = Fields({
    "kind": Choice("bldc"), "b0": POS, "J": POS, "L": POS, "R": POS, "km": POS, "ke": POS,
    "tau_L": NONNEG, "pole_pairs": Number(min=1, integer=True), "u_limit_V": Nullable(POS),
    "default_scenario": Nullable(_Str()),
    "default_tuner": Nullable(_Str()),
}, defaults={"tau_L": 0.0, "u_limit_V": 250.0, "default_scenario": None, "default_tuner": None})

DC_PARAMS = ("Ra", "La", "Bm", "J", "K", "TL")
DC_MOTOR = Fields({
    "kind": Choice("dc"), "Ra": POS, "La": POS, "Bm": NONNEG, "J": POS, "K": POS, "TL": NONNEG,
    "u_limit_V": Nullable(POS),
    "initial_state": Fields({"ia_A": REAL, "w_rad_s": REAL}, defaults={"ia_A": 0.0, "w_rad_s": 0.0}),
    "ranges": MapOf(DC_PARAMS, Interval(NONNEG)),
    "default_scenario": Nullable(_Str()),
    "default_tuner": Nullable(_Str()),
}, defaults={"u_limit_V": 250.0, "initial_state": None, "ranges": None, "default_scenario": None,
             "default_tuner": None})

DRIFT_KEYS = ("b0", "J", "L", "R", "km", "ke", "Ra", "La", "Bm", "K")
FACTOR = Number(gt=0, max=10)   # a parameter's multiplier: positive (the model divides by J, L, ...)
STEP = Fields({"at_s": NONNEG, "factor": FACTOR})
RAMP = Fields({"from_s": NONNEG, "to_s": NONNEG, "factor": FACTOR})
SCENARIO = Fields({
    "name": _Str(),
    "duration_s": POS,
    "reference": Fields({"times_s": Sequence(NONNEG), "speeds_rad_s": Sequence(REAL)}),
    "load": Fields({"torque_Nm": REAL, "start_s": NONNEG, "end_s": NONNEG},
                   defaults={"torque_Nm": 0.0, "start_s": 0.0, "end_s": 0.0}),
    "noise": Fields({"theta_rad": NONNEG, "speed_rad_s": NONNEG, "current_A": NONNEG},
                    defaults={"theta_rad": 0.0, "speed_rad_s": 0.0, "current_A": 0.0}),
    "drift": MapOf(DRIFT_KEYS, Fields({"amplitude": Number(min=0, max=0.9), "omega_rad_s": NONNEG})),
    # p(t) = p (1 + a cos(w t)) * step(t) * ramp(t): each factor 1 where the scenario names none
    "steps": MapOf(DRIFT_KEYS, Sequence(STEP)),    # factor from at_s on (the last step reached holds)
    "ramps": MapOf(DRIFT_KEYS, RAMP),              # 1 up to from_s, linear to factor at to_s, then held
}, defaults={"load": None, "noise": None, "drift": None, "steps": None, "ramps": None})

STRATEGIES = ("catscg", "ode", "oga", "opso", "fixed")
OPTIMIZER_NAMES = ("code", "ode", "oga", "opso", "coa", "rcoa", "grcoa")


class _AnyMapping:
    """A mapping passed through to the component that validates it (e.g. COA settings)."""

    def check(self, value, path, file):
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise ConfigError(file, path, f"must be a mapping, got {value!r}")
        return dict(value)
TUNER = Fields({
    "strategy": Choice(*STRATEGIES),
    "dt_s": POS,
    "period_s": POS,
    "window_s": POS,
    "horizon_s": POS,
    "first_tuning_s": Nullable(NONNEG),
    "initial_gains": Fields({"kp": NONNEG, "ki": NONNEG}),
    "identifier": Nullable(Choice(*OPTIMIZER_NAMES)),
    "predictor": Nullable(Choice(*OPTIMIZER_NAMES)),
    "identification": Fields({
        "integration": Choice("backward", "forward"),
        "bound_scale": Interval(POS),
        "tau_L_max_Nm": NONNEG,
        "initial": Choice("nominal", "midpoint"),
    }, defaults={"integration": "backward", "bound_scale": [0.5, 2.0], "tau_L_max_Nm": 0.05,
                 "initial": "nominal"}),
    "prediction": Fields({
        "u_min_V": REAL, "u_max_V": REAL, "kp": Interval(NONNEG), "ki": Interval(NONNEG),
        "constraint": Choice("count", "amount", "saturate"),
        "dt_s": Nullable(POS),
        "keep_unless_better": Number(min=0, max=1),   # hil.tuner.catscg.keeps; 0 = the paper's loop
        "keep_margin": NONNEG,                        # rad^2 s, with keep_unless_better
        "load": Choice("identified", "steady", "steady-elite"),       # steady: the load the drive holds (Catscg.cycle)
        "gain_move_fraction": Number(gt=0, max=1),    # of the way to the optimiser's gains; 1 = the paper
        "transient_horizon_s": Nullable(POS),         # the horizon through a step; null = horizon_s
        "transient_dt_s": Nullable(POS),              # its integration step; null = prediction.dt_s
    }, defaults={"constraint": "count", "dt_s": None, "keep_unless_better": 0.0, "keep_margin": 0.0,
                 "load": "identified", "gain_move_fraction": 1.0, "transient_horizon_s": None,
                 "transient_dt_s": None}),
    "optimizer": Fields({
        "NP": Number(min=4, integer=True), "Gmax": Number(min=1, integer=True),
        "CR": Number(min=0, max=1), "F": Number(min=0, max=2),
        "ga": Fields({"pc": Number(min=0, max=1), "eta_c": NONNEG, "eta_m": NONNEG, "pm": Number(min=0, max=1)},
                     defaults={"pc": 1.0, "eta_c": 20.0, "eta_m": 20.0, "pm": 0.0}),
        "pso": Fields({"w_max": NONNEG, "w_min": NONNEG, "c1": NONNEG, "c2": NONNEG},
                      defaults={"w_max": 0.9, "w_min": 0.4, "c1": 2.0, "c2": 2.0}),
        "coa": _AnyMapping(),   # COA / R-COA settings (hil.optim.coa.coa_hyper), e.g. {max_evals: 275}
    }, defaults={"ga": None, "pso": None, "coa": {"max_evals": 275, "K1": 40, "K2": 40, "K3": 40}}),
}, defaults={"first_tuning_s": None, "identifier": None, "predictor": None, "identification": None})

SECTIONS = ("motor", "scenario", "tuner")
RUN = Fields({"motor": None, "scenario": None, "tuner": None, "seed": Number(min=0, integer=True)},
             defaults={"seed": 1})


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads 1e-3 and 5E6 as floats (YAML 1.1 demands a dot)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def parse_yaml(text: str):
    return yaml.load(text, Loader=_Loader)


SECTION_DIRS = {"motor": "motors", "scenario": "scenarios", "tuner": "tuner"}


def section_path(section: str, name: str) -> Path:
    """configs/<dir>/<name>.yaml of a named motor, scenario or tuner."""
    return CONFIG_DIR / SECTION_DIRS[section] / f"{name}.yaml"


def _read_yaml(path: Path):
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(str(path), "", "file not found") from None
    except OSError as e:
        raise ConfigError(str(path), "", f"cannot read: {e.strerror}") from None
    try:
        return parse_yaml(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(str(path), "", f"not valid YAML{where}: {getattr(e, 'problem', e)}") from None


def _check_ratio(file, path, value, dt, what, of="dt_s"):
    n = value / dt
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise ConfigError(file, path, f"{what} ({value} s) must be a whole number >= 1 of {of} ({dt} s)")


def validate_motor(raw, file="") -> dict:
    kind = raw.get("kind") if isinstance(raw, dict) else None
    if kind == "bldc":
        return BLDC_MOTOR.check(raw, "motor", file)
    if kind == "dc":
        m = DC_MOTOR.check(raw, "motor", file)
        for k, (lo, _hi) in m["ranges"].items():
            if lo <= 0 and k in ("Ra", "La", "J", "K"):
                raise ConfigError(file, f"motor.ranges.{k}", f"lower bound must be > 0 (it divides), got {lo}")
        return m
    raise ConfigError(file, "motor.kind", f"must be one of bldc, dc; got {kind!r}")


def validate_scenario(raw, file="") -> dict:
    s = SCENARIO.check(raw, "scenario", file)
    ref = s["reference"]
    if len(ref["times_s"]) != len(ref["speeds_rad_s"]):
        raise ConfigError(file, "scenario.reference", "times_s and speeds_rad_s must have the same length")
    if ref["times_s"][0] != 0.0:
        raise ConfigError(file, "scenario.reference.times_s[0]", "must be 0 (the reference starts at t = 0)")
    if any(b <= a for a, b in zip(ref["times_s"], ref["times_s"][1:], strict=False)):
        raise ConfigError(file, "scenario.reference.times_s", "must be strictly increasing")
    if s["load"]["end_s"] < s["load"]["start_s"]:
        raise ConfigError(file, "scenario.load", "end_s must be >= start_s")
    for name, steps in s["steps"].items():
        for i in range(1, len(steps)):
            if steps[i]["at_s"] <= steps[i - 1]["at_s"]:
                raise ConfigError(file, f"scenario.steps.{name}[{i}].at_s",
                                  f"must be after the previous step's at_s ({steps[i - 1]['at_s']} s), "
                                  f"got {steps[i]['at_s']}")
    for name, r in s["ramps"].items():
        if r["to_s"] <= r["from_s"]:
            raise ConfigError(file, f"scenario.ramps.{name}.to_s",
                              f"must be after from_s ({r['from_s']} s), got {r['to_s']}")
    return s


def validate_tuner(raw, file="") -> dict:
    t = TUNER.check(raw, "tuner", file)
    dt = t["dt_s"]
    for key in ("period_s", "window_s", "horizon_s"):
        _check_ratio(file, f"tuner.{key}", t[key], dt, key)
    if t["window_s"] > t["period_s"]:
        raise ConfigError(file, "tuner.window_s",
                          f"window ({t['window_s']} s) longer than the period ({t['period_s']} s)")
    if t["first_tuning_s"] is None:
        t["first_tuning_s"] = t["window_s"]
    if t["first_tuning_s"] < t["window_s"]:
        raise ConfigError(file, "tuner.first_tuning_s", "must be >= window_s (the window must be full)")
    _check_ratio(file, "tuner.first_tuning_s", t["first_tuning_s"], dt, "first_tuning_s")
    p = t["prediction"]
    if p["dt_s"] is not None:
        _check_ratio(file, "tuner.prediction.dt_s", p["dt_s"], dt, "prediction.dt_s")
        _check_ratio(file, "tuner.horizon_s", t["horizon_s"], p["dt_s"], "horizon_s", "prediction.dt_s")
    pred_dt = p["dt_s"] or dt
    if p["transient_dt_s"] is not None:
        if p["transient_horizon_s"] is None:
            raise ConfigError(file, "tuner.prediction.transient_dt_s",
                              "needs transient_horizon_s (the horizon it steps)")
        _check_ratio(file, "tuner.prediction.transient_dt_s", p["transient_dt_s"], pred_dt, "transient_dt_s",
                     "the prediction's step")
    if p["transient_horizon_s"] is not None:
        _check_ratio(file, "tuner.prediction.transient_horizon_s", p["transient_horizon_s"],
                     p["transient_dt_s"] or pred_dt, "transient_horizon_s", "its step")
    if p["u_min_V"] >= p["u_max_V"]:
        raise ConfigError(file, "tuner.prediction",
                          f"bounds inverted: u_min_V {p['u_min_V']} >= u_max_V {p['u_max_V']}")
    if t["identifier"] in ("coa", "rcoa", "grcoa") or t["predictor"] in ("coa", "rcoa", "grcoa"):
        from hil.optim.coa import coa_hyper

        try:
            coa_hyper(t["identifier"] if t["identifier"] in ("coa", "rcoa", "grcoa") else t["predictor"],
                      **t["optimizer"]["coa"])
        except ValueError as e:
            raise ConfigError(file, "tuner.optimizer.coa", str(e)) from None
    pso = t["optimizer"]["pso"]
    if pso["w_min"] > pso["w_max"]:
        raise ConfigError(file, "tuner.optimizer.pso", "w_min must be <= w_max")
    return t


VALIDATORS = {"motor": validate_motor, "scenario": validate_scenario, "tuner": validate_tuner}


def load_section(section: str, ref, base: Path | None = None) -> tuple[dict, str]:
    """(validated section, source) from a name, a path or an inline mapping."""
    raw, source = _raw_section(section, ref, base)
    return VALIDATORS[section](raw, source), source


def load_run(path: str | os.PathLike) -> dict:
    """Load and validate a run config file; raises ConfigError naming file, field and reason."""
    return build_run(str(path))


def _raw_section(section: str, ref, base: Path | None, seen: frozenset = frozenset(),
                 file: str = "") -> tuple[dict, str]:
    """(raw mapping, source file) of a section reference, unvalidated; `extends: NAME` resolved.

    `file` is the run file that holds the reference: it names inline sections in messages.
    """
    if isinstance(ref, dict):
        return dict(ref), f"{file} (inline {section})" if file else f"<inline {section}>"
    if not isinstance(ref, str) or not ref:
        raise ConfigError(file, section, f"must be a name, a path or a mapping, got {ref!r}")
    if ref.endswith((".yaml", ".yml")) or "/" in ref:
        path = Path(ref)
        if not path.is_absolute() and base is not None and not path.exists():
            path = base / path
    else:
        path = section_path(section, ref)
        if not path.exists():
            known = sorted(p.stem for p in path.parent.glob("*.yaml"))
            raise ConfigError(file, section, f"no {section} named {ref!r} in {path.parent}; known: {', '.join(known)}")
    raw = _read_yaml(path)
    if not isinstance(raw, dict):
        raise ConfigError(str(path), section, f"must be a mapping, got {type(raw).__name__}")
    if "extends" in raw:  # a variant: the named base, with this file's fields merged over it
        parent = raw.pop("extends")
        if len(seen) > 8 or str(path) in seen:
            raise ConfigError(str(path), "extends", "circular or too deep chain of extends")
        base_raw, _ = _raw_section(section, parent, path.parent, seen | {str(path)}, str(path))
        raw = _merge(base_raw, raw)
    return raw, str(path)


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _assign(raw: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    node = raw
    for k in keys[:-1]:
        if not isinstance(node.get(k), dict):
            node[k] = {}
        node = node[k]
    node[keys[-1]] = value


def build_run(config: str | dict | None = None, *, motor: str | None = None, scenario: str | None = None,
              tuner: str | None = None, seed: int | None = None, sets: list[str] | tuple = (),
              base: Path | None = None, file: str = "<defaults>") -> dict:
    """A validated run config from a run file or mapping (default: bldc / noc / catscg; a motor may
    name its own default scenario and tuner) plus overrides.

    sets: "section.field.path=VALUE" strings, VALUE parsed as YAML (e.g. tuner.horizon_s=1e-3).
    """
    raw: dict = {"motor": "bldc", "scenario": None, "tuner": None, "seed": 1}
    if isinstance(config, dict):
        raw = dict(config)
    elif config is not None:
        p = Path(config)
        loaded = _read_yaml(p)
        if not isinstance(loaded, dict):
            raise ConfigError(str(p), "", f"a run config must be a mapping, got {type(loaded).__name__}")
        raw, base, file = loaded, p.parent, str(p)
    for key in raw:
        if key not in RUN.fields:
            raise ConfigError(file, key, f"unknown field; known fields: {', '.join(RUN.fields)}")
    for key, val in (("motor", motor), ("scenario", scenario), ("tuner", tuner), ("seed", seed)):
        if val is not None:
            raw[key] = val
    out = {"seed": RUN.fields["seed"].check(raw.get("seed", 1), "seed", file)}
    sections, sources = {}, {}
    for section in SECTIONS:
        if section not in raw:
            raise ConfigError(file, section, "missing required field")
        ref = raw[section]
        if section == "scenario" and ref is None:   # the motor's own test scenario, else NOC
            ref = sections["motor"].get("default_scenario") or "noc"
        if section == "tuner" and ref is None:      # the motor's own tuner, else the default CATSCG
            ref = sections["motor"].get("default_tuner") or "catscg"
        sections[section], sources[section] = _raw_section(section, ref, base, file=file)
    for item in sets:
        if "=" not in item:
            raise ConfigError("--set", item, "must look like section.field=value")
        path, text = item.split("=", 1)
        section = path.split(".", 1)[0]
        if section not in SECTIONS or "." not in path:
            raise ConfigError("--set", path, f"must start with one of {', '.join(SECTIONS)} and name a field")
        try:
            value = parse_yaml(text)
        except yaml.YAMLError:
            raise ConfigError("--set", path, f"value {text!r} is not valid YAML") from None
        _assign(sections[section], path.split(".", 1)[1], value)
        if not sources[section].endswith(" (with --set)"):
            sources[section] += " (with --set)"
    for section in SECTIONS:
        out[section] = VALIDATORS[section](sections[section], sources[section])
    _check_drift(out["motor"], out["scenario"], sources["scenario"])
    out["sources"] = sources
    return out


MOTOR_PARAMS = {"bldc": ("b0", "J", "L", "R", "km", "ke"), "dc": ("Ra", "La", "Bm", "J", "K")}


def _check_drift(motor: dict, scenario: dict, file: str) -> None:
    """Drift, steps and ramps may only name parameters of the run's motor kind."""
    names = MOTOR_PARAMS[motor["kind"]]
    for section in ("drift", "steps", "ramps"):
        for key in scenario.get(section) or {}:
            if key not in names:
                raise ConfigError(file, f"scenario.{section}.{key}",
                                  f"not a parameter of a {motor['kind']} motor; {section} apply to {', '.join(names)}")


# ---------------------------------------------------------------------------- bench configs

TIME_MODES = ("lockstep", "realtime")
LINK = Fields({
    "bitrate": POS,
    "data_bitrate": Nullable(POS),
    "frames": Choice("classic", "fd"),      # fd: the window and the answer in CAN FD frames (Capture_FD, Answer_FD)
    "quantization": Choice("wire", "exact"),
    "model_latency": Choice(True, False),
    "latency_compensation": Choice("none", "always", "reference_changes", "transients"),
    "gains_take_effect": Choice("at_instant", "on_arrival"),
    "host_allowance_s": NONNEG,
    "heartbeat_period_s": POS,
    "encoder_period_s": POS,
    "metrics_every": Number(min=1, integer=True),
    "host_heartbeat_period_s": POS,
    "watchdog_timeout_s": POS,
    "answer_timeout_s": POS,
    "attach_timeout_s": POS,
    "drive_timeout_s": POS,
    "chunk_s": POS,
    "capture_every_s": POS,
    "clear_errors": Choice("auto", "never"),
}, defaults={"clear_errors": "auto", "bitrate": 1_000_000, "data_bitrate": None, "frames": "classic",
             "quantization": "wire",
             "model_latency": True,
             "latency_compensation": "transients", "gains_take_effect": "at_instant",
             "host_allowance_s": 5.0e-4, "heartbeat_period_s": 0.1, "encoder_period_s": 0.01, "metrics_every": 10,
             "host_heartbeat_period_s": 0.02,
             "watchdog_timeout_s": 0.1, "answer_timeout_s": 2.0, "attach_timeout_s": 10.0,
             "drive_timeout_s": 2.0, "chunk_s": 5.0e-4, "capture_every_s": 1.0e-3})
DRIVE_LIMITS = Fields({"kp": Interval(NONNEG), "ki": Interval(NONNEG)},
                      defaults={"kp": [0.0, 200.0], "ki": [0.0, 200.0]})
# realtime.drive / realtime.host: a Linux rig's real-time settings for each side (hil.host.rtsched), off by default
REALTIME_SIDE = Fields({"cpu_affinity": Nullable(Sequence(Number(min=0, integer=True))),
                        "sched_fifo_priority": Nullable(Number(min=1, max=99, integer=True)),
                        "lock_memory": Choice(True, False)},
                       defaults={"cpu_affinity": None, "sched_fifo_priority": None, "lock_memory": False})
REALTIME = Fields({"drive": REALTIME_SIDE, "host": REALTIME_SIDE}, defaults={"drive": None, "host": None})


class MessageRef(Spec):
    """A DBC message by name (Set_Vel_Gains) or a CAN id (an integer: node 0's id, or any id)."""

    def check(self, value, path, file):
        from hil.protocol.codec import database

        names = [m.name for m in database().messages]
        if isinstance(value, str) and value in names:
            return value
        if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < 2**29:
            return value
        raise ConfigError(file, path, f"must be a message of drive.dbc ({', '.join(names)}) or a CAN id, got {value!r}")


RATE = Number(min=0, max=1)
# faults.drive_to_host / faults.host_to_drive: what the fault layer (hil.bus.faults) does to the
# frames of one direction; times in s of the run (simulated in lockstep, since the start in real time)
FAULT_DIRECTION = Fields({
    "drop_rate": RATE, "drop_burst": Number(min=1, integer=True),
    "duplicate_rate": RATE,
    "reorder_rate": RATE, "reorder_window": Number(min=1, integer=True),
    "corrupt_rate": RATE, "corrupt_mode": Choice("crc", "deliver"),
    "delay_s": NONNEG, "jitter_s": NONNEG,
    "messages": Nullable(Sequence(MessageRef())),
    "silence": Fields({"at_s": Nullable(NONNEG), "for_s": NONNEG}, defaults={"at_s": None, "for_s": 0.0}),
}, defaults={"drop_rate": 0.0, "drop_burst": 1, "duplicate_rate": 0.0, "reorder_rate": 0.0, "reorder_window": 1,
             "corrupt_rate": 0.0, "corrupt_mode": "crc", "delay_s": 0.0, "jitter_s": 0.0, "messages": None,
             "silence": None})
FAULTS = Fields({
    "seed": Nullable(Number(min=0, integer=True)),     # null: the run's seed
    "drive_to_host": FAULT_DIRECTION, "host_to_drive": FAULT_DIRECTION,
    # a babbling node: frames of id `id` at rate_hz from at_s for for_s; a lower id wins arbitration
    "babble": Fields({"id": Number(min=0, max=0x7FF, integer=True), "rate_hz": NONNEG, "at_s": NONNEG,
                      "for_s": NONNEG}, defaults={"id": 0, "rate_hz": 0.0, "at_s": 0.0, "for_s": 0.0}),
}, defaults={"seed": None, "drive_to_host": None, "host_to_drive": None, "babble": None})
BENCH_FIELDS = ("run", "bus", "node_id", "axes", "time_mode", "link", "drive", "realtime", "faults")
AXIS_FIELDS = ("node_id", "run", "seed", "set", "window_offset_s")


def _bus_section(ref, base: Path | None, file: str) -> tuple[dict, str]:
    if isinstance(ref, dict):
        bus, source = dict(ref), file
    elif isinstance(ref, str) and ref:
        path = Path(ref) if ref.endswith((".yaml", ".yml")) or "/" in ref else CONFIG_DIR / "bus" / f"{ref}.yaml"
        if not path.is_absolute() and base is not None and not path.exists():
            path = base / path
        if not path.exists():
            known = sorted(p.stem for p in (CONFIG_DIR / "bus").glob("*.yaml"))
            raise ConfigError(str(path), "bus", f"no bus named {ref!r}; known: {', '.join(known)}")
        bus, source = _read_yaml(path), str(path)
    else:
        raise ConfigError(file, "bus", f"must be a bus name, a path or a mapping of can.Bus arguments, got {ref!r}")
    if not isinstance(bus, dict) or not isinstance(bus.get("interface"), str):
        raise ConfigError(source, "bus.interface",
                          "missing: the python-can interface (virtual, udp_multicast, socketcan)")
    return bus, source


def load_bench(path: str | os.PathLike, sets: list[str] | tuple = (), seed: int | None = None,
               nodes: list[int] | None = None) -> dict:
    """Load and validate a bench config: a run plus bus, node id, time mode, link and drive limits,
    or several axes (`axes`: a node id and a run each) on one bus.

    sets: overrides; paths starting with motor., scenario. or tuner. go to the run (every
    axis's), others to the bench (e.g. link.quantization=exact, node_id=3, bus.channel=vcan1).
    seed: the run's seed (axis i of a multi-axis config: seed + i). nodes: the axes to keep
    (select_nodes); for a single-axis config one node id, which becomes its node_id.
    """
    p = Path(path)
    raw = _read_yaml(p)
    file = str(p)
    if not isinstance(raw, dict):
        raise ConfigError(file, "", f"a bench config must be a mapping, got {type(raw).__name__}")
    raw = dict(raw)
    for key in raw:
        if key not in BENCH_FIELDS:
            raise ConfigError(file, key, f"unknown field; known fields: {', '.join(BENCH_FIELDS)}")
    run_sets = [s for s in sets if s.split(".", 1)[0] in SECTIONS]
    bench_sets = [s for s in sets if s not in run_sets]
    if "bus" not in raw:
        raise ConfigError(file, "bus", "missing required field")
    bus, bus_source = _bus_section(raw["bus"], p.parent, file)
    raw["bus"] = bus
    for item in bench_sets:
        if "=" not in item:
            raise ConfigError("--set", item, "must look like field.path=value")
        key, text = item.split("=", 1)
        if key.split(".", 1)[0] not in BENCH_FIELDS:
            raise ConfigError("--set", key, f"must start with one of {', '.join(SECTIONS + BENCH_FIELDS)}")
        _assign(raw, key, parse_yaml(text))
    if nodes is not None and "axes" not in raw:
        if len(nodes) != 1:
            raise ConfigError("--nodes", "nodes", f"{file} has one axis: give one node id, got {nodes}")
        raw["node_id"] = nodes[0]
        nodes = None
    if "axes" in raw:
        axes = _axes(raw, p, file, run_sets, seed)
    else:
        run = _bench_run(raw.get("run"), p, file, run_sets, seed)
        node = Number(min=0, max=63, integer=True).check(raw.get("node_id", 0), "node_id", file)
        axes = [{"node_id": node, "run": run, "window_offset_s": 0.0}]
    mode = Choice(*TIME_MODES).check(raw.get("time_mode", "lockstep"), "time_mode", file)
    link = LINK.check(raw.get("link"), "link", file)
    drive = DRIVE_LIMITS.check(raw.get("drive"), "drive", file)
    realtime = REALTIME.check(raw.get("realtime"), "realtime", file)
    faults = FAULTS.check(raw.get("faults"), "faults", file)
    if faults["seed"] is None:
        faults["seed"] = axes[0]["run"]["seed"]
    bench = {"bus": bus, "time_mode": mode, "link": link, "drive": drive, "realtime": realtime, "faults": faults,
             "sources": {"bench": file, "bus": bus_source, **axes[0]["run"]["sources"]}}
    return select_nodes(_with_axes(bench, axes, file), nodes)


def parse_nodes(text: str | None) -> list[int] | None:
    """--nodes "0,1,2" -> [0, 1, 2] (None for None)."""
    if text is None:
        return None
    try:
        nodes = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ConfigError("--nodes", "nodes", f"must be node ids separated by commas, got {text!r}") from None
    if not nodes:
        raise ConfigError("--nodes", "nodes", "no node id given")
    return nodes


def _with_axes(bench: dict, axes: list[dict], file: str) -> dict:
    """bench with its axes (each with its contention_s on the shared bus) and, for the code that
    serves one axis, the first axis's run, node_id and contention_s at the top level."""
    link = bench["link"]
    if any(a["window_offset_s"] is None for a in axes):   # staggered: each where the bus delays it least
        auto = stagger_offsets(link, axes)
        for a, off in zip(axes, auto, strict=True):
            if a["window_offset_s"] is None:
                a["window_offset_s"] = off
                _offset_instants(a["run"]["tuner"], off)
    for a in axes:
        tuner = a["run"]["tuner"]
        window_samples = round(tuner["window_s"] / tuner["dt_s"]) + 1
        if link["quantization"] == "wire" and window_samples > 11:
            raise ConfigError(file, "link.quantization", "a wire window carries at most 11 samples; "
                              "shorten tuner.window_s or use quantization: exact")
    contention = axes_contention_s(link, axes) if link["model_latency"] else [0.0] * len(axes)
    axes = [{**a, "contention_s": c} for a, c in zip(axes, contention, strict=True)]
    for a in axes:
        tuner = a["run"]["tuner"]
        if link["gains_take_effect"] == "at_instant" and link["model_latency"]:
            latency = answer_latency_s(link, round(tuner["window_s"] / tuner["dt_s"]) + 1, a["contention_s"])
            if latency >= tuner["period_s"]:
                raise ConfigError(file, "link.gains_take_effect",
                                  f"at_instant takes each window the answer latency ({latency * 1e3:.3g} ms, node "
                                  f"{a['node_id']}) before its tuning instant, which must stay under the tuning period "
                                  f"({tuner['period_s'] * 1e3:.3g} ms); lower link.host_allowance_s or use on_arrival")
    first = axes[0]
    return {**bench, "axes": axes, "run": first["run"], "node_id": first["node_id"],
            "contention_s": first["contention_s"], "window_offset_s": first["window_offset_s"]}


def _offset_instants(tuner: dict, offset_s: float) -> None:
    """Move a tuner's instants (first_tuning_s, in whole samples) by an axis's window offset (s)."""
    tuner["first_tuning_s"] = round((tuner["first_tuning_s"] + offset_s) / tuner["dt_s"]) * tuner["dt_s"]


def axis_view(bench: dict, node_id: int) -> dict:
    """The bench as one axis's code sees it: that axis's run, node_id, contention_s and
    window_offset_s at the top level (the bus, link, drive limits and faults are the bench's)."""
    for a in bench["axes"]:
        if a["node_id"] == node_id:
            return {**bench, "run": a["run"], "node_id": node_id, "contention_s": a["contention_s"],
                    "window_offset_s": a["window_offset_s"]}
    raise KeyError(node_id)


def select_nodes(bench: dict, nodes: list[int] | None, file: str = "--nodes") -> dict:
    """The bench with only the axes of `nodes` (None: all), their bus contention recomputed
    among themselves (an axis run alone has none)."""
    if nodes is None:
        return bench
    known = [a["node_id"] for a in bench["axes"]]
    unknown = [n for n in nodes if n not in known]
    if unknown or not nodes:
        raise ConfigError(file, "nodes", f"node(s) {unknown or nodes} not among the config's axes {known}")
    axes = [{k: v for k, v in a.items() if k != "contention_s"} for a in bench["axes"] if a["node_id"] in nodes]
    return _with_axes(bench, axes, file)


def _bench_run(run_ref, p: Path, file: str, run_sets, seed) -> dict:
    if isinstance(run_ref, str):
        rp = Path(run_ref)
        if not rp.is_absolute() and not rp.exists():
            rp = p.parent / rp
        return build_run(str(rp), seed=seed, sets=run_sets)
    if isinstance(run_ref, dict):
        return build_run(run_ref, seed=seed, sets=run_sets, base=p.parent, file=file)
    raise ConfigError(file, "run", "missing: a run config path or mapping (motor, scenario, tuner, seed)")


def _axes(raw: dict, p: Path, file: str, run_sets, seed) -> list[dict]:
    """The axes of a multi-axis bench config: each a node id and a run, the top-level run (a
    mapping) being every axis's default; seed S on the command line gives axis i seed S + i.
    Tuning instants are staggered across the period by window_offset_s: given for every axis,
    or for none (then each where the others' frames delay it least: stagger_offsets)."""
    items = raw["axes"]
    if "node_id" in raw:
        raise ConfigError(file, "node_id", "a config with axes gives each axis its node_id (axes[i].node_id)")
    if not isinstance(items, list) or not items:
        raise ConfigError(file, "axes", f"must be a non-empty list of axes (node_id, run), got {items!r}")
    default = raw.get("run") or {}
    if isinstance(default, str):
        default = _read_yaml(Path(default) if Path(default).is_absolute() else p.parent / default)
    if not isinstance(default, dict):
        raise ConfigError(file, "run", "with axes, the run (every axis's default) must be a mapping or a run file")
    axes, seen = [], set()
    for i, item in enumerate(items):
        where = f"axes[{i}]"
        if not isinstance(item, dict):
            raise ConfigError(file, where, f"must be a mapping (node_id, run, seed, window_offset_s), got {item!r}")
        for key in item:
            if key not in AXIS_FIELDS:
                raise ConfigError(file, f"{where}.{key}", f"unknown field; known fields: {', '.join(AXIS_FIELDS)}")
        if "node_id" not in item:
            raise ConfigError(file, f"{where}.node_id", "missing required field")
        node = Number(min=0, max=63, integer=True).check(item["node_id"], f"{where}.node_id", file)
        if node in seen:
            raise ConfigError(file, f"{where}.node_id", f"node {node} is already another axis's")
        seen.add(node)
        own = item.get("run") or {}
        if not isinstance(own, dict):
            raise ConfigError(file, f"{where}.run", f"must be a mapping (motor, scenario, tuner, seed), got {own!r}")
        run_raw = {**default, **own, **({"seed": item["seed"]} if "seed" in item else {})}
        own_sets = item.get("set") or []   # this axis's overrides (motor.J=...), before the command line's
        if not isinstance(own_sets, list) or not all(isinstance(s, str) for s in own_sets):
            raise ConfigError(file, f"{where}.set", f"must be a list of section.field=value strings, got {own_sets!r}")
        try:
            run = build_run(run_raw, seed=None if seed is None else seed + i, sets=own_sets + list(run_sets),
                            base=p.parent, file=file)
        except ConfigError as e:
            if e.file == file:
                raise ConfigError(file, f"{where}.run.{e.path}", e.reason) from None
            raise ConfigError(e.file, e.path, f"{e.reason} (in {where}'s run)") from None
        axes.append({"node_id": node, "run": run, "offset_raw": item.get("window_offset_s")})
    t0 = axes[0]["run"]["tuner"]
    for i, a in enumerate(axes):
        t = a["run"]["tuner"]
        for key in ("dt_s", "period_s"):
            if t[key] != t0[key]:
                raise ConfigError(file, f"axes[{i}].run.tuner.{key}",
                                  f"{t[key]} differs from axes[0]'s {t0[key]}: the axes share one clock and one period")
        off = a.pop("offset_raw")
        if off is not None:
            off = NONNEG.check(off, f"axes[{i}].window_offset_s", file)
            if off >= t["period_s"]:
                raise ConfigError(file, f"axes[{i}].window_offset_s",
                                  f"must be under the period ({t['period_s']} s)")
            if off:
                _check_ratio(file, f"axes[{i}].window_offset_s", off, t["dt_s"], "window_offset_s")
            _offset_instants(t, off)
        a["window_offset_s"] = off     # (None: staggered by _with_axes)
    return axes

