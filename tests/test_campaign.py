"""Campaigns: bad configs fail before any run; a campaign killed with SIGKILL resumes with only the missing
runs and gives the same tables; the Dask executor (a LocalCluster) gives the same results as the local pool."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.campaign import executors as E
from hil.campaign import load_campaign, run_campaign
from hil.campaign.jobs import config_hash
from hil.cli import main
from hil.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "configs" / "campaigns" / "quick.yaml"
HIL = Path(sys.executable).with_name("hil")
TABLE_KEYS = ("descriptive", "wilcoxon", "wilcoxon_wins", "friedman", "posthoc", "posthoc_wins")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The quick campaign, uninterrupted, on the local process pool."""
    out = tmp_path_factory.mktemp("quick-ref")
    s = run_campaign(load_campaign(str(QUICK)), out, progress=False)
    return s, out


def _ise_by_key(out: Path) -> dict:
    return {r["key"]: r["ise"] for r in E.load_records(out / E.RUNS_FILE).values()}


def _tables(s: dict) -> dict:
    return json.loads(json.dumps({k: s["tables"][k] for k in TABLE_KEYS}))


def test_quick_campaign_outputs(reference):
    s, out = reference
    camp = load_campaign(str(QUICK))
    assert s["runs"]["total"] == len(camp.jobs) == 4 * 2 * 3
    assert s["runs"]["ran"] == 24 and s["runs"]["complete"]
    t = s["tables"]
    assert set(t["descriptive"]) == {"noc", "doc"}
    assert set(t["descriptive"]["noc"]) == {"catscg", "ode", "oga", "opso"}
    assert len(t["wilcoxon"]["noc"]) == 6 and len(t["posthoc"]["doc"]) == 6
    assert set(t["friedman"]["noc"]["ranks"]) == {"catscg", "ode", "oga", "opso"}
    for name in ("tables.md", "table4.csv", "table5.csv", "table6.csv", "table7.csv", "table8.csv", "table9.csv",
                 "ise_boxplot.png", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    md = (out / "tables.md").read_text()
    for title in ("Table 4.", "Table 5.", "Table 6.", "Table 7.", "Table 8.", "Table 9."):
        assert title in md
    assert "CATSCG vs. ATCB/ODE" in md
    # every ISE of the quick campaign is a plausible 0.5 s start-up ISE (not a NaN, not a blow-up)
    assert all(20.0 < v < 40.0 for v in _ise_by_key(out).values())
    # ise_after_startup beside ise: in every record, and its table over the same runs
    recs = list(E.load_records(out / E.RUNS_FILE).values())
    assert all(0 < r["ise_after_startup"] < r["ise"] for r in recs)
    for cond in ("noc", "doc"):
        for st in ("catscg", "ode", "oga", "opso"):
            v = [r["ise_after_startup"] for r in recs if r["condition"] == cond and r["strategy"] == st]
            assert len(v) == 3
            assert t["after_startup"][cond][st]["mean"] == pytest.approx(sum(v) / 3, rel=1e-12)
    assert "ISE after start-up" in md and (out / "ise_after_startup.csv").stat().st_size > 0


def _count_lines(path: Path) -> int:
    if not path.exists():
        return 0
    return sum(1 for line in path.read_text().splitlines() if line.strip().endswith("}"))


def test_resume_after_sigkill(reference, tmp_path):
    ref, ref_out = reference
    out = tmp_path / "killed"
    cmd = [str(HIL), "campaign", str(QUICK), "--out", str(out), "--json", "--no-figures", "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    runs = out / E.RUNS_FILE
    deadline = time.monotonic() + 60
    while _count_lines(runs) < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its pool workers: the session we started
    proc.communicate(timeout=30)
    before = len(E.load_records(runs))
    assert 3 <= before < 24, f"{before} runs written before the kill"
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    s = json.loads(done.stdout)
    assert s["runs"]["done_before"] == before
    assert s["runs"]["ran"] == 24 - before
    keys = [json.loads(line)["key"] for line in runs.read_text().splitlines() if line.strip().endswith("}")]
    assert len(keys) == 24 and len(set(keys)) == 24  # nothing run twice
    assert _ise_by_key(out) == _ise_by_key(ref_out)
    assert _tables(s) == _tables(ref)
    # a third start finds everything done
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert json.loads(again.stdout)["runs"]["ran"] == 0


def test_dask_local_cluster_matches_local_pool(reference, tmp_path):
    import distributed  # dask[distributed] is in the dev extra: this runs, never skips
    ref, ref_out = reference
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        s = run_campaign(load_campaign(str(QUICK)), tmp_path, executor="dask", scheduler=cl.scheduler_address,
                         progress=False, figures=False)
    assert s["runs"]["ran"] == 24 and s["runs"]["complete"]
    assert _ise_by_key(tmp_path) == _ise_by_key(ref_out)
    assert _tables(s) == _tables(ref)
    pids = {r["pid"] for r in E.load_records(tmp_path / E.RUNS_FILE).values()}
    assert os.getpid() not in pids and len(pids) >= 1


def test_dask_missing_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(RuntimeError, match=r"pip install"):
        E.make_executor("dask", None, "tcp://127.0.0.1:1")


BAD = {
    "unknown_strategy.yaml": ("strategies: [catscg, pso]\nseeds: [1]\n", "strategies[1]", "unknown strategy 'pso'"),
    "empty_seeds.yaml": ("seeds: []\n", "seeds", "empty list"),
    "empty_seed_range.yaml": ("seeds: {first: 5, last: 1}\n", "seeds", "empty seed range"),
    "duplicated_strategy.yaml": ("strategies: [catscg, ode, catscg]\nseeds: [1]\n", "strategies[2]",
                                 "duplicated entry 'catscg' (also at strategies[0])"),
    "duplicated_seed.yaml": ("seeds: [1, 2, 1]\n", "seeds[2]", "duplicated entry 1"),
    "duplicated_condition.yaml": ("conditions: [noc, noc]\nseeds: [1]\n", "conditions[1]", "duplicated entry 'noc'"),
    "unknown_condition.yaml": ("conditions: [noc, windy]\nseeds: [1]\n", "conditions[1]", "no scenario named 'windy'"),
    "unknown_field.yaml": ("seed: [1]\n", "seed", "unknown field"),
    "bad_override.yaml": ("seeds: [1]\nsets: ['tuner.horizon_s=-1']\n", "tuner.horizon_s", "must be a number > 0"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_campaign_configs_fail_before_any_run(name, tmp_path, capsys):
    text, field, reason = BAD[name]
    path = tmp_path / name
    path.write_text(text)
    out = tmp_path / "out"
    with pytest.raises(ConfigError) as e:
        load_campaign(str(path))
    msg = str(e.value)
    assert str(path) in msg and field in msg and reason in msg, msg
    assert main(["campaign", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "config error" in err and str(path) in err and reason in err and "Traceback" not in err
    assert not out.exists()  # nothing ran, nothing written


def test_config_hash_and_truncated_lines(tmp_path):
    camp = load_campaign(str(QUICK))
    j = camp.jobs[0]
    changed = json.loads(json.dumps(j["cfg"]))
    changed["tuner"]["optimizer"]["NP"] += 1
    assert config_hash(changed, j["strategy"], None) != j["hash"]
    assert config_hash(json.loads(json.dumps(j["cfg"])), j["strategy"], None) == j["hash"]
    path = tmp_path / E.RUNS_FILE
    path.write_text(json.dumps({"key": "a", "hash": "h", "ise": 1.0}) + "\n" + '{"key": "b", "hash": "h", "is')
    assert list(E.load_records(path)) == [("a", "h")]
    E._repair_tail(path)
    assert path.read_text().endswith("\n")
