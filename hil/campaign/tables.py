"""Tables 4-9 of paper 000 as Markdown and CSV, laid out like the paper's, and the campaign's plots."""

from __future__ import annotations

import csv
import io
from pathlib import Path

DISPLAY = {"catscg": "CATSCG", "ode": "ATCB/ODE", "oga": "ATCB/OGA", "opso": "ATCB/OPSO", "fixed": "fixed PI",
           "fixed-commissioned": "fixed (commissioned)", "fixed-oracle": "fixed (oracle)"}
COND = {"noc": "NOC", "doc": "DOC"}

# Paper 000, section 4.2: the printed values, for the side-by-side tables.
PAPER = {
    "table4": {  # mean, std, min, max
        "noc": {"catscg": (25.0690, 0.5515, 24.7177, 26.7540), "ode": (25.7099, 0.6303, 24.8184, 26.5760),
                "oga": (25.6657, 0.6827, 24.7470, 26.4691), "opso": (26.1632, 0.4290, 24.8573, 26.9761)},
        "doc": {"catscg": (28.2791, 1.0214, 27.3197, 31.3868), "ode": (28.7739, 0.9620, 27.2317, 30.6307),
                "oga": (28.8977, 0.8481, 27.1414, 30.0556), "opso": (29.5448, 0.6452, 27.7060, 30.9074)},
    },
    "table5": {  # (first, second): R+, R-, p
        "noc": {("catscg", "ode"): (390, 75, 0.0007), ("catscg", "oga"): (359, 106, 0.0081),
                ("catscg", "opso"): (451, 14, 2.0489e-7), ("ode", "oga"): (222, 243, 0.8393),
                ("ode", "opso"): (377, 88, 0.0021), ("oga", "opso"): (375, 90, 0.0025)},
        "doc": {("catscg", "ode"): (330, 135, 0.0449), ("catscg", "oga"): (342, 123, 0.0234),
                ("catscg", "opso"): (434, 31, 4.4219e-6), ("ode", "oga"): (239, 226, 0.9032),
                ("ode", "opso"): (400, 65, 0.0002), ("oga", "opso"): (423, 42, 2.0798e-5)},
    },
    "table6": {"catscg": (3, 3), "ode": (1, 1), "oga": (1, 1), "opso": (0, 0)},
    "table7": {  # ranks, statistic, p
        "noc": ({"catscg": 1.667, "ode": 2.667, "oga": 2.4, "opso": 3.267}, 23.76, 2.8034e-5),
        "doc": ({"catscg": 1.9, "ode": 2.467, "oga": 2.267, "opso": 3.367}, 21.0, 1.0528e-4),
    },
    "table8": {  # (first, second): unadjusted, Holm, Shaffer, Bergmann, z
        "noc": {("catscg", "ode"): (2.6998e-3, 1.3499e-2, 8.0994e-3, 8.0994e-3, -3.0),
                ("catscg", "oga"): (2.7807e-2, 8.3421e-2, 8.3421e-2, 5.5614e-2, -2.2),
                ("catscg", "opso"): (1.5867e-6, 9.5199e-6, 9.5199e-6, 9.5199e-6, -4.8),
                ("ode", "oga"): (4.2371e-1, 4.2371e-1, 4.2371e-1, 4.2371e-1, 0.8),
                ("ode", "opso"): (7.1861e-2, 1.4372e-1, 1.4372e-1, 7.1861e-2, -1.8),
                ("oga", "opso"): (9.3224e-3, 3.7290e-2, 2.7967e-2, 2.7967e-2, -2.6)},
        "doc": {("catscg", "ode"): (8.9131e-2, 2.6739e-1, 2.6739e-1, 2.6739e-1, -1.7),
                ("catscg", "oga"): (2.7133e-1, 5.4266e-1, 5.4266e-1, 2.7133e-1, -1.1),
                ("catscg", "opso"): (1.0825e-5, 6.4951e-5, 6.4951e-5, 6.4951e-5, -4.4),
                ("ode", "oga"): (5.4851e-1, 5.4851e-1, 5.4851e-1, 5.4851e-1, 0.6),
                ("ode", "opso"): (6.9339e-3, 2.7736e-2, 2.0802e-2, 1.3868e-2, -2.7),
                ("oga", "opso"): (9.6685e-4, 4.8342e-3, 2.9005e-3, 2.9005e-3, -3.3)},
    },
    "table9": {"catscg": (9, 4), "ode": (0, 4), "oga": (4, 4), "opso": (0, 0)},
}


