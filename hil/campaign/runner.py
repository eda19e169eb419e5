"""Experiment campaigns: strategies x conditions x seeds (x variants), run in parallel, resumable.

A campaign config (configs/campaigns/*.yaml) is validated as a whole, and every run config it implies
is resolved, before the first run starts. Each finished run is appended as one JSON line to
`<out>/runs.jsonl`, keyed by variant/strategy/condition/seed and a hash of the run's resolved config:
a campaign restarted after a crash or a kill does only the runs whose (key, hash) is not there yet,
and a run whose config changed is run again.

The executor is a `concurrent.futures.Executor`: a local `ProcessPoolExecutor` (default: one worker a
core), or a Dask cluster's `distributed.Client(address).get_executor()` (`executor='dask'`).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from hil.config import CONFIG_DIR, ConfigError, build_run
from hil.config import _read_yaml as read_yaml
from hil.config.schema import Choice, Fields, Nullable, Number, Sequence

ADAPTIVE = ("catscg", "ode", "oga", "opso")
FIXED = ("fixed-commissioned", "fixed-oracle")   # the baseline's entries when baseline.commissioned is set
CAMPAIGN_DIR = CONFIG_DIR / "campaigns"
RUNS_FILE = "runs.jsonl"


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


def _resolve(camp: Campaign, base: Path, condition: str, seed: int, sets: list[str], where: str,
             tuner: str | None = None) -> dict:
    try:
        return build_run(motor=camp.motor, scenario=condition, tuner=tuner or camp.tuner, seed=seed, sets=sets,
                         base=base, file=camp.file)
    except ConfigError as e:
        raise ConfigError(camp.file, where, f"run config invalid: {e}") from None


def _job(camp, cfg, variant, strategy, condition, seed, gains=None, name=None) -> dict:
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
            templates = {t: _resolve(camp, base, cond, camp.seeds[0], sets, where, t)
                         for t in sorted({e["tuner"] for e in camp.entries.values()})}
            for seed in camp.seeds:
                for s in camp.strategies:
                    e = camp.entries[s]
                    cfg = dict(templates[e["tuner"]], seed=seed)
                    jobs.append(_job(camp, cfg, v["name"], e["strategy"], cond, seed, name=s))
    if camp.baseline:
        seed = camp.baseline["seed"]
        grid_conds = list(camp.conditions)
        if camp.baseline["commissioned"] and camp.baseline["commissioned"] not in grid_conds:
            grid_conds.append(camp.baseline["commissioned"])
        for ci, cond in enumerate(grid_conds):
            cfg = _resolve(camp, base, cond, seed, camp.sets, f"baseline, conditions[{ci}] ({cond})")
            for kp in camp.baseline["grid"]:
                for ki in camp.baseline["grid"]:
                    jobs.append(_job(camp, cfg, "fixed-grid", "fixed", cond, seed, [kp, ki]))
    return jobs


def best_grid_gains(camp: Campaign, recs: list[dict]) -> dict:
    """{condition: grid record} of the best fixed gains on each grid condition, by baseline.criterion."""
    crit = camp.baseline["criterion"]
    out = {}
    for r in recs:
        if r["variant"] == "fixed-grid" and r.get(crit) is not None:
            b = out.get(r["condition"])
            if b is None or r[crit] < b[crit]:
                out[r["condition"]] = r
    return out


def fixed_jobs(camp: Campaign, recs: list[dict]) -> list[dict]:
    """The fixed baselines over every seed and condition, from the grid's records: fixed-commissioned
    (the best gains on baseline.commissioned, what an engineer would commission) and fixed-oracle (the
    best gains on each condition, known in advance); [] until the grid of those conditions ran."""
    if not (camp.baseline and camp.baseline["commissioned"]):
        return []
    best = best_grid_gains(camp, recs)
    com = camp.baseline["commissioned"]
    if com not in best or any(c not in best for c in camp.conditions):
        return []
    jobs = []
    variant = camp.variants[0]
    for ci, cond in enumerate(camp.conditions):
        template = _resolve(camp, camp.base_dir, cond, camp.seeds[0], camp.sets + variant["sets"],
                            f"fixed baselines, conditions[{ci}] ({cond})")
        for name, g in (("fixed-commissioned", best[com]["gains"]), ("fixed-oracle", best[cond]["gains"])):
            camp.fixed_gains[(name, cond)] = list(g)
            for seed in camp.seeds:
                jobs.append(_job(camp, dict(template, seed=seed), variant["name"], "fixed", cond, seed, list(g),
                                 name=name))
    return jobs


# ------------------------------------------------------------------------------ running

def execute(job: dict) -> dict:
    """Run one job in a worker process; returns its JSON line (never raises: errors are recorded)."""
    t0 = time.perf_counter()
    rec = {k: job.get(k) for k in ("key", "hash", "variant", "strategy", "name", "condition", "seed", "gains")}
    rec["name"] = rec["name"] or rec["strategy"]
    try:
        from hil.runs.simulate import run_closed_loop

        gains = tuple(job["gains"]) if job["gains"] is not None else None
        rec.update(run_closed_loop(job["cfg"], strategy=job["strategy"], gains=gains).summary())
    except Exception as e:  # noqa: BLE001 - one failed run must not stop a campaign
        rec["error"] = f"{type(e).__name__}: {e}"
    rec["job_wall_s"] = time.perf_counter() - t0
    rec["pid"] = os.getpid()
    return rec


def execute_recorded(job: dict, log_path: str, report_dir: str) -> dict:
    """Re-run one job with an MCAP recorder and plot the record (hil.report.plots.report)."""
    from hil.record.reader import read_log
    from hil.record.writer import Recorder
    from hil.report.plots import report
    from hil.runs.simulate import run_closed_loop

    cfg = {**job["cfg"], "tuner": {**job["cfg"]["tuner"], "strategy": job["strategy"]}}
    rec = Recorder(log_path)
    rec.config(cfg)
    gains = tuple(job["gains"]) if job.get("gains") is not None else None
    r = run_closed_loop(cfg, strategy=job["strategy"], gains=gains, recorder=rec)
    out = {"seed": cfg["seed"], "motor": cfg["motor"]["kind"], "condition": cfg["scenario"]["name"],
           "strategy": job["strategy"], **r.summary()}
    rec.summary(out)
    rec.finish()
    rep = report(read_log(log_path), report_dir)
    return {"key": job["key"], "ise": r.ise, "log": log_path, "report_dir": report_dir, "files": rep.get("files", [])}


def speed_traces(camp: Campaign, cond: str, every: int = 20) -> dict:
    """{name: (t, w_true, ref)} of the first seed under `cond` for the first strategy (the adaptive
    run) and fixed-commissioned, every `every` samples (100 us), for the campaign's speed plot."""
    from firmware_sim.plant import TRACE_COLUMNS
    from hil.runs.simulate import run_closed_loop

    seed = camp.seeds[0]
    first = camp.strategies[0]
    jobs = {j["name"]: j for j in camp.jobs if j["condition"] == cond and j["seed"] == seed
            and j["variant"] == camp.variants[0]["name"] and j["name"] in (first, "fixed-commissioned")}
    out = {}
    for name in (first, "fixed-commissioned"):
        j = jobs[name]
        gains = tuple(j["gains"]) if j["gains"] is not None else None
        r = run_closed_loop(j["cfg"], strategy=j["strategy"], gains=gains, decimate=every)
        tr = r.trace
        label = f"{name} (kp {gains[0]:g}, ki {gains[1]:g})" if gains else f"{name} ({camp.entries[name]['tuner']})"
        out[label] = (tr[:, 0], tr[:, 1 + TRACE_COLUMNS.index("w_true")], tr[:, 1 + TRACE_COLUMNS.index("ref")],
                      r.ise_after_startup)
    return out


