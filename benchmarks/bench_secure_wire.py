"""What authenticated gains cost on the wire path (issue 25): per answer on the host, per gains
frame on the drive, the drive's freshness state write, and the tuner cycle with and without.

    python benchmarks/bench_secure_wire.py [--number 2000] [--repeat 7] [--runs 3]

Figures (timeit's best of --repeat runs of --number calls, divided by --number, in one process):
  host_answer_us   the host's answer as Host._send_gains sends it (encoded, handed to a link that
                   drops it): security none (Gains_Seq with its CRC, Set_Vel_Gains; CAN FD one
                   Answer_FD) against cmac (GainsSigner: Gains_Auth with the freshness value and
                   tag, Set_Vel_Gains; CAN FD one Answer_FD_Auth)
  drive_gains_us   a real firmware_sim Drive (real time, not stepped) receiving one answer's gains
                   frames and applying them (decode, gate, acknowledgement on a virtual bus):
                   none against cmac, its last accepted value kept in each store below
  state_write_us   one write of the last accepted value: the two slots in place (hil.security.slots,
                   the drive's) against tmp + os.replace (hil.security.files.atomic_write, the
                   foundation's), without and with fsync, in the temporary directory and in /dev/shm
  lockstep         --runs runs each of configs/bench/lockstep-virtual.yaml (drive and host in one
                   process, lockstep) with security none and cmac: the host's cycle_us p50 / p99
                   (identification and prediction: authentication is not in it) and wall_s, and
                   whether ISE and cycles are the same
Prints one JSON object: machine (lscpu's model name, CPUs, kernel, Python, load) and the figures.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import timeit
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import can  # noqa: E402

from firmware_sim.drive import Drive  # noqa: E402
from hil.config import load_bench  # noqa: E402
from hil.host.secure import GainsSigner  # noqa: E402
from hil.protocol import codec as P  # noqa: E402
from hil.security.files import atomic_write  # noqa: E402
from hil.security.keys import new_ring, write_key_file  # noqa: E402
from hil.security.slots import SlotState  # noqa: E402
from hil.sysinfo import machine  # noqa: E402

CONFIG = ROOT / "configs/bench/lockstep-virtual.yaml"
GAINS = {"Vel_Gain": 50.0, "Vel_Integrator_Gain": 150.0}


class NullLink:
    """What the signer and the host need of a DriveLink: send(name, signals), the frame encoded."""

    def __init__(self):
        self.codec = P.Codec(0)
        self.frames: list[can.Message] = []
        self.keep = False

    def send(self, name: str, signals: dict | None = None) -> can.Message:
        m = self.codec.encode(name, signals)
        if self.keep:
            self.frames.append(m)
        return m


def best_us(fn, number: int, repeat: int) -> float:
    return round(1e6 * min(timeit.repeat(fn, number=number, repeat=repeat)) / number, 3)


def fs_type(path: str) -> str | None:
    r = subprocess.run(["findmnt", "-n", "-o", "FSTYPE", "--target", path], capture_output=True, text=True)
    return (r.stdout.strip().splitlines() or [None])[0]


def host_answer(keys: Path, number: int, repeat: int) -> dict:
    out = {}
    link = NullLink()

    def none_classic():
        data = P.layout("Set_Vel_Gains").packer.encode(GAINS)
        link.send("Bench_Host", {"Host_Mux": P.HOST_GAINS_SEQ, "Gains_Seq": 7, "Gains_Crc": P.gains_crc(7, data),
                                 "Gains_Crc_Mode": 3})
        link.send("Set_Vel_Gains", GAINS)

    def none_fd():
        link.send("Answer_FD", {"Ans_Window_Seq": 3, "Ans_Keep_Gains": 0, "Ans_Gains_Seq": 7, "Ans_Kp": 50.0,
                                "Ans_Ki": 150.0})

    for frames, fn in (("classic", none_classic), ("fd", none_fd)):
        out[f"none_{frames}"] = best_us(fn, number, repeat)
    for frames in ("classic", "fd"):
        sets = ["security.mode=cmac", f"security.key_file={keys}"] + (["link.frames=fd"] if frames == "fd" else [])
        signer = GainsSigner(load_bench(CONFIG, sets))
        signer.start()
        seq = [0]

        def cmac_answer(signer=signer, fd=frames == "fd", seq=seq):
            if fd:
                signer.send_fd_answer(link, 3, seq[0] & 0xFFFF, 50.0, 150.0)
            else:
                signer.send_pair(link, seq[0] & 0xFFFF, "Set_Vel_Gains", GAINS)
            seq[0] += 1

        out[f"cmac_{frames}"] = best_us(cmac_answer, number, repeat)
    return out


def drive_gains(keys: Path, number: int, repeat: int, state_dir: str | None, fsync: bool, fd: bool,
                mode: str) -> float:
    """us per answer's gains frames handled by a real Drive."""
    sets = [f"bus.channel=bench-{uuid.uuid4().hex[:8]}", "time_mode=realtime"] + \
        (["link.frames=fd", "link.data_bitrate=5000000"] if fd else [])
    if mode == "cmac":
        sets += ["security.mode=cmac", f"security.key_file={keys}", "security.alarm_per_s=1e9",
                 f"security.state_fsync={str(fsync).lower()}"]
        sets += [f"security.state_dir={state_dir}"] if state_dir else []
    bench = load_bench(CONFIG, sets)
    bus = can.Bus(**bench["bus"])
    drive = Drive(bench, bus)
    drive.handle(P.Codec(0).encode("Bench_Host", {"Host_Mux": P.HOST_HEARTBEAT, "Host_Counter": 0, "Host_State": 1}))
    link = NullLink()
    link.keep = True
    total = number * repeat
    if mode == "cmac":
        signer = GainsSigner(bench)
        signer.start()
        signer.sync(link)
        for seq in range(total):
            if fd:
                signer.send_fd_answer(link, seq & 0xFFFF, seq & 0xFFFF, 50.0, 150.0)
            else:
                signer.send_pair(link, seq & 0xFFFF, "Set_Vel_Gains", GAINS)
    else:
        for seq in range(total):
            if fd:
                link.send("Answer_FD", {"Ans_Window_Seq": seq & 0xFFFF, "Ans_Keep_Gains": 0,
                                        "Ans_Gains_Seq": seq & 0xFFFF, "Ans_Kp": 50.0, "Ans_Ki": 150.0})
            else:
                data = P.layout("Set_Vel_Gains").packer.encode(GAINS)
                link.send("Bench_Host", {"Host_Mux": P.HOST_GAINS_SEQ, "Gains_Seq": seq & 0xFFFF,
                                         "Gains_Crc": P.gains_crc(seq & 0xFFFF, data), "Gains_Crc_Mode": 3})
                link.send("Set_Vel_Gains", GAINS)
    frames = iter(link.frames)
    per = 1 if fd else 2
    if mode == "cmac" and not fd:
        drive.handle(next(frames))
        drive.handle(next(frames))          # (the sync)

    def one():
        for _ in range(per):
            drive.handle(next(frames))

    us = best_us(one, number, repeat)
    applied = len(drive.applied)
    assert applied == min(total, 8192) or applied == 8192, applied
    if drive.security is not None:
        assert drive.security.summary()["verified"] == total
        drive.security.close()
    bus.shutdown()
    return us


