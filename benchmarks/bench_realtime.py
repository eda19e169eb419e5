"""Does real time hold on this machine? N real-time runs of a bench config over the netns bus.

Each run is `hil bench --config CONFIG --spawn-drive --json` (the drive emulator and the host as
two processes over python-can's udp_multicast) inside a network namespace this script creates
with scripts/netns-bus.sh and deletes at the end (needs root and iproute2's `ip netns`). Right
after the runs, benchmarks/machine_stalls.py probes the machine (two busy processes for a few
seconds: how long it stops them), so that a bad run can be told from a bad minute.

  python benchmarks/bench_realtime.py                                     # 10 runs of realtime-netns.yaml
  python benchmarks/bench_realtime.py --runs 3
  python benchmarks/bench_realtime.py --config configs/bench/lockstep-netns.yaml --set time_mode=realtime
  python benchmarks/bench_realtime.py --set realtime.drive.cpu_affinity=[1] --set realtime.host.cpu_affinity=[0]
  python benchmarks/bench_realtime.py --slower 2.5         # each side's work stretched 2.5x: a 2.5x slower machine
  python benchmarks/bench_realtime.py --cpu-share 0.4      # each side on 40 % of a core (stalls, not a slower CPU)
  python benchmarks/bench_realtime.py --runs 5 --record /tmp/rt   # alternately without and with --record (audited)
  python benchmarks/bench_realtime.py --runs 5 --live              # ... without and with --live and a client

--slower F runs every side with HIL_SLOWER=F (hil/slower.py: each stretch of a thread's work,
up to each frame it sends and each wait, takes F times its CPU time), and measures how well that
stands in for a slower machine: the in-process cycle (`hil simulate --json`, NOC seed 1) free and
slowed, with their ratios (`slower`). Of the stand-ins DESIGN.md 6b names, it is the one whose
in-process cycle ratio is nearest the factor (docs/protocol.md).

--cpu-share F starts the drive (firmware-sim) and the host (hil bench, no --spawn-drive) each in a
cgroup limited to a fraction F of a core (benchmarks/cpushare.py), and measures how well that
stands in for a slower machine: the in-process cycle (`hil simulate --json`, NOC seed 1) free,
under the share, and under the share with SCHED_FIFO (`chrt -f 50`, as the bench's sides run),
with their ratios (`cpu_share`), and the kernel's throttling of each side.

Prints ONE JSON object: the machine (lscpu's model name, CPUs, kernel), the config and overrides,
per run: deadline_misses, late_effects (count and % of cycles), unacked, frames lost, cycles,
cycle_us p50/p99/max, answer_us p50/p99/max (the host's answers: window in, gains out),
cpu_steal_ms (hypervisor steal during the run), wall_s and, when the bench JSON carries them,
drive {lag_ms {p50, p99, max}, overruns, cpu_pct} and host {cpu_pct}; then machine_stalls (the
probe's JSON) and a summary: the worst of each figure over the runs and how many runs met issue
12's targets (0 misses, 0 lost, late effects <= 1 % of cycles, drive lag p99 <= 1 ms and max <= 5
ms, drive CPU <= 25 % of its share: of a core, or under --cpu-share F of F cores, issue 21's
reading; for a config of several axes issue 21's six-axis targets instead: 0 misses, 0 lost, late
effects <= 1 % of cycles on every axis, host CPU <= 70 % of a core; a target whose figure the
bench does not report is left out and named in summary.unreported). A progress line per run on
stderr. Exit 0 when every run completed, 1 when one failed (its error is in the JSON), 2 without
root or `ip netns`. The machine may be shared: say so with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from hil.slower import ENV as SLOWER_ENV
from hil.sysinfo import NETNS_SCRIPT as NETNS
from hil.sysinfo import machine, netns_down, netns_up

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DEFAULT_CONFIG = "configs/bench/realtime-netns.yaml"
RUN_TIMEOUT_S = 600.0     # a hang guard per run
# issue 12's "what it must show", per run
TARGETS = {"deadline_misses": 0, "frames_lost": 0, "late_effects_pct": 1.0, "drive_lag_p99_ms": 1.0,
           "drive_lag_max_ms": 5.0, "drive_cpu_pct": 25.0}
# several axes (arm6-realtime-netns-fd.yaml): issue 21's six-axis targets, late effects per axis
AXES_TARGETS = {"deadline_misses": 0, "frames_lost": 0, "axis_late_effects_pct": 1.0, "host_cpu_pct": 70.0}






def _pct(part, whole) -> float | None:
    return None if part is None or not whole else round(100.0 * part / whole, 3)


def _sets(sets: list[str]) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


def _apart(netns: str, config: str, sets: list[str], share,
           extra: tuple = ()) -> tuple[subprocess.CompletedProcess, dict | None]:
    """The drive and the host as two commands, each in its cgroup of `share` (CpuShare): the
    host's result, and the drive's figures (as hil bench --spawn-drive reports them)."""
    run = [str(NETNS), "exec", netns]   # (inside the group before the namespace: `ip netns exec` hides /sys's cgroups)
    drive = subprocess.Popen(share.wrap("drive", run + [str(BIN / "firmware-sim"), "--config", config,
                                                        *_sets(sets)]),
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
    try:
        r = subprocess.run(share.wrap("host", run + [str(BIN / "hil"), "bench", "--config", config, "--json",
                                                     *extra, *_sets(sets)]),
                           capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=ROOT)
        text, _ = drive.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if drive.poll() is None:
            drive.kill()
            drive.communicate()
    lines = (text or "").strip().splitlines()
    d = json.loads(lines[-1]) if lines else None
    if d is None:
        return r, None
    from hil.host.drive_process import drive_figures

    return r, drive_figures(d if "axes" in d else {**d, "axes": [d]})


LIVE_PORT = 8765
LIVE_CLIENT = ROOT / "benchmarks" / "live_client.py"


def one_run(netns: str, config: str, sets: list[str], share=None, live: bool = False,
            record: Path | None = None) -> dict:
    """One `hil bench --spawn-drive --json` in the namespace (with share: the two sides apart,
    each in its cgroup; live: with --live and benchmarks/live_client.py subscribed to every
    channel; record: with --record there, then `hil audit` of it): its figures, or its error."""
    t0 = time.monotonic()
    drive_figs = None
    client = None
    extra = ["--live", f"127.0.0.1:{LIVE_PORT}", "--live-wait", "60"] if live else []
    if record is not None:
        extra += ["--record", str(record)]
    try:
        if live:
            client = subprocess.Popen([str(NETNS), "exec", netns, sys.executable, str(LIVE_CLIENT), str(LIVE_PORT)],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if share is None:
            cmd = [str(NETNS), "exec", netns, str(BIN / "hil"), "bench", "--config", config, "--spawn-drive", "--json",
                   *extra, *_sets(sets)]
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=ROOT)
        else:
            r, drive_figs = _apart(netns, config, sets, share, extra)
    except subprocess.TimeoutExpired:
        return {"error": f"no result within {RUN_TIMEOUT_S:.0f} s"}
    finally:
        live_out = None
        if client is not None:
            try:
                live_out = json.loads((client.communicate(timeout=60)[0] or "null").strip().splitlines()[-1])
            except (subprocess.TimeoutExpired, json.JSONDecodeError, IndexError):
                client.kill()
                live_out = {"error": "the live client gave no result"}
    lines = r.stdout.strip().splitlines()
    if r.returncode != 0 or not lines:
        return {"error": f"exit {r.returncode}: {r.stderr.strip()[-2000:]}"}
    out = json.loads(lines[-1])
    if drive_figs is not None:
        out["drive"] = drive_figs
    cycles = out.get("cycles")
    cyc = out.get("cycle_us") or {}
    row = {
        "deadline_misses": out.get("deadline_misses"),
        "late_effects": out.get("late_effects"),
        "late_effects_pct": _pct(out.get("late_effects"), cycles),
        "unacked": out.get("unacked"),
        "frames_lost": (out.get("frames") or {}).get("lost"),
        "cycles": cycles,
        "windows": out.get("windows"),
        "cycle_us": {k: cyc.get(k) for k in ("p50", "p99", "max")},
        "answer_us": {k: (out.get("answer_us") or {}).get(k) for k in ("p50", "p99", "max")},
        "cpu_steal_ms": out.get("cpu_steal_ms"),
        "wall_s": out.get("wall_s"),
        "run_s": round(time.monotonic() - t0, 3),
        "done": out.get("done"),
        "time_mode": out.get("time_mode"),
        "host_allowance_ms": _allowance_ms(out),
    }
    if live_out is not None:
        row["live_client"] = live_out
    if record is not None:
        a = subprocess.run([str(BIN / "hil"), "audit", str(record), "--json"], capture_output=True, text=True,
                           timeout=RUN_TIMEOUT_S, cwd=ROOT)
        try:
            audit = json.loads(a.stdout.strip().splitlines()[-1])
            row["audit"] = {"ok": audit.get("ok"), "problems": len(audit.get("problems") or []),
                            "bytes": record.stat().st_size}
        except (json.JSONDecodeError, IndexError):
            row["audit"] = {"ok": False, "error": a.stderr.strip()[-500:]}
    drive = out.get("drive")   # the drive's real-time figures, where the bench reports them
    if isinstance(drive, dict):
        lag = drive.get("lag_ms") if isinstance(drive.get("lag_ms"), dict) else {}
        row["drive"] = {"lag_ms": {k: lag.get(k) for k in ("p50", "p99", "max")} if lag else None,
                        "overruns": drive.get("overruns"), "cpu_pct": drive.get("cpu_pct")}
    host = out.get("host")
    if isinstance(host, dict):
        row["host"] = {"cpu_pct": host.get("cpu_pct")}
    if len(out.get("axes") or []) > 1:   # several axes: each one's own figures
        row["axes"] = [{"node_id": a["node_id"], "deadline_misses": a["deadline_misses"],
                        "late_effects": a["late_effects"], "frames_lost": a["frames"]["lost"], "cycles": a["cycles"]}
                       for a in out["axes"]]
    return row


def _allowance_ms(out: dict) -> dict | None:
    """The host allowance at the start and the end (ms; several axes: the largest of theirs)."""
    each = [a.get("host_allowance") for a in out.get("axes") or [out]]
    each = [a for a in each if a and a.get("start_s") is not None]
    if not each:
        return None
    return {"mode": each[0]["mode"], "start": round(1e3 * max(a["start_s"] for a in each), 3),
            "end": round(1e3 * max(a["end_s"] for a in each), 3), "raises": sum(a.get("raises", 0) for a in each)}


def progress(i: int, n: int, row: dict) -> str:
    if "error" in row:
        return f"run {i}/{n}: FAILED: {row['error'].splitlines()[-1] if row['error'] else ''}"
    d = row.get("drive") or {}
    lag = d.get("lag_ms") or {}
    parts = [f"misses {row['deadline_misses']}", f"late {row['late_effects']} ({row['late_effects_pct']} %)",
             f"lost {row['frames_lost']}",
             f"cycle p50/p99 {_us(row['cycle_us']['p50'])}/{_us(row['cycle_us']['p99'])} us",
             f"answer p99/max {_us(row['answer_us']['p99'])}/{_us(row['answer_us']['max'])} us",
             f"steal {row['cpu_steal_ms']} ms"]
    if row.get("host_allowance_ms"):
        a = row["host_allowance_ms"]
        parts.append(f"allowance {a['start']}->{a['end']} ms")
    if d:
        parts.append(f"drive lag p99/max {lag.get('p99')}/{lag.get('max')} ms, cpu {d.get('cpu_pct')} %")
    if row.get("host"):
        parts.append(f"host cpu {row['host'].get('cpu_pct')} %")
    return f"run {i}/{n}: " + ", ".join(parts)


def _us(v) -> str:
    return "?" if v is None else f"{v:.0f}"


def _worst(values) -> float | None:
    vals = [v for v in values if v is not None]
    return max(vals) if vals else None


def figures(row: dict) -> dict:
    """The run's figures named as in TARGETS and AXES_TARGETS (None: not reported)."""
    d = row.get("drive") or {}
    lag = d.get("lag_ms") or {}
    axes = row.get("axes") or []
    return {"deadline_misses": row.get("deadline_misses"), "frames_lost": row.get("frames_lost"),
            "late_effects_pct": row.get("late_effects_pct"), "drive_lag_p99_ms": lag.get("p99"),
            "drive_lag_max_ms": lag.get("max"), "drive_cpu_pct": d.get("cpu_pct"),
            "host_cpu_pct": (row.get("host") or {}).get("cpu_pct"),
            "axis_late_effects_pct": max((round(100.0 * a["late_effects"] / a["cycles"], 3) for a in axes
                                          if a.get("cycles")), default=row.get("late_effects_pct"))}


