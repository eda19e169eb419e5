"""Rebuild a whole MCAP file from one cut short by a crash (a killed writer, a power loss).

    hil recover run.mcap                  # writes run-recovered.mcap beside it
    hil recover run.mcap -o whole.mcap --json

Every complete chunk of the input is kept; a chunk that fails its CRC or its decompression is
dropped, and the walk stops at the first record cut short. The output has a summary, chunk
indexes and statistics, so Foxglove, the `mcap` CLI and `make_reader` open it. Prints what was
kept (messages per topic) and what was dropped (chunks, the bytes after the cut).
Exit codes as `mcap recover`'s: 0 lossless, 3 some data lost, 1 failed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.commands.common import emit

HELP = "rebuild a whole MCAP file (summary, indexes) from a truncated one"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="IN.mcap")
    p.add_argument("-o", "--out", metavar="OUT.mcap", help="where to write (default: IN-recovered.mcap beside IN)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil.record.recover import RecoverError, recover

    src = Path(args.log)
    dst = Path(args.out) if args.out else src.with_name(f"{src.stem}-recovered{src.suffix}")
    if dst.resolve() == src.resolve():
        raise ValueError(f"{dst}: the output must not be the input")
    try:
        rec = recover(src, dst)
    except (RecoverError, OSError) as e:
        print(f"hil recover: {src}: {e}", file=sys.stderr)
        return 1
    out = {"in": str(src), "out": str(dst), **rec.as_dict()}
    dropped = [f"  dropped chunk at byte {o}: {why}" for o, why in rec.chunks_dropped]
    if rec.bytes_dropped:
        dropped.append(f"  dropped {rec.bytes_dropped} bytes from byte {rec.cut_at}: {rec.cut_why}")
    elif rec.cut_at is not None:
        dropped.append(f"  stopped at byte {rec.cut_at}: {rec.cut_why}")
    emit(out, args.json, [
        f"{src} -> {dst}: {'lossless' if rec.lossless else 'SOME DATA LOST'}, kept {out['messages']} messages "
        f"in {rec.chunks_kept} chunks" + ("" if rec.footer else " (the input had no footer)"),
        *(f"  {topic}: {n}" for topic, n in sorted(rec.messages.items())),
        *dropped,
    ])
    return 0 if rec.lossless else 3
