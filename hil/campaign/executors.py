"""Running a campaign's jobs: the worker-side runs (plain, recorded, speed traces), the executors
(a local process pool or a Dask cluster), and `<out>/runs.jsonl`, appended as runs finish and read
back to resume (a job is done when its (key, hash) is there with an ISE and no error)."""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from pathlib import Path

from hil.campaign.jobs import Campaign

RUNS_FILE = "runs.jsonl"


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