def targets(share: float | None = None, axes: int = 1) -> dict:
    """TARGETS for a side limited to `share` of a core (--cpu-share; None: a core): the drive's CPU
    target is 25 % of what it has, so 10 % of a core under 0.4. Several axes: AXES_TARGETS."""
    if axes > 1:
        return AXES_TARGETS
    return TARGETS if share is None else {**TARGETS, "drive_cpu_pct": round(TARGETS["drive_cpu_pct"] * share, 6)}


def summary(rows: list[dict], share: float | None = None) -> dict:
    """The worst of each figure over the completed runs, and how many met targets(share, axes)."""
    ok = [r for r in rows if "error" not in r]
    figs = [figures(r) for r in ok]
    goal = targets(share, max((len(r.get("axes") or []) for r in ok), default=1))
    unreported = sorted(k for k in goal if all(f[k] is None for f in figs)) if figs else sorted(goal)
    met = sum(all(f[k] is not None and f[k] <= t for k, t in goal.items() if k not in unreported) for f in figs)
    return {
        "runs": len(rows), "completed": len(ok),
        "max_deadline_misses": _worst(r["deadline_misses"] for r in ok),
        "total_deadline_misses": sum(r["deadline_misses"] or 0 for r in ok),
        "max_late_effects": _worst(r["late_effects"] for r in ok),
        "max_late_effects_pct": _worst(r["late_effects_pct"] for r in ok),
        "max_axis_late_effects_pct": _worst(f["axis_late_effects_pct"] for f in figs),
        "max_unacked": _worst(r["unacked"] for r in ok),
        "max_frames_lost": _worst(r["frames_lost"] for r in ok),
        "max_cycle_p50_us": _worst(r["cycle_us"]["p50"] for r in ok),
        "max_cycle_p99_us": _worst(r["cycle_us"]["p99"] for r in ok),
        "max_cpu_steal_ms": _worst(r["cpu_steal_ms"] for r in ok),
        "max_drive_lag_p99_ms": _worst(f["drive_lag_p99_ms"] for f in figs),
        "max_drive_lag_max_ms": _worst(f["drive_lag_max_ms"] for f in figs),
        "max_drive_overruns": _worst((r.get("drive") or {}).get("overruns") for r in ok),
        "max_drive_cpu_pct": _worst(f["drive_cpu_pct"] for f in figs),
        "max_host_cpu_pct": _worst(f["host_cpu_pct"] for f in figs),
        "targets": goal,
        "unreported": unreported,
        "runs_meeting_targets": met,
    }


