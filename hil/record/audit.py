"""Check a run record with nothing but the record.

- frame counters contiguous in each direction (a deleted frame leaves a gap);
- every Set_Vel_Gains (or Exact_Gains) acknowledged by a Gains_Ack of its sequence number;
- deadlines: each set of gains took effect within one tuning period of its window;
- no gains outside the drive's bounds were applied;
- each gains frame carries what the tuner decided (an altered payload differs);
- the metrics recomputed from the record (cycles, deadline misses, frame counts, bus load, the
  drive's last reported ISE) match the recorded summary.
A file cut short by a crash is reported as truncated, not corrupt.

A run with injected faults (the /faults channel, hil.faults) audits ok when everything amiss is
explained by them: an unacknowledged set of gains is injected when a recorded fault hit its
Gains_Seq, its gains frame or its acknowledgement; what no fault explains stays a problem.
Frames are decoded by id whatever their recorded direction and whichever sender the DBC gives
their message (a passive log, such as python-can's can.Logger writes, has no meaningful direction);
a record without config decodes each frame as its own node's (P.split_id). A finding repeated
many times (the same kind for the same DBC message) is reported once with its count.
"""

from __future__ import annotations

import struct
from collections import Counter

import can

from hil.protocol import codec as P
from hil.protocol.budget import frame_time_s
from hil.record.reader import Log


def _msg(rec: dict) -> can.Message:
    return can.Message(timestamp=rec["timestamp"], arbitration_id=rec["id"], is_extended_id=rec["is_extended"],
                       is_remote_frame=rec.get("is_rtr", False), is_error_frame=rec.get("is_error", False),
                       is_fd=rec.get("is_fd", False), dlc=rec["dlc"], data=bytes(rec["data"]),
                       channel=rec.get("channel") or None)


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


class _Decoder:
    """Decodes a record's frames by their id. A record with a config holds one node's frames
    (others' are skipped); one without (a passive log, python-can's can.Logger) decodes each frame
    as its own node's (P.split_id), whichever sender the DBC gives its message (a passive log's
    frames carry no meaningful direction)."""

    def __init__(self, node_id: int | None):
        self.node = node_id
        self._codecs: dict[int, P.Codec] = {}

    def codec(self, node: int) -> P.Codec:
        c = self._codecs.get(node)
        if c is None:
            c = self._codecs[node] = P.Codec(node)
        return c

    def decode(self, m: can.Message) -> tuple[P.Frame | None, str | None]:
        """(frame, None), (None, None) for another node's frame, or (frame, name) for a frame whose
        11-bit message came with a 29-bit id (python-can's default is_extended_id=True): decoded
        as the DBC message of that id, as cantools reads it, and named for a finding. Raises
        ProtocolError."""
        node, _cmd = P.split_id(m.arbitration_id)
        if self.node is not None and node != self.node:
            return None, None
        codec = self.codec(node)
        try:
            return codec.decode(m), None
        except P.ProtocolError as e:
            if e.code != P.UNKNOWN_ID or not m.is_extended_id or m.arbitration_id > 0x7FF:
                raise
            std = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=False,
                              is_remote_frame=m.is_remote_frame, is_fd=m.is_fd, dlc=m.dlc, data=m.data,
                              check=False)
            try:
                f = codec.decode(std)
            except P.ProtocolError:
                raise e from None
            return f, f.name


class _Findings:
    """The problems found, each with its kind: (what, DBC message or place) when it can repeat."""

    def __init__(self):
        self.items: list[tuple[tuple, str]] = []

    def add(self, kind: tuple, text: str) -> None:
        self.items.append((kind, text))

    def __len__(self) -> int:
        return len(self.items)

    def folded(self) -> list[str]:
        """Each kind of finding once, in the order first found: alone as it is, repeated as its
        first instance and a count."""
        kinds: dict[tuple, list[str]] = {}
        for kind, text in self.items:
            kinds.setdefault(kind, []).append(text)
        return [v[0] if len(v) == 1 else f"{v[0]} (and {len(v) - 1} more like it)" for v in kinds.values()]


