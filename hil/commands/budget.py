"""The CAN bus budget of a bench config: bits per frame with worst-case stuffing, load per message
and per axis, and each axis's modelled answer latency.

    hil budget --config configs/bench/lockstep-netns.yaml [--fd --data-bitrate 5e6] [--json]
    hil budget --config configs/bench/arm6-lockstep-fd.yaml

Counts the frames of one tuning period at the config's settings: the capture window, the
answer, the acknowledgement, heartbeats, encoder estimates and metrics at their rates. On a
CAN FD link (link.frames: fd) the window is two 64-byte Capture_FD frames carrying the last
acknowledgement and the answer one Answer_FD; --fd prices a classic config that way (with
--data-bitrate for the data phase). A config with several axes is priced per axis and in
total, classic and CAN FD side by side, with each axis's answer latency (its own frames, the
host allowance, and the lower node ids' frames that win the bus ahead of it). With
security.mode cmac the load counts the authenticated answer (Gains_Auth in place of Gains_Seq,
or Answer_FD_Auth) and the periodic sync; the latency stays the unauthenticated answer's (the
schedule does not change with the mode: docs/protocol.md).
"""

from __future__ import annotations

import argparse

from hil.commands.common import emit

HELP = "print the bus budget (load per message and per axis, worst-case stuffing)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, metavar="FILE", help="bench config")
    p.add_argument("--fd", action="store_true", help="price the window and answer as CAN FD frames (link.frames=fd)")
    p.add_argument("--data-bitrate", type=float, help="CAN FD data-phase bitrate (bit/s), default: the config's")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE", help="override a field")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def price(bench: dict) -> dict:
    """The load of every axis (load_table of its traffic), the total, and each axis's latency."""
    from hil.protocol.budget import answer_latency_s, axis_traffic, load_table

    link = bench["link"]
    axes, messages, total = [], {}, 0.0
    for a in bench["axes"]:
        tuner = a["run"]["tuner"]
        table = load_table(axis_traffic(link, tuner, bench.get("security")), tuner["period_s"], link["bitrate"],
                           link["data_bitrate"])
        n1 = round(tuner["window_s"] / tuner["dt_s"]) + 1
        latency = answer_latency_s(link, n1, a["contention_s"])
        axes.append({"node_id": a["node_id"], "load_pct": table["total_load_pct"],
                     "latency_ms": 1e3 * latency, "contention_ms": 1e3 * a["contention_s"],
                     "window_offset_ms": 1e3 * a["window_offset_s"]})
        total += table["total_load_pct"]
        for name, row in table["messages"].items():
            m = messages.setdefault(name, {"frames_per_s": 0.0, "frame_us": row["frame_us"], "load_pct": 0.0})
            m["frames_per_s"] += row["frames_per_s"]
            m["load_pct"] += row["load_pct"]
    return {"messages": messages, "axes": axes, "total_load_pct": total, "bitrate": link["bitrate"],
            "security": (bench.get("security") or {}).get("mode", "none"),
            "data_bitrate": link["data_bitrate"], "frames": link["frames"],
            "period_s": bench["axes"][0]["run"]["tuner"]["period_s"]}


def run(args: argparse.Namespace) -> int:
    from hil.config import load_bench

    sets = list(args.sets) + (["link.frames=fd"] if args.fd else []) + (
        [f"link.data_bitrate={args.data_bitrate}"] if args.data_bitrate else [])
    bench = load_bench(args.config, sets)
    out = price(bench)
    other = "classic" if out["frames"] == "fd" else "fd"
    try:   # the same axes in the other frame kind, side by side
        alt = price(load_bench(args.config, sets + [f"link.frames={other}"]))
        out["other"] = {"frames": other, "total_load_pct": alt["total_load_pct"],
                        "axes": [{"node_id": a["node_id"], "load_pct": a["load_pct"], "latency_ms": a["latency_ms"]}
                                 for a in alt["axes"]]}
    except Exception as e:   # (e.g. gains at the instant impossible on classic CAN with these axes)
        out["other"] = {"frames": other, "error": str(e)}
    dbr = out["data_bitrate"]
    lines = [f"{'message (all axes)':42s} {'frames/s':>9s} {'us/frame':>9s} {'load %':>7s}"]
    for name, r in out["messages"].items():
        lines.append(f"{name:42s} {r['frames_per_s']:9.1f} {r['frame_us']:9.1f} {r['load_pct']:7.2f}")
    lines.append(f"{'total':42s} {'':9s} {'':9s} {out['total_load_pct']:7.2f}   at {out['bitrate'] / 1e6:g} Mbit/s"
                 + (f", data {dbr / 1e6:g} Mbit/s" if out["frames"] == "fd" and dbr else "")
                 + f" ({out['frames']}{', security cmac' if out['security'] == 'cmac' else ''})")
    if len(out["axes"]) > 1:
        alt = out["other"]
        lines.append(f"{'node':>4s} {'offset ms':>9s} {'load %':>7s} {'latency ms':>10s} {'of it others':>12s}"
                     + (f"   {alt['frames']}: load %, latency ms" if "axes" in alt else ""))
        for i, a in enumerate(out["axes"]):
            extra = ""
            if "axes" in alt:
                b = alt["axes"][i]
                extra = f"   {b['load_pct']:7.2f} {b['latency_ms']:7.3f}"
            lines.append(f"{a['node_id']:4d} {a['window_offset_ms']:9.3f} {a['load_pct']:7.2f} {a['latency_ms']:10.3f} "
                         f"{a['contention_ms']:12.3f}{extra}")
        why = alt.get("error", "").split(": ", 2)[-1]
        lines.append(f"{'all':>4s} {'':9s} {out['total_load_pct']:7.2f}" + (
            f"   {alt['frames']}: {alt['total_load_pct']:.2f} %" if "axes" in alt else f"   {alt['frames']}: {why}"))
    emit(out, args.json, lines)
    return 0
