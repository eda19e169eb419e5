"""The fixed-gain baselines: the best gains of the campaign's fixed-gain grid on each condition, and
the fixed-commissioned / fixed-oracle jobs they give over every seed."""

from __future__ import annotations

from hil.campaign.jobs import Campaign, make_job, resolve


def best_grid_gains(camp: Campaign, recs: list[dict]) -> dict:
    """{condition: grid record} of the best fixed gains on each grid condition, by baseline.criterion."""
    crit = camp.baseline["criterion"]
    out = {}
    for r in recs:
        if r["variant"] == "fixed-grid" and r.get(crit) is not None:
            b = out.get(r["condition"])
            if b is None or r[crit] < b[crit]:
                out[r["condition"]] = r
    return out


def fixed_jobs(camp: Campaign, recs: list[dict]) -> list[dict]:
    """The fixed baselines over every seed and condition, from the grid's records: fixed-commissioned
    (the best gains on baseline.commissioned, what an engineer would commission) and fixed-oracle (the
    best gains on each condition, known in advance); [] until the grid of those conditions ran."""
    if not (camp.baseline and camp.baseline["commissioned"]):
        return []
    best = best_grid_gains(camp, recs)
    com = camp.baseline["commissioned"]
    if com not in best or any(c not in best for c in camp.conditions):
        return []
    jobs = []
    variant = camp.variants[0]
    for ci, cond in enumerate(camp.conditions):
        template = resolve(camp, camp.base_dir, cond, camp.seeds[0], camp.sets + variant["sets"],
                            f"fixed baselines, conditions[{ci}] ({cond})")
        for name, g in (("fixed-commissioned", best[com]["gains"]), ("fixed-oracle", best[cond]["gains"])):
            camp.fixed_gains[(name, cond)] = list(g)
            for seed in camp.seeds:
                jobs.append(make_job(camp, dict(template, seed=seed), variant["name"], "fixed", cond, seed, list(g),
                                 name=name))
    return jobs