def _n(s: str) -> str:
    return DISPLAY.get(s, s)


def _c(c: str) -> str:
    return COND.get(c, c)


def _p(p: float) -> str:
    return f"{p:.4f}" if p >= 1e-3 else f"{p:.4e}"


def _bold(text: str, on: bool) -> str:
    return f"**{text}**" if on else text


def _md(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return "\n".join(out)


def _paper_pair(table: dict, cond: str, a: str, b: str):
    return table.get(cond, {}).get((a, b))


def table_rows(tables: dict, names: list[str], alpha: float, paper: bool) -> dict:
    """{table id: (title, header, rows)}: the paper's Tables 4-9 (rows as display strings)."""
    out = {}
    conds = list(tables["descriptive"])
    # Table 4: best (lowest) of each column in bold, per condition
    header = ["Cond.", "Strategy", "Mean (ISE)", "STD (ISE)", "Min (ISE)", "Max (ISE)"]
    if paper:
        header += ["Mean (paper)", "STD (paper)", "Min (paper)", "Max (paper)"]
    rows = []
    for cond in conds:
        d = tables["descriptive"][cond]
        best = {f: min(d[s][f] for s in names) for f in ("mean", "std", "min", "max")}
        for i, s in enumerate(names):
            row = [_c(cond) if i == 0 else "", _n(s)]
            row += [_bold(f"{d[s][f]:.4f}", d[s][f] == best[f]) for f in ("mean", "std", "min", "max")]
            if paper:
                pv = PAPER["table4"].get(cond, {}).get(s)
                row += [f"{x:.4f}" for x in pv] if pv else ["-"] * 4
            rows.append(row)
    out["table4"] = ("Table 4. Descriptive statistical results (ISE, rad^2/s).", header, rows)
    if tables["wilcoxon"]:
        header = ["Cond.", "Test", "R+", "R-", "p-Value"] + (["R+ (paper)", "R- (paper)", "p (paper)"] if paper else [])
        rows = []
        for cond in conds:
            for i, r in enumerate(tables["wilcoxon"].get(cond, [])):
                row = [_c(cond) if i == 0 else "", f"{_n(r['first'])} vs. {_n(r['second'])}",
                       f"{r['r_plus']:g}", f"{r['r_minus']:g}", _bold(_p(r["p"]), r["p"] <= alpha)]
                if paper:
                    pv = _paper_pair(PAPER["table5"], cond, r["first"], r["second"])
                    row += [f"{pv[0]}", f"{pv[1]}", _p(pv[2])] if pv else ["-"] * 3
                rows.append(row)
        out["table5"] = ("Table 5. Pairwise Wilcoxon signed-rank tests (two-sided) over the ISE.", header, rows)
        out["table6"] = (f"Table 6. Summary of the pairwise Wilcoxon tests (wins at p <= {alpha:g}).",
                         *_wins_rows(tables["wilcoxon_wins"], names, conds, PAPER["table6"] if paper else None))
    if tables["friedman"]:
        header = ["Cond.", "Strategy", "Rank", "Statistic", "p-Value"]
        header += ["Rank (paper)", "Statistic (paper)", "p (paper)"] if paper else []
        rows = []
        for cond in conds:
            fr = tables["friedman"][cond]
            best = min(fr["ranks"].values())
            pp = PAPER["table7"].get(cond)
            for i, s in enumerate(names):
                row = [_c(cond) if i == 0 else "", _bold(_n(s), fr["ranks"][s] == best), f"{fr['ranks'][s]:.3f}",
                       f"{fr['statistic']:.4g}" if i == 0 else "", _p(fr["p"]) if i == 0 else ""]
                if paper:
                    row += [f"{pp[0][s]:g}" if pp and s in pp[0] else "-",
                            f"{pp[1]:g}" if pp and i == 0 else "", _p(pp[2]) if pp and i == 0 else ""]
                rows.append(row)
        out["table7"] = ("Table 7. Multi-comparative Friedman test over the ISE.", header, rows)
        header = ["Cond.", "Test", "Unadjusted", "Holm", "Shaffer", "Bergmann", "z"]
        header += ["Unadj. (paper)", "Bergmann (paper)", "z (paper)"] if paper else []
        rows = []
        for cond in conds:
            for i, r in enumerate(tables["posthoc"].get(cond, [])):
                row = [_c(cond) if i == 0 else "", f"{_n(r['first'])} vs. {_n(r['second'])}"]
                row += [_bold(f"{r[m]:.4e}", r[m] <= alpha) for m in ("unadjusted", "holm", "shaffer", "bergmann")]
                row.append(f"{r['z']:.3g}")
                if paper:
                    pv = _paper_pair(PAPER["table8"], cond, r["first"], r["second"])
                    row += [f"{pv[0]:.4e}", f"{pv[3]:.4e}", f"{pv[4]:g}"] if pv else ["-"] * 3
                rows.append(row)
        out["table8"] = ("Table 8. Post-hoc Friedman tests: unadjusted p and its Holm, Shaffer and Bergmann-Hommel "
                         "adjustments.", header, rows)
        out["table9"] = (f"Table 9. Summary of the post-hoc Friedman tests (wins at p <= {alpha:g}, one per p column).",
                         *_wins_rows(tables["posthoc_wins"], names, conds, PAPER["table9"] if paper else None))
    return out


def _wins_rows(w: dict, names: list[str], conds: list[str], paper: dict | None):
    header = ["Strategy"] + [f"Wins under {_c(c)}" for c in conds] + ["Total Wins"]
    if paper:
        header += ["Total (paper)"]
    totals = {s: sum(w.get(c, {}).get(s, 0) for c in conds) for s in names}
    best = max(totals.values()) if totals else 0
    rows = []
    for s in names:
        row = [_bold(_n(s), totals[s] == best and best > 0)] + [w.get(c, {}).get(s, 0) for c in conds] + [totals[s]]
        if paper:
            row.append(sum(paper[s]) if s in paper else "-")
        rows.append(row)
    return header, rows


def markdown(tables: dict, names: list[str], alpha: float, paper: bool = False) -> str:
    parts = []
    for title, header, rows in table_rows(tables, names, alpha, paper).values():
        parts.append(f"{title}\n\n{_md(header, rows)}\n")
    after = after_startup_rows(tables, names)
    if after:
        parts.insert(1, f"{after[0]}\n\n{_md(after[1], after[2])}\n")
    return "\n".join(parts)


def after_startup_rows(tables: dict, names: list[str]):
    """(title, header, rows) of the ISE after start-up (from first_tuning_s + period_s on: what the
    tuner controls) per condition and strategy, beside the whole ISE's mean; None without it."""
    after = tables.get("after_startup") or {}
    if not after:
        return None
    header = ["Cond.", "Strategy", "Mean (after start-up)", "STD", "Min", "Max", "Mean (ISE)"]
    rows = []
    for cond, d in after.items():
        best = {f: min(d[s][f] for s in names) for f in ("mean", "std", "min", "max")}
        whole = tables["descriptive"].get(cond, {})
        for i, s in enumerate(names):
            row = [_c(cond) if i == 0 else "", _n(s)]
            row += [_bold(f"{d[s][f]:.4f}", d[s][f] == best[f]) for f in ("mean", "std", "min", "max")]
            row.append(f"{whole[s]['mean']:.4f}" if s in whole else "-")
            rows.append(row)
    return ("ISE after start-up (rad^2/s, from the end of the first tuning period on: what the tuner controls).",
            header, rows)


def write_after_startup_csv(tables: dict, names: list[str], out_dir: Path) -> list[str]:
    """ise_after_startup.csv: the rows of after_startup_rows without emphasis; [] without them."""
    after = after_startup_rows(tables, names)
    if after is None:
        return []
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(after[1])
    last = ""
    for r in after[2]:
        r = [str(x).replace("**", "") for x in r]
        last = r[0] = r[0] or last
        w.writerow(r)
    (out_dir / "ise_after_startup.csv").write_text(buf.getvalue())
    return ["ise_after_startup.csv"]


def after_startup_tests_rows(tests: dict, alpha: float):
    """(header, rows) of each strategy against each fixed baseline per condition: means of the ISE
    after start-up, their ratio, and the Wilcoxon signed-rank test paired by seed."""
    header = ["Cond.", "Strategy", "Baseline (kp, ki)", "Mean", "Baseline mean", "Ratio", "R+", "R-", "p-value",
              f"Wins (alpha {alpha:g})"]
    rows = []
    for cond, rs in tests.items():
        for i, r in enumerate(rs):
            g = r.get("gains")
            rows.append([_c(cond) if i == 0 else "", _n(r["strategy"]),
                         _n(r["baseline"]) + (f" ({g[0]:g}, {g[1]:g})" if g else ""), f"{r['mean']:.4f}",
                         f"{r['baseline_mean']:.4f}", _bold(f"{r['ratio']:.2f}x", r["ratio"] <= 1.0),
                         f"{r['r_plus']:g}", f"{r['r_minus']:g}", _p(r["p"]),
                         "-" if r["winner"] is None else _n(r["winner"])])
    return header, rows


def after_startup_tests_md(tests: dict, alpha: float) -> str:
    header, rows = after_startup_tests_rows(tests, alpha)
    return ("Against the fixed baselines: ISE after start-up (rad^2/s), means over the seeds, ratio to the "
            "baseline's mean (bold: at most 1.0x), Wilcoxon signed-rank test paired by seed (R+ ranks where "
            "the strategy is lower).\n\n" + _md(header, rows) + "\n")


def write_after_startup_tests_csv(tests: dict, out_dir: Path) -> list[str]:
    header, rows = after_startup_tests_rows(tests, 0.05)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header[:-1])
    last = ""
    for r in rows:
        r = [str(x).replace("**", "") for x in r[:-1]]
        last = r[0] = r[0] or last
        w.writerow(r)
    (out_dir / "after_startup_tests.csv").write_text(buf.getvalue())
    return ["after_startup_tests.csv"]


