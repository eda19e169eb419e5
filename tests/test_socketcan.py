"""The bench over real Linux SocketCAN (vcan0), with Debian's can-utils as an independent peer.

Deselected by default (pytest.ini: -m 'not socketcan'); run with `pytest -m socketcan`. Needs a
vcan0 interface: on an ordinary Linux machine `modprobe vcan; ip link add dev vcan0 type vcan;
ip link set up vcan0`; on a kernel without CAN, inside ../shared/tools/vcan-vm/run-in-vcan-vm.sh
(Python is ~15x slower there: lockstep only, short scenarios, long timeouts).
"""

from __future__ import annotations

import json
import math
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

import cantools
import pytest

pytestmark = [
    pytest.mark.socketcan,
    pytest.mark.skipif(not Path("/sys/class/net/vcan0").exists(), reason="no vcan0 interface (/sys/class/net/vcan0)"),
]

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG = "configs/bench/socketcan-vcan0.yaml"
SHORT = ["scenario.duration_s=0.5"]          # 100 tuning periods: enough, and quick in the VM
DB = cantools.database.load_file(str(ROOT / "hil/protocol/drive.dbc"))
TIMEOUT = 600                                # generous: the VM runs Python ~15x slower


def _sets(sets) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


def _json(text: str) -> dict:
    lines = text.strip().splitlines()
    assert lines, "no output"
    return json.loads(lines[-1])


def _drive(*sets: str, start_timeout: float = 300.0) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "firmware-sim"), "--config", CONFIG, "--start-timeout", str(start_timeout),
                             *_sets(sets)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_heartbeat(timeout: float = 120.0) -> None:
    """Block until the drive emulator is on the bus (its first heartbeat, seen by candump)."""
    r = subprocess.run(["candump", "-L", "-n", "1", "-T", str(int(timeout * 1000)), "vcan0,001:7FF"],
                       capture_output=True, text=True, timeout=timeout + 30)
    assert r.stdout.strip(), f"no heartbeat on vcan0 within {timeout} s: {r.stderr}"


def _candump_lines(out: str) -> list[tuple[int, bytes]]:
    """(id, data) of candump -L lines: '(1700000000.123456) vcan0 01F#0D00000000000000'."""
    frames = []
    for line in out.strip().splitlines():
        _ts, _iface, frame = line.split()
        cid, data = frame.split("#")
        frames.append((int(cid, 16), bytes.fromhex(data)))
    return frames


def _stop(p: subprocess.Popen) -> str:
    if p.poll() is None:
        p.terminate()
    out, _err = p.communicate(timeout=60)
    return out


def _bench_with_drive(sets: list[str]) -> tuple[dict, dict]:
    """A firmware-sim process and `hil bench` against it over vcan0, both with `sets`: the bench's
    JSON and the drive's. Both start at once (each takes ~20 s to import in the VM); the host waits
    for the drive."""
    drive = _drive(*sets)
    try:
        r = subprocess.run([str(BIN / "hil"), "bench", "--config", CONFIG, "--json",
                            *_sets([*sets, "link.attach_timeout_s=300"])],
                           cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT)
        if r.returncode != 0:
            drive.kill()
            _d_out, d_err = drive.communicate()
            pytest.fail(f"hil bench exited {r.returncode}: {r.stderr[-3000:]}\ndrive's log:\n{d_err[-4000:]}")
        out = _json(r.stdout)
        d_out, d_err = drive.communicate(timeout=TIMEOUT)
    finally:
        if drive.poll() is None:
            drive.kill()
            drive.communicate()
    assert drive.returncode == 0, d_err[-4000:]
    return out, _json(d_out)


def test_bench_end_to_end_over_vcan0():
    out, s = _bench_with_drive(SHORT)
    assert out["done"] and out["time_mode"] == "lockstep" and out["quantization"] == "wire"
    assert out["sim_s"] == 0.5 and out["cycles"] == out["windows"] == 100
    assert out["frames"]["lost"] == 0 and out["frames"]["rejected"] == 0 and out["deadline_misses"] == 0
    assert s["started"] and s["samples"] == 100_000 and s["fallback"] is False and s["rejected"] == 0
    assert s["acks"] == 100 and s["ise"] == pytest.approx(out["ise"], rel=1e-6)   # the host has the float32 ISE


@pytest.fixture(scope="module")
def idle_drive():
    """A drive emulator on vcan0, idle (not started), in real-time mode so that valid gains apply at once."""
    drive = _drive("time_mode=realtime")
    try:
        _wait_heartbeat()
        yield drive
    finally:
        _stop(drive)


def _cansend(frame: str) -> None:
    subprocess.run(["cansend", "vcan0", frame], check=True, timeout=30)


