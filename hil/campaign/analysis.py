"""A campaign's analysis: ISE matrices [seed, strategy] from the run records, the paper's tables,
the after-start-up tests against the fixed baselines, the sweep points, and the best/worst runs."""

from __future__ import annotations

from hil.campaign.jobs import FIXED, Campaign


def matrices(camp: Campaign, recs: list[dict], variant: str, key: str = "ise") -> tuple[dict, dict]:
    """({condition: matrix[seed, strategy]} of the records' `key` (ise, ise_after_startup) over the seeds
    that have every strategy, {condition: seeds})."""
    import numpy as np

    by = {(r["condition"], r.get("name") or r["strategy"], r["seed"]): r[key] for r in recs
          if r["variant"] == variant and r.get(key) is not None}
    groups, seeds = {}, {}
    names = camp.names
    for cond in camp.conditions:
        ok = [s for s in camp.seeds if all((cond, st, s) in by for st in names)]
        if ok:
            groups[cond] = np.array([[by[(cond, st, s)] for st in names] for s in ok])
            seeds[cond] = ok
    return groups, seeds


def analyse(camp: Campaign, recs: list[dict]) -> dict:
    """The paper's tables on the first variant, the sweep points over all variants, the fixed-gain baseline."""
    from hil.campaign import stats

    primary = camp.variants[0]["name"]
    groups, seeds = matrices(camp, recs, primary)
    names = camp.names
    out = {"variant": primary, "seeds": seeds, **stats.paper_tables(groups, names, camp.alpha)}
    # what the tuner controls: the ISE from the end of the first tuning period on (rad^2/s)
    after, _ = matrices(camp, recs, primary, "ise_after_startup")
    out["after_startup"] = {cond: {s: stats.descriptive(m[:, j]) for j, s in enumerate(names)}
                            for cond, m in after.items()}
    if camp.names != camp.strategies:
        # each entry against each fixed baseline, paired by seed: ratio of the means, Wilcoxon
        tests = {}
        for cond, m in after.items():
            rows = []
            for j, s in enumerate(names):
                for fb in FIXED:
                    if s == fb or (s in FIXED and fb != "fixed-commissioned"):
                        continue
                    k = names.index(fb)
                    w = stats.wilcoxon_pair(m[:, j], m[:, k], camp.alpha)
                    w["winner"] = None if w["winner"] is None else (s, fb)[w["winner"]]
                    rows.append({"strategy": s, "baseline": fb, "gains": camp.fixed_gains.get((fb, cond)),
                                 "mean": float(m[:, j].mean()), "baseline_mean": float(m[:, k].mean()),
                                 "ratio": float(m[:, j].mean() / m[:, k].mean()), **w})
            tests[cond] = rows
        out["after_startup_tests"] = tests
    if len(camp.variants) > 1:
        sweep = []
        for v in camp.variants:
            g, _ = matrices(camp, recs, v["name"])
            for cond, m in g.items():
                for j, s in enumerate(camp.strategies):
                    sweep.append({"variant": v["name"], "axis": v["axis"], "value": v["value"], "condition": cond,
                                  "strategy": s, **stats.descriptive(m[:, j])})
        out["sweep"] = sweep
    base = [r for r in recs if r["variant"] == "fixed-grid"]
    if base:
        out["baseline"] = {}
        crit = camp.baseline["criterion"] if camp.baseline else "ise"
        for cond in dict.fromkeys([*camp.conditions, *([camp.baseline["commissioned"]] if camp.baseline
                                                      and camp.baseline["commissioned"] else [])]):
            rows = [r for r in base if r["condition"] == cond and r.get(crit) is not None]
            if rows:
                b = min(rows, key=lambda r: r[crit])
                out["baseline"][cond] = {"kp": b["gains"][0], "ki": b["gains"][1], "ise": b["ise"], "seed": b["seed"],
                                         "ise_after_startup": b.get("ise_after_startup"), "grid_runs": len(rows)}
    return out


def best_worst_jobs(camp: Campaign, recs: list[dict]) -> list[tuple[str, dict]]:
    primary = camp.variants[0]["name"]
    jobs = {j["key"]: j for j in camp.jobs}
    out = []
    for cond in camp.conditions:
        for s in camp.strategies:
            rows = [r for r in recs if r["variant"] == primary and r["condition"] == cond
                    and (r.get("name") or r["strategy"]) == s]
            if not rows:
                continue
            for tag, r in (("best", min(rows, key=lambda r: r["ise"])), ("worst", max(rows, key=lambda r: r["ise"]))):
                out.append((f"{cond}-{s}-{tag}-seed{r['seed']}", jobs[r["key"]]))
    return out
