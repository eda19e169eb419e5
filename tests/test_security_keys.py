"""hil/security/keys.py and `hil keys new` (issue 25): key files made with mode 0600, refused when
others may read them (ssh's rule, its message), keys absent from every repr, str and error, HKDF
derivation checked against RFC 5869 written out with hmac, and the real CLI in a subprocess."""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import pickle
import re
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from hil.security.files import atomic_write, too_open
from hil.security.keys import (
    DIRECTIONS,
    Key,
    KeyFileError,
    derive,
    load_key_file,
    new_ring,
    parse_nodes,
    read_master_secret,
    write_key_file,
)
from hil.security.mac import Authenticator

HANG_S = 120.0       # a guard against a hung process, never a speed check
BIN = Path(sys.executable).parent
HIL = [str(BIN / "hil")] if (BIN / "hil").exists() else [sys.executable, "-m", "hil.cli"]


def hex_keys(path: Path) -> list[str]:
    doc = json.loads(path.read_text())
    return [k for per_node in doc["keys"].values() for k in per_node.values()]


def assert_no_key_in(text: str, keys: list[str]) -> None:
    low = text.lower()
    for k in keys:
        assert k.lower() not in low
        assert k[:8].lower() not in low                     # not even a piece of one


@pytest.fixture
def key_file(tmp_path) -> Path:
    return write_key_file(tmp_path / "keys.json", new_ring(parse_nodes("0-5")))


def test_a_new_key_file_is_0600_whatever_the_umask(tmp_path):
    for umask in (0o000, 0o022, 0o077):
        old = os.umask(umask)
        try:
            path = write_key_file(tmp_path / f"k{umask:o}.json", new_ring([0, 1]))
        finally:
            os.umask(old)
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k0.json", "k22.json", "k77.json"]   # no tmp left


def test_the_file_s_format_and_a_round_trip(key_file):
    doc = json.loads(key_file.read_text())
    assert doc["format"] == "hil-bench-keys" and doc["version"] == 1 and doc["algorithm"] == "AES-128-CMAC"
    assert doc["derivation"] == "random"
    assert sorted(doc["keys"]) == sorted(DIRECTIONS)
    for d in DIRECTIONS:
        assert sorted(doc["keys"][d], key=int) == [str(n) for n in range(6)]
    keys = hex_keys(key_file)
    assert len(keys) == 12 and len(set(keys)) == 12 and all(re.fullmatch(r"[0-9a-f]{32}", k) for k in keys)
    ring = load_key_file(key_file)
    assert ring.nodes == list(range(6)) and len(ring) == 12
    for d in DIRECTIONS:
        for n in range(6):
            k = ring.get(n, d)
            assert (k.node, k.direction) == (n, d)
            assert k.reveal().hex() == doc["keys"][d][str(n)]


def test_an_existing_file_is_kept_without_overwrite(key_file):
    before = key_file.read_bytes()
    with pytest.raises(KeyFileError, match="exists; keep it, or pass --force"):
        write_key_file(key_file, new_ring([0]))
    assert key_file.read_bytes() == before
    write_key_file(key_file, new_ring([0]), overwrite=True)
    assert load_key_file(key_file).nodes == [0]


@pytest.mark.parametrize("mode, why", [(0o644, "readable by others"), (0o604, "readable by others"),
                                       (0o640, "readable by its group"), (0o620, "writable by its group"),
                                       (0o602, "writable by others"), (0o610, "executable by its group")])
def test_a_file_others_may_reach_is_refused_like_ssh(key_file, mode, why):
    os.chmod(key_file, mode)
    with pytest.raises(KeyFileError) as e:
        load_key_file(key_file)
    assert str(e.value) == f"key file {key_file} is {why} (mode {mode:04o}); chmod 600 {key_file}"
    assert_no_key_in(str(e.value), hex_keys(key_file))


def test_the_0644_message(key_file):
    os.chmod(key_file, 0o644)
    with pytest.raises(KeyFileError, match=re.escape(f"key file {key_file} is readable by others (mode 0644); "
                                                     f"chmod 600 {key_file}")):
        load_key_file(key_file)
    os.chmod(key_file, 0o600)
    assert len(load_key_file(key_file)) == 12
    os.chmod(key_file, 0o400)                                          # tighter is fine
    assert len(load_key_file(key_file)) == 12


