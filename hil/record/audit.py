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
Frames are decoded by id whatever their recorded direction (a passive log has none), and a
finding repeated many times is reported once with its count.
"""

from __future__ import annotations

import re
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


def audit(log: Log) -> dict:
    cfg = log.first("/config") or {}
    summary = log.first("/summary") or {}
    frames = log.topic("/can/frames")
    cycles = log.topic("/tuner/cycles")
    problems: list[str] = []
    run = cfg.get("run", cfg)
    tuner = run.get("tuner", {})
    dt = tuner.get("dt_s", 5e-6)
    period_steps = round(tuner.get("period_s", 5e-3) / dt)
    limits = cfg.get("drive", {"kp": tuner.get("prediction", {}).get("kp", [0, 1e9]),
                               "ki": tuner.get("prediction", {}).get("ki", [0, 1e9])})
    codec = P.Codec(cfg.get("node_id", 0))
    bitrate = cfg.get("link", {}).get("bitrate", 1e6)

    faults = log.topic("/faults")
    hit = {(e["id"], e["data"]) for e in faults}          # frames a fault touched, as sent
    acks_hit = set()                                      # gains seqs whose acknowledgement a fault touched
    for e in faults:
        if e["direction"] == "drive_to_host":
            try:
                f = codec.decode(can.Message(arbitration_id=e["id"], data=bytes.fromhex(e["data"]),
                                             is_extended_id=e["id"] > 0x7FF))
            except P.ProtocolError:
                continue
            if f is not None and f.name == "Bench_Drive" and f.signals.get("Drive_Mux") == P.MUX_ACK:
                acks_hit.add(int(f.signals["Ack_Seq"]))
    pair_frames: dict[int, list] = {}   # gains seq -> (id, data hex) of its Gains_Seq and gains frame
    gaps = []
    expected = {"tx": 0, "rx": 0}
    busy = 0.0
    armed = armed_frame = None
    next_seq = 0
    sets: dict[int, tuple] = {}      # gains seq -> (kp, ki, frame counter)
    acks: dict[int, tuple] = {}      # gains seq -> (result, effect sample)
    last_ise = None
    for rec in frames:
        d = rec["direction"]
        if rec["counter"] != expected[d]:
            gaps.append({"direction": d, "expected": expected[d], "found": rec["counter"],
                         "timestamp": rec["timestamp"]})
            problems.append(f"{d} frame {expected[d]} missing (next is {rec['counter']}, t={rec['timestamp']:.6f})")
        expected[d] = rec["counter"] + 1
        m = _msg(rec)
        busy += frame_time_s(len(m.data), bitrate, extended=m.is_extended_id, fd=m.is_fd)
        try:
            f = codec.decode(m)
        except P.ProtocolError as e:
            problems.append(f"{d} frame {rec['counter']}: {e}")
            continue
        if f is None:
            continue
        s = f.signals
        if f.name == "Bench_Host" and s.get("Host_Mux") == P.HOST_GAINS_SEQ:
            armed = int(s["Gains_Seq"])
            armed_frame = (m.arbitration_id, bytes(m.data).hex())
        elif f.name in ("Set_Vel_Gains", "Exact_Gains"):
            seq = armed if armed is not None else next_seq
            pair_frames[seq] = [(m.arbitration_id, bytes(m.data).hex())] + ([armed_frame] if armed is not None else [])
            armed, next_seq = None, (seq + 1) & 0xFFFF
            exact = f.name == "Exact_Gains"
            sets[seq] = (s["X_Kp" if exact else "Vel_Gain"], s["X_Ki" if exact else "Vel_Integrator_Gain"],
                         rec["counter"], exact)
        elif f.name == "Bench_Drive" and s.get("Drive_Mux") == P.MUX_ACK:
            acks[int(s["Ack_Seq"])] = (int(s["Ack_Result"]), int(s["Effect_Sample"]))
        elif f.name == "Bench_Drive" and s.get("Drive_Mux") == P.MUX_METRICS:
            last_ise = float(s["ISE"])
        elif f.name == "Exact_Metrics":
            last_ise = float(s["X_ISE"])

    unacked = sorted(seq for seq in sets if seq not in acks)
    injected = [seq for seq in unacked if seq in acks_hit or any(p in hit for p in pair_frames.get(seq, ()))]
    for seq in unacked:
        if seq not in injected:
            problems.append(f"gains seq {seq} (tx frame {sets[seq][2]}) never acknowledged")
    window_step = {c["gains_seq"]: c["step"] for c in cycles if c.get("gains_seq") is not None}
    misses = 0
    out_of_bounds = []
    for seq, (result, effect) in acks.items():
        if seq in window_step and result == 0 and effect - window_step[seq] > period_steps:
            misses += 1
        if result == 0 and seq in sets:
            kp, ki, counter, _exact = sets[seq]
            (klo, khi), (ilo, ihi) = limits["kp"], limits["ki"]
            if not (klo <= kp <= khi and ilo <= ki <= ihi):
                out_of_bounds.append(seq)
                problems.append(f"gains seq {seq} (tx frame {counter}) applied outside bounds: kp={kp} ki={ki}")
    misses += sum(1 for seq in unacked if seq in window_step)
    for c in cycles:
        seq = c.get("gains_seq")
        if seq is None or seq not in sets:
            if frames and seq is not None:
                problems.append(f"cycle at step {c['step']}: gains seq {seq} was never sent")
            continue
        kp, ki, counter, exact = sets[seq]
        wire = tuple(c["gains"]) if exact else (f32(c["gains"][0]), f32(c["gains"][1]))
        if (kp, ki) != wire:
            problems.append(f"tx frame {counter} carries kp={kp} ki={ki}, but the tuner decided {c['gains']} "
                            f"at step {c['step']}")
        if not frames:
            break
    if not frames:   # an in-process record: the gains themselves must lie in the tuner's bounds
        for c in cycles:
            kp, ki = c["gains"]
            (klo, khi), (ilo, ihi) = limits["kp"], limits["ki"]
            if not (klo <= kp <= khi and ilo <= ki <= ihi):
                problems.append(f"cycle at step {c['step']}: gains {c['gains']} outside bounds")

    recomputed = {"cycles": len(cycles), "deadline_misses": misses, "tx": expected["tx"], "rx": expected["rx"]}
    if summary:
        if summary.get("cycles") is not None and summary["cycles"] != len(cycles):
            problems.append(f"summary says {summary['cycles']} cycles, the record holds {len(cycles)}")
        if frames and summary.get("deadline_misses") is not None and summary["deadline_misses"] != misses:
            problems.append(f"summary says {summary['deadline_misses']} deadline misses, the record shows {misses}")
        if frames and "frames" in summary:
            for d in ("tx", "rx"):
                if summary["frames"][d] != expected[d]:
                    problems.append(f"summary says {summary['frames'][d]} {d} frames, the record holds {expected[d]}")
        if last_ise is not None and summary.get("ise_wire_f32") is not None and summary["ise_wire_f32"] != last_ise:
            problems.append(f"summary ISE {summary['ise_wire_f32']} differs from the drive's last Metrics {last_ise}")
    sim_s = summary.get("sim_s") or 0.0
    recomputed["bus_load_pct"] = 100.0 * busy / sim_s if sim_s and frames else None
    recomputed["ise_from_metrics"] = last_ise
    findings = _summarise(problems)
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
        "problems": findings[:50],
        "problem_count": len(problems),
        "injected": dict(sorted(Counter(e["kind"] for e in faults).items())),
        "unacked_by_injected_faults": len(injected),
        "reader_stopped_at": log.error,
    }


def _summarise(problems: list[str]) -> list[str]:
    """Each kind of finding once: alone as it is, repeated as its first instance and a count."""
    kinds: dict[str, list[str]] = {}
    for p in problems:
        kinds.setdefault(re.sub(r"[-+]?\d[\d.e+-]*", "N", p), []).append(p)
    return [v[0] if len(v) == 1 else f"{v[0]} (and {len(v) - 1} more like it)" for v in kinds.values()]