def paired_summary(without: list[dict], with_live: list[dict], share: float | None = None) -> dict:
    """The runs with --live or --record beside those without (alternated in the same sitting):
    each side's summary, and the ratio of their cycle p99 medians."""
    import statistics

    def p99s(rows):
        return [r["cycle_us"]["p99"] for r in rows if "error" not in r and r["cycle_us"].get("p99")]

    a, b = p99s(without), p99s(with_live)
    return {"runs": with_live, "summary": summary(with_live, share), "without_summary": summary(without, share),
            "cycle_p99_median_us": {"without": statistics.median(a) if a else None,
                                    "with": statistics.median(b) if b else None},
            "cycle_p99_ratio": round(statistics.median(b) / statistics.median(a), 4) if a and b else None}


SIMULATE_NOC = [str(BIN / "hil"), "simulate", "--condition", "noc", "--seed", "1", "--json"]   # the machine's gauge


def _cycle_us(cmd: list[str], env: dict | None = None) -> dict:
    """The cycle_us of one `hil simulate --json` (cmd), or {"error": its stderr's tail}."""
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=ROOT, env=env)
    lines = r.stdout.strip().splitlines()
    return json.loads(lines[-1])["cycle_us"] if r.returncode == 0 and lines else {"error": r.stderr[-500:]}