def test_too_open():
    assert too_open(0o100600) is None and too_open(0o400) is None and too_open(0o700) is None
    assert too_open(0o644) == "readable by others"
    assert too_open(0o660) == "readable by its group"


def test_keys_are_absent_from_repr_str_and_format(key_file):
    keys = hex_keys(key_file)
    ring = load_key_file(key_file)
    k = ring.get(2, "host_to_drive")
    texts = [repr(k), str(k), f"{k}", f"{k!r}", repr(ring), str(ring), repr(Authenticator(k)), repr([k, ring]),
             repr({"key": k}), k.fingerprint]
    for t in texts:
        assert_no_key_in(t, keys)
    assert repr(k) == "Key(node=2, direction='host_to_drive', secret=<hidden>)"
    assert re.fullmatch(r"[0-9a-f]{16}", k.fingerprint)
    assert not hasattr(k, "__dict__")
    with pytest.raises(TypeError, match="not pickled"):
        pickle.dumps(k)


def test_keys_are_absent_from_errors(tmp_path, key_file):
    keys = hex_keys(key_file)
    ring = load_key_file(key_file)
    with pytest.raises(KeyFileError, match=r"no host_to_drive key for node 9 in .* \(it has nodes 0-5\)") as e:
        ring.get(9, "host_to_drive")
    assert_no_key_in(str(e.value), keys)
    text = key_file.read_text()
    first = keys[0]
    broken = {
        "cut": text[:len(text) // 2],                                 # not JSON: its position, not its text
        "odd": text.replace(first, first[:-1] + "g"),                  # a key that is not hex
        "short": text.replace(first, first[:-2]),
        "node": text.replace('"0": "' + first, '"64": "' + first),
        "direction": text.replace('"host_to_drive"', '"sideways"'),
        "bytes": text.encode()[:40] + b"\xff\xfe" + text.encode()[40:],
    }
    for name, body in broken.items():
        bad = tmp_path / f"{name}.json"
        atomic_write(bad, body if isinstance(body, bytes) else body.encode())
        with pytest.raises(KeyFileError) as e:
            load_key_file(bad)
        assert str(bad) in str(e.value)
        assert_no_key_in(str(e.value), keys)
        chain = e.value.__cause__ or (None if e.value.__suppress_context__ else e.value.__context__)
        assert chain is None, name                                     # no decoder error carrying the text


def test_a_key_is_16_bytes_and_says_so_without_the_bytes():
    with pytest.raises(ValueError) as e:
        Key(b"\x01" * 15, 0, "host_to_drive")
    assert "0101" not in str(e.value)
    with pytest.raises(ValueError):
        Key(bytes(16), 64, "host_to_drive")
    with pytest.raises(ValueError):
        Key(bytes(16), 0, "both")


def hkdf_sha256(ikm: bytes, info: bytes, length: int = 16) -> bytes:
    """RFC 5869 with no salt (a string of zeros), written out with hmac: the oracle for derive()."""
    prk = hmac.new(b"\x00" * 32, ikm, hashlib.sha256).digest()
    okm, t, i = b"", b"", 1
    while len(okm) < length:
        t = hmac.new(prk, t + info + bytes([i]), hashlib.sha256).digest()
        okm, i = okm + t, i + 1
    return okm[:length]


def test_hkdf_derivation(tmp_path):
    master = bytes(range(32))
    k = derive(master, 3, "drive_to_host")
    assert k.reveal() == hkdf_sha256(master, b"hil-bench/v1/drive_to_host/node/3")
    a, b = new_ring([0, 1, 2], master), new_ring([0, 1, 2], master)
    assert a.derivation == "HKDF-SHA256"
    secrets = {a.get(n, d).reveal() for n in range(3) for d in DIRECTIONS}
    assert len(secrets) == 6                                           # every key its own
    assert all(a.get(n, d) == b.get(n, d) for n in range(3) for d in DIRECTIONS)
    assert new_ring([0], bytes(range(1, 33))).get(0, "host_to_drive") != a.get(0, "host_to_drive")
    with pytest.raises(ValueError, match="at least 16 bytes"):
        derive(b"short", 0, "host_to_drive")


def test_master_secret_files(tmp_path):
    f = tmp_path / "master.bin"
    atomic_write(f, b"s" * 15)
    with pytest.raises(KeyFileError, match="15 bytes; it needs at least 16"):
        read_master_secret(f)
    atomic_write(f, b"0123456789abcdef\n")
    assert read_master_secret(f) == b"0123456789abcdef\n"              # every byte, the newline too
    os.chmod(f, 0o644)
    with pytest.raises(KeyFileError, match=re.escape(f"master secret file {f} is readable by others (mode 0644)")) as e:
        read_master_secret(f)
    assert "0123456789abcdef" not in str(e.value)


def test_parse_nodes():
    assert parse_nodes("0-5") == [0, 1, 2, 3, 4, 5]
    assert parse_nodes("7, 0,2-3,2") == [0, 2, 3, 7]
    assert parse_nodes("63") == [63]
    for bad, why in (("0-64", "over 63"), ("5-2", "backwards"), ("a", "not a node id"), ("", "not a node id"),
                     ("-1", "not a node id"), ("1-", "not a node id")):
        with pytest.raises(ValueError, match=why):
            parse_nodes(bad)


def hil(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=HANG_S, cwd=cwd)


def test_hil_keys_new_through_the_cli(tmp_path):
    r = hil("keys", "new", "--nodes", "0-5", "--out", "keys.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    path = tmp_path / "keys.json"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    keys = hex_keys(path)
    assert len(keys) == 12
    ring = load_key_file(path)
    assert ring.nodes == list(range(6)) and ring.derivation == "random"
    assert "keys.json: 12 keys (random), nodes 0-5" in r.stdout
    for n in range(6):
        assert ring.get(n, "host_to_drive").fingerprint in r.stdout
    assert_no_key_in(r.stdout + r.stderr, keys)

    again = hil("keys", "new", "--nodes", "0-5", "--out", "keys.json", cwd=tmp_path)
    assert again.returncode == 2 and again.stdout == ""
    assert again.stderr.strip() == "hil keys: error: key file keys.json exists; keep it, or pass --force to " \
                                   "replace its keys"
    assert hex_keys(path) == keys

    forced = hil("keys", "new", "--nodes", "1,3", "--out", "keys.json", "--force", "--json", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    out = json.loads(forced.stdout)
    assert out["nodes"] == [1, 3] and out["keys"] == 4 and out["mode"] == "0600" and out["derivation"] == "random"
    new = hex_keys(path)
    assert not set(new) & set(keys)
    assert_no_key_in(forced.stdout, new)


def test_hil_keys_new_with_a_master_secret_through_the_cli(tmp_path):
    master = tmp_path / "master.bin"
    master.write_bytes(bytes(range(32)))
    os.chmod(master, 0o644)
    r = hil("keys", "new", "--nodes", "0-1", "--out", "k.json", "--master-secret-file", str(master), cwd=tmp_path)
    assert r.returncode == 2 and not (tmp_path / "k.json").exists()
    assert f"master secret file {master} is readable by others (mode 0644); chmod 600 {master}" in r.stderr
    os.chmod(master, 0o600)
    for name in ("k.json", "k2.json"):
        r = hil("keys", "new", "--nodes", "0-1", "--out", name, "--master-secret-file", str(master), "--json",
                cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["derivation"] == "HKDF-SHA256"
    assert hex_keys(tmp_path / "k.json") == hex_keys(tmp_path / "k2.json")      # the same secret, the same keys
    assert load_key_file(tmp_path / "k.json").get(1, "host_to_drive").reveal() == \
        hkdf_sha256(bytes(range(32)), b"hil-bench/v1/host_to_drive/node/1")


def test_hil_keys_help_and_errors(tmp_path):
    r = hil("keys", "new", "--help", cwd=tmp_path)
    assert r.returncode == 0
    for word in ("--nodes", "--out", "--master-secret-file", "--force", "0600", "example: hil keys new"):
        assert word in r.stdout
    r = hil("keys", cwd=tmp_path)
    assert r.returncode == 2 and "new" in r.stderr
    r = hil("keys", "new", "--nodes", "0-99", "--out", "k.json", cwd=tmp_path)
    assert r.returncode == 2 and "node id 99 is over 63" in r.stderr and "Traceback" not in r.stderr
    r = hil("--help", cwd=tmp_path)
    assert "keys" in r.stdout
