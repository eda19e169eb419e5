"""A campaign's definition: the campaign YAML's schema, loading and validating it, and expanding it
into jobs (strategies x conditions x seeds x variants, plus the fixed-gain grid), each keyed by
variant/name/condition/seed and a hash of its resolved run config (what resuming matches on)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from hil.config import CONFIG_DIR, ConfigError, build_run, read_yaml
from hil.config.schema import Choice, Fields, Nullable, Number, Sequence

ADAPTIVE = ("catscg", "ode", "oga", "opso")
FIXED = ("fixed-commissioned", "fixed-oracle")   # the baseline's entries when baseline.commissioned is set
CAMPAIGN_DIR = CONFIG_DIR / "campaigns"


class _Str:
    def check(self, value, path, file):
        if not isinstance(value, str) or not value:
            raise ConfigError(file, path, f"must be a non-empty string, got {value!r}")
        return value


class _Any:
    def check(self, value, path, file):
        return value


STR = _Str()
CAMPAIGN = Fields({
    "name": Nullable(STR),
    "description": _Any(),
    "motor": STR,
    "tuner": STR,
    "strategies": _Any(),      # checked below: each one of ADAPTIVE, no duplicates
    "conditions": _Any(),
    "seeds": _Any(),           # a list of seeds or {first: 1, last: 30}
    "sets": Sequence(STR, min_len=0),
    "variants": _Any(),
    # the fixed-gain grid on baseline.seed; with `commissioned` (a condition) the campaign also runs, on
    # every seed, the grid's best gains on that condition (fixed-commissioned) and on each condition
    # (fixed-oracle), best by `criterion`
    "baseline": Nullable(Fields({"grid": Sequence(Number(min=0)), "seed": Number(min=0, integer=True),
                                 "commissioned": Nullable(STR),
                                 "criterion": Choice("ise", "ise_after_startup")},
                                defaults={"grid": [0.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 150.0, 200.0],
                                          "seed": 1, "commissioned": None, "criterion": "ise"})),
    "alpha": Number(gt=0, max=1),
    "workers": Nullable(Number(min=1, integer=True)),
    "report": Fields({"boxplot": _Any(), "best_worst": _Any(), "speed": _Any()},
                     defaults={"boxplot": True, "best_worst": True, "speed": True}),
}, defaults={"name": None, "description": "", "motor": "bldc", "tuner": "catscg",
             "strategies": list(ADAPTIVE), "conditions": ["noc", "doc"], "seeds": {"first": 1, "last": 30},
             "sets": [], "variants": None, "baseline": None, "alpha": 0.05, "workers": None, "report": None})
# a strategy entry: a name of ADAPTIVE (with the campaign's tuner), or {name, strategy, tuner}
ENTRY = Fields({"name": STR, "strategy": Choice(*ADAPTIVE), "tuner": Nullable(STR)}, defaults={"tuner": None})
VARIANT = Fields({"name": STR, "sets": Sequence(STR, min_len=0), "axis": Nullable(STR), "value": Nullable(Number())},
                 defaults={"sets": [], "axis": None, "value": None})
SEED_RANGE = Fields({"first": Number(min=0, integer=True), "last": Number(min=0, integer=True)})


@dataclass
class Campaign:
    name: str
    file: str
    motor: str
    tuner: str
    strategies: list[str]
    conditions: list[str]
    seeds: list[int]
    sets: list[str]
    variants: list[dict]
    baseline: dict | None
    alpha: float
    workers: int | None
    report: dict
    description: str = ""
    jobs: list[dict] = field(default_factory=list)
    entries: dict = field(default_factory=dict)   # strategy name -> {strategy, tuner}
    base_dir: Path = Path(".")
    fixed_gains: dict = field(default_factory=dict)   # (name, condition) -> [kp, ki], once the grid ran

    @property
    def names(self) -> list[str]:
        """The columns of the tables: the strategies, then the fixed baselines when the campaign runs them."""
        return self.strategies + (list(FIXED) if self.baseline and self.baseline.get("commissioned") else [])

    def summary(self) -> dict:
        return {"name": self.name, "file": self.file, "motor": self.motor, "tuner": self.tuner,
                "strategies": self.strategies, "conditions": self.conditions, "seeds": self.seeds,
                "sets": self.sets, "variants": self.variants, "baseline": self.baseline, "alpha": self.alpha}


def _unique_list(value, path: str, file: str, item, what: str) -> list:
    if not isinstance(value, (list, tuple)):
        raise ConfigError(file, path, f"must be a list of {what}, got {value!r}")
    if not value:
        raise ConfigError(file, path, f"empty list: a campaign needs at least one {what.rstrip('s')}")
    out, seen = [], {}
    for i, v in enumerate(value):
        v = item(v, f"{path}[{i}]")
        key = json.dumps(v, sort_keys=True)
        if key in seen:
            raise ConfigError(file, f"{path}[{i}]", f"duplicated entry {v!r} (also at {path}[{seen[key]}])")
        seen[key] = i
        out.append(v)
    return out


def campaign_path(ref: str) -> Path:
    """A campaign by path, or by name in configs/campaigns."""
    p = Path(ref)
    if p.suffix in (".yaml", ".yml") or "/" in ref:
        return p
    return CAMPAIGN_DIR / f"{ref}.yaml"


def load_campaign(ref: str, sets: list[str] | tuple = ()) -> Campaign:
    """Validate a campaign file and resolve (and validate) every run config it implies.

    Raises ConfigError naming the file, the field and the reason, before anything runs."""
    path = campaign_path(ref)
    file = str(path)
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ConfigError(file, "", f"a campaign config must be a mapping, got {type(raw).__name__}")
    c = CAMPAIGN.check(raw, "", file)

    entries = {}

    def strategy(v, p):
        if isinstance(v, dict):
            e = ENTRY.check(v, p, file)
            if e["name"] in ADAPTIVE + FIXED and (e["name"] != e["strategy"] or e["tuner"] not in (None, c["tuner"])):
                raise ConfigError(file, f"{p}.name", f"{e['name']!r} is taken; name this entry otherwise")
            entries[e["name"]] = {"strategy": e["strategy"], "tuner": e["tuner"] or c["tuner"]}
            return e["name"]
        if v not in ADAPTIVE:
            raise ConfigError(file, p, f"unknown strategy {v!r}; known: {', '.join(ADAPTIVE)}")
        entries[v] = {"strategy": v, "tuner": c["tuner"]}
        return v

    def condition(v, p):
        return STR.check(v, p, file)

    def seed(v, p):
        return Number(min=0, integer=True).check(v, p, file)

    strategies = _unique_list(c["strategies"], "strategies", file, strategy, "strategies")
    conditions = _unique_list(c["conditions"], "conditions", file, condition, "conditions")
    seeds_raw = c["seeds"]
    if isinstance(seeds_raw, dict):
        rng = SEED_RANGE.check(seeds_raw, "seeds", file)
        if rng["last"] < rng["first"]:
            raise ConfigError(file, "seeds", f"empty seed range: last {rng['last']} < first {rng['first']}")
        seeds_raw = list(range(rng["first"], rng["last"] + 1))
    seeds = _unique_list(seeds_raw, "seeds", file, seed, "seeds")
    if c["variants"] is None:
        variants = [{"name": "base", "sets": [], "axis": None, "value": None}]
    else:
        variants = _unique_list(c["variants"], "variants", file, lambda v, p: VARIANT.check(v, p, file), "variants")
        names = {}
        for i, v in enumerate(variants):
            if v["name"] in names:
                raise ConfigError(file, f"variants[{i}].name",
                                  f"duplicated entry {v['name']!r} (also at variants[{names[v['name']]}])")
            names[v["name"]] = i
    camp = Campaign(name=c["name"] or path.stem, file=file, motor=c["motor"], tuner=c["tuner"],
                    strategies=strategies, conditions=conditions, seeds=seeds, sets=list(c["sets"]) + list(sets),
                    variants=variants, baseline=c["baseline"], alpha=c["alpha"], workers=c["workers"],
                    report=c["report"], description=c["description"] or "", entries=entries)
    camp.base_dir = path.parent
    camp.jobs = _expand(camp, path.parent)
    return camp


def _strip(cfg: dict) -> dict:
    return {k: v for k, v in cfg.items() if k != "sources"}


def config_hash(cfg: dict, strategy: str, gains) -> str:
    blob = json.dumps({"cfg": _strip(cfg), "strategy": strategy, "gains": gains}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def resolve(camp: Campaign, base: Path, condition: str, seed: int, sets: list[str], where: str,
             tuner: str | None = None) -> dict:
    try:
        return build_run(motor=camp.motor, scenario=condition, tuner=tuner or camp.tuner, seed=seed, sets=sets,
                         base=base, file=camp.file)
    except ConfigError as e:
        raise ConfigError(camp.file, where, f"run config invalid: {e}") from None


def make_job(camp, cfg, variant, strategy, condition, seed, gains=None, name=None) -> dict:
    """One run; `name` is its column in the tables (the strategy unless an entry or a fixed baseline)."""
    name = name or strategy
    key = f"{variant}/{name}/{condition}/{seed}"
    if gains is not None:
        key += f"/kp={gains[0]:g},ki={gains[1]:g}"
    return {"key": key, "hash": config_hash(cfg, strategy, gains), "variant": variant, "strategy": strategy,
            "name": name, "condition": condition, "seed": seed, "gains": gains, "cfg": cfg}


def _expand(camp: Campaign, base: Path) -> list[dict]:
    jobs = []
    for vi, v in enumerate(camp.variants):
        sets = camp.sets + v["sets"]
        for ci, cond in enumerate(camp.conditions):
            where = f"variants[{vi}] ({v['name']}), conditions[{ci}] ({cond})"
            templates = {t: resolve(camp, base, cond, camp.seeds[0], sets, where, t)
                         for t in sorted({e["tuner"] for e in camp.entries.values()})}
            for seed in camp.seeds:
                for s in camp.strategies:
                    e = camp.entries[s]
                    cfg = dict(templates[e["tuner"]], seed=seed)
                    jobs.append(make_job(camp, cfg, v["name"], e["strategy"], cond, seed, name=s))
    if camp.baseline:
        seed = camp.baseline["seed"]
        grid_conds = list(camp.conditions)
        if camp.baseline["commissioned"] and camp.baseline["commissioned"] not in grid_conds:
            grid_conds.append(camp.baseline["commissioned"])
        for ci, cond in enumerate(grid_conds):
            cfg = resolve(camp, base, cond, seed, camp.sets, f"baseline, conditions[{ci}] ({cond})")
            for kp in camp.baseline["grid"]:
                for ki in camp.baseline["grid"]:
                    jobs.append(make_job(camp, cfg, "fixed-grid", "fixed", cond, seed, [kp, ki]))
    return jobs
