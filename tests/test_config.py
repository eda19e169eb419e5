"""Config loading: the shipped configs load with the papers' values; every malformed config in
tests/bad_configs/ is refused by the real CLI with one clear message and no traceback.

Each bad config states what it expects in its header comments:
    # field: tuner.dt_s              the field path the message must name (<top> for the file)
    # reason: must be a number > 0   a phrase of the reason
    # file: other.yaml               (optional) the file the message must name, default itself
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from hil.config import CONFIG_DIR, ConfigError, build_run, load_run, load_section

ROOT = Path(__file__).resolve().parents[1]
BAD = ROOT / "tests" / "bad_configs"
HIL = Path(sys.executable).with_name("hil")
BAD_FILES = sorted(BAD.glob("*.yaml"))
MISSING = "tests/bad_configs/no_such_file.yaml"


def _header(path: Path) -> dict:
    out = {}
    for line in path.read_text().splitlines():
        m = re.match(r"#\s*(field|reason|file):\s*(.+?)\s*$", line)
        if m:
            out[m.group(1)] = m.group(2)
    return out


def _cli(rel: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run([str(HIL), "simulate", "--config", rel, "--json"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, env=env)


@pytest.fixture(scope="module")
def cli_results() -> dict[str, subprocess.CompletedProcess]:
    """Every bad config through `hil simulate --config FILE`, a few processes at a time."""
    rels = [str(p.relative_to(ROOT)) for p in BAD_FILES] + [MISSING]
    with ThreadPoolExecutor(max_workers=4) as pool:
        return dict(zip(rels, pool.map(_cli, rels), strict=True))


def test_enough_bad_configs_each_with_expectations():
    assert len(BAD_FILES) >= 15
    for p in BAD_FILES:
        h = _header(p)
        assert "field" in h and "reason" in h, f"{p.name}: header lacks '# field:' or '# reason:'"


def _message(res: subprocess.CompletedProcess, name: str) -> str:
    assert "Traceback" not in res.stderr, f"{name}: traceback on stderr:\n{res.stderr}"
    assert res.returncode != 0, f"{name}: exit 0"
    assert res.returncode == 2, f"{name}: exit {res.returncode} (usage/config errors exit 2)"
    assert res.stdout == "", f"{name}: stdout not empty: {res.stdout!r}"
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"{name}: expected exactly one line on stderr, got:\n{res.stderr}"
    return lines[0]


@pytest.mark.parametrize("path", BAD_FILES, ids=[p.stem for p in BAD_FILES])
def test_bad_config_gives_one_clear_message(path, cli_results):
    rel = str(path.relative_to(ROOT))
    line = _message(cli_results[rel], path.name)
    h = _header(path)
    assert line.startswith("hil simulate: "), line
    # "FILE: FIELD.PATH: REASON": the field path, then the reason after it
    assert f"{h['field']}: " in line, f"{path.name}: field path {h['field']!r} not named in: {line}"
    after = line.split(f"{h['field']}: ", 1)[1]
    assert h["reason"] in after, f"{path.name}: reason {h['reason']!r} not in: {line}"


@pytest.mark.parametrize("path", BAD_FILES, ids=[p.stem for p in BAD_FILES])
def test_bad_config_message_names_the_file(path, cli_results):
    # The file that holds the mistake: the run file itself (inline sections included), or the
    # section file it references by path.
    rel = str(path.relative_to(ROOT))
    line = _message(cli_results[rel], path.name)
    want = _header(path).get("file", path.name)
    assert want in line, f"{path.name}: message does not name {want!r}: {line}"


def test_missing_config_file(cli_results):
    line = _message(cli_results[MISSING], MISSING)
    assert "no_such_file.yaml" in line and "not found" in line


# ---------------------------------------------------------------------------------------------
# Shipped configs
# ---------------------------------------------------------------------------------------------

RUN_FILES = sorted((CONFIG_DIR / "runs").glob("*.yaml"))
SECTION_FILES = [(s, p) for s, d in (("motor", "motors"), ("scenario", "scenarios"), ("tuner", "tuner"))
                 for p in sorted((CONFIG_DIR / d).glob("*.yaml"))]


def test_shipped_configs_exist():
    assert RUN_FILES and len(SECTION_FILES) >= 5


@pytest.mark.parametrize("path", RUN_FILES, ids=[p.stem for p in RUN_FILES])
def test_shipped_run_configs_load(path):
    cfg = load_run(path)
    assert set(cfg) >= {"motor", "scenario", "tuner", "seed", "sources"}


@pytest.mark.parametrize("section,path", SECTION_FILES, ids=[f"{s}-{p.stem}" for s, p in SECTION_FILES])
def test_shipped_section_configs_load(section, path):
    cfg, source = load_section(section, str(path))
    assert isinstance(cfg, dict) and source == str(path)


def test_defaults_are_the_papers_settings():
    cfg = build_run()
    m, s, t = cfg["motor"], cfg["scenario"], cfg["tuner"]
    # paper 000, Table 3 (maxon EC 90 flat)
    assert (m["kind"], m["b0"], m["J"], m["L"], m["R"], m["km"], m["ke"], m["tau_L"], m["pole_pairs"]) == (
        "bldc", 3.1288e-4, 5.06e-4, 1.07e-3, 0.844, 0.231, 0.231, 0.0, 11)
    # eq. 32 and section 4.1
    assert s["duration_s"] == 3.0
    assert s["reference"] == {"times_s": [0.0, 1.0, 2.0], "speeds_rad_s": [150.0, 100.0, 125.0]}
    assert t["dt_s"] == 5e-6 and t["period_s"] == 5e-3
    o = t["optimizer"]
    assert (o["NP"], o["Gmax"], o["CR"], o["F"]) == (25, 10, 0.5, 0.5)
    assert t["strategy"] == "catscg"



def test_default_tuner_is_the_period_horizon_reading_and_the_paper_literal_is_one_name_away():
    default, paper = build_run()["tuner"], build_run(tuner="catscg-paper")["tuner"]
    # the default predicts over the whole 5 ms period at 25 us, u_hat saturated like the drive
    assert (default["horizon_s"], default["prediction"]["constraint"], default["prediction"]["dt_s"]) == (
        5e-3, "saturate", 2.5e-5)
    # the paper read literally: a 50 us horizon at dt, violations counted (eq. 24)
    assert (paper["horizon_s"], paper["prediction"]["constraint"], paper["prediction"]["dt_s"]) == (
        5e-5, "count", None)
    # gain changes that earn their keep (issue 13): the held load, a keep margin; the paper's loop has neither
    own = ("load", "keep_margin", "gain_move_fraction", "transient_horizon_s", "transient_dt_s")
    assert tuple(default["prediction"][k] for k in own) + (default["identification"]["tau_L_max_Nm"],) == (
        "steady-elite", 2e-4, 0.5, 2e-2, 1.25e-4, 2.0)
    assert tuple(paper["prediction"][k] for k in own) + (
        paper["prediction"]["keep_unless_better"], paper["identification"]["tau_L_max_Nm"]) == (
        "identified", 0.0, 1.0, None, None, 0.0, 0.05)
    # issue 21: the prediction in long exponential steps; catscg-euler is the same tuner in Euler steps
    # and a cycle that only settles after a step looks 5 ms ahead, not 20
    steps = ("integrator", "step_s", "transient_integrator", "transient_step_s", "exponential_loop",
             "settling_horizon_s")
    assert tuple(default["prediction"][k] for k in steps) == ("exponential", 2e-4, "exponential", 5e-4, "euler",
                                                              5e-3)
    assert tuple(paper["prediction"][k] for k in steps) == ("euler", None, "euler", None, "euler", None)
    euler = build_run(tuner="catscg-euler")["tuner"]
    assert {**euler, "prediction": {k: v for k, v in euler["prediction"].items() if k not in steps}} == {
        **default, "prediction": {k: v for k, v in default["prediction"].items() if k not in steps}}
    # everything else is the paper's in both
    rest = {k for k in default if k not in ("horizon_s", "prediction", "identification")}
    assert {k: default[k] for k in rest} == {k: paper[k] for k in rest}
    own = ("constraint", "dt_s") + own + steps
    assert {k: v for k, v in default["prediction"].items() if k not in own} == {
        k: v for k, v in paper["prediction"].items() if k not in own}
    assert {k: v for k, v in default["identification"].items() if k != "tau_L_max_Nm"} == {
        k: v for k, v in paper["identification"].items() if k != "tau_L_max_Nm"}
    # the old name of the default still loads, to the same settings
    assert load_section("tuner", "catscg-period-horizon")[0] == default

def test_doc_scenario_is_section_4_1():
    s, _ = load_section("scenario", "doc")
    assert s["load"] == {"torque_Nm": 1.0, "start_s": 0.5, "end_s": 2.5}
    assert s["noise"] == {"theta_rad": 0.01, "speed_rad_s": 0.1, "current_A": 0.001}
    # eq. 33: b0 and L with cos(pi t), J and R with cos(2 pi t / 3), km and ke with cos(2 pi t)
    pi = 3.141592653589793
    want = {"b0": pi, "L": pi, "J": 2 * pi / 3, "R": 2 * pi / 3, "km": 2 * pi, "ke": 2 * pi}
    assert set(s["drift"]) == set(want)
    for k, w in want.items():
        assert s["drift"][k]["amplitude"] == 0.1
        assert s["drift"][k]["omega_rad_s"] == pytest.approx(w, rel=1e-15)


def test_dc_motor_is_table16_with_table17_ranges():
    m, _ = load_section("motor", "dc")
    assert [m[k] for k in ("Ra", "La", "Bm", "J", "K", "TL")] == [0.6, 0.03, 0.1, 0.6, 1.85, 15.0]
    assert m["initial_state"] == {"ia_A": 22.8284, "w_rad_s": 122.3259}
    assert m["ranges"]["K"] == [1.0, 2.0] and m["ranges"]["TL"] == [10.0, 20.0]


# ---------------------------------------------------------------------------------------------
# Loading in process
# ---------------------------------------------------------------------------------------------

def test_config_error_carries_file_path_and_reason():
    with pytest.raises(ConfigError) as e:
        load_run(BAD / "np_not_integer.yaml")
    # DESIGN.md section 8's example message
    assert "tuner.optimizer.NP: must be an integer >= 4, got 2.5" in str(e.value)
    assert e.value.path == "tuner.optimizer.NP"


def test_set_overrides_and_their_errors():
    cfg = build_run(tuner="catscg-euler", sets=["tuner.optimizer.NP=50", "tuner.horizon_s=1e-4"])
    assert cfg["tuner"]["optimizer"]["NP"] == 50 and cfg["tuner"]["horizon_s"] == 1e-4
    with pytest.raises(ConfigError, match=r"tuner\.optimizer\.NP: must be an integer >= 4"):
        build_run(sets=["tuner.optimizer.NP=2.5"])
    with pytest.raises(ConfigError, match="--set"):
        build_run(sets=["tuner.optimizer.NP"])
    with pytest.raises(ConfigError, match="must start with one of"):
        build_run(sets=["plant.x=1"])


def test_inline_scenario_without_optional_sections_loads(tmp_path):
    # load, noise and drift have defaults (no load, no noise, no drift): a scenario may omit them
    run = tmp_path / "run.yaml"
    run.write_text("motor: bldc\ntuner: catscg\nscenario:\n  name: plain\n  duration_s: 0.01\n"
                   "  reference: {times_s: [0.0], speeds_rad_s: [100.0]}\n")
    cfg = load_run(run)
    s = cfg["scenario"]
    assert s["load"] == {"torque_Nm": 0.0, "start_s": 0.0, "end_s": 0.0}
    assert s["noise"] == {"theta_rad": 0.0, "speed_rad_s": 0.0, "current_A": 0.0}
    assert s["drift"] == {}


BENCH_FILES = sorted((CONFIG_DIR / "bench").glob("*.yaml"))


@pytest.mark.parametrize("path", BENCH_FILES, ids=[p.stem for p in BENCH_FILES])
def test_shipped_bench_configs_load(path):
    from hil.config import load_bench

    bench = load_bench(path)
    assert bench["link"]["latency_compensation"] in ("none", "always", "reference_changes", "transients")
    assert bench["link"]["gains_take_effect"] in ("at_instant", "on_arrival")
    assert bench["run"]["tuner"]["period_s"] == 5e-3 and bench["time_mode"] in ("lockstep", "realtime")
