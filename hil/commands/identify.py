"""Identify the DC motor parameters from a 240 V step (paper 001, section 3) with COA / R-COA / GA / SA.

The record is the true plant's response (configs/motors/<motor>.yaml, Table 16) sampled as in
configs/identify/dc-step.yaml, or a CSV given with --record (t_s, ia_A, w_rad_s; a first row at
t = 0 is the initial state). Reports the parameters, total_error (eq. 23, and per sample),
param_error (eq. 24), loops (per carrier wave for COA / R-COA) and wall_s.

Examples:
  hil identify --motor dc --optimizer rcoa --seed 1 --json
  hil identify --case electrical --optimizer coa           # Table 18: Ra, La only
  hil identify --case mechanical                           # Table 19: Bm, J only
  hil identify --motor dc-no-load --case joint --kb 0.5    # Table 20: TL = 0, the other five
  hil identify --noise-std 2 --kb 0.3                      # Table 21: noisy speed, lower weight
  hil identify --range-scale 4                             # Table 24: quadrupled search box
  hil identify --optimizer ga --runs 10 --json             # seeds SEED..SEED+9, means
"""

from __future__ import annotations

import argparse

import numpy as np

from hil.commands.common import emit

HELP = "identify the DC motor's Ra, La, Bm, J, K, TL from a voltage step (eq. 23) and report eq. 24"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="identification settings (default configs/identify/dc-step.yaml)")
    p.add_argument("--motor", metavar="NAME", help="DC motor config name or path (default: the settings' motor)")
    p.add_argument("--optimizer", default="rcoa", metavar="NAME", help="rcoa, coa, grcoa, ga or sa (default rcoa)")
    p.add_argument("--case", default="full", choices=("full", "electrical", "mechanical", "joint"),
                   help="parameters to fit: all six, Ra and La (Table 18), Bm and J (Table 19), or all but "
                        "TL (Table 20, with --motor dc-no-load)")
    p.add_argument("--seed", type=int, default=1, help="seed of the optimiser and of the noise (default 1)")
    p.add_argument("--runs", type=int, default=1, metavar="N", help="run seeds SEED..SEED+N-1 and average")
    p.add_argument("--record", metavar="CSV", help="identify from this record instead of the simulated plant")
    b = p.add_argument_group("through the bus")
    b.add_argument("--bench", metavar="BENCH.yaml", nargs="?", const="configs/bench/identify-dc-virtual.yaml",
                   help="run the step test on a drive over CAN (default configs/bench/identify-dc-virtual.yaml) "
                        "and identify from what it sent")
    b.add_argument("--spawn-drive", action="store_true", help="with --bench: start the drive emulator too")
    b.add_argument("--bench-set", dest="bench_sets", action="append", default=[], metavar="PATH=VALUE",
                   help="with --bench: override a bench field, e.g. link.quantization=exact")
    p.add_argument("--noise-std", type=float, metavar="RAD_S", help="Gaussian noise on the recorded speed (Table 21)")
    p.add_argument("--ka", type=float, help="weight of the current error in eq. 23 (default 1)")
    p.add_argument("--kb", type=float, help="weight of the speed error in eq. 23 (default 1)")
    p.add_argument("--range-scale", type=float, metavar="S",
                   help="search box hi = lo + S (hi - lo): 1 Table 17, 2 / 4 Table 24")
    c = p.add_argument_group("COA / R-COA overrides")
    c.add_argument("--map", dest="maps", action="append", metavar="NAME", help="map per wave (repeatable)")
    for k in ("K1", "K2", "K3"):
        c.add_argument(f"--{k}", type=int, help=f"stall criterion {k}")
    c.add_argument("--eps", type=float, help="second-wave shrink fraction (eq. 12)")
    c.add_argument("--delta", type=float, help="third-wave shrink fraction (eq. 14)")
    p.add_argument("--max-evals", type=int, help="evaluation budget (0: none)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _settings(args) -> dict:
    from hil.runs.identify import load_settings, validate_settings

    s = load_settings(args.config)
    raw = {k: v for k, v in s.items()}
    raw["weights"] = dict(s["weights"])
    raw["noise"] = dict(s["noise"])
    if args.motor:
        raw["motor"] = args.motor
    if args.ka is not None:
        raw["weights"]["ka"] = args.ka
    if args.kb is not None:
        raw["weights"]["kb"] = args.kb
    if args.noise_std is not None:
        raw["noise"]["speed_std_rad_s"] = args.noise_std
    if args.range_scale is not None:
        raw["range_scale"] = args.range_scale
    return validate_settings(raw, "--options")


def _overrides(args) -> dict:
    o = {"maps": args.maps, "K1": args.K1, "K2": args.K2, "K3": args.K3, "eps": args.eps, "delta": args.delta}
    o = {k: v for k, v in o.items() if v is not None}
    if o and args.optimizer not in ("rcoa", "coa", "grcoa"):
        raise ValueError(f"{', '.join('--' + k for k in o)} only apply to rcoa, coa, grcoa")
    if args.max_evals is not None:
        if args.max_evals < 0:
            raise ValueError(f"--max-evals must be >= 0, got {args.max_evals}")
        o["max_evals"] = args.max_evals
    return o


def run(args: argparse.Namespace) -> int:
    from hil.runs.identify import OPTIMIZER_NAMES, bench_record, identify, load_motor, read_record

    if args.optimizer not in OPTIMIZER_NAMES:
        raise ValueError(f"unknown optimizer {args.optimizer!r}; known: {', '.join(OPTIMIZER_NAMES)}")
    if args.runs < 1:
        raise ValueError(f"--runs must be >= 1, got {args.runs}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    settings = _settings(args)
    motor = load_motor(settings["motor"])
    overrides = _overrides(args)
    record = read_record(args.record) if args.record else None
    bench_info = None
    if args.bench:
        record, bench_info = bench_record(args.bench, args.bench_sets, settings["voltage_V"], spawn=args.spawn_drive)
    runs = [identify(args.optimizer, args.case, s, settings, motor, record, overrides)
            for s in range(args.seed, args.seed + args.runs)]
    if bench_info is not None:
        for r in runs:
            r["bench"] = bench_info
    if args.runs == 1:
        out = runs[0]
        pr = "  ".join(f"{k} {v:.4f}" for k, v in out["params"].items())
        emit(out, args.json, [
            f"dc {out['case']} by {out['optimizer']}, seed {out['seed']}",
            f"  params       {pr}",
            f"  total error  {out['total_error']:.4f} (eq. 23; {out['total_error_per_sample']:.5f} per sample, "
            f"{out['samples']} samples)",
            f"  param error  {out['param_error']:.4f} (eq. 24)",
            f"  loops        {out.get('wave_loops', out['loops'])} ({out['loops']} evaluations, {out['wall_s']:.3f} s)",
        ])
        return 0
    names = list(runs[0]["params"])
    out = {"optimizer": args.optimizer, "case": args.case, "seeds": [r["seed"] for r in runs], "runs": len(runs),
           "params_mean": {k: float(np.mean([r["params"][k] for r in runs])) for k in names},
           "total_error_mean": float(np.mean([r["total_error"] for r in runs])),
           "total_error_per_sample_mean": float(np.mean([r["total_error_per_sample"] for r in runs])),
           "param_error_mean": float(np.mean([r["param_error"] for r in runs])),
           "param_error_per_seed": [r["param_error"] for r in runs],
           "loops_mean": float(np.mean([r["loops"] for r in runs])),
           "wall_s": float(sum(r["wall_s"] for r in runs))}
    emit(out, args.json, [
        f"dc {args.case} by {args.optimizer}: {out['runs']} runs",
        "  params mean  " + "  ".join(f"{k} {v:.4f}" for k, v in out["params_mean"].items()),
        f"  total error mean {out['total_error_mean']:.4f}   param error mean {out['param_error_mean']:.4f}",
        f"  loops mean {out['loops_mean']:.0f}, {out['wall_s']:.3f} s",
    ])
    return 0
