"""The CAN bus budget of a bench config: bits per frame with worst-case stuffing, load per message.

    hil budget --config configs/bench/lockstep-netns.yaml [--fd --data-bitrate 5e6] [--json]

Counts the frames of one tuning period at the config's settings: the capture window, the
answer (Gains_Seq, Set_Vel_Gains, Cycle_Done), the acknowledgement, heartbeats, encoder
estimates and metrics at their rates. --fd prices the window's 8-byte samples (and its header
and end) packed eight to a 64-byte CAN FD frame, the layout for more axes or longer windows.
"""

from __future__ import annotations

import argparse
import math

from hil.commands.common import emit

HELP = "print the bus budget (load per message type, worst-case stuffing)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, metavar="FILE", help="bench config")
    p.add_argument("--fd", action="store_true", help="carry the capture window in CAN FD frames")
    p.add_argument("--data-bitrate", type=float, help="CAN FD data-phase bitrate (bit/s), default: the bitrate")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE", help="override a field")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def traffic(bench: dict, fd: bool = False) -> dict:
    """Frames per tuning period: {message: (count, bytes, extended, fd)}."""
    t, link = bench["run"]["tuner"], bench["link"]
    period = t["period_s"]
    n1 = round(t["window_s"] / t["dt_s"]) + 1
    per = {}
    if fd:
        per["Capture window (FD, 64 B, 8 samples each)"] = (math.ceil((n1 + 2) / 8), 64, False, True)
    else:
        per["Capture window samples"] = (n1, 8, False, False)
        per["Capture header + end"] = (2, 8, False, False)
    per["Gains_Seq + Set_Vel_Gains + Cycle_Done"] = (3, 8, False, False)
    per["Gains_Ack"] = (1, 8, False, False)
    per["Heartbeat + Encoder_Estimates"] = (period / link["heartbeat_period_s"] + period / link["encoder_period_s"],
                                            8, False, False)
    per["Host_Heartbeat"] = (period / link["host_heartbeat_period_s"], 8, False, False)
    per["Metrics"] = (1 / link["metrics_every"], 8, False, False)
    return per


def run(args: argparse.Namespace) -> int:
    from hil.config import load_bench
    from hil.protocol.budget import load_table

    bench = load_bench(args.config, args.sets)
    out = load_table(traffic(bench, args.fd), bench["run"]["tuner"]["period_s"], bench["link"]["bitrate"],
                     args.data_bitrate)
    lines = [f"{'message':42s} {'frames/s':>9s} {'us/frame':>9s} {'load %':>7s}"]
    for name, r in out["messages"].items():
        lines.append(f"{name:42s} {r['frames_per_s']:9.1f} {r['frame_us']:9.1f} {r['load_pct']:7.2f}")
    lines.append(f"{'total':42s} {'':9s} {'':9s} {out['total_load_pct']:7.2f}   at {out['bitrate'] / 1e6:g} Mbit/s")
    emit(out, args.json, lines)
    return 0
