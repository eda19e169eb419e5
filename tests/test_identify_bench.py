"""hil identify --bench: paper 001's DC step test through the bus, against the in-process record."""

from __future__ import annotations

import json

import numpy as np

from hil.cli import main
from hil.runs.identify import load_motor, load_settings, make_record


def _bench(capsys, *extra):
    assert main(["identify", "--bench", "--spawn-drive", "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_exact_bench_record_is_the_in_process_step_response(capsys, monkeypatch):
    """With float64 samples the drive's open-loop Euler run at its 5 us step is the step response itself."""
    captured = {}
    import hil.runs.identify as ident

    real = ident.identify

    def spy(*a, **k):
        captured["record"] = a[5] if len(a) > 5 else k["record"]
        return real(*a, **k)

    monkeypatch.setattr(ident, "identify", spy)
    out = _bench(capsys, "--bench-set", "link.quantization=exact")
    t, ia, w, x0 = captured["record"]
    settings = dict(load_settings(), plant_dt_s=5e-6)
    t_ref, ia_ref, w_ref = make_record(load_motor("dc"), settings)
    assert np.allclose(t, t_ref, rtol=1e-12, atol=0)
    assert np.array_equal(ia, ia_ref) and np.array_equal(w, w_ref)
    assert x0 == (22.8284, 122.3259)
    assert out["bench"]["lost_frames"] == 0 and out["samples"] == 1000


def test_wire_bench_identifies_within_the_papers_error(capsys):
    """Quantised to the DBC's resolutions (0.08 A, 0.05 rad/s), R-COA still lands near the true motor."""
    out = _bench(capsys)
    assert out["bench"]["quantization"] == "wire" and out["bench"]["windows"] > 90
    assert out["param_error"] < 1.0743   # the paper's R-COA result (Table 22)
    assert abs(out["params"]["K"] - 1.85) < 0.01
