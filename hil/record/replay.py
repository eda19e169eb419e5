"""Re-run every recorded tuner cycle from its recorded inputs and generator states.

The tuner is rebuilt from the recorded config; each cycle starts from the recorded generator
state, elite Theta and elite gains, sees the recorded window, and the reference the host saw
(derived from the recorded scenario). Its gains must equal the recorded ones bit for bit.
"""

from __future__ import annotations

import numpy as np

from hil.bench import reference_profile, tuner_lead
from hil.record.reader import Log
from hil.record.schemas import unpack_array
from hil.tuner.catscg import Catscg


def run_config_of(log: Log) -> dict:
    cfg = _config_of(log)
    return cfg.get("run", cfg)


def _config_of(log: Log) -> dict:
    cfg = log.first("/config")
    if cfg is None:
        raise ValueError(f"{log.path}: no /config record: cannot rebuild the tuner")
    return cfg


def replay(log: Log) -> dict:
    cfg = _config_of(log)
    run = cfg.get("run", cfg)
    lead_s, lead_when = tuner_lead(cfg) if "link" in cfg else (0.0, "always")   # a bench log: as the host ran
    cycles = log.topic("/tuner/cycles")
    if not cycles:
        return {"cycles": 0, "mismatches": 0, "first_mismatch": None}
    tuner = Catscg(run["motor"], run["tuner"], run["seed"], lead_s=lead_s, lead_when=lead_when)
    ref = reference_profile(run["scenario"])
    dt = run["tuner"]["dt_s"]
    mismatches = []
    for i, c in enumerate(cycles):
        tuner.restore(c["state_before"], c["theta_before"], c["gains_before"])
        t = c["step"] * dt + np.arange(tuner.n_ref) * tuner.pred_dt
        out = tuner.cycle(c["step"], unpack_array(c["states"]), unpack_array(c["u"]), ref(t))
        if out.gains != c["gains"] or out.theta != c["theta"]:
            mismatches.append({"index": i, "step": c["step"], "recorded": c["gains"], "replayed": out.gains})
    return {"cycles": len(cycles), "mismatches": len(mismatches),
            "first_mismatch": mismatches[0] if mismatches else None}
