"""The Foxglove layout shipped with the project (docs/foxglove/hil-bench.json), built with
foxglove-sdk's typed layouts (foxglove.layouts), so that every panel names a channel and field
the record has (tests/test_layout.py checks each path against hil.record.schemas).

    python -m hil.record.layout docs/foxglove/hil-bench.json     # rewrite it after a schema change
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

LAYOUT_FILE = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "hil-bench.json"
THETA_ELECTRICAL = ("ke_L", "R_L", "inv_L")
THETA_MECHANICAL = ("b0_J", "km_J", "inv_J", "tau_L")


def _plot(title: str, series: list[tuple[str, str]], min_y: float | None = None):
    import foxglove.layouts as fl

    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label) for path, label in series],
        show_legend=True, legend_display="top", min_y_value=min_y, is_synced=True))


def build():
    """The layout: speed against reference, speed error, gains, identified parameters, cycle time
    against the allowance, bus load, and the log."""
    import foxglove.layouts as fl

    def split(direction, *items):
        return fl.SplitContainer(direction=direction, items=[fl.SplitItem(proportion=p, content=c) for p, c in items])

    speed = _plot("Speed and reference (rad/s)", [("/plant/truth.w", "w"), ("/plant/truth.ref", "ref")])
    error = _plot("Speed error ref - w (rad/s)", [("/plant/truth.err", "error")])
    gains = _plot("Gains", [("/tuner/cycles.kp", "kp (V s/rad)"), ("/tuner/cycles.ki", "ki (V/rad)")], 0.0)
    theta = fl.TabContainer(tabs=[
        fl.TabItem(title="Theta: electrical", content=_plot(
            "Identified Theta, electrical", [(f"/tuner/cycles.theta_by_name.{n}", n) for n in THETA_ELECTRICAL])),
        fl.TabItem(title="Theta: mechanical", content=_plot(
            "Identified Theta, mechanical", [(f"/tuner/cycles.theta_by_name.{n}", n) for n in THETA_MECHANICAL])),
    ])
    cycle = _plot("Tuner cycle and answer (us)", [("/tuner/cycles.cycle_us", "cycle"),
                                                  ("/tuner/cycles.answer_us", "answer"),
                                                  ("/tuner/cycles.allowance_us", "host allowance")], 0.0)
    load = _plot("Bus load (%)", [("/bus/load.load_pct", "load")], 0.0)
    log = fl.LogPanel(title="Log", config=fl.LogConfig(topic_to_render="/log", min_log_level=2))
    return fl.Layout(content=split(
        "column",
        (2, split("row", (2, speed), (1, error))),
        (2, split("row", (1, gains), (1, theta))),
        (2, split("row", (1, cycle), (1, load), (2, log))),
    ))


def layout_json() -> str:
    """The layout as the shipped file holds it (indented, one trailing newline)."""
    return json.dumps(json.loads(build().to_json()), indent=2) + "\n"


def paths(node=None) -> list[str]:
    """Every message path the layout's panels read (plots' series, the log's topic)."""
    node = json.loads(layout_json()) if node is None else node
    found = []
    if isinstance(node, dict):
        if "value" in node and isinstance(node["value"], str) and node["value"].startswith("/"):
            found.append(node["value"])
        if isinstance(node.get("topicToRender"), str):
            found.append(node["topicToRender"])
        for v in node.values():
            found += paths(v)
    elif isinstance(node, list):
        for v in node:
            found += paths(v)
    return found


if __name__ == "__main__":
    ap = argparse.ArgumentParser(prog="python -m hil.record.layout",
                                 description="Write the Foxglove layout of hil-bench's records (the panels "
                                             "README.md lists) as JSON.")
    ap.add_argument("out", nargs="?", type=Path, default=LAYOUT_FILE, help=f"the file to write (default {LAYOUT_FILE})")
    out = ap.parse_args().out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(layout_json())
    print(f"wrote {out}")
