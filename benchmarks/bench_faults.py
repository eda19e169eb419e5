"""What bus faults cost the default tuner: lockstep ISE against lost frames, answer jitter and a host silence.

Every run is `hil bench --config CONFIG --spawn-drive --json --seed S --set bus.channel=...` with
the condition's `--set faults...` (CONFIG: configs/bench/lockstep-virtual.yaml, the drive in a
thread on python-can's virtual bus). The runs are made by calling the CLI's own code
(hil.cli.main) in two worker processes, so that each process pays numba's cache load once; the
drive and host classes are observed (not altered) to learn, for the silence, the simulated
sample of the last host frame the drive heard before its watchdog fell back, of the
Clear_Errors that ended the fallback and of the gains applied after it. One run per benchmark
is also made with the `hil bench` command itself in a subprocess, and its JSON is compared with
the in-process one (cli_check).

Conditions (30 seeds each, seeds 1..N; faults.seed is the run's seed):
  fault_free                the reference: no faults section active
  drop_0.1 / drop_1 / drop_5   faults.drive_to_host.drop_rate = 0.001 / 0.01 / 0.05 (the drive's frames)
  jitter_0.5 / jitter_1 / jitter_2   faults.host_to_drive.jitter_s = 0.5 / 1 / 2 ms (uniform, per answer:
                            lockstep lengthens each window's answer latency on the simulated clock)
  silence                   faults.host_to_drive.silence.at_s = 1.5, for_s = 0.1 (every host frame lost)
Drop rate 0 and jitter 0 are the fault-free run.

  python benchmarks/bench_faults.py                         # 8 conditions x 30 seeds, 2 workers (a few minutes)
  python benchmarks/bench_faults.py --seeds 5 --only drop_1 --only silence
  python benchmarks/bench_faults.py --set link.host_allowance_s=5e-4 --plot docs/faults.png

Prints ONE JSON object on stdout: machine (lscpu's model name, CPUs, kernel), config, sets,
seeds, per condition: n, completed, mean and standard error (std / sqrt(n), ddof 1) of ise and
ise_after_startup, and of the per-seed relative difference against the fault-free run of the
same seed ((x - x_free) / x_free, in %), the means of incomplete_windows, cycles, unacked, the
injected faults by kind and the drive's stale / unpaired gains; for the silence: per seed the
fallback (drive.fallback_step), its time after the silence start and after the last host frame
the drive heard (ms), whether that is within the watchdog timeout plus one watchdog check
interval (the drive checks at each capture, every tuning period), Clear_Errors sent, the
sample it cleared the fallback at, gains applied after it, the drive not in fallback at the
end, the run completed; then targets (issue 15): drop_1 mean ISE within 2 % of the fault-free
mean, drop_5 within 10 %, silence: fallback and recovery in every seed. A progress line per run
on stderr. Exit 0 when every run completed (whatever the targets say: they are figures), 1 when
one did not.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import math
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path

from hil.sysinfo import machine

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DEFAULT_CONFIG = "configs/bench/lockstep-virtual.yaml"
SILENCE_AT_S, SILENCE_FOR_S = 1.5, 0.1
CONDITIONS = {
    "fault_free": [],
    "drop_0.1": ["faults.drive_to_host.drop_rate=0.001"],
    "drop_1": ["faults.drive_to_host.drop_rate=0.01"],
    "drop_5": ["faults.drive_to_host.drop_rate=0.05"],
    "jitter_0.5": ["faults.host_to_drive.jitter_s=0.0005"],
    "jitter_1": ["faults.host_to_drive.jitter_s=0.001"],
    "jitter_2": ["faults.host_to_drive.jitter_s=0.002"],
    "silence": [f"faults.host_to_drive.silence.at_s={SILENCE_AT_S}",
                f"faults.host_to_drive.silence.for_s={SILENCE_FOR_S}"],
}
# for the plot and the table: the x value of each condition
DROP_PCT = {"fault_free": 0.0, "drop_0.1": 0.1, "drop_1": 1.0, "drop_5": 5.0}
JITTER_MS = {"fault_free": 0.0, "jitter_0.5": 0.5, "jitter_1": 1.0, "jitter_2": 2.0}
TARGETS_PCT = {"drop_1": 2.0, "drop_5": 10.0}
MAX_WORKERS = 2


def git_state(since: float | None = None) -> dict:
    """The commit measured, the files that differ from it (the tree may hold others' work) and,
    with since (a time.time()), those of them changed after it (during the runs)."""
    def git(*a):
        r = subprocess.run(["git", *a], capture_output=True, text=True, cwd=ROOT)
        return r.stdout.strip() if r.returncode == 0 else None
    r = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True,
                       cwd=ROOT)
    dirty = r.stdout.rstrip() if r.returncode == 0 else None
    modified = [line[3:] for line in dirty.splitlines()] if dirty else []
    out = {"commit": git("rev-parse", "--short", "HEAD"), "modified": modified}
    if since is not None:
        out["changed_during_run"] = [f for f in modified if (ROOT / f).exists() and (ROOT / f).stat().st_mtime > since]
    return out




# ------------------------------------------------------------------------------- worker side
_SEEN: dict = {}


def _observe() -> None:
    """Wrap (call through) Drive.__init__, Drive.enter_fallback, Drive._on_clear_errors and
    Host.__init__ so that a run's drive and host tell what happened when, in simulated samples."""
    from firmware_sim.drive import Drive
    from hil.host import axis as bench

    enter, clear, drive_init = Drive.enter_fallback, Drive._on_clear_errors, Drive.__init__
    host_init = bench.Host.__init__

    def enter_fallback(self, why):
        if not self.fallback:
            _SEEN["fallbacks"].append({"k": int(self.runner.k), "last_host_k": int(self.last_host_step), "why": why})
        return enter(self, why)

    def on_clear_errors(self, f):
        if self.fallback:
            _SEEN["clears"].append(int(self.runner.k))
        return clear(self, f)

    def init_drive(self, *a, **k):
        drive_init(self, *a, **k)
        _SEEN["drive"] = self

    def init_host(self, *a, **k):
        host_init(self, *a, **k)
        _SEEN["host"] = self

    Drive.enter_fallback, Drive._on_clear_errors, Drive.__init__ = enter_fallback, on_clear_errors, init_drive
    bench.Host.__init__ = init_host


def _worker_init() -> None:
    logging.basicConfig(level=logging.ERROR)   # the runs' per-window warnings stay out of the progress
    _observe()


def bench_argv(config: str, seed: int, sets: list[str], channel: str) -> list[str]:
    argv = ["bench", "--config", config, "--spawn-drive", "--json", "--seed", str(seed),
            "--set", f"bus.channel={channel}"]
    for s in sets:
        argv += ["--set", s]
    return argv


def one_run(job: tuple) -> dict:
    """One `hil bench ... --json` in this process (hil.cli.main), with what the observers saw."""
    from hil import cli

    name, seed, sets, config = job
    _SEEN.clear()
    _SEEN.update(fallbacks=[], clears=[], host=None, drive=None)
    out = io.StringIO()
    err = io.StringIO()
    t0 = time.monotonic()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main(bench_argv(config, seed, sets, f"bench-faults-{os.getpid()}-{name}-{seed}"))
    except Exception as e:   # a crash of the bench is a figure too
        rc, err = -1, io.StringIO(f"{type(e).__name__}: {e}")
    wall = time.monotonic() - t0
    run = {"condition": name, "seed": seed, "rc": rc, "wall_s": round(wall, 3)}
    try:
        res = json.loads(out.getvalue().strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        run["error"] = err.getvalue().strip()[-2000:] or "no JSON"
        return run
    run["bench"] = res
    drive = _SEEN.get("drive")
    host = _SEEN.get("host")
    if drive is not None and hasattr(drive, "applied"):   # the drive's own list: (seq, sample, kp, ki)
        applied = [(int(seq), int(k), float(kp), float(ki)) for seq, k, kp, ki in drive.applied]
        lim = drive.limits
        out_of_bounds = sum(1 for _s, _k, kp, ki in applied
                            if not (lim["kp"][0] <= kp <= lim["kp"][1] and lim["ki"][0] <= ki <= lim["ki"][1]))
        seqs = [a[0] for a in applied]
        observed = {"applied_from": "drive", "applied_k": [a[1] for a in applied], "gains_applied": len(applied),
                    "out_of_bounds_applied": out_of_bounds,
                    # applied at most once and never after a newer one: the numbers only increase
                    "seq_not_increasing": sum(1 for a, b in zip(seqs, seqs[1:], strict=False) if b <= a)}
    else:   # a drive without that list: the acknowledgements the host received (APPLIED, effect sample)
        acks = {} if host is None else host.result.acks
        ks = sorted(k for result, k in acks.values() if result == 0)
        observed = {"applied_from": "host acks", "applied_k": ks, "gains_applied": len(ks),
                    "out_of_bounds_applied": None, "seq_not_increasing": None}
    run["observed"] = {"fallbacks": _SEEN["fallbacks"], "clears": _SEEN["clears"], **observed}
    return run


# ------------------------------------------------------------------------------- figures
def mean_se(xs: list[float]) -> dict:
    xs = [float(x) for x in xs if x is not None]
    n = len(xs)
    if not n:
        return {"mean": None, "se": None, "n": 0}
    m = sum(xs) / n
    se = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1) / n) if n > 1 else None
    return {"mean": m, "se": se, "n": n}


