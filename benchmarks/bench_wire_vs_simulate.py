"""ISE of `hil bench` (lockstep, in-process virtual bus) against `hil simulate`, per seed.

What the wire costs the tuner: the realistic link (wire quantisation and the modelled answer
latency, configs/bench/lockstep-virtual.yaml; `default`: gains taking effect at the tuning
instants, the lead predicted in transients) and its parts and alternatives (`on_arrival`: the
window taken at the instant, the gains acting the latency later), against the in-process loop on
the same seeds. A `noise floor` variant re-runs `hil simulate` with the initial kp 2 % off (it acts
for the first 50 us only): how far single seeds move when nothing but the optimisers' path changes.

  python benchmarks/bench_wire_vs_simulate.py                   # seeds 1..30, NOC and DOC, ~6 min
  python benchmarks/bench_wire_vs_simulate.py --seeds 100 --variants default   # ~3 min

Prints one JSON object: per scenario the reference mean ISE and, per variant, the mean ISE, the
difference of the means (%), the single-seed differences (%): smallest, largest, mean and its
standard error.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from multiprocessing import Pool

BENCH = "configs/bench/lockstep-virtual.yaml"
TUNER = "catscg"   # the default tuner (5 ms period horizon)
ARRIVAL = "link.gains_take_effect=on_arrival"
VARIANTS = {   # name -> bench --set overrides (None: hil simulate with these run overrides)
    "default": ["link.quantization=wire", "link.model_latency=true", "link.gains_take_effect=at_instant",
                "link.latency_compensation=transients"],
    "at_instant_uncompensated": ["link.quantization=wire", "link.model_latency=true",
                                 "link.gains_take_effect=at_instant", "link.latency_compensation=none"],
    "wire_latency": ["link.quantization=wire", "link.model_latency=true", "link.latency_compensation=none", ARRIVAL],
    "wire_only": ["link.quantization=wire", "link.model_latency=false"],
    "latency_only": ["link.quantization=exact", "link.model_latency=true", "link.latency_compensation=none",
                     ARRIVAL],
    "wire_latency_compensated": ["link.quantization=wire", "link.model_latency=true",
                                 "link.latency_compensation=always", ARRIVAL],
    "wire_latency_compensated_at_steps": ["link.quantization=wire", "link.model_latency=true",
                                          "link.latency_compensation=reference_changes", ARRIVAL],
    "wire_latency_compensated_transients": ["link.quantization=wire", "link.model_latency=true",
                                            "link.latency_compensation=transients", ARRIVAL],
    "noise_floor": None,
}


def _simulate(seed: int, scenario: str, tuner: str, sets: list[str]) -> float:
    from hil.config import build_run
    from hil.runs.simulate import run_closed_loop

    return run_closed_loop(build_run(None, scenario=scenario, tuner=tuner, seed=seed, sets=sets)).ise


def _bench(seed: int, scenario: str, tuner: str, sets: list[str], config: str = BENCH) -> float:
    from hil.config import load_bench
    from hil.host.axes import run_one
    from hil.host.axis import Host
    from hil.host.drive_process import open_bus
    from hil.runs.bench import spawn_drive

    sets = sets + [f"run.seed={seed}", f"run.scenario={scenario}", f"run.tuner={tuner}"]
    bench = load_bench(config, sets)
    bus = open_bus(bench)
    try:
        host = Host(bench, bus)
        drive, _ = spawn_drive(bench, config, sets, None)
        host.attach()
        host.start()
        run_one(host)
        drive.join(10)
        return host.summary()["ise"]
    finally:
        bus.shutdown()


def _job(job: tuple) -> tuple:
    variant, seed, scenario, tuner, config, extra = job
    key = (variant, seed, scenario)
    if variant == "reference":
        return key, _simulate(seed, scenario, tuner, [])
    if variant == "noise_floor":
        return key, _simulate(seed, scenario, tuner, ["tuner.initial_gains.kp=51"])
    return key, _bench(seed, scenario, tuner, [*VARIANTS[variant], *extra], config)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=30, help="seeds 1..N (default 30)")
    ap.add_argument("--scenarios", default="noc,doc", help="comma-separated (default noc,doc)")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated of {', '.join(VARIANTS)}")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tuner", default=TUNER, help=f"tuner config name (default {TUNER})")
    ap.add_argument("--bench", default=BENCH, help=f"bench config (default {BENCH}: the default tuner's "
                    "realistic host allowance, 0.8 ms)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                    help="extra bench override for every bench variant, e.g. link.host_allowance_s=1.2e-3")
    args = ap.parse_args()
    variants = args.variants.split(",")
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {unknown}; choose from {list(VARIANTS)}")
    scenarios = args.scenarios.split(",")
    jobs = [(v, s, sc, args.tuner, args.bench, tuple(args.sets)) for v in ["reference", *variants] for sc in scenarios
            for s in range(1, args.seeds + 1)]
    ise = {}
    with Pool(args.workers) as pool:
        for i, (job, value) in enumerate(pool.imap_unordered(_job, jobs), 1):
            ise[job] = value
            print(f"\r{i}/{len(jobs)} runs", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    seeds = range(1, args.seeds + 1)
    out = {"seeds": args.seeds, "tuner": args.tuner, "bench": args.bench, "extra_sets": args.sets, "scenarios": {}}
    for sc in scenarios:
        ref = [ise[("reference", s, sc)] for s in seeds]
        row = {"reference_mean_ise": sum(ref) / len(ref), "variants": {}}
        for v in variants:
            val = [ise[(v, s, sc)] for s in seeds]
            diff = [100.0 * (a / b - 1.0) for a, b in zip(val, ref, strict=True)]
            row["variants"][v] = {
                "mean_ise": sum(val) / len(val),
                "mean_diff_pct": 100.0 * (sum(val) / sum(ref) - 1.0),
                "seed_diff_pct_min": min(diff), "seed_diff_pct_max": max(diff),
                "seed_diff_pct_mean": statistics.fmean(diff),
                "seed_diff_pct_sem": statistics.stdev(diff) / len(diff) ** 0.5 if len(diff) > 1 else None,
                "seeds_within_1pct": sum(abs(d) < 1.0 for d in diff),
            }
        out["scenarios"][sc] = row
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
