"""The axes of a bench: several drives (a node id and a run each) on one bus. `axes_of` reads them
from a bench config, `with_axes` staggers their windows and gives each its bus contention,
`axis_view` is one axis's view of the bench, `select_nodes` keeps some of them (--nodes)."""

from __future__ import annotations

from pathlib import Path

from hil.config.loading import read_yaml
from hil.config.run import build_run, check_ratio
from hil.config.schema import NONNEG, ConfigError, Number
from hil.protocol.budget import answer_latency_s, axes_contention_s, stagger_offsets

AXIS_FIELDS = ("node_id", "run", "seed", "set", "window_offset_s")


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


def with_axes(bench: dict, axes: list[dict], file: str) -> dict:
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
    return with_axes(bench, axes, file)


def axes_of(raw: dict, p: Path, file: str, run_sets, seed) -> list[dict]:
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
        default = read_yaml(Path(default) if Path(default).is_absolute() else p.parent / default)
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
                check_ratio(file, f"axes[{i}].window_offset_s", off, t["dt_s"], "window_offset_s")
            _offset_instants(t, off)
        a["window_offset_s"] = off     # (None: staggered by with_axes)
    return axes