def silence_figures(run: dict, dt: float, timeout_s: float, period_s: float) -> dict:
    b = run.get("bench", {})
    obs = run.get("observed", {})
    drive = b.get("drive") or {}
    fb = [f for f in obs.get("fallbacks", []) if f["k"] * dt >= SILENCE_AT_S]
    first = fb[0] if fb else None
    out = {"seed": run["seed"], "completed": bool(b.get("done")) and run["rc"] == 0,
           "fallback_step": drive.get("fallback_step"), "fell_back": first is not None,
           "why": first["why"] if first else None}
    if first is not None:
        after_silence_ms = (first["k"] * dt - SILENCE_AT_S) * 1e3
        after_last_ms = (first["k"] - first["last_host_k"]) * dt * 1e3
        out.update(fallback_after_silence_start_ms=round(after_silence_ms, 3),
                   last_host_frame_before_silence_ms=round((SILENCE_AT_S - first["last_host_k"] * dt) * 1e3, 3),
                   fallback_after_last_host_frame_ms=round(after_last_ms, 3),
                   # the watchdog trips once it has heard nothing for more than its timeout, at its
                   # next check (each capture, every tuning period): (timeout, timeout + period]
                   within_timeout_plus_check=timeout_s * 1e3 < after_last_ms <= (timeout_s + period_s) * 1e3 + 1e-6)
        clears = [k for k in obs.get("clears", []) if k >= first["k"]]
        out["cleared_at_ms_after_silence_end"] = (round((clears[0] * dt - SILENCE_AT_S - SILENCE_FOR_S) * 1e3, 3)
                                                  if clears else None)
        out["gains_applied_after_clear"] = sum(1 for k in obs.get("applied_k", []) if clears and k >= clears[0])
    out["clear_errors_sent"] = b.get("clear_errors_sent")
    out["in_fallback_at_end"] = drive.get("fallback")
    out["refused"] = b.get("refused")
    out["recovered"] = bool(out["fell_back"] and (out["clear_errors_sent"] or 0) >= 1
                            and out["in_fallback_at_end"] is False and out.get("gains_applied_after_clear", 0) > 0)
    return out