def write_csv(tables: dict, names: list[str], alpha: float, out_dir: Path) -> list[str]:
    """table4.csv ... table9.csv, the same rows as the Markdown without emphasis."""
    files = []
    for tid, (_title, header, rows) in table_rows(tables, names, alpha, paper=False).items():
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(header)
        last = ""
        for r in rows:
            r = [str(x).replace("**", "") for x in r]
            if tid not in ("table6", "table9"):
                last = r[0] = r[0] or last
            w.writerow(r)
        (out_dir / f"{tid}.csv").write_text(buf.getvalue())
        files.append(f"{tid}.csv")
    return files


# ------------------------------------------------------------------------------ plots

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def boxplot(groups: dict, names: list[str], path: Path, baseline: dict | None = None, what: str = "ISE",
            log: bool = False) -> None:
    """`what` per strategy, one panel per condition (matrix[run, strategy]); the best fixed gains as a
    line; log: a logarithmic axis (conditions whose values span decades)."""
    plt = _plt()
    conds = list(groups)
    fig, axes = plt.subplots(1, len(conds), figsize=(4.5 * len(conds), 4.2), squeeze=False)
    for ax, cond in zip(axes[0], conds, strict=True):
        m = groups[cond]
        ax.boxplot([m[:, j] for j in range(len(names))], tick_labels=[_n(s) for s in names])
        if baseline and cond in baseline:
            b = baseline[cond]
            ax.axhline(b["ise"], color="tab:red", ls="--", lw=1,
                       label=f"best fixed PI (kp {b['kp']:g}, ki {b['ki']:g})")
            ax.legend(fontsize=8)
        ax.set_title(f"{_c(cond)}: {what} over {m.shape[0]} runs", fontsize=10)
        ax.set_ylabel(f"{what} (rad$^2$/s)")
        if log:
            ax.set_yscale("log")
        ax.tick_params(axis="x", labelrotation=20)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sweep_plot(points: list[dict], path: Path, baseline: dict | None = None) -> None:
    """Mean ISE (+- std over seeds) against each swept axis, one line per condition and strategy."""
    plt = _plt()
    axes_names = sorted({p["axis"] for p in points if p["axis"]})
    if not axes_names:
        return
    fig, axes = plt.subplots(1, len(axes_names), figsize=(5.5 * len(axes_names), 4.2), squeeze=False)
    colors = {"noc": "tab:blue", "doc": "tab:orange"}
    for ax, axis in zip(axes[0], axes_names, strict=True):
        pts = [p for p in points if p["axis"] == axis]
        for cond, strat in sorted({(p["condition"], p["strategy"]) for p in pts}):
            line = sorted((p for p in pts if p["condition"] == cond and p["strategy"] == strat),
                          key=lambda p: p["value"])
            x = [p["value"] * 1e3 for p in line]
            ax.errorbar(x, [p["mean"] for p in line], yerr=[p["std"] for p in line], marker="o", capsize=3,
                        color=colors.get(cond), label=f"{_n(strat)} {_c(cond)}")
        if baseline:
            for cond, b in baseline.items():
                ax.axhline(b["ise"], color=colors.get(cond), ls="--", lw=1,
                           label=f"best fixed PI {_c(cond)} ({b['ise']:.2f})")
        ax.set_xscale("log")
        ax.set_xlabel(f"{axis.replace('_s', '')} (ms)")
        ax.set_ylabel("ISE (rad$^2$/s)")
        ax.set_title(f"ISE against tuner.{axis}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def speed_plot(traces: dict, path: Path, cond: str) -> None:
    """Speed of an adaptive and a fixed-gain run on the same axes (traces {label: (t, w, ref, ise
    after start-up)}): the whole run, and below it the error over 65 ms around
    each event of the scenarios (load on at 0.5 s, reference steps at 1 and 2 s, the payload at 1.5 s,
    load off at 2.5 s)."""

    plt = _plt()
    fig = plt.figure(figsize=(13, 6.5))
    zooms = (0.5, 1.0, 1.5, 2.0, 2.5)   # load on, reference step, payload, reference step, load off
    gs = fig.add_gridspec(2, len(zooms), height_ratios=[1.2, 1])
    top = fig.add_subplot(gs[0, :])
    first = next(iter(traces.values()))
    t0, ref0 = first[0], first[2]
    colors = ["tab:blue", "tab:orange"]
    top.plot(t0, ref0, "k--", lw=1, label="reference")
    for (label, (t, w, _ref, after)), col in zip(traces.items(), colors, strict=False):
        top.plot(t, w, lw=0.9, color=col, label=f"{label}: ISE after start-up {after:.3f}")
    top.set_xlabel("t (s)")
    top.set_ylabel("speed (rad/s)")
    top.set_title(f"{_c(cond)}: speed, seed 1", fontsize=10)
    top.legend(fontsize=8, loc="lower right")   # the speeds sit at 100-150 rad/s: nothing below but t = 0
    top.grid(alpha=0.3)
    for k, ts in enumerate(zooms):
        ax = fig.add_subplot(gs[1, k])
        for (_label, (t, w, ref, _a)), col in zip(traces.items(), colors, strict=False):
            m = (t >= ts - 0.005) & (t <= ts + 0.06)
            ax.plot(t[m] * 1e3, ref[m] - w[m], lw=0.9, color=col)
        ax.set_title(f"error from {ts:g} s", fontsize=9)
        ax.set_xlabel("t (ms)", fontsize=8)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.set_ylabel("ref - speed (rad/s)")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
