"""Experiment campaigns: strategies x conditions x seeds (x variants), run in parallel, resumable.

A campaign config (configs/campaigns/*.yaml) is validated as a whole, and every run config it implies
is resolved, before the first run starts. Each finished run is appended as one JSON line to
`<out>/runs.jsonl`, keyed by variant/strategy/condition/seed and a hash of the run's resolved config:
a campaign restarted after a crash or a kill does only the runs whose (key, hash) is not there yet,
and a run whose config changed is run again.

The executor is a `concurrent.futures.Executor`: a local `ProcessPoolExecutor` (default: one worker a
core), or a Dask cluster's `distributed.Client(address).get_executor()` (`executor='dask'`).

This module ties the rest (run_campaign) and writes the result files: jobs.py (the campaign's schema,
loading, jobs and their hashes), baselines.py (the fixed-gain baselines), executors.py (the runs, the
executors, runs.jsonl), analysis.py (the tables' numbers); stats.py and tables.py below them.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import as_completed
from pathlib import Path

from hil.campaign.analysis import analyse, best_worst_jobs, matrices
from hil.campaign.baselines import fixed_jobs
from hil.campaign.executors import execute_recorded, make_executor, results, run_jobs, speed_traces
from hil.campaign.jobs import ADAPTIVE, Campaign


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
            groups, _ = matrices(camp, recs, analysis["variant"])
            if camp.report["boxplot"] and groups:
                T.boxplot(groups, camp.names, out / "ise_boxplot.png", analysis.get("baseline"))
                files.append("ise_boxplot.png")
                after, _ = matrices(camp, recs, analysis["variant"], "ise_after_startup")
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
                for tag, job in best_worst_jobs(camp, recs):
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