def summarise(runs: list[dict], conditions: list[str], bench_cfg: dict) -> dict:
    dt = bench_cfg["run"]["tuner"]["dt_s"]
    timeout_s = bench_cfg["link"]["watchdog_timeout_s"]
    period_s = bench_cfg["run"]["tuner"]["period_s"]
    by = {c: {r["seed"]: r for r in runs if r["condition"] == c} for c in conditions}
    free = by.get("fault_free", {})
    out = {}
    for c in conditions:
        rs = [by[c][s] for s in sorted(by[c])]
        ok = [r for r in rs if "bench" in r]
        s = {"n": len(rs), "completed": sum(1 for r in ok if r["bench"].get("done") and r["rc"] == 0),
             "sets": CONDITIONS[c]}
        for key in ("ise", "ise_after_startup"):
            s[key] = mean_se([r["bench"].get(key) for r in ok])
            rel = []
            for r in ok:
                f = free.get(r["seed"], {}).get("bench")
                if f and f.get(key) and r["bench"].get(key) is not None:
                    rel.append(100.0 * (r["bench"][key] - f[key]) / f[key])
            s[f"{key}_rel_pct"] = mean_se(rel)
        for key in ("incomplete_windows", "cycles", "unacked", "refused", "clear_errors_sent"):
            s[key] = mean_se([r["bench"].get(key) for r in ok])["mean"]
        for key in ("gains_applied", "out_of_bounds_applied", "seq_not_increasing"):
            vals = [(r.get("observed") or {}).get(key) for r in ok]
            s[key] = None if any(v is None for v in vals) else sum(vals)
        for key in ("stale_gains", "unpaired_gains", "rejected", "lockstep_syncs"):
            s[f"drive_{key}"] = sum((r["bench"].get("drive") or {}).get(key) or 0 for r in ok)
        kinds: dict = {}
        for r in ok:
            for d, counts in (r["bench"].get("faults") or {}).items():
                if isinstance(counts, dict):
                    for k, v in counts.items():
                        if k not in ("offered", "delivered", "held"):
                            kinds[f"{d}.{k}"] = kinds.get(f"{d}.{k}", 0) + v
        s["faults_mean"] = {k: v / len(ok) for k, v in sorted(kinds.items())} if ok else {}
        s["failed"] = [{"seed": r["seed"], "rc": r["rc"], "error": r.get("error")} for r in rs
                       if "bench" not in r or not r["bench"].get("done") or r["rc"] != 0]
        if c == "silence":
            per = [silence_figures(r, dt, timeout_s, period_s) for r in rs]
            s["per_seed"] = per
            fell = [p for p in per if p["fell_back"]]
            s["fell_back"] = len(fell)
            s["within_timeout_plus_check"] = sum(1 for p in fell if p["within_timeout_plus_check"])
            s["recovered"] = sum(1 for p in per if p["recovered"])
            for key in ("fallback_after_silence_start_ms", "fallback_after_last_host_frame_ms",
                        "cleared_at_ms_after_silence_end", "gains_applied_after_clear"):
                vals = [p[key] for p in fell if p.get(key) is not None]
                s[key] = {"min": min(vals), "max": max(vals), "mean": sum(vals) / len(vals)} if vals else None
        out[c] = s
    return out


