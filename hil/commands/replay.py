"""Re-run every recorded tuner cycle from its recorded inputs and generator state.

    hil replay LOG.mcap --json
    hil replay LOG.mcap --node 2        # one axis of a record of several

Prints cycles and mismatches (0 for an untouched record). A record of several axes: each node's
cycles are replayed by that axis's own tuner (its run, seed and lead); one line per node, then the
total (JSON: `axes`, one entry per node). --node N: that node's cycles alone. Exit 0 when every
gain decision is reproduced bit for bit, 1 otherwise, 2 for a node the record has not.
"""

from __future__ import annotations

import argparse

from hil.commands.common import emit

HELP = "re-run the recorded tuner cycles (one tuner per axis) and compare their gains bit for bit"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--node", type=int, metavar="N", help="replay one axis (node id) of a record of several")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil.record.reader import read_log
    from hil.record.replay import replay

    out = replay(read_log(args.log), node=args.node)
    lines = [f"{args.log} node {a['node']}: {a['cycles']} cycles replayed, {a['mismatches']} mismatches"
             for a in ([out] if args.node is not None else out.get("axes", []))]
    if args.node is None:
        lines.append(f"{args.log}{' total' if 'axes' in out else ''}: {out['cycles']} cycles replayed, "
                     f"{out['mismatches']} mismatches")
    emit(out, args.json, lines)
    return 0 if out["mismatches"] == 0 else 1
