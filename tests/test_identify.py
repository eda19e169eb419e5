"""DC motor identification from a voltage step (paper 001 section 3): record, eq. 23, eq. 24, cases, errors."""

import json

import numpy as np
import pytest

from hil.cli import main
from hil.config import ConfigError
from hil.models.dc import steady_state, step_response
from hil.objectives.dc_identification import criterion_of_params
from hil.runs.identify import (
    CASES,
    check_record,
    identify,
    load_motor,
    load_settings,
    make_record,
    pack_context,
    param_error,
    search_box,
    true_params,
    validate_settings,
)

SETTINGS = load_settings()
MOTOR = load_motor("dc")
P_TRUE = true_params(MOTOR)


def same_step(settings=SETTINGS, **kw):
    """Settings whose plant and model share one Euler step, so the true parameters fit exactly."""
    raw = {**settings, "plant_dt_s": settings["model_dt_s"], **kw}
    return validate_settings(raw)


def ctx_for(settings, ia, w, free=CASES["full"], ka=1.0, kb=1.0):
    m = round(settings["sample_dt_s"] / settings["model_dt_s"])
    return pack_context(ia, w, settings["voltage_V"], 22.8284, 122.3259, settings["model_dt_s"], m, P_TRUE, free,
                        ka, kb)


def test_record_is_the_true_plant_step_response():
    t, ia, w = make_record(MOTOR, SETTINGS)
    assert t.shape == (1000,) and t[0] == pytest.approx(1e-3) and t[-1] == pytest.approx(1.0)
    ref = np.empty((100001, 2))
    step_response(P_TRUE, 22.8284, 122.3259, 240.0, 1e-5, 100000, ref)
    assert np.array_equal(ia, ref[100::100, 0]) and np.array_equal(w, ref[100::100, 1])
    ia_ss, w_ss = steady_state(P_TRUE, 240.0)          # section 3.3: 14.8600 A, 124.9103 rad/s
    assert ia_ss == pytest.approx(14.8600, abs=1e-4) and w_ss == pytest.approx(124.9103, abs=1e-4)
    assert ia[-1] == pytest.approx(ia_ss, abs=1e-3) and w[-1] == pytest.approx(w_ss, abs=1e-3)


def test_criterion_is_eq_23():
    s = same_step()
    _t, ia, w = make_record(MOTOR, s)
    assert criterion_of_params(P_TRUE, ctx_for(s, ia, w)) == pytest.approx(0.0, abs=1e-6)
    ia2 = ia.copy()
    ia2[17] += 0.5
    assert criterion_of_params(P_TRUE, ctx_for(s, ia2, w, ka=2.0)) == pytest.approx(1.0, abs=1e-6)
    assert criterion_of_params(P_TRUE, ctx_for(s, ia, w + 1.0, kb=0.3)) == pytest.approx(0.3 * 1000, rel=1e-9)
    bad = P_TRUE.copy()
    bad[1] = 0.0
    assert criterion_of_params(bad, ctx_for(s, ia, w)) == np.inf


def test_param_error_is_eq_24_as_printed():
    # Table 22 last row with La = 0.0337 (the printed 0.3370 is a typo): eq. 24 gives 0.8170, the paper 1.0743
    p = [0.6274, 0.0337, 0.0992, 0.5645, 1.8465, 15.6379]
    assert param_error(p, P_TRUE) == pytest.approx(0.0274 + 100 * 0.0037 + 0.0008 + 10 * 0.0355 + 0.1 * 0.6379)
    k_only = P_TRUE.copy()
    k_only[4] += 1.0
    assert param_error(k_only, P_TRUE) == 0.0   # eq. 24 has no K term


def test_search_boxes_tables_17_and_24():
    lo, hi = search_box(MOTOR)
    assert lo.tolist() == [0.1, 0.01, 0.05, 0.1, 1.0, 10.0] and hi.tolist() == [0.8, 0.05, 0.5, 0.8, 2.0, 20.0]
    _lo, hi4 = search_box(MOTOR, 4)
    assert hi4 == pytest.approx([2.9, 0.17, 1.85, 2.9, 5.0, 50.0])
    with pytest.raises(ValueError, match="range scale"):
        search_box(MOTOR, 0.5)