def in_process_cycle(share) -> dict:
    """`hil simulate --json` (NOC seed 1): cycle us free, under the share, and under it with
    SCHED_FIFO; ratios to free (how well the share stands in for a slower machine)."""
    base = SIMULATE_NOC
    fifo = ["chrt", "-f", "50", *base]
    runs = {"free": base, "free_fifo": fifo, "share": share.wrap("host", base), "share_fifo": share.wrap("host", fifo)}
    out: dict = {name: _cycle_us(cmd) for name, cmd in runs.items()}
    for name, ref in (("share", "free"), ("share_fifo", "free_fifo")):
        if "p50" in out[name] and "p50" in out[ref]:
            out[f"{name}_ratio"] = {q: round(out[name][q] / out[ref][q], 3) for q in ("p50", "p99")}
    return out


def in_process_slower(factor: float) -> dict:
    """`hil simulate --json` (NOC seed 1): cycle us free and with HIL_SLOWER=factor, three of each
    alternately (the medians), and their ratios (how well the stretch stands in for a slower CPU)."""
    import statistics

    runs: dict[str, list[dict]] = {"free": [], "slower": []}
    for _ in range(3):
        for name, env in (("free", {k: v for k, v in os.environ.items() if k != SLOWER_ENV}),
                          ("slower", {**os.environ, SLOWER_ENV: str(factor)})):
            cycle = _cycle_us(SIMULATE_NOC, env)
            if "error" in cycle:
                return {"error": f"{name}: {cycle['error']}"}
            runs[name].append(cycle)
    out: dict = {name: {q: round(statistics.median(c[q] for c in rows), 1) for q in ("p50", "p99")}
                 for name, rows in runs.items()}
    out["ratio"] = {q: round(out["slower"][q] / out["free"][q], 3) for q in ("p50", "p99")}
    return out


