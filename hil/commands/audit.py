"""Check a run record with nothing but the record (see hil/record/audit.py for the checks).

    hil audit LOG.mcap --json

Prints ok, frames, gaps, unacked, deadline_misses, truncated and the problems found, each with
its place in the record; a finding repeated (the same kind for the same message) is printed once
with its count, problem_count counts them all. Exit 0 when ok, 1 when a check failed or the file is truncated.
"""

from __future__ import annotations

import argparse

from hil.commands.common import emit

HELP = "check a run record: counters, acknowledgements, deadlines, bounds, recomputed metrics"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil.record.audit import audit
    from hil.record.reader import read_log

    out = audit(read_log(args.log))
    status = "ok" if out["ok"] else ("truncated" if out["truncated"] and not out["problem_count"] else "FAILED")
    lines = [f"{args.log}: {status}: {out['frames']} frames, {out['gaps']} gaps, {out['unacked']} unacked, "
             f"{out['deadline_misses']} deadline misses, {out['problem_count']} problems",
             *(f"  - {p}" for p in out["problems"])]   # (a finding repeated: once, with its count)
    emit(out, args.json, lines)
    return 0 if out["ok"] else 1