def test_electrical_and_mechanical_cases():
    e = identify("coa", "electrical", 1, SETTINGS, MOTOR)   # Table 18: Ra, La to <= 1 %
    assert e["free"] == ["Ra", "La"] and e["params"]["K"] == 1.85
    assert abs(e["params"]["Ra"] - 0.6) < 0.006 and abs(e["params"]["La"] - 0.03) < 3e-4
    m = identify("rcoa", "mechanical", 1, SETTINGS, MOTOR)  # Table 19: Bm, J to <= 1.5 %
    assert abs(m["params"]["Bm"] - 0.1) < 1.5e-3 and abs(m["params"]["J"] - 0.6) < 9e-3
    assert len(m["wave_loops"]) == 3 and sum(m["wave_loops"]) == m["loops"]


def test_full_case_beats_the_papers_solution_on_our_record():
    r = identify("rcoa", "full", 1, SETTINGS, MOTOR)
    _t, ia, w = make_record(MOTOR, SETTINGS)
    paper = np.array([0.6274, 0.0337, 0.0992, 0.5645, 1.8465, 15.6379])   # Table 22, final row
    assert r["total_error"] < criterion_of_params(paper, ctx_for(SETTINGS, ia, w))
    assert r["param_error"] < 3.0
    assert r["stages"][0]["total_error"] >= r["stages"][1]["total_error"] >= r["stages"][2]["total_error"]
    assert r["total_error_per_sample"] == pytest.approx(r["total_error"] / 1000)
    assert r == {**identify("rcoa", "full", 1, SETTINGS, MOTOR), "wall_s": r["wall_s"]}   # repeatable


def test_noisy_speed_record():
    noisy = validate_settings({**SETTINGS, "noise": {"speed_std_rad_s": 2.0}})
    _t, ia, w = make_record(MOTOR, SETTINGS)
    _t, ia_n, w_n = make_record(MOTOR, noisy, seed=5)
    assert np.array_equal(ia, ia_n)
    assert np.std(w_n - w) == pytest.approx(2.0, rel=0.1)
    assert np.array_equal(w_n, make_record(MOTOR, noisy, seed=5)[2])
    assert not np.array_equal(w_n, make_record(MOTOR, noisy, seed=6)[2])


def test_bad_records():
    t = 1e-3 * np.arange(1, 21)
    ok = np.ones(20)
    assert check_record(t, ok, ok, 1e-4) == 10
    with pytest.raises(ValueError, match="non-finite"):
        check_record(t, np.where(t > 0.01, np.nan, 1.0), ok, 1e-4)
    with pytest.raises(ValueError, match="at least 10"):
        check_record(t[:5], ok[:5], ok[:5], 1e-4)
    with pytest.raises(ValueError, match="constant sample step"):
        check_record(t ** 1.01, ok, ok, 1e-4)
    with pytest.raises(ValueError, match="whole multiple"):
        check_record(t, ok, ok, 3e-4)


@pytest.mark.parametrize("change,msg", [({"horizon_s": 1.00005}, "whole number"), ({"weights": {"ka": 0}}, "ka"),
                                        ({"sample_dt_s": 1.5e-4}, "whole number"), ({"horizon_s": 0.005}, "samples"),
                                        ({"colour": 1}, "unknown field"),
                                        ({"optimizers": {"rcoa": {"K1": 0}}}, "K1")])
def test_bad_settings(change, msg):
    with pytest.raises(ConfigError, match=msg):
        validate_settings({**SETTINGS, **change}, "x.yaml")


