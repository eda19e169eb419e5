"""The bench config's `security:` section: its defaults (mode none, so stock clients work), and
each thing wrong with it refused on load with one line naming the file and the field, never a
key: no key file with cmac, a key file missing, readable by others, without a node's key, a
freshness window out of range, an unknown field."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hil.config import ConfigError, load_bench
from hil.security.keys import load_key_file, new_ring, write_key_file

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs/bench/lockstep-virtual.yaml"
ARM6 = ROOT / "configs/bench/arm6-lockstep-fd.yaml"
HIL = Path(sys.executable).with_name("hil")


@pytest.fixture
def keys(tmp_path) -> Path:
    path = tmp_path / "keys.json"
    write_key_file(path, new_ring(list(range(0, 4))))
    return path


def _secrets(path: Path) -> list[str]:
    ring = load_key_file(path)
    return [ring.get(n, d).reveal().hex() for n in ring.nodes for d in ("host_to_drive", "drive_to_host")]


def test_defaults_are_mode_none():
    sec = load_bench(CONFIG)["security"]
    assert sec == {"mode": "none", "key_file": None, "freshness_window": 1 << 16, "alarm_per_s": 50.0,
                   "sync_period_s": 1.0, "state_dir": None, "state_fsync": False}


def test_cmac_with_a_key_file_resolves_it(keys, tmp_path):
    sec = load_bench(CONFIG, ["security.mode=cmac", f"security.key_file={keys}",
                              "security.freshness_window=1024", f"security.state_dir={tmp_path}"])["security"]
    assert sec["mode"] == "cmac" and sec["key_file"] == str(keys.resolve()) and sec["freshness_window"] == 1024
    assert sec["state_dir"] == str(tmp_path.resolve())


def test_a_relative_key_file_is_found_beside_the_bench_file(keys, tmp_path):
    bench = tmp_path / "bench.yaml"
    bench.write_text(CONFIG.read_text() + "security: {mode: cmac, key_file: keys.json}\n")
    assert not Path("keys.json").exists()        # (the tests run from the repo's root)
    assert load_bench(bench)["security"]["key_file"] == str(keys.resolve())


@pytest.mark.parametrize("sets,field,reason", [
    (["security.mode=cmac"], "security.key_file", "required with security.mode cmac"),
    (["security.mode=hmac"], "security.mode", "must be one of none, cmac"),
    (["security.mode=cmac", "security.key_file=/nonexistent/keys.json"], "security.key_file", "no such file"),
    (["security.freshness_window=0"], "security.freshness_window", "must be an integer >= 1"),
    (["security.freshness_window=16777217"], "security.freshness_window", "<= 16777216"),
    (["security.alarm_per_s=0"], "security.alarm_per_s", "must be a number > 0"),
    (["security.sync_period_s=-1"], "security.sync_period_s", "must be a number > 0"),
    (["security.state_fsync=maybe"], "security.state_fsync", "must be one of true, false"),
    (["security.key=abc"], "security.key", "unknown field"),
])
def test_each_bad_field_is_named(sets, field, reason):
    with pytest.raises(ConfigError) as e:
        load_bench(CONFIG, sets)
    assert e.value.path == field and reason in e.value.reason, str(e.value)


def test_a_key_file_others_may_read_is_refused_like_ssh(keys):
    os.chmod(keys, 0o644)
    with pytest.raises(ConfigError) as e:
        load_bench(CONFIG, ["security.mode=cmac", f"security.key_file={keys}"])
    assert e.value.path == "security.key_file" and "readable by others (mode 0644); chmod 600" in e.value.reason
    assert not any(k in str(e.value) for k in _secrets_unchecked(keys))


def _secrets_unchecked(path: Path) -> list[str]:
    os.chmod(path, 0o600)
    out = _secrets(path)
    os.chmod(path, 0o644)
    return out


def test_every_axis_needs_its_key(keys):
    with pytest.raises(ConfigError) as e:      # the arm's nodes are 1-6, the file has 0-3
        load_bench(ARM6, ["security.mode=cmac", f"security.key_file={keys}"])
    assert e.value.path == "security.key_file" and "no host_to_drive key for node 4" in e.value.reason
    assert "it has nodes 0-3" in e.value.reason
    assert not any(k in str(e.value) for k in _secrets(keys))
    bench = load_bench(ARM6, ["security.mode=cmac", f"security.key_file={keys}"], nodes=[1, 2, 3])
    assert bench["security"]["mode"] == "cmac" and [a["node_id"] for a in bench["axes"]] == [1, 2, 3]


def test_a_broken_key_file_is_named_without_its_text(tmp_path):
    path = tmp_path / "keys.json"
    path.write_text('{"format": "hil-bench-keys", "keys": {"host_to_drive": {"0": "00112233445566778899aabbccddeeff"')
    os.chmod(path, 0o600)
    with pytest.raises(ConfigError) as e:
        load_bench(CONFIG, ["security.mode=cmac", f"security.key_file={path}"])
    assert "not JSON at line 1" in str(e.value) and "00112233" not in str(e.value)


def test_the_cli_says_it_in_one_line(keys):
    r = subprocess.run([str(HIL), "bench", "--config", str(CONFIG), "--set", "security.mode=cmac", "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "security.key_file: required with security.mode cmac" in r.stderr
