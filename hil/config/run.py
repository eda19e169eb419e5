"""The run schema: a motor, a scenario and a tuner, each by name (configs/<section>/<name>.yaml),
by path (relative to the run file), or inline as a mapping, plus a seed. `build_run` and `load_run`
return the resolved, validated config as plain dicts (the form recorded with every run)."""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from hil.config.loading import assign, parse_yaml, raw_section, read_yaml
from hil.config.schema import (
    NONNEG,
    POS,
    REAL,
    Choice,
    ConfigError,
    Fields,
    Interval,
    MapOf,
    Nullable,
    Number,
    Sequence,
)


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
        "integrator": Choice("euler", "exponential"),  # the steady horizon's: catscg_bldc / bldc_exponential
        "step_s": Nullable(POS),                      # its integration step; null = prediction.dt_s
        "exponential_loop": Choice("euler", "continuous"),  # exponential: the loop of dt_s Euler steps, or exact
        "transient_integrator": Choice("euler", "exponential"),  # the transient horizon's
        "transient_step_s": Nullable(POS),            # its exponential step; null = transient_dt_s
        "settling_horizon_s": Nullable(POS),          # the horizon while the speed settles; null = the transient
        "NP": Nullable(Number(min=4, integer=True)),  # the prediction's population; null = optimizer.NP
        "Gmax": Nullable(Number(min=1, integer=True)),  # its generations; null = optimizer.Gmax
    }, defaults={"constraint": "count", "dt_s": None, "keep_unless_better": 0.0, "keep_margin": 0.0,
                 "load": "identified", "gain_move_fraction": 1.0, "transient_horizon_s": None,
                 "transient_dt_s": None, "integrator": "euler", "step_s": None, "exponential_loop": "euler",
                 "transient_integrator": "euler", "transient_step_s": None, "settling_horizon_s": None,
                 "NP": None, "Gmax": None}),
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


def check_ratio(file, path, value, dt, what, of="dt_s"):
    """ConfigError unless value (s) is a whole number >= 1 of dt (s)."""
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
        check_ratio(file, f"tuner.{key}", t[key], dt, key)
    if t["window_s"] > t["period_s"]:
        raise ConfigError(file, "tuner.window_s",
                          f"window ({t['window_s']} s) longer than the period ({t['period_s']} s)")
    if t["first_tuning_s"] is None:
        t["first_tuning_s"] = t["window_s"]
    if t["first_tuning_s"] < t["window_s"]:
        raise ConfigError(file, "tuner.first_tuning_s", "must be >= window_s (the window must be full)")
    check_ratio(file, "tuner.first_tuning_s", t["first_tuning_s"], dt, "first_tuning_s")
    p = t["prediction"]
    if p["dt_s"] is not None:
        check_ratio(file, "tuner.prediction.dt_s", p["dt_s"], dt, "prediction.dt_s")
        check_ratio(file, "tuner.horizon_s", t["horizon_s"], p["dt_s"], "horizon_s", "prediction.dt_s")
    pred_dt = p["dt_s"] or dt
    for key, step, euler_dt, horizon in (("integrator", "step_s", pred_dt, "horizon_s"),
                                         ("transient_integrator", "transient_step_s", p["transient_dt_s"] or pred_dt,
                                          "transient_horizon_s")):
        if p[step] is not None:
            check_ratio(file, f"tuner.prediction.{step}", p[step], pred_dt, step, "the prediction's dt_s")
        if p[key] != "exponential":
            continue
        if p["constraint"] != "saturate":
            raise ConfigError(file, f"tuner.prediction.{key}", "exponential needs constraint: saturate "
                              f"(it clips u like the drive), got {p['constraint']!r}")
        n = (p[step] or euler_dt) / euler_dt
        if p["exponential_loop"] == "euler" and (abs(n - round(n)) > 1e-6 * n or round(n) < 2 or round(n) % 2):
            raise ConfigError(file, f"tuner.prediction.{step}",
                              f"{step} ({p[step]} s) must be an even number >= 2 of the Euler steps it takes "
                              f"at a time ({euler_dt} s): each half step is one propagator")
        length = t["horizon_s"] if horizon == "horizon_s" else p["transient_horizon_s"]
        if length is not None:
            check_ratio(file, f"tuner.prediction.{step}", length, p[step] or euler_dt, horizon, step)
    if p["transient_dt_s"] is not None:
        if p["transient_horizon_s"] is None:
            raise ConfigError(file, "tuner.prediction.transient_dt_s",
                              "needs transient_horizon_s (the horizon it steps)")
        check_ratio(file, "tuner.prediction.transient_dt_s", p["transient_dt_s"], pred_dt, "transient_dt_s",
                     "the prediction's step")
    if p["transient_horizon_s"] is not None:
        check_ratio(file, "tuner.prediction.transient_horizon_s", p["transient_horizon_s"],
                     p["transient_dt_s"] or pred_dt, "transient_horizon_s", "its step")
    if p["settling_horizon_s"] is not None:
        key = "tuner.prediction.settling_horizon_s"
        if p["transient_horizon_s"] is None:
            raise ConfigError(file, key, "needs transient_horizon_s (a settling cycle shortens that horizon)")
        if p["settling_horizon_s"] > p["transient_horizon_s"]:
            raise ConfigError(file, key, f"{p['settling_horizon_s']} s is longer than transient_horizon_s "
                              f"({p['transient_horizon_s']} s), the reference a cycle takes")
        t_step = (p["transient_step_s"] if p["transient_integrator"] == "exponential" else None) \
            or p["transient_dt_s"] or pred_dt
        check_ratio(file, key, p["settling_horizon_s"], t_step, "settling_horizon_s", "the transient horizon's step")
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
    raw, source = raw_section(section, ref, base)
    return VALIDATORS[section](raw, source), source


def load_run(path: str | os.PathLike) -> dict:
    """Load and validate a run config file; raises ConfigError naming file, field and reason."""
    return build_run(str(path))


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
        loaded = read_yaml(p)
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
        sections[section], sources[section] = raw_section(section, ref, base, file=file)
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
        assign(sections[section], path.split(".", 1)[1], value)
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