def _dump(filter_: str, n: int, timeout_s: float = 60.0) -> subprocess.Popen:
    p = subprocess.Popen(["candump", "-L", "-n", str(n), "-T", str(int(timeout_s * 1000)), f"vcan0,{filter_}"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(0.5)   # let candump bind before anything is sent
    return p


@pytest.mark.skipif(shutil.which("cansend") is None or shutil.which("candump") is None,
                    reason="can-utils not installed (apt-get install can-utils)")
def test_cansend_set_vel_gains_in_odrive_layout(idle_drive):
    good = struct.pack("<ff", 12.5, 150.0).hex().upper()
    nan = struct.pack("<ff", math.nan, 1.0).hex().upper()
    big = struct.pack("<ff", 1.0, 1e6).hex().upper()
    dump = _dump("01F:7FF", 5)                            # Bench_Drive: Gains_Ack and Error_Report
    _cansend("01E#0000000000000000")                      # a Bench_Host heartbeat: this host speaks the extensions
    for data in (good, nan, big):
        _cansend(f"01B#{data}")
    out, err = dump.communicate(timeout=120)
    frames = _candump_lines(out)
    assert len(frames) == 5, (out, err)
    msgs = [DB.decode_message(cid, data, decode_choices=False) for cid, data in frames]
    acks = [(m["Ack_Seq"], m["Ack_Result"]) for m in msgs if m["Drive_Mux"] == 13]
    errors = [(m["Error_Code"], m["Rejected_Id"]) for m in msgs if m["Drive_Mux"] == 15]
    assert acks == [(0, 0), (1, 1), (2, 2)]               # APPLIED, NOT_FINITE, OUT_OF_BOUNDS
    assert errors == [(2, 0x01B), (3, 0x01B)]              # NOT_FINITE, OUT_OF_BOUNDS


@pytest.mark.skipif(shutil.which("candump") is None, reason="can-utils not installed (apt-get install can-utils)")
def test_candump_reads_the_drive_heartbeat(idle_drive):
    r = subprocess.run(["candump", "-L", "-n", "3", "-T", "60000", "vcan0,001:7FF"], capture_output=True, text=True,
                       timeout=120)
    frames = _candump_lines(r.stdout)
    assert len(frames) == 3, r.stderr
    for cid, data in frames:
        assert cid == 0x001 and len(data) == 8
        hb = DB.decode_message(cid, data, decode_choices=False)
        assert hb["Axis_State"] == 1 and hb["Axis_Error"] == 0          # idle, no error
        assert hb["Controller_Error_Flag"] == 0 and hb["Trajectory_Done_Flag"] == 0
        assert struct.unpack("<IB", data[:5]) == (0, 1)                 # ODrive's layout, by hand


def test_vcan0_is_a_can_device():
    assert Path("/sys/class/net/vcan0/type").read_text().strip() == "280", "vcan0 is not ARPHRD_CAN"


# the fault layer (hil/bus/faults.py) on the host's side of vcan0: 3 % of the drive's frames dropped,
# seeded. The drive gets the same faults section: it does not inject anything, it only announces
# each lockstep wait (Lockstep_Await) so that the host can answer the windows it lost. 50 tuning
# periods (the VM is slow); lockstep and seeded, so the same frames are lost every time
# (node 5: the module's idle drive at node 0 is still on vcan0 while this runs)
FAULTS = ["faults.drive_to_host.drop_rate=0.03", "node_id=5"]
QUARTER = ["scenario.duration_s=0.25"]


def test_fault_layer_over_vcan0_drops_the_drives_frames_and_the_run_completes():
    out, s = _bench_with_drive([*QUARTER, *FAULTS])
    f = out["faults"]["drive_to_host"]
    assert f["dropped"] > 0 and f["delivered"] == f["offered"] - f["dropped"]
    assert out["done"] and out["sim_s"] == 0.25
    assert out["incomplete_windows"] > 0
    assert out["cycles"] + out["incomplete_windows"] == 50       # each window tuned on, or counted and kept
    assert s["started"] and s["samples"] == 50_000 and s["fallback"] is False
    assert s["acks"] == out["cycles"] and s["unpaired_gains"] == 0 and s["stale_gains"] == 0
    # lockstep with seeded faults is the same run on any bus: python-can's virtual bus, in process
    # (with the vcan0 config's long timeouts: the VM is slow, and timeouts do not change a lockstep run)
    ref = subprocess.run([str(BIN / "hil"), "bench", "--config", "configs/bench/lockstep-virtual.yaml", "--spawn-drive",
                          "--json", *_sets([*QUARTER, *FAULTS, "link.answer_timeout_s=60", "link.drive_timeout_s=60"])],
                         cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT)
    assert ref.returncode == 0, ref.stderr[-3000:]
    ref = _json(ref.stdout)
    # (not the fault counts: the host also counts, and draws for, the heartbeats of a drive that
    # idled before it attached, a wall-clock number)
    assert (out["ise"], out["incomplete_windows"], out["cycles"], out["frames"]["lost"]) == (
        ref["ise"], ref["incomplete_windows"], ref["cycles"], ref["frames"]["lost"])