def stalls(seconds: float) -> dict:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from machine_stalls import stalls as probe

    return probe(seconds=seconds, processes=2, over_ms=3.0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_realtime.py", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=DEFAULT_CONFIG, metavar="FILE",
                    help=f"bench config over the netns bus (default {DEFAULT_CONFIG})")
    ap.add_argument("--runs", type=int, default=10, metavar="N", help="real-time runs (default 10)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                    help="passed to each `hil bench` (e.g. time_mode=realtime on lockstep-netns.yaml)")
    ap.add_argument("--stall-seconds", type=float, default=3.0, metavar="S",
                    help="how long machine_stalls.py probes after the runs (default 3; 0: skip)")
    ap.add_argument("--live", action="store_true",
                    help="each run twice, alternately: without and with `hil bench --live` and a client "
                         "(benchmarks/live_client.py) subscribed to every channel; their summaries and the "
                         "ratio of the cycle p99 medians (with / without)")
    ap.add_argument("--record", metavar="DIR",
                    help="as --live, with `hil bench --record DIR/run-N.mcap` (and --live too, if given); each "
                         "record audited with `hil audit`")
    ap.add_argument("--slower", type=float, metavar="F",
                    help="every side with HIL_SLOWER=F: its work stretched F times (hil/slower.py), a machine F "
                         "times slower; reports the in-process cycle's ratio too")
    ap.add_argument("--cpu-share", type=float, metavar="F",
                    help="each side in a cgroup limited to a fraction F of a core (root; F <= 0.47 with SCHED_FIFO)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    if args.record:
        Path(args.record).mkdir(parents=True, exist_ok=True)
    if args.slower is not None:
        if not args.slower >= 1:
            ap.error(f"--slower must be at least 1, got {args.slower}")
        os.environ[SLOWER_ENV] = str(args.slower)   # (every run's processes inherit it)
    share = None
    if args.cpu_share is not None:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from cpushare import CpuShare

        try:
            share = CpuShare(args.cpu_share)
        except (ValueError, OSError) as e:
            print(f"bench_realtime.py: --cpu-share: {e}", file=sys.stderr)
            return 2
    ns = netns_up("hilrt", "bench_realtime.py")
    if ns is None:
        return 2
    rows: list[dict] = []
    live_rows: list[dict] = []
    shared = None
    try:
        t0 = time.time()
        for i in range(1, args.runs + 1):
            row = one_run(ns, args.config, args.sets, share)
            rows.append(row)
            print(progress(i, args.runs, row), file=sys.stderr, flush=True)
            if args.live or args.record:
                rec = Path(args.record) / f"run-{i:02d}.mcap" if args.record else None
                row = one_run(ns, args.config, args.sets, share, live=args.live, record=rec)
                live_rows.append(row)
                label = " ".join(x for x, on in (("--live", args.live), ("--record", rec)) if on)
                audit = f", audit {'ok' if row['audit'].get('ok') else 'FAILED'}" if "audit" in row else ""
                print(f"  {label} {progress(i, args.runs, row)}{audit}", file=sys.stderr, flush=True)
        if share is not None:
            shared = {"share": args.cpu_share, **share.settings(), "throttled_in_the_runs": share.throttled(),
                      "in_process_cycle_us": in_process_cycle(share)}
        slowed = None
        if args.slower is not None:
            slowed = {"factor": args.slower, "in_process_cycle_us": in_process_slower(args.slower)}
        probe = stalls(args.stall_seconds) if args.stall_seconds > 0 else None
        t1 = time.time()
    finally:
        netns_down(ns)
        if share is not None:
            share.remove()
    result = {"benchmark": "bench_realtime", "machine": machine(), "config": args.config, "sets": args.sets,
              "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t0)), "seconds": round(t1 - t0, 1),
              "runs": rows, "machine_stalls": probe, "summary": summary(rows, args.cpu_share),
              **({"cpu_share": shared} if shared is not None else {}),
              **({"slower": slowed} if slowed is not None else {}),
              **({"paired": {"with": [x for x, on in (("--live", args.live), ("--record", args.record)) if on],
                             **paired_summary(rows, live_rows, args.cpu_share)}} if live_rows else {})}
    json.dump(result, sys.stdout)
    sys.stdout.write("\n")
    return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
