"""What authenticating a gains frame costs (issue 25): us per MAC, per verify, per freshness check.

    python benchmarks/bench_cmac.py [--number 20000] [--repeat 7]

Each figure is timeit's best of --repeat runs of --number calls, divided by --number, in one
process (the best run is the one least disturbed by other work on the machine):
  mac_us           Authenticator.tag: the 19-byte input of an 8-byte gains frame (data id,
                   payload, 64-bit freshness) and its CMAC from the key's copied CMAC object,
                   truncated; for 40-bit (classic) and 64-bit (FD) tags
  verify_us        Authenticator.verify of the right tag, and of a wrong one (the same work:
                   compare_digest)
  cmac_19B_us      the CMAC alone: `copy` of the keyed object (what Authenticator does) against
                   `new_context` (CMAC(AES(key)) built for each MAC) and `new_cipher` (AES and
                   CMAC both built each time)
  mac_input_us     building the input alone
  receive_us       Receiver.receive of a classic frame's 24 bits: rebuild, verify, accept; with
                   no state file, and with one written at every acceptance (tmp + os.replace)
                   without and with fsync, in the temporary directory and in /dev/shm (tmpfs),
                   each named with its file system (findmnt)
Prints one JSON object: machine (lscpu's model name, CPUs, kernel, Python, load), the
cryptography and OpenSSL versions, the settings and the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cryptography  # noqa: E402
from cryptography.hazmat.backends.openssl import backend  # noqa: E402
from cryptography.hazmat.primitives import cmac  # noqa: E402
from cryptography.hazmat.primitives.ciphers import algorithms  # noqa: E402

from hil.security.freshness import Receiver, Sender, low_bits  # noqa: E402
from hil.security.keys import Key  # noqa: E402
from hil.security.mac import TAG_BITS_CLASSIC, TAG_BITS_FD, Authenticator, mac_input  # noqa: E402
from hil.sysinfo import machine  # noqa: E402

SET_VEL_GAINS = 0x01B


def best_us(fn, number: int, repeat: int) -> float:
    return round(1e6 * min(timeit.repeat(fn, number=number, repeat=repeat)) / number, 3)


def fs_type(path: str) -> str | None:
    r = subprocess.run(["findmnt", "-n", "-o", "FSTYPE", "--target", path], capture_output=True, text=True)
    return (r.stdout.strip().splitlines() or [None])[0]


def receive_cost(state_file: Path | None, fsync: bool, number: int, repeat: int, key: Key) -> float:
    auth = Authenticator(key, TAG_BITS_CLASSIC)
    payload = struct.pack("<ff", 50.0, 200.0)
    tx = Sender(1)
    rx = Receiver(last=tx.next(), state_file=state_file, fsync=fsync)
    frames = []

    def one():
        v = tx.next()
        tag = auth.tag(SET_VEL_GAINS, payload, v)     # made outside the timed part below
        frames.append((low_bits(v, 24), tag))

    for _ in range(number * repeat):
        one()
    it = iter(frames)

    def receive():
        fresh, tag = next(it)
        why = rx.receive(fresh, lambda value: auth.verify(SET_VEL_GAINS, payload, value, tag))
        assert why is None, why

    return best_us(receive, number, repeat)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--number", type=int, default=20000, help="calls per timed run")
    ap.add_argument("--repeat", type=int, default=7, help="timed runs; the best is kept")
    args = ap.parse_args()
    n, r = args.number, args.repeat

    key = Key(os.urandom(16), 0, "host_to_drive")
    payload = struct.pack("<ff", 50.0, 200.0)
    fv = 0x0000_0001_0000_1234
    data = mac_input(SET_VEL_GAINS, 0, payload, fv)
    out: dict = {"machine": machine(), "cryptography": cryptography.__version__,
                 "openssl": backend.openssl_version_text(), "number": n, "repeat": r,
                 "input_bytes": len(data)}

    out["mac_us"], out["verify_us"] = {}, {}
    for name, bits in (("classic_40", TAG_BITS_CLASSIC), ("fd_64", TAG_BITS_FD)):
        auth = Authenticator(key, bits)
        good = auth.tag(SET_VEL_GAINS, payload, fv)
        bad = bytes(len(good))
        out["mac_us"][name] = best_us(lambda a=auth: a.tag(SET_VEL_GAINS, payload, fv), n, r)
        out["verify_us"][name] = {
            "good": best_us(lambda a=auth, t=good: a.verify(SET_VEL_GAINS, payload, fv, t), n, r),
            "bad": best_us(lambda a=auth, t=bad: a.verify(SET_VEL_GAINS, payload, fv, t), n, r)}
        assert auth.verify(SET_VEL_GAINS, payload, fv, good) and not auth.verify(SET_VEL_GAINS, payload, fv, bad)

    secret = key.reveal()
    aes = algorithms.AES(secret)
    template = cmac.CMAC(aes)

    def copy():
        c = template.copy()
        c.update(data)
        return c.finalize()

    def new_context():
        c = cmac.CMAC(aes)
        c.update(data)
        return c.finalize()

    def new_cipher():
        c = cmac.CMAC(algorithms.AES(secret))
        c.update(data)
        return c.finalize()

    assert copy() == new_context() == new_cipher()
    out["cmac_19B_us"] = {"copy": best_us(copy, n, r), "new_context": best_us(new_context, n, r),
                          "new_cipher": best_us(new_cipher, n, r)}
    out["mac_input_us"] = best_us(lambda: mac_input(SET_VEL_GAINS, 0, payload, fv), n, r)

    out["receive_us"] = {"no_state_file": receive_cost(None, False, n, r, key)}
    small = max(1, n // 10)           # a file write per call: fewer calls
    for base in dict.fromkeys([tempfile.gettempdir(), "/dev/shm"]):
        if not os.path.isdir(base):
            continue
        with tempfile.TemporaryDirectory(prefix="bench_cmac", dir=base) as tmp:
            state = Path(tmp) / "drive.accepted"
            out["receive_us"][f"state_file in {base} ({fs_type(tmp)})"] = {
                "no_fsync": receive_cost(state, False, small, r, key),
                "fsync": receive_cost(state, True, max(1, small // 10), r, key)}
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