def targets(summary: dict) -> dict:
    t = {}
    base = summary.get("fault_free", {}).get("ise", {}).get("mean")
    for c, lim in TARGETS_PCT.items():
        if c in summary and base:
            m = summary[c]["ise"]["mean"]
            diff = 100.0 * (m - base) / base
            t[c] = {"mean_ise": m, "fault_free_mean_ise": base, "diff_pct": round(diff, 3), "limit_pct": lim,
                    "met": abs(diff) <= lim}
    if "silence" in summary:
        s = summary["silence"]
        t["silence"] = {"seeds": s["n"], "fell_back": s["fell_back"],
                        "within_timeout_plus_check": s["within_timeout_plus_check"], "recovered": s["recovered"],
                        "completed": s["completed"],
                        "met": s["n"] == s["fell_back"] == s["within_timeout_plus_check"] == s["recovered"]
                        == s["completed"]}
    return t


def cli_check(config: str, sets: list[str]) -> dict:
    """Seed 1 of drop_1 with the `hil bench` command in a subprocess: the same JSON as in process?"""
    sets = sets + CONDITIONS["drop_1"]
    argv = bench_argv(config, 1, sets, "bench-faults-cli-check")
    r = subprocess.run([str(BIN / "hil"), *argv], capture_output=True, text=True, cwd=ROOT, timeout=600)
    try:
        cli = json.loads(r.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {"rc": r.returncode, "error": r.stderr[-2000:], "matches": False}
    mine = one_run(("drop_1", 1, sets, config))["bench"]
    keys = ("ise", "ise_after_startup", "cycles", "windows", "incomplete_windows", "unacked", "faults", "frames")
    diff = {k: (cli.get(k), mine.get(k)) for k in keys if cli.get(k) != mine.get(k)}
    return {"command": "hil " + " ".join(argv), "rc": r.returncode, "compared": list(keys), "matches": not diff,
            "differences": diff}


def plot(summary: dict, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for ax, xs, label in ((axes[0], DROP_PCT, "drive's frames dropped (%)"),
                          (axes[1], JITTER_MS, "answer jitter (ms, uniform 0..x)")):
        names = [c for c in xs if c in summary]
        x = list(range(len(names)))
        for key, fmt, lab in (("ise_rel_pct", "o-", "ISE"), ("ise_after_startup_rel_pct", "s--", "ISE after start-up")):
            m = [summary[c][key]["mean"] for c in names]
            e = [summary[c][key]["se"] or 0.0 for c in names]
            ax.errorbar(x, m, yerr=e, fmt=fmt, capsize=4, label=lab)
        ax.set_xticks(x, [f"{xs[c]:g}" for c in names])
        ax.axhline(0.0, color="grey", lw=0.8)
        if xs is DROP_PCT:
            for c, lim in TARGETS_PCT.items():
                if c in names:
                    i = names.index(c)
                    ax.plot([i - 0.25, i + 0.25], [lim, lim], color="red", lw=1.5)
                    ax.plot([i - 0.25, i + 0.25], [-lim, -lim], color="red", lw=1.5)
            ax.plot([], [], color="red", label="target: mean ISE within +-2 % / +-10 %")
        ax.set_xlabel(label)
        ax.set_ylabel("vs fault-free, same seed (%): mean +- SE")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    ax = axes[2]
    s = summary.get("silence")
    if s:
        per = [p for p in s["per_seed"] if p["fell_back"]]
        ax.plot([p["seed"] for p in per], [p["fallback_after_last_host_frame_ms"] for p in per], "o",
                label="fallback after the last host frame")
        ax.plot([p["seed"] for p in per], [p["fallback_after_silence_start_ms"] for p in per], "x",
                label="fallback after the silence start")
        ax.plot([p["seed"] for p in per], [SILENCE_FOR_S * 1e3 + (p["cleared_at_ms_after_silence_end"] or float("nan"))
                                           for p in per], "^", label="fallback cleared (Clear_Errors)")
        ax.axhline(100.0, color="red", lw=1, label="watchdog timeout 100 ms")
        ax.axhspan(0, SILENCE_FOR_S * 1e3, color="grey", alpha=0.15, label="host silence (from its start)")
        ax.set_xlabel("seed")
        ax.set_ylabel("ms")
        ax.set_title(f"100 ms host silence at {SILENCE_AT_S} s: {s['recovered']}/{s['n']} recovered", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def markdown(out: dict) -> str:
    """The table of docs/faults.md from the benchmark's JSON."""
    def ms(d, scale=1.0, digits=4):
        if not d or d.get("mean") is None:
            return "n/a"
        se = d.get("se")
        if se is None:
            return f"{d['mean'] * scale:.{digits}f}"
        return f"{d['mean'] * scale:.{digits}f} ± {se * scale:.{digits}f}"

    rows = ["| condition | `--set` | ISE (rad²/s) | vs fault-free (%) | ISE after start-up | vs fault-free (%) "
            "| incomplete windows | cycles | unacked | completed |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for c, s in out["conditions"].items():
        sets = "<br>".join(f"`{x}`" for x in s["sets"]) or "(none)"
        rows.append(f"| {c} | {sets} | {ms(s['ise'])} | {ms(s['ise_rel_pct'], digits=2)} | "
                    f"{ms(s['ise_after_startup'])} | {ms(s['ise_after_startup_rel_pct'], digits=2)} | "
                    f"{s['incomplete_windows']:.1f} | {s['cycles']:.1f} | {s['unacked']:.1f} | "
                    f"{s['completed']}/{s['n']} |")
    return "\n".join(rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default=DEFAULT_CONFIG, help=f"lockstep bench config (default {DEFAULT_CONFIG})")
    p.add_argument("--seeds", type=int, default=30, help="seeds 1..N per condition (default 30)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                   help="passed to every hil bench run (repeatable)")
    p.add_argument("--only", action="append", choices=list(CONDITIONS), metavar="CONDITION",
                   help=f"run only these conditions (repeatable; fault_free is always run): {', '.join(CONDITIONS)}")
    p.add_argument("--workers", type=int, default=MAX_WORKERS, help=f"worker processes (1..{MAX_WORKERS})")
    p.add_argument("--plot", metavar="PNG", help="write the figure (relative ISE vs drop rate and jitter, the silence)")
    p.add_argument("--no-cli-check", action="store_true", help="skip the subprocess `hil bench` comparison")
    p.add_argument("--runs-out", metavar="JSON", help="also write every run's bench JSON to this file")
    p.add_argument("--markdown", metavar="MD", help="also write the table (mean ± SE per condition) as Markdown")
    p.add_argument("--from-json", metavar="JSON", help="make --plot / --markdown from this benchmark output, no runs")
    args = p.parse_args(argv)
    if not 1 <= args.workers <= MAX_WORKERS:
        p.error(f"--workers must be 1..{MAX_WORKERS} (the machine is shared)")
    os.chdir(ROOT)
    if args.from_json:
        out = json.loads(Path(args.from_json).read_text())
        if args.plot:
            m = out["machine"]
            plot(out["conditions"], args.plot, f"bench_faults: {out['config']}, {out['seeds']} seeds, lockstep; "
                                               f"{m['model_name']}, {m['cpus']} CPUs")
        if args.markdown:
            Path(args.markdown).write_text(markdown(out))
        return 0
    from hil.config import load_bench

    bench_cfg = load_bench(args.config, list(args.sets))
    if bench_cfg["time_mode"] != "lockstep" or bench_cfg["bus"]["interface"] != "virtual":
        p.error("this benchmark runs lockstep on the in-process virtual bus")
    conditions = ["fault_free"] + [c for c in CONDITIONS if c != "fault_free" and (not args.only or c in args.only)]
    jobs = [(c, s, list(args.sets) + CONDITIONS[c], args.config) for c in conditions
            for s in range(1, args.seeds + 1)]
    mach = machine()
    git_start, wall_start = git_state(), time.time()
    t0 = time.monotonic()
    runs = []
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(args.workers, initializer=_worker_init) as pool:
        for i, r in enumerate(pool.imap_unordered(one_run, jobs), 1):
            runs.append(r)
            b = r.get("bench", {})
            print(f"[{i}/{len(jobs)}] {r['condition']} seed {r['seed']}: rc {r['rc']} ISE {b.get('ise')} "
                  f"incomplete {b.get('incomplete_windows')} {r['wall_s']:.1f} s "
                  f"(elapsed {time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
        check = None if args.no_cli_check else pool.apply(_cli_check_job, ((args.config, list(args.sets)),))
    summary = summarise(runs, conditions, bench_cfg)
    git = {**git_start, "changed_during_run": git_state(wall_start)["changed_during_run"]}
    out = {"benchmark": "bench_faults", "machine": mach, "git": git, "config": args.config, "sets": args.sets,
           "seeds": args.seeds, "workers": args.workers, "time_mode": "lockstep",
           "watchdog_timeout_s": bench_cfg["link"]["watchdog_timeout_s"],
           "period_s": bench_cfg["run"]["tuner"]["period_s"],
           "silence": {"at_s": SILENCE_AT_S, "for_s": SILENCE_FOR_S}, "wall_s": round(time.monotonic() - t0, 1),
           "conditions": summary, "targets": targets(summary), "cli_check": check}
    if args.runs_out:
        Path(args.runs_out).write_text(json.dumps(runs))
    if args.plot:
        plot(summary, args.plot, f"bench_faults: {args.config}, {args.seeds} seeds, lockstep; {mach['model_name']}, "
                                 f"{mach['cpus']} CPUs")
        out["plot"] = args.plot
    if args.markdown:
        Path(args.markdown).write_text(markdown(out))
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0 if all(s["completed"] == s["n"] for s in summary.values()) else 1


def _cli_check_job(a):
    return cli_check(*a)


if __name__ == "__main__":
    sys.exit(main())
