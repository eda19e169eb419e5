"""Key files: one AES-128 key per node id and direction, in a JSON file only its owner may read.

    {
      "format": "hil-bench-keys",
      "version": 1,
      "algorithm": "AES-128-CMAC",
      "derivation": "random",               (or "HKDF-SHA256")
      "keys": {
        "host_to_drive": {"0": "<32 hex digits>", "1": "...", ...},
        "drive_to_host": {"0": "<32 hex digits>", ...}
      }
    }

Each key is 16 bytes, either drawn with `secrets.token_bytes` (the default) or derived with
HKDF-SHA256 (RFC 5869, cryptography's HKDF) from a master secret: no salt, info
b"hil-bench/v1/<direction>/node/<n>", so the same master secret gives the same keys again and a
fleet's key files can be rebuilt from it. The file holds the keys themselves in both cases, so
loading never needs the master secret.

A file is written atomically with mode 0600 (`hil keys new`) and refused on loading when its
group or others have any permission, like ssh. A `Key` never shows its bytes: its repr and str
name the node and direction only, and no error message of this package quotes a key.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import re
import secrets
from pathlib import Path

from hil.security.files import SecurityFileError, atomic_write, read_private

FORMAT = "hil-bench-keys"
VERSION = 1
KEY_BYTES = 16                       # AES-128
DIRECTIONS = ("host_to_drive", "drive_to_host")
MAX_NODE = 63                        # CAN Simple: 6-bit node ids
MIN_MASTER_SECRET_BYTES = 16
HKDF_INFO = "hil-bench/v1/{direction}/node/{node}"


class KeyFileError(SecurityFileError):
    """A key file (or master secret file) that cannot be used: the file and the reason, no key."""


class Key:
    """One 128-bit key, the node and direction it serves. The bytes are hidden from repr, str and
    formatting; `reveal()` is the one way to read them (for the MAC)."""

    __slots__ = ("_secret", "node", "direction")

    def __init__(self, secret: bytes, node: int, direction: str):
        if not isinstance(secret, (bytes, bytearray)) or len(secret) != KEY_BYTES:
            raise ValueError(f"a key is {KEY_BYTES} bytes")          # never the value itself
        check_node(node)
        if direction not in DIRECTIONS:
            raise ValueError(f"direction {direction!r}: not one of {', '.join(DIRECTIONS)}")
        self._secret = bytes(secret)
        self.node = node
        self.direction = direction

    def reveal(self) -> bytes:
        """The key's 16 bytes."""
        return self._secret

    @property
    def fingerprint(self) -> str:
        """16 hex digits of SHA-256 over a label and the key: tells two keys apart in a log without
        showing either (ssh's fingerprints play this part)."""
        return hashlib.sha256(b"hil-bench/v1/key-fingerprint/" + self._secret).hexdigest()[:16]

    def __repr__(self) -> str:
        return f"Key(node={self.node}, direction={self.direction!r}, secret=<hidden>)"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Key):
            return NotImplemented
        return (self.node, self.direction) == (other.node, other.direction) and \
            hmac.compare_digest(self._secret, other._secret)

    def __hash__(self) -> int:
        return hash((self.node, self.direction))      # not of the bytes

    def __reduce__(self):
        raise TypeError("a Key is not pickled (it would carry its bytes); pass the key file's path")


def check_node(node: int) -> int:
    if not isinstance(node, int) or isinstance(node, bool) or not 0 <= node <= MAX_NODE:
        raise ValueError(f"node id {node!r}: not an integer in 0..{MAX_NODE}")
    return node


def parse_nodes(spec: str) -> list[int]:
    """"0-5" -> [0, 1, 2, 3, 4, 5]; "0,2,4-6" -> [0, 2, 4, 5, 6]. Sorted, no repeats."""
    nodes: set[int] = set()
    for part in spec.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise ValueError(f"--nodes {spec!r}: {part!r} is not a node id or a range like 0-5")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if lo > hi:
            raise ValueError(f"--nodes {spec!r}: the range {part} runs backwards")
        for n in (lo, hi):
            if n > MAX_NODE:
                raise ValueError(f"--nodes {spec!r}: node id {n} is over {MAX_NODE} (6-bit CAN Simple ids)")
        nodes.update(range(lo, hi + 1))
    return sorted(nodes)


def derive(master_secret: bytes, node: int, direction: str) -> Key:
    """The key of (node, direction) derived from a master secret with HKDF-SHA256."""
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.kdf.hkdf import HKDF

    if len(master_secret) < MIN_MASTER_SECRET_BYTES:
        raise ValueError(f"a master secret is at least {MIN_MASTER_SECRET_BYTES} bytes "
                         f"(got {len(master_secret)})")
    info = HKDF_INFO.format(direction=direction, node=check_node(node)).encode()
    hkdf = HKDF(algorithm=hashes.SHA256(), length=KEY_BYTES, salt=None, info=info)
    return Key(hkdf.derive(master_secret), node, direction)