def load_records(path: Path) -> dict:
    """{(key, hash): record} of the finished runs in a runs.jsonl; a line cut by a kill is skipped."""
    done = {}
    if not path.exists():
        return done
    with open(path) as f:
        for line in f:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict) and "key" in rec and "hash" in rec and "error" not in rec and "ise" in rec:
                done[(rec["key"], rec["hash"])] = rec
    return done


def make_executor(kind: str, workers: int | None, scheduler: str | None):
    """(executor, closer) for 'local' (processes) or 'dask' (a distributed scheduler at `scheduler`)."""
    if kind == "local":
        ex = ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1)
        return ex, lambda: ex.shutdown(wait=True, cancel_futures=True)
    if kind == "dask":
        try:
            from distributed import Client
        except ImportError:
            raise RuntimeError("--executor dask needs dask.distributed: pip install 'hil-bench[dask]' "
                               "(or 'dask[distributed]')") from None
        if not scheduler:
            raise ValueError("--executor dask needs --scheduler ADDRESS (e.g. tcp://127.0.0.1:8786)")
        client = Client(scheduler)
        ex = client.get_executor()

        def close():
            ex.shutdown(wait=True)
            client.close()

        return ex, close
    raise ValueError(f"unknown executor {kind!r}; known: local, dask")