def test_cli_identify_json(capsys):
    assert main(["identify", "--motor", "dc", "--optimizer", "rcoa", "--case", "mechanical", "--seed", "1",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("params", "total_error", "param_error", "loops", "wall_s", "wave_loops", "total_error_per_sample"):
        assert key in out


@pytest.mark.parametrize("argv,msg", [
    (["--optimizer", "pso"], "unknown optimizer"), (["--K1", "0"], "K1 must be"),
    (["--map", "henon"], "unknown chaotic"), (["--range-scale", "0.5"], "range scale"), (["--kb", "0"], "kb"),
    (["--optimizer", "ga", "--K2", "5"], "only apply"),
    (["--motor", "bldc"], "needs a dc motor"),
])
def test_cli_identify_errors_are_one_line(capsys, argv, msg):
    assert main(["identify", *argv]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1 and "Traceback" not in err


def test_cli_identify_bad_record_file(tmp_path, capsys):
    rec = tmp_path / "rec.csv"
    rows = ["t_s,ia_A,w_rad_s", "0,22.8284,122.3259"] + [f"{j * 1e-3},{15.0},{'nan' if j == 7 else 124.0}"
                                                          for j in range(1, 30)]
    rec.write_text("\n".join(rows) + "\n")
    assert main(["identify", "--record", str(rec), "--case", "electrical"]) == 2
    err = capsys.readouterr().err
    assert "non-finite" in err and err.count("\n") == 1
    rec.write_text("t_s,ia_A,w_rad_s\n0.001,1,2\n0.002,1,2\n")
    assert main(["identify", "--record", str(rec)]) == 2
    assert "at least 10" in capsys.readouterr().err


def test_cli_identify_from_record_file(tmp_path, capsys):
    s = same_step()
    t, ia, w = make_record(MOTOR, s)
    rec = tmp_path / "rec.csv"
    np.savetxt(rec, np.column_stack([np.r_[0.0, t], np.r_[22.8284, ia], np.r_[122.3259, w]]), delimiter=",",
               header="t_s,ia_A,w_rad_s", comments="")
    assert main(["identify", "--record", str(rec), "--case", "electrical", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert abs(out["params"]["Ra"] - 0.6) < 0.006 and out["samples"] == 1000


def test_cli_optimize(capsys):
    assert main(["optimize", "--function", "F3", "--optimizer", "rcoa", "--seed", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(("x", "f", "P", "loops", "wall_s")) <= set(out) and len(out["loops"]) == 3 and out["P"] < 1e-3
    for argv, msg in ((["--function", "F8"], "unknown benchmark"), (["--function", "F4", "--n", "3"], "n = 2"),
                      (["--function", "F1", "--map", "x"], "unknown chaotic"),
                      (["--function", "F1", "--K2", "0"], "K2"),
                      (["--function", "F1", "--optimizer", "sa", "--eps", "0.1"], "only apply")):
        assert main(["optimize", *argv]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1


def test_joint_case_without_load_torque_table_20():
    """Table 20: T_L = 0 in the plant and held there; Ra, La, Bm, J, K fitted jointly."""
    motor = load_motor("dc-no-load")
    assert motor["TL"] == 0.0 and motor["Ra"] == MOTOR["Ra"]           # extends dc, only T_L differs
    r = identify("rcoa", "joint", 1, {**SETTINGS, "weights": {"ka": 1.0, "kb": 0.5}}, motor)
    assert r["free"] == ["Ra", "La", "Bm", "J", "K"] and r["params"]["TL"] == 0.0
    assert abs(r["params"]["K"] - 1.85) < 0.01 and abs(r["params"]["Bm"] - 0.1) < 0.005
    assert r["param_error"] < 1.5
    _t, ia, w = make_record(motor, SETTINGS)
    ctx = ctx_for(SETTINGS, ia, w, kb=0.5)
    fitted = np.array([r["params"][k] for k in ("Ra", "La", "Bm", "J", "K", "TL")])
    assert criterion_of_params(fitted, ctx) == pytest.approx(r["total_error"], rel=1e-9)
    assert r["total_error"] < 0.1 * criterion_of_params(np.array([0.5, 0.04, 0.2, 0.4, 1.7, 0.0]), ctx)