def audit(log: Log) -> dict:
    cfg = log.first("/config") or {}
    summary = log.first("/summary") or {}
    frames = log.topic("/can/frames")
    cycles = log.topic("/tuner/cycles")
    problems = _Findings()
    run = cfg.get("run", cfg)
    tuner = run.get("tuner", {})
    dt = tuner.get("dt_s", 5e-6)
    period_steps = round(tuner.get("period_s", 5e-3) / dt)
    limits = cfg.get("drive", {"kp": tuner.get("prediction", {}).get("kp", [0, 1e9]),
                               "ki": tuner.get("prediction", {}).get("ki", [0, 1e9])})
    node_id = cfg.get("node_id", 0) if cfg else None    # no config: each frame's own node
    decoder = _Decoder(node_id)
    bitrate = cfg.get("link", {}).get("bitrate", 1e6)

    faults = log.topic("/faults")
    hit = {(e["id"], e["data"]) for e in faults}          # frames a fault touched, as sent
    acks_hit = set()                                      # (node, gains seq) whose acknowledgement a fault touched
    for e in faults:
        if e["direction"] == "drive_to_host":
            try:
                f, _ = decoder.decode(can.Message(arbitration_id=e["id"], data=bytes.fromhex(e["data"]),
                                                  is_extended_id=e["id"] > 0x7FF))
            except P.ProtocolError:
                continue
            if f is not None and f.name == "Bench_Drive" and f.signals.get("Drive_Mux") == P.MUX_ACK:
                acks_hit.add((f.node, int(f.signals["Ack_Seq"])))
    pair_frames: dict[tuple, list] = {}   # (node, gains seq) -> (id, data hex) of its Gains_Seq and gains frame
    gaps = []
    expected = {"tx": 0, "rx": 0}
    busy = 0.0
    armed: dict[int, tuple] = {}     # node -> (gains seq, (id, data hex)) of its last Gains_Seq
    next_seq: dict[int, int] = {}    # node -> the number of its next unnumbered gains
    sets: dict[tuple, tuple] = {}    # (node, gains seq) -> (kp, ki, frame counter, exact, message)
    acks: dict[tuple, tuple] = {}    # (node, gains seq) -> (result, effect sample)
    last_ise = None
    for rec in frames:
        d = rec.get("direction") or "rx"    # (a record without directions: one stream)
        counter = rec.get("counter")
        if counter is not None:
            if counter != expected.setdefault(d, 0):
                gaps.append({"direction": d, "expected": expected[d], "found": counter,
                             "timestamp": rec["timestamp"]})
                problems.add(("gap", d), f"{d} frame {expected[d]} missing (next is {counter}, "
                                         f"t={rec['timestamp']:.6f})")
            expected[d] = counter + 1
        m = _msg(rec)
        busy += frame_time_s(len(m.data), bitrate, extended=m.is_extended_id, fd=m.is_fd)
        try:
            f, wrong_format = decoder.decode(m)
        except P.ProtocolError as e:
            problems.add(("decode", e.code, m.is_extended_id, P.split_id(m.arbitration_id)[1]),
                         f"{d} frame {counter}: {e}")
            continue
        if f is None:
            continue
        if wrong_format:
            problems.add(("29-bit id", f.name), f"{d} frame {counter}: {f.name} (id 0x{m.arbitration_id:X}) came "
                                                f"with a 29-bit id; the DBC's is an 11-bit frame (a drive ignores it)")
            continue
        s = f.signals
        node = f.node
        if f.name == "Bench_Host" and s.get("Host_Mux") == P.HOST_GAINS_SEQ:
            armed[node] = (int(s["Gains_Seq"]), (m.arbitration_id, bytes(m.data).hex()))
        elif f.name in ("Set_Vel_Gains", "Exact_Gains"):
            seq, armed_frame = armed.pop(node, (None, None))
            if seq is None:
                seq = next_seq.get(node, 0)
            pair_frames[node, seq] = [(m.arbitration_id, bytes(m.data).hex())] + ([armed_frame] if armed_frame else [])
            next_seq[node] = (seq + 1) & 0xFFFF
            exact = f.name == "Exact_Gains"
            sets[node, seq] = (s["X_Kp" if exact else "Vel_Gain"], s["X_Ki" if exact else "Vel_Integrator_Gain"],
                               counter, exact, f.name)
        elif f.name == "Bench_Drive" and s.get("Drive_Mux") == P.MUX_ACK:
            acks[node, int(s["Ack_Seq"])] = (int(s["Ack_Result"]), int(s["Effect_Sample"]))
        elif f.name == "Bench_Drive" and s.get("Drive_Mux") == P.MUX_METRICS:
            last_ise = float(s["ISE"])
        elif f.name == "Exact_Metrics":
            last_ise = float(s["X_ISE"])

    several = len({node for node, _seq in sets} | {node for node, _seq in acks}) > 1

    def gains(key: tuple) -> str:
        return f"gains seq {key[1]}" + (f" of node {key[0]}" if several else "")

    unacked = sorted(key for key in sets if key not in acks)
    injected = [key for key in unacked if key in acks_hit or any(p in hit for p in pair_frames.get(key, ()))]
    for key in unacked:
        if key not in injected:
            problems.add(("unacked", sets[key][4]), f"{gains(key)} (tx frame {sets[key][2]}) never acknowledged")
    window_step = {(node_id, c["gains_seq"]): c["step"] for c in cycles if c.get("gains_seq") is not None}
    misses = 0
    out_of_bounds = []
    for key, (result, effect) in acks.items():
        if key in window_step and result == 0 and effect - window_step[key] > period_steps:
            misses += 1
        if result == 0 and key in sets:
            kp, ki, counter, _exact, name = sets[key]
            (klo, khi), (ilo, ihi) = limits["kp"], limits["ki"]
            if not (klo <= kp <= khi and ilo <= ki <= ihi):
                out_of_bounds.append(key)
                problems.add(("out of bounds", name),
                             f"{gains(key)} (tx frame {counter}) applied outside bounds: kp={kp} ki={ki}")
    misses += sum(1 for key in unacked if key in window_step)
    for c in cycles:
        key = (node_id, c.get("gains_seq"))
        if key[1] is None or key not in sets:
            if frames and key[1] is not None:
                problems.add(("never sent",), f"cycle at step {c['step']}: gains seq {key[1]} was never sent")
            continue
        kp, ki, counter, exact, name = sets[key]
        wire = tuple(c["gains"]) if exact else (f32(c["gains"][0]), f32(c["gains"][1]))
        if (kp, ki) != wire:
            problems.add(("altered", name), f"tx frame {counter} carries kp={kp} ki={ki}, but the tuner decided "
                                            f"{c['gains']} at step {c['step']}")
        if not frames:
            break
    if not frames:   # an in-process record: the gains themselves must lie in the tuner's bounds
        for c in cycles:
            kp, ki = c["gains"]
            (klo, khi), (ilo, ihi) = limits["kp"], limits["ki"]
            if not (klo <= kp <= khi and ilo <= ki <= ihi):
                problems.add(("cycle out of bounds",), f"cycle at step {c['step']}: gains {c['gains']} outside bounds")

    recomputed = {"cycles": len(cycles), "deadline_misses": misses, "tx": expected["tx"], "rx": expected["rx"]}
    if summary:
        if summary.get("cycles") is not None and summary["cycles"] != len(cycles):
            problems.add(("summary", "cycles"),
                         f"summary says {summary['cycles']} cycles, the record holds {len(cycles)}")
        if frames and summary.get("deadline_misses") is not None and summary["deadline_misses"] != misses:
            problems.add(("summary", "deadline_misses"),
                         f"summary says {summary['deadline_misses']} deadline misses, the record shows {misses}")
        if frames and "frames" in summary:
            for d in ("tx", "rx"):
                if summary["frames"][d] != expected[d]:
                    problems.add(("summary", d),
                                 f"summary says {summary['frames'][d]} {d} frames, the record holds {expected[d]}")
        if last_ise is not None and summary.get("ise_wire_f32") is not None and summary["ise_wire_f32"] != last_ise:
            problems.add(("summary", "ise"),
                         f"summary ISE {summary['ise_wire_f32']} differs from the drive's last Metrics {last_ise}")
    sim_s = summary.get("sim_s") or 0.0
    recomputed["bus_load_pct"] = 100.0 * busy / sim_s if sim_s and frames else None
    recomputed["ise_from_metrics"] = last_ise
    return {
        "ok": not problems and not log.truncated,
        "truncated": log.truncated,
        "corrupt": False,
        "frames": len(frames),
        "gaps": len(gaps),
        "unacked": len(unacked),
        "deadline_misses": misses,
        "out_of_bounds": len(out_of_bounds),
        "recomputed": recomputed,
        "problems": problems.folded()[:50],
        "problem_count": len(problems),
        "injected": dict(sorted(Counter(e["kind"] for e in faults).items())),
        "unacked_by_injected_faults": len(injected),
        "reader_stopped_at": log.error,
    }
