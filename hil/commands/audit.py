"""Check a run record with nothing but the record (see hil/record/audit.py for the checks).

    hil audit LOG.mcap --json
    hil audit LOG.mcap --node 2         # one axis of a record of several

Prints ok, frames, gaps, unacked, deadline_misses, truncated and the problems found, each with
its place in the record; a finding repeated (the same kind for the same message) is printed once
with its count, problem_count counts them all. A record of several axes: one status line per
node (its frames, cycles, unacked, deadline misses and problems), then the total's (with the
bus's own findings, such as gaps in the recorder's counters); the JSON's `axes` holds one entry
per node. --node N: that node's entry alone.

A record cut by a crash (no footer, or no /summary: the run's process died) is audited up to the
cut: the output names the cut (`cut`: why, the last frame's time, the last complete cycle) and
lists the gains in flight at it (`cut_off`), which are not problems. `hil recover` makes a whole
file of one without footer.

--against DRIVE.mcap checks the record against the drive's own (firmware-sim --record, hil bench
--drive-record; hil/record/against.py): every gains the host sent received and applied once, at
the sample the host's record says, with its values, or named with its reason (lost to an injected
fault, lost on the bus, refused, late). Its findings go under `against` in the JSON.
--key-file F (security.mode cmac; hil/record/reverify.py) verifies every authenticated frame again
with F's drive keys, by the drive's own rules, and names a frame that verified on the bus but not
here, or the reverse (against the drive's verdicts in its own record; in the host's, against the
gains the drive acknowledged). Its findings go under `security`.
Exit 0 when ok (a cut record too, when consistent up to the cut; --strict: 1 for a cut record),
1 when a check failed, 2 for a node the record has not (one line naming it).
"""

from __future__ import annotations

import argparse

from hil.commands.common import emit

HELP = "check a run record: counters, acknowledgements, deadlines, bounds, recomputed metrics (per axis)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--node", type=int, metavar="N", help="audit one axis (node id) of a record of several")
    p.add_argument("--strict", action="store_true", help="exit 1 for a record cut by a crash, however consistent")
    p.add_argument("--against", metavar="DRIVE.mcap",
                   help="check the record against the drive's own record (firmware-sim --record)")
    p.add_argument("--key-file", metavar="F",
                   help="security.mode cmac: verify every authenticated frame again with the drive keys of F, "
                        "and name any that verified on the bus but not here, or the reverse")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _status(out: dict, cut: bool) -> str:
    return ("ok, cut" if cut else "ok") if out["ok"] else "FAILED"


def _cut_lines(out: dict) -> list[str]:
    c = out["cut"]
    if c is None:
        return []
    where = (f"last complete cycle at step {c['last_cycle_step']} (t={c['last_cycle_t']} s)"
             if c["last_cycle_step"] is not None else "no complete cycle")
    t = f"{c['last_frame_after_s']:.3f} s into the record" if c["last_frame_after_s"] is not None else "n/a"
    return [f"  cut: {c['why']}; last frame {t}, {where}"]


def _cut_off_lines(out: dict) -> list[str]:
    """The gains in flight at the cut or at a drive's restart (never acknowledged: not problems)."""
    lines = []
    for at in ("the cut", "a drive restart"):
        off = ", ".join(f"gains seq {g['gains_seq']}" + (f" of node {g['node']}" if len(out["axes"]) > 1 else "")
                        for g in out["cut_off"] if g["at"] == at)
        if off:
            lines.append(f"  cut off (in flight at {at}): {off}")
    return lines


def _node_line(log: str, a: dict, truncated: bool) -> str:
    return (f"{log} node {a['node']}: {_status(a, truncated)}: {a['frames']} frames, {a['cycles']} cycles, "
            f"{a['unacked']} unacked, {a['deadline_misses']} deadline misses, {a['problem_count']} problems")


def run(args: argparse.Namespace) -> int:
    from hil.record.audit import audit
    from hil.record.reader import read_log

    out = audit(read_log(args.log))
    truncated = out["cut"] is not None
    if args.node is not None:
        entry = next((a for a in out["axes"] if a["node"] == args.node), None)
        if entry is None:
            raise ValueError(f"{args.log}: --node {args.node}: no such axis in the record (its nodes: "
                             f"{', '.join(str(a['node']) for a in out['axes']) or 'none'})")
        entry = {**entry, "truncated": out["truncated"], "cut": out["cut"]}
        emit(entry, args.json, [_node_line(args.log, entry, truncated), *(f"  - {p}" for p in entry["problems"])])
        return 0 if entry["ok"] and not (args.strict and truncated) else 1
    total = (f"{out['frames']} frames, {out['gaps']} gaps, {out['unacked']} unacked, "
             f"{out['deadline_misses']} deadline misses, {out['problem_count']} problems")
    if len(out["axes"]) > 1:
        lines = []
        for a in out["axes"]:
            lines += [_node_line(args.log, a, truncated), *(f"  - {p}" for p in a["problems"])]
        lines += [f"{args.log} total: {_status(out, truncated)}: {total}", *(f"  - {p}" for p in out["bus_problems"])]
    else:   # one axis: as before there were several
        lines = [f"{args.log}: {_status(out, truncated)}: {total}",
                 *(f"  - {p}" for p in out["problems"])]   # (a finding repeated: once, with its count)
    extra: list[str] = []
    if args.against:
        from hil.record.against import against

        out["against"] = vs = against(read_log(args.log), read_log(args.against))
        extra = _against_lines(args.against, vs)
    if args.key_file:
        from hil.record.reverify import reverify
        from hil.security.keys import load_key_file

        out["security"] = sec = reverify(read_log(args.log), load_key_file(args.key_file))
        extra += [f"security ({args.key_file}, against {sec['compared_with']}): {'ok' if sec['ok'] else 'FAILED'}: "
                  f"{sec['verified']} gains verified, {sec['syncs']} syncs, " + ", ".join(f"{r} {sec[r]}" for r in
                                                              ("mac_fail", "freshness_fail", "malformed", "unpaired")),
                  *(f"  - {m}" for m in sec["mismatches"])]
    ok = out["ok"] and (not args.against or out["against"]["ok"]) and (not args.key_file or out["security"]["ok"])
    emit(out, args.json, lines + _cut_lines(out) + _cut_off_lines(out) + extra)
    return 0 if ok and not (args.strict and truncated) else 1


def _against_lines(path: str, vs: dict) -> list[str]:
    """The check against the drive's record: its counts, each gains named with its reason, its problems."""
    lines = [f"against {path}: {'ok' if vs['ok'] else 'FAILED'}: {vs['gains_sent']} gains sent, "
             f"{vs['applied_once']} applied once ({vs['on_time']} on time, {len(vs['late'])} late, "
             f"{vs['late_effects']} late effects), {len(vs['refused'])} refused, {len(vs['lost'])} lost "
             f"({vs['lost_injected']} to injected faults)"]
    for kind in ("lost", "refused", "late"):
        for g in vs[kind][:20]:
            lines.append(f"  {kind}: gains seq {g['seq']} of node {g['node']}: {g['reason']}")
        if len(vs[kind]) > 20:
            lines.append(f"  {kind}: ... and {len(vs[kind]) - 20} more")
    return lines + [f"  - {p}" for p in vs["problems"]]
