"""Key files for authenticated gains (issue 25): one AES-128 key per node id and direction.

    hil keys new --nodes 0-5 --out keys.json
    hil keys new --nodes 0,3,7-9 --out keys.json --master-secret-file master.bin --json

`new` writes one key for each node and each direction (host_to_drive: the host's gains to the
drive; drive_to_host: the drive's frames to the host), drawn at random with Python's `secrets`,
or derived with HKDF-SHA256 from a master secret file (at least 16 bytes, every byte of it used;
the same secret gives the same keys again). The file is JSON, created atomically with mode 0600;
an existing file is kept unless --force. Loading refuses a key file (or master secret file) that
its group or others may read, like ssh. No key is ever printed: the output names the file, the
nodes and each key's fingerprint (16 hex digits of a SHA-256 over the key: tells keys apart,
shows none).

Beside the key file, a sender keeps one epoch file per key it sends with
(KEYS.host_to_drive.N.epoch, raised at each start, so that no freshness value is sent twice
under a key), and a drive emulator the last value it accepted (KEYS.host_to_drive.N.accepted).
The epoch belongs to the key: keys derived again from the same master secret are the same keys,
so keep their epoch files with them (a sender that starts over at epoch 1 under an old key is
refused by every drive that kept its state, and can be replayed to one that did not).
"""

from __future__ import annotations

import argparse
import stat
import sys

from hil.commands.common import emit

HELP = "make a key file for authenticated gains (hil keys new --nodes 0-5 --out FILE)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="keys_command", metavar="ACTION")
    new = sub.add_parser("new", help="write a new key file (mode 0600)",
                         description="Write one random AES-128 key per node id and direction "
                                     "(host_to_drive, drive_to_host) to a new JSON key file, mode 0600.",
                         epilog="example: hil keys new --nodes 0-5 --out keys.json")
    new.add_argument("--nodes", required=True, metavar="IDS",
                     help="node ids: a list and ranges of 0..63, e.g. 0-5 or 0,2,4-6")
    new.add_argument("--out", required=True, metavar="FILE", help="the key file to create")
    new.add_argument("--master-secret-file", metavar="F",
                     help="derive the keys with HKDF-SHA256 from this file's bytes (>= 16, mode 0600) "
                          "instead of drawing them at random")
    new.add_argument("--force", action="store_true", help="replace FILE if it exists (its old keys are lost)")
    new.add_argument("--json", action="store_true", help="print one JSON object (no keys in it)")
    p.set_defaults(_keys_parser=p)


def run(args: argparse.Namespace) -> int:
    if args.keys_command != "new":
        args._keys_parser.print_help(sys.stderr)
        return 2
    from hil.security.keys import DIRECTIONS, new_ring, parse_nodes, read_master_secret, write_key_file

    nodes = parse_nodes(args.nodes)
    master = read_master_secret(args.master_secret_file) if args.master_secret_file else None
    ring = new_ring(nodes, master)
    path = write_key_file(args.out, ring, overwrite=args.force)
    mode = f"{stat.S_IMODE(path.stat().st_mode):04o}"
    fingerprints = {d: {str(n): ring.get(n, d).fingerprint for n in nodes} for d in DIRECTIONS}
    out = {"path": str(path), "mode": mode, "nodes": nodes, "directions": list(DIRECTIONS),
           "keys": len(ring), "derivation": ring.derivation, "fingerprints": fingerprints}
    emit(out, args.json, [
        f"{path}: {len(ring)} keys ({ring.derivation}), nodes {args.nodes}, "
        f"{' and '.join(DIRECTIONS)}, mode {mode}",
        *(f"  node {n}: " + "  ".join(f"{d} {fingerprints[d][str(n)]}" for d in DIRECTIONS) for n in nodes),
    ])
    return 0
