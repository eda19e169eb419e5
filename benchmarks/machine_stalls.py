"""How long this machine stops a running process: can it hold a real-time bench's deadlines?

    python benchmarks/machine_stalls.py [--seconds 3] [--processes 2] [--over-ms 3]

Runs `processes` busy Python loops at once (the real-time bench runs two: drive and host) and
records every gap between two consecutive clock readings longer than 0.5 ms: time in which the
process did not run (another task, an interrupt, or the hypervisor taking the virtual CPU). A
real-time bench answers a capture window in about 2 ms of its 5 ms period, so gaps beyond ~3 ms
cost deadlines whatever the bench does. Prints one JSON object: per process the gap count, the
count over `over_ms`, the largest gap (ms), and the CPU time stolen by the hypervisor meanwhile
(Linux /proc/stat).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time


def _probe(seconds: float, over_ms: float, out) -> None:
    gaps = []
    last = time.perf_counter()
    t_end = last + seconds
    while last < t_end:
        now = time.perf_counter()
        if now - last > 5e-4:
            gaps.append(1e3 * (now - last))
        last = now
    out.put({"gaps": len(gaps), "over": sum(g > over_ms for g in gaps), "max_ms": round(max(gaps, default=0.0), 3)})


def stalls(seconds: float = 3.0, processes: int = 2, over_ms: float = 3.0) -> dict:
    """Gaps seen by `processes` busy loops running together for `seconds` (see module doc)."""
    from hil.sysinfo import cpu_steal_s

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_probe, args=(seconds, over_ms, q)) for _ in range(processes)]
    steal0 = cpu_steal_s()
    for p in procs:
        p.start()
    rows = [q.get(timeout=seconds + 60) for _ in procs]
    for p in procs:
        p.join()
    steal1 = cpu_steal_s()
    return {"seconds": seconds, "over_ms": over_ms, "processes": rows,
            "max_ms": max(r["max_ms"] for r in rows), "over": sum(r["over"] for r in rows),
            "cpu_steal_ms": None if steal0 is None else round(1e3 * (steal1 - steal0), 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--over-ms", type=float, default=3.0, help="gaps longer than this are counted (ms)")
    a = ap.parse_args()
    json.dump(stalls(a.seconds, a.processes, a.over_ms), sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