class KeyRing:
    """The keys of one key file: `ring.get(node, direction)`. Its repr names the file and nodes."""

    def __init__(self, keys: dict[tuple[int, str], Key], derivation: str = "random", path: Path | None = None):
        self._keys = dict(keys)
        self.derivation = derivation
        self.path = path

    @property
    def nodes(self) -> list[int]:
        return sorted({n for n, _ in self._keys})

    def get(self, node: int, direction: str) -> Key:
        try:
            return self._keys[(node, direction)]
        except KeyError:
            where = f" in {self.path}" if self.path else ""
            raise KeyFileError(f"no {direction} key for node {node}{where} (it has nodes "
                               f"{_ranges(self.nodes)})") from None

    def __len__(self) -> int:
        return len(self._keys)

    def __repr__(self) -> str:
        return f"KeyRing(path={str(self.path) if self.path else None!r}, nodes={_ranges(self.nodes)!r}, " \
               f"keys={len(self)}, derivation={self.derivation!r})"

    def to_json(self) -> bytes:
        keys = {d: {str(n): k.reveal().hex() for (n, dd), k in sorted(self._keys.items()) if dd == d}
                for d in DIRECTIONS}
        doc = {"format": FORMAT, "version": VERSION, "algorithm": "AES-128-CMAC",
               "derivation": self.derivation, "keys": keys}
        return (json.dumps(doc, indent=2) + "\n").encode()


def new_ring(nodes: list[int], master_secret: bytes | None = None) -> KeyRing:
    """One key per node and direction: random (`secrets`), or derived from `master_secret`."""
    if not nodes:
        raise ValueError("no node ids")
    keys = {}
    for n in nodes:
        for d in DIRECTIONS:
            keys[(n, d)] = derive(master_secret, n, d) if master_secret is not None else \
                Key(secrets.token_bytes(KEY_BYTES), n, d)
    return KeyRing(keys, "HKDF-SHA256" if master_secret is not None else "random")


def write_key_file(path: str | os.PathLike, ring: KeyRing, *, overwrite: bool = False) -> Path:
    """Write `ring` to `path` atomically with mode 0600. An existing file is kept unless
    overwrite=True (new keys orphan every drive and epoch file that used the old ones)."""
    path = Path(path)
    try:
        atomic_write(path, ring.to_json(), mode=0o600, fsync=True, overwrite=overwrite)
    except FileExistsError:
        raise KeyFileError(f"key file {path} exists; keep it, or pass --force to replace its keys") from None
    except OSError as e:
        raise KeyFileError(f"key file {path}: cannot write it ({e.strerror})") from None
    ring.path = path
    return path


def read_master_secret(path: str | os.PathLike) -> bytes:
    """Every byte of a master secret file (a trailing newline included), refused like a key file
    when others may read it, and when it is shorter than 16 bytes."""
    data = read_private(path, "master secret file", KeyFileError)
    if len(data) < MIN_MASTER_SECRET_BYTES:
        raise KeyFileError(f"master secret file {path}: {len(data)} bytes; it needs at least "
                           f"{MIN_MASTER_SECRET_BYTES} (e.g. head -c 32 /dev/urandom > {path})")
    return data


def load_key_file(path: str | os.PathLike) -> KeyRing:
    """The keys of a key file, after its mode check. Every error names the file and the field."""
    path = Path(path)
    raw = read_private(path, "key file", KeyFileError)
    doc, where = _parse_json(raw)
    if where is not None:
        raise KeyFileError(f"key file {path}: not JSON{where}")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise KeyFileError(f"key file {path}: format: not {FORMAT!r}")
    if doc.get("version") != VERSION:
        raise KeyFileError(f"key file {path}: version: {doc.get('version')!r}, this bench reads {VERSION}")
    keys_doc = doc.get("keys")
    if not isinstance(keys_doc, dict):
        raise KeyFileError(f"key file {path}: keys: not a mapping")
    keys = {}
    for d, per_node in keys_doc.items():
        if d not in DIRECTIONS:
            raise KeyFileError(f"key file {path}: keys.{d}: not a direction ({', '.join(DIRECTIONS)})")
        if not isinstance(per_node, dict):
            raise KeyFileError(f"key file {path}: keys.{d}: not a mapping of node ids to keys")
        for n, text in per_node.items():
            field = f"keys.{d}.{n}"
            if not re.fullmatch(r"\d{1,2}", n) or int(n) > MAX_NODE:
                raise KeyFileError(f"key file {path}: {field}: not a node id in 0..{MAX_NODE}")
            if not isinstance(text, str) or not re.fullmatch(r"[0-9a-fA-F]{32}", text):
                raise KeyFileError(f"key file {path}: {field}: not a key of 32 hex digits")
            keys[(int(n), d)] = Key(bytes.fromhex(text), int(n), d)
    if not keys:
        raise KeyFileError(f"key file {path}: keys: empty")
    return KeyRing(keys, str(doc.get("derivation", "random")), path)


def _parse_json(raw: bytes) -> tuple[object, str | None]:
    """(document, None), or (None, where it is not JSON). The decoder's exception holds the whole
    text, keys included: only its position leaves this function, and the error is raised by the
    caller outside the `except`, so that no traceback or __context__ carries it."""
    try:
        return json.loads(raw), None
    except json.JSONDecodeError as e:
        return None, f" at line {e.lineno} column {e.colno}"
    except (ValueError, UnicodeDecodeError):
        return None, " (not UTF-8 text)"


def _ranges(nodes: list[int]) -> str:
    """[0, 1, 2, 5] -> "0-2,5"."""
    out, i = [], 0
    while i < len(nodes):
        j = i
        while j + 1 < len(nodes) and nodes[j + 1] == nodes[j] + 1:
            j += 1
        out.append(str(nodes[i]) if i == j else f"{nodes[i]}-{nodes[j]}")
        i = j + 1
    return ",".join(out)