def _repair_tail(path: Path) -> None:
    """A kill mid-write can leave a last line without its newline: end it so appends start a new line."""
    if path.exists() and path.stat().st_size:
        with open(path, "rb+") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")


def run_jobs(jobs: list[dict], out_dir: Path, executor: Executor, progress: bool = True) -> dict:
    """Run the jobs not yet in out_dir/runs.jsonl, appending each line as its run finishes."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / RUNS_FILE
    done = load_records(path)
    todo = [j for j in jobs if (j["key"], j["hash"]) not in done]
    stats = {"total": len(jobs), "done_before": len(jobs) - len(todo), "ran": 0, "failed": 0, "errors": []}
    if not todo:
        return stats
    from tqdm import tqdm

    _repair_tail(path)
    bar = tqdm(total=len(jobs), initial=stats["done_before"], desc="runs", unit="run", file=sys.stderr,
               disable=None if progress else True, dynamic_ncols=True)
    with open(path, "a") as f:
        futures = [executor.submit(execute, j) for j in todo]
        for fut in as_completed(futures):
            rec = fut.result()
            f.write(json.dumps(rec) + "\n")
            f.flush()
            if "error" in rec:
                stats["failed"] += 1
                stats["errors"].append(f"{rec['key']}: {rec['error']}")
            else:
                stats["ran"] += 1
            bar.update(1)
    bar.close()
    return stats


def results(camp: Campaign, out_dir: Path) -> list[dict]:
    """The records of the campaign's current jobs, in job order (missing ones left out)."""
    done = load_records(out_dir / RUNS_FILE)
    return [done[(j["key"], j["hash"])] for j in camp.jobs if (j["key"], j["hash"]) in done]


# ------------------------------------------------------------------------------ analysis and outputs

def _matrices(camp: Campaign, recs: list[dict], variant: str, key: str = "ise") -> tuple[dict, dict]:
    """({condition: matrix[seed, strategy]} of the records' `key` (ise, ise_after_startup) over the seeds
    that have every strategy, {condition: seeds})."""
    import numpy as np

    by = {(r["condition"], r.get("name") or r["strategy"], r["seed"]): r[key] for r in recs
          if r["variant"] == variant and r.get(key) is not None}
    groups, seeds = {}, {}
    names = camp.names
    for cond in camp.conditions:
        ok = [s for s in camp.seeds if all((cond, st, s) in by for st in names)]
        if ok:
            groups[cond] = np.array([[by[(cond, st, s)] for st in names] for s in ok])
            seeds[cond] = ok
    return groups, seeds


def analyse(camp: Campaign, recs: list[dict]) -> dict:
    """The paper's tables on the first variant, the sweep points over all variants, the fixed-gain baseline."""
    from hil.campaign import stats

    primary = camp.variants[0]["name"]
    groups, seeds = _matrices(camp, recs, primary)
    names = camp.names
    out = {"variant": primary, "seeds": seeds, **stats.paper_tables(groups, names, camp.alpha)}
    # what the tuner controls: the ISE from the end of the first tuning period on (rad^2/s)
    after, _ = _matrices(camp, recs, primary, "ise_after_startup")
    out["after_startup"] = {cond: {s: stats.descriptive(m[:, j]) for j, s in enumerate(names)}
                            for cond, m in after.items()}
    if camp.names != camp.strategies:
        # each entry against each fixed baseline, paired by seed: ratio of the means, Wilcoxon
        tests = {}
        for cond, m in after.items():
            rows = []
            for j, s in enumerate(names):
                for fb in FIXED:
                    if s == fb or (s in FIXED and fb != "fixed-commissioned"):
                        continue
                    k = names.index(fb)
                    w = stats.wilcoxon_pair(m[:, j], m[:, k], camp.alpha)
                    w["winner"] = None if w["winner"] is None else (s, fb)[w["winner"]]
                    rows.append({"strategy": s, "baseline": fb, "gains": camp.fixed_gains.get((fb, cond)),
                                 "mean": float(m[:, j].mean()), "baseline_mean": float(m[:, k].mean()),
                                 "ratio": float(m[:, j].mean() / m[:, k].mean()), **w})
            tests[cond] = rows
        out["after_startup_tests"] = tests
    if len(camp.variants) > 1:
        sweep = []
        for v in camp.variants:
            g, _ = _matrices(camp, recs, v["name"])
            for cond, m in g.items():
                for j, s in enumerate(camp.strategies):
                    sweep.append({"variant": v["name"], "axis": v["axis"], "value": v["value"], "condition": cond,
                                  "strategy": s, **stats.descriptive(m[:, j])})
        out["sweep"] = sweep
    base = [r for r in recs if r["variant"] == "fixed-grid"]
    if base:
        out["baseline"] = {}
        crit = camp.baseline["criterion"] if camp.baseline else "ise"
        for cond in dict.fromkeys([*camp.conditions, *([camp.baseline["commissioned"]] if camp.baseline
                                                      and camp.baseline["commissioned"] else [])]):
            rows = [r for r in base if r["condition"] == cond and r.get(crit) is not None]
            if rows:
                b = min(rows, key=lambda r: r[crit])
                out["baseline"][cond] = {"kp": b["gains"][0], "ki": b["gains"][1], "ise": b["ise"], "seed": b["seed"],
                                         "ise_after_startup": b.get("ise_after_startup"), "grid_runs": len(rows)}
    return out


