"""PNG plots of a run record (matplotlib, Agg backend) and a Markdown summary."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hil.host.axis import reference_profile  # noqa: E402
from hil.models import bldc  # noqa: E402
from hil.protocol import codec as P  # noqa: E402
from hil.protocol.budget import frame_time_s  # noqa: E402
from hil.record.audit import _msg  # noqa: E402
from hil.record.reader import Log  # noqa: E402
from hil.record.replay import nodes_of, run_config_of  # noqa: E402
from hil.record.schemas import unpack_array  # noqa: E402

BUDGET_US = 5000.0


def _true_theta(run: dict, t: np.ndarray) -> np.ndarray:
    """Theta (eq. 13) of the emulated motor at times t: nominal, drifted (eq. 33), plus the load."""
    m, s = run["motor"], run["scenario"]
    out = np.empty((t.size, 7))
    for i, ti in enumerate(t):
        p = []
        for name in bldc.PARAM_NAMES:
            v = m[name]
            d = s["drift"].get(name)
            if d:
                v *= 1.0 + d["amplitude"] * math.cos(d["omega_rad_s"] * ti)
            p.append(v)
        if s["load"]["start_s"] <= ti <= s["load"]["end_s"]:
            p[6] += s["load"]["torque_Nm"]
        out[i] = bldc.theta_of(p)
    return out


def gains_figure(t_c: np.ndarray, g: np.ndarray, zoom_s: float = 0.25):
    """PI gains as steps: kp and ki on their own axes over the run (each held value a flat step, the
    changes counted in the title), and below them the zoom_s after the reference step at 1 s (50
    cycles at 5 ms), every cycle a marker, where a person can follow each change."""
    moves = int(np.count_nonzero(np.any(np.diff(g, axis=0) != 0.0, axis=1))) if len(g) > 1 else 0
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), height_ratios=[1, 1, 1.2])
    units = ("kp (V s/rad)", "ki (V/rad)")
    for j, (ax, name) in enumerate(zip(axes[:2], units, strict=True)):
        ax.step(t_c, g[:, j], where="post", lw=0.9, color=f"C{j}")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].set_title(f"PI gains: {len(g)} cycles, {moves} changes")
    axes[1].set_xlabel("t (s)")
    t0 = 1.0 - 0.02 if t_c.size and t_c[-1] > 1.0 else (t_c[0] if t_c.size else 0.0)
    m = (t_c >= t0) & (t_c <= t0 + zoom_s)
    z = axes[2]
    for j, name in enumerate(units):
        z.step(t_c[m], g[m, j], where="post", lw=1.0, color=f"C{j}", marker=".", ms=4, label=name)
    z.set_title(f"zoom: {t0:g} to {t0 + zoom_s:g} s, one marker a cycle", fontsize=9)
    z.set_xlabel("t (s)")
    z.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
    z.grid(alpha=0.3)
    return fig


def _axis_plots(run: dict, cycles: list, traces: list, faults: list, save, suffix: str = "",
                title: str = "") -> None:
    """One run's (one axis's) plots: speed, control, phase voltages (in-process records), gains,
    parameters and latency, saved as NAME{suffix}.png, each titled with `title` when given;
    faults: the injected faults to mark on the speed error."""
    dt = run["tuner"]["dt_s"]

    def save_as(fig, name):
        if title:
            fig.suptitle(title, fontsize=11, fontweight="bold")
        save(fig, name.replace(".png", f"{suffix}.png"))

    t_c = np.array([c["step"] * dt for c in cycles])
    overview = next((tr for tr in traces if tr["t"] < 0), None)
    # speed with reference, and the error on its own axes below (an inset would cover the data)
    fig, (ax, ax_err) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, height_ratios=[2, 1])
    if overview:
        a = unpack_array(overview["rows"])
        t, w, ref, u = a[:, 0], a[:, 2], a[:, 3], a[:, 4]
        ax.plot(t, w, lw=1, label="speed (true)")
        ax.plot(t, ref, "k--", lw=1, label="reference")
        err_t, err = t, ref - w
    else:
        w = np.array([unpack_array(c["states"])[-1, 1] for c in cycles])
        ref = reference_profile(run["scenario"])(t_c)
        ax.plot(t_c, w, lw=1, label="speed (measured, window ends)")
        ax.plot(t_c, ref, "k--", lw=1, label="reference")
        err_t, err = t_c, ref - w
        u = np.array([unpack_array(c["u"])[-1] for c in cycles]) if cycles else np.zeros(0)
        t = t_c
    ax.set_ylabel("speed (rad/s)")
    ax.legend(loc="lower right")   # the speeds sit near the reference: below them only the start-up
    ax.grid(alpha=0.3)
    ax_err.plot(err_t, err, lw=0.8, color="tab:red")
    ax_err.set_ylabel("error (rad/s)")
    ax_err.set_xlabel("t (s)")
    # the start-up's and the steps' errors span +-150 rad/s: symmetric log keeps the rest readable
    ax_err.set_yscale("symlog", linthresh=1.0)
    ax_err.grid(alpha=0.3)
    if faults:   # injected faults (hil.bus.faults) as ticks on the time axis of the error, by kind
        kinds = sorted({e["kind"] for e in faults})
        colours = plt.cm.tab10(np.arange(len(kinds)) % 10)
        for kind, c in zip(kinds, colours, strict=True):
            ts = [e["t"] for e in faults if e["kind"] == kind]
            ax_err.plot(ts, np.full(len(ts), 0.04), "|", ms=9, mew=1.0, color=c, label=f"{kind} ({len(ts)})",
                        transform=ax_err.get_xaxis_transform())   # along the bottom edge, off the data
        ax_err.legend(loc="upper right", fontsize=7, title="injected faults", title_fontsize=7)
    save_as(fig, "speed.png")
    # control action
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.plot(t, u, lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("u (V)")
    ax.set_title("control action")
    save_as(fig, "control.png")
    # phase voltages over short windows
    spans = [tr for tr in traces if tr["t"] >= 0]
    if spans:
        fig, axes = plt.subplots(1, len(spans), figsize=(12, 3.5), sharey=True)
        for axi, tr in zip(np.atleast_1d(axes), spans, strict=True):
            a = unpack_array(tr["rows"])
            vab, vbc = np.array([bldc.line_voltages(th, uu) for th, uu in zip(a[:, 1], a[:, 4], strict=True)]).T
            axi.plot(a[:, 0], vab, lw=0.7, label="Vab")
            axi.plot(a[:, 0], vbc, lw=0.7, label="Vbc")
            axi.plot(a[:, 0], -vab - vbc, lw=0.7, label="Vca")
            axi.set_xlabel("t (s)")
            axi.set_title(f"from {tr['t']:g} s")
        np.atleast_1d(axes)[0].set_ylabel("V")
        np.atleast_1d(axes)[0].legend(fontsize=7)
        save_as(fig, "phase_voltages.png")
    if cycles:
        save_as(gains_figure(t_c, np.array([c["gains"] for c in cycles])), "gains.png")
        th = np.array([c["theta"] for c in cycles])
        true = _true_theta(run, t_c)
        fig, axes = plt.subplots(4, 2, figsize=(10, 9), sharex=True)
        for i, axi in enumerate(axes.flat[:7]):
            axi.plot(t_c, th[:, i], lw=0.7, label="identified")
            axi.plot(t_c, true[:, i], "k--", lw=0.8, label="true")
            axi.set_title(bldc.THETA_NAMES[i], fontsize=9)
        axes.flat[0].legend(fontsize=7)
        axes.flat[7].axis("off")
        save_as(fig, "parameters.png")
        us = np.array([c["id_us"] + c["pred_us"] for c in cycles])
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.hist(us, bins=50)
        ax.axvline(BUDGET_US, color="r", ls="--", label="5 ms budget")
        ax.set_xlabel("tuning cycle (us)")
        ax.set_ylabel("cycles")
        ax.legend()
        save_as(fig, "latency.png")


def _cell(v) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def axes_table(axes: list[dict]) -> list[str]:
    """The Markdown table of a multi-axis summary's `axes`: one row per node (ISE, ISE after
    start-up where the summary has it, cycles, deadline misses, late effects, lost frames; a node
    that left the run says why), and their sums."""
    cols = [("ise", "ISE (rad^2/s)"), ("ise_after_startup", "ISE after start-up"), ("cycles", "cycles"),
            ("deadline_misses", "deadline misses"), ("late_effects", "late effects"), ("lost_frames", "lost frames")]
    if not any("ise_after_startup" in a for a in axes):
        cols.pop(1)
    rows = [{**a, "lost_frames": (a.get("frames") or {}).get("lost")} for a in axes]
    sums = {k: sum(r[k] for r in rows) if all(isinstance(r.get(k), int | float) for r in rows) else None
            for k, _h in cols}
    lines = ["| node | " + " | ".join(h for _k, h in cols) + " |", "|---|" + "---|" * len(cols)]
    for node, r in [(r.get("node_id"), r) for r in rows] + [("all", sums)]:
        note = f" (left the run: {r['lost']})" if r.get("lost") else ""
        lines.append(f"| {node} | " + " | ".join(_cell(r.get(k)) for k, _h in cols) + " |" + note)
    return lines


def report(log: Log, out_dir: str | Path) -> dict:
    """The plots and summary.md of a record. A record of several axes: one set of plots per axis
    (speed_node1.png, gains_node1.png, ..., each titled with its node id and scenario), the load
    of the whole bus, and in summary.md a table of every axis (ISE, ISE after start-up, cycles,
    deadline misses, late effects, lost frames) from the summary's `axes`."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = log.first("/config") or {}
    cycles = log.topic("/tuner/cycles")
    traces = log.topic("/plant/trace")
    summary = log.first("/summary") or {}
    faults = log.topic("/faults")
    files = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)

    nodes = nodes_of(log)
    several = len(nodes) > 1
    if several:
        default = cfg.get("node_id", nodes[0])
        for n in nodes:
            run = run_config_of(log, n)
            mine = [c for c in cycles if (default if c.get("node") is None else c["node"]) == n]
            _axis_plots(run, mine, [], [e for e in faults if P.split_id(e["id"])[0] == n], save,
                        suffix=f"_node{n}", title=f"node {n} ({run['scenario'].get('name', '')})".replace(" ()", ""))
    else:
        _axis_plots(run_config_of(log), cycles, traces, faults, save)
    frames = log.topic("/can/frames")
    if frames:
        bitrate = cfg.get("link", {}).get("bitrate", 1e6)
        data_bitrate = cfg.get("link", {}).get("data_bitrate")   # (CAN FD: the data phase's)
        ts = np.array([f["timestamp"] for f in frames])
        busy = np.array([frame_time_s(len(m.data), bitrate, extended=m.is_extended_id, fd=m.is_fd,
                                      data_bitrate=data_bitrate) for m in map(_msg, frames)])
        # frames carry wall-clock stamps: map them linearly onto the run's simulated time
        sim_s = float(summary.get("sim_s") or 0.0) or (ts.max() - ts.min())
        t_sim = (ts - ts.min()) * sim_s / max(ts.max() - ts.min(), 1e-9)
        width = sim_s / 30
        edges = np.arange(0.0, sim_s + width, width)
        load, _ = np.histogram(t_sim, bins=edges, weights=busy)
        fig, ax = plt.subplots(figsize=(9, 3.5))
        ax.step(edges[:-1], 100 * load / width, where="post", label="worst-case stuffing")
        ax.axhline(50, color="r", ls="--", label="50 % limit")
        ax.set_ylim(0, max(60, 110 * load.max() / width))
        ax.set_xlabel("simulated time (s)")
        ax.set_ylabel(f"bus load at {bitrate / 1e6:g} Mbit/s (%)" if not data_bitrate or data_bitrate == bitrate
                      else f"bus load at {bitrate / 1e6:g}/{data_bitrate / 1e6:g} Mbit/s (%)")
        ax.legend()
        save(fig, "bus_load.png")
    md = ["# Run report", "", f"record: `{log.path}`" + (" (truncated)" if log.truncated else ""), ""]
    for k in ("ise", "ise_after_startup", "cycles", "deadline_misses", "bus_load_pct", "wall_s", "sim_s"):
        if k in summary:
            md.append(f"- {k}: {summary[k]}")
    if "cycle_us" in summary:
        md.append(f"- cycle_us: {json.dumps(summary['cycle_us'])}")
    for k in ("incomplete_windows", "faults"):
        if summary.get(k):
            md.append(f"- {k}: {json.dumps(summary[k])}")
    if several and summary.get("axes"):
        md += ["", *axes_table(summary["axes"])]
    md += ["", *[f"![{f}]({f})" for f in files]]
    (out / "summary.md").write_text("\n".join(md) + "\n")
    files.append("summary.md")
    return {"out": str(out), "files": files}
