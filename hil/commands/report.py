"""Plots of a run record, like the paper's Figures 6-13, and a short Markdown summary.

    hil report LOG.mcap --out DIR

speed.png (speed and reference, error inset), control.png (control action), phase_voltages.png
(Vab, Vbc, Vca over 50 ms from 0, 1 and 2 s; in-process records), gains.png, parameters.png
(identified Theta against the true one), latency.png (tuning-cycle time against the 5 ms
budget), bus_load.png (bench records), and summary.md.

A record of several axes (a bench config with `axes`): each axis's plots as NAME_node<N>.png
(speed_node1.png, gains_node1.png, ...), titled with the node id and its scenario, one
bus_load.png for the whole bus, and in summary.md a table of every axis (ISE, ISE after
start-up, cycles, deadline misses, late effects, lost frames) and their sums.
"""

from __future__ import annotations

import argparse

from hil.commands.common import emit

HELP = "plot a run record (speed, control, phase voltages, gains, parameters, latency, bus load; per axis)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil.record.reader import read_log
    from hil.report.plots import report

    out = report(read_log(args.log), args.out)
    emit(out, args.json, [f"report of {args.log} -> {args.out}: {', '.join(out['files'])}"])
    return 0