def _best_worst_jobs(camp: Campaign, recs: list[dict]) -> list[tuple[str, dict]]:
    primary = camp.variants[0]["name"]
    jobs = {j["key"]: j for j in camp.jobs}
    out = []
    for cond in camp.conditions:
        for s in camp.strategies:
            rows = [r for r in recs if r["variant"] == primary and r["condition"] == cond
                    and (r.get("name") or r["strategy"]) == s]
            if not rows:
                continue
            for tag, r in (("best", min(rows, key=lambda r: r["ise"])), ("worst", max(rows, key=lambda r: r["ise"]))):
                out.append((f"{cond}-{s}-{tag}-seed{r['seed']}", jobs[r["key"]]))
    return out


def write_outputs(camp: Campaign, analysis: dict, out_dir: Path) -> list[str]:
    from hil.campaign import tables as T

    paper = (set(camp.names) <= set(ADAPTIVE) and all(e["tuner"] == camp.tuner for e in camp.entries.values())
             and set(camp.conditions) <= {"noc", "doc"})
    md = [f"# Campaign {camp.name}\n", camp.description.strip() + "\n" if camp.description else "",
          f"Tuner `{camp.tuner}`, motor `{camp.motor}`, seeds {camp.seeds[0]}..{camp.seeds[-1]} "
          f"({len(camp.seeds)}), variant `{analysis['variant']}`"
          + (f", overrides `{' '.join(camp.sets)}`" if camp.sets else "") + ".\n",
          T.markdown(analysis, camp.names, camp.alpha, paper=paper)]
    if analysis.get("after_startup_tests"):
        md.append(T.after_startup_tests_md(analysis["after_startup_tests"], camp.alpha))
    if "baseline" in analysis:
        md.append("Best fixed PI gains on the same plant (grid over the tuner's bounds):\n")
        md.append(T._md(["Cond.", "kp", "ki", "ISE", "ISE after start-up", "grid runs"],
                        [[T._c(c), f"{b['kp']:g}", f"{b['ki']:g}", f"{b['ise']:.4f}",
                          "-" if b.get("ise_after_startup") is None else f"{b['ise_after_startup']:.4f}",
                          b["grid_runs"]] for c, b in analysis["baseline"].items()]) + "\n")
    if "sweep" in analysis:
        md.append("Sweep (mean, std, min, max of the ISE over the seeds):\n")
        md.append(T._md(["variant", "axis", "value (ms)", "Cond.", "Strategy", "mean", "std", "min", "max"],
                        [[p["variant"], p["axis"] or "-", f"{p['value'] * 1e3:g}" if p["value"] is not None else "-",
                          T._c(p["condition"]), T._n(p["strategy"]), f"{p['mean']:.4f}", f"{p['std']:.4f}",
                          f"{p['min']:.4f}", f"{p['max']:.4f}"] for p in analysis["sweep"]]) + "\n")
    (out_dir / "tables.md").write_text("\n".join(x for x in md if x))
    files = ["tables.md", *T.write_csv(analysis, camp.names, camp.alpha, out_dir),
             *T.write_after_startup_csv(analysis, camp.names, out_dir)]
    if analysis.get("after_startup_tests"):
        files += T.write_after_startup_tests_csv(analysis["after_startup_tests"], out_dir)
    return files