def state_write(number: int, repeat: int) -> dict:
    out = {}
    for base in dict.fromkeys([tempfile.gettempdir(), "/dev/shm"]):
        if not os.path.isdir(base):
            continue
        with tempfile.TemporaryDirectory(prefix="bench_secure", dir=base) as tmp:
            row = {}
            for fsync in (False, True):
                n = number if not fsync else max(1, number // 20)
                s = SlotState(Path(tmp) / f"s{int(fsync)}.slots", "00" * 16, fsync=fsync)
                v = [0]

                def slot_write(s=s, v=v):
                    v[0] += 1
                    s.write(v[0])

                row[f"slots{'_fsync' if fsync else ''}"] = best_us(slot_write, n, repeat)
                s.close()
                path = Path(tmp) / f"j{int(fsync)}.accepted"

                def json_write(path=path, fsync=fsync, v=v):
                    v[0] += 1
                    atomic_write(path, (json.dumps({"last_accepted": v[0]}) + "\n").encode(), fsync=fsync)

                row[f"tmp_replace{'_fsync' if fsync else ''}"] = best_us(json_write, max(1, n // 5), repeat)
            out[f"{base} ({fs_type(tmp)})"] = row
    return out


def lockstep(keys: Path, runs: int) -> dict:
    from hil.runs.bench import run_bench

    out = {}
    for mode in ("none", "cmac"):
        rows = []
        for _ in range(runs):
            sets = [f"bus.channel=bench-{uuid.uuid4().hex[:8]}"] + (
                ["security.mode=cmac", f"security.key_file={keys}"] if mode == "cmac" else [])
            s = run_bench(load_bench(CONFIG, sets), str(CONFIG), sets, spawn=True)
            rows.append(s)
        out[mode] = {"cycle_us_p50": [round(r["cycle_us"]["p50"], 1) for r in rows],
                     "cycle_us_p99": [round(r["cycle_us"]["p99"], 1) for r in rows],
                     "cycle_us_p99_median": round(statistics.median(r["cycle_us"]["p99"] for r in rows), 1),
                     "wall_s": [round(r["wall_s"], 2) for r in rows], "ise": rows[0]["ise"],
                     "cycles": rows[0]["cycles"]}
    out["same_ise_and_cycles"] = out["none"]["ise"] == out["cmac"]["ise"] and \
        out["none"]["cycles"] == out["cmac"]["cycles"]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--number", type=int, default=2000, help="calls per timed run")
    ap.add_argument("--repeat", type=int, default=7, help="timed runs; the best is kept")
    ap.add_argument("--runs", type=int, default=3, help="lockstep bench runs per security mode (0: none)")
    args = ap.parse_args()
    logging.getLogger("firmware_sim").setLevel(logging.ERROR)
    n, r = args.number, args.repeat
    out: dict = {"machine": machine(), "number": n, "repeat": r}
    with tempfile.TemporaryDirectory(prefix="bench_secure_keys") as tmp:
        keys = Path(tmp) / "keys.json"
        write_key_file(keys, new_ring([0]))
        out["host_answer_us"] = host_answer(keys, n, r)
        d = {"none_classic": drive_gains(keys, n, r, None, False, False, "none"),
             "none_fd": drive_gains(keys, n, r, None, False, True, "none")}
        for label, state_dir in ((f"slots in {tmp} ({fs_type(tmp)})", None),
                                 ("slots in /dev/shm", "/dev/shm" if os.path.isdir("/dev/shm") else None)):
            if label.endswith("/dev/shm") and state_dir is None:
                continue
            d[f"cmac_classic, {label}"] = drive_gains(keys, n, r, state_dir, False, False, "cmac")
            d[f"cmac_fd, {label}"] = drive_gains(keys, n, r, state_dir, False, True, "cmac")
        d[f"cmac_classic, slots fsync in {tmp}"] = drive_gains(keys, max(1, n // 20), r, None, True, False, "cmac")
        out["drive_gains_us"] = d
        out["state_write_us"] = state_write(n, r)
        if args.runs:
            out["lockstep"] = lockstep(keys, args.runs)
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