def run_campaign(camp: Campaign, out_dir: str | Path | None = None, *, executor: str = "local",
                 scheduler: str | None = None, workers: int | None = None, progress: bool = True,
                 figures: bool = True) -> dict:
    """Run (or finish) a campaign and write its tables, plots and best/worst run reports to out_dir."""
    import numpy as np

    from hil.campaign import tables as T

    t0 = time.perf_counter()
    out = Path(out_dir) if out_dir else Path("out") / "campaigns" / camp.name
    out.mkdir(parents=True, exist_ok=True)
    (out / "campaign.json").write_text(json.dumps(camp.summary(), indent=1))
    ex, close = make_executor(executor, workers or camp.workers, scheduler)
    figures_info = []
    try:
        run = run_jobs(camp.jobs, out, ex, progress)
        extra = fixed_jobs(camp, results(camp, out))   # the fixed baselines need the grid's records
        if extra:
            camp.jobs += extra
            more = run_jobs(extra, out, ex, progress)
            run = {"total": run["total"] + more["total"], "done_before": run["done_before"] + more["done_before"],
                   "ran": run["ran"] + more["ran"], "failed": run["failed"] + more["failed"],
                   "errors": run["errors"] + more["errors"]}
        t_runs = time.perf_counter() - t0
        recs = results(camp, out)
        analysis = analyse(camp, recs)
        files = write_outputs(camp, analysis, out)
        complete = run["failed"] == 0 and len(recs) == len(camp.jobs)
        t1 = time.perf_counter()
        if figures and complete:
            groups, _ = _matrices(camp, recs, analysis["variant"])
            if camp.report["boxplot"] and groups:
                T.boxplot(groups, camp.names, out / "ise_boxplot.png", analysis.get("baseline"))
                files.append("ise_boxplot.png")
                after, _ = _matrices(camp, recs, analysis["variant"], "ise_after_startup")
                if after:
                    T.boxplot(after, camp.names, out / "ise_after_startup_boxplot.png", None,
                              what="ISE after start-up", log=True)
                    files.append("ise_after_startup_boxplot.png")
            if camp.report["speed"] and camp.names != camp.strategies:
                futs = [(cond, ex.submit(speed_traces, camp, cond)) for cond in camp.conditions]
                for cond, fut in futs:
                    name = f"speed_{cond}.png"
                    T.speed_plot(fut.result(), out / name, cond)
                    files.append(name)
            if analysis.get("sweep"):
                T.sweep_plot(analysis["sweep"], out / "sweep.png", analysis.get("baseline"))
                files.append("sweep.png")
            if camp.report["best_worst"]:
                bw = out / "best_worst"
                bw.mkdir(exist_ok=True)
                futs = {}
                for tag, job in _best_worst_jobs(camp, recs):
                    (bw / tag).mkdir(exist_ok=True)
                    futs[ex.submit(execute_recorded, job, str(bw / tag / "run.mcap"), str(bw / tag))] = (tag, job)
                by_key = {r["key"]: r for r in recs}
                for fut in as_completed(futs):
                    tag, job = futs[fut]
                    try:
                        r = fut.result()
                    except Exception as e:  # noqa: BLE001 - a failed figure must not lose the campaign's tables
                        figures_info.append({"run": tag, "key": job["key"], "error": f"{type(e).__name__}: {e}"})
                        continue
                    figures_info.append({"run": tag, "key": job["key"], "ise": r["ise"],
                                         "ise_campaign": by_key[job["key"]]["ise"], "dir": f"best_worst/{tag}"})
                figures_info.sort(key=lambda x: x["run"])
        t_fig = time.perf_counter() - t1
    finally:
        close()
    wall = np.array([r["job_wall_s"] for r in recs]) if recs else np.zeros(1)
    summary = {"name": camp.name, "out": str(out), "executor": executor, "wall_s": time.perf_counter() - t0,
               "runs_wall_s": t_runs, "figures_wall_s": t_fig,
               "runs": {**{k: v for k, v in run.items() if k != "errors"}, "complete": complete,
                        "run_wall_s": {"mean": float(wall.mean()), "max": float(wall.max())}},
               "errors": run["errors"], "tables": analysis, "files": files, "best_worst": figures_info}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    return summary


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
