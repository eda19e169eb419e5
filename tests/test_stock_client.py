"""A stock CAN Simple client (no tuning host) against `firmware-sim` in real time over the netns
bus: it sees an ODrive's own traffic (heartbeat, encoder estimates, answers to its requests) and
none of the bench's extensions, which go out only once a host has spoken them. Its Set_Vel_Gains
are applied with security.mode none; with cmac it still reads the drive as well, and its gains
are refused, each counted as unpaired (it has no authenticator to send).

The client is written from ODrive's CAN Simple layout with struct, not from the project's DBC.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

from helpers import HANG_S, stop, wait_for_line
from helpers import netns_popen as _popen

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
REALTIME = "configs/bench/realtime-netns.yaml"
SECONDS = 4.0

STOCK_CLIENT = ROOT / "benchmarks" / "stock_client.py"   # struct only, no project code


GAINS = 5


def _stock_run(netns, tmp_path, *sets: str) -> tuple[Counter, dict]:
    import yaml

    bus = yaml.safe_load(Path("configs/bus/netns-udp.yaml").read_text())
    log = tmp_path / "drive.log"
    args = [str(BIN / "firmware-sim"), "--config", REALTIME, "--log", str(log),
            "--set", f"scenario.duration_s={SECONDS + 1.5}", "--set", "link.watchdog_timeout_s=0.5"]
    for s in sets:
        args += ["--set", s]
    drive = _popen(netns, *args)
    client = _popen(netns, sys.executable, str(STOCK_CLIENT), str(SECONDS), json.dumps(bus), str(GAINS))
    try:
        out, err = client.communicate(timeout=HANG_S)
        wait_for_line(log, "done:")
        d_out, _ = drive.communicate(timeout=HANG_S)
    finally:
        stop(client, drive)
    assert client.returncode == 0, err
    seen = json.loads(out)
    counts = Counter({int(k): v for k, v in seen["counts"].items()})
    assert seen["extended"] == 0 and counts[0x1F] == 0                   # no extension frame at all
    assert set(counts) <= {0x001, 0x009, 0x014}                            # heartbeat, estimates, Get_Iq
    assert counts[0x014] == 3                                              # each Get_Iq request answered
    assert 8 <= counts[0x009] / counts[0x001] <= 12                        # estimates every 10 ms, heartbeat 100 ms
    summary = json.loads(d_out.strip().splitlines()[-1])
    assert summary["windows"] == 0 and summary["started"]
    assert summary["tx"] / summary["sim_s"] <= 150                         # frames per simulated second, all of them
    per_s = sum(counts.values()) / SECONDS
    print(f"stock client: {per_s:.0f} frames/s from the drive {dict(counts)}; drive behind the wall clock "
          f"{summary['realtime']['behind_ms']} ms, lag max {summary['realtime']['lag_ms']['max']} ms, "
          f"CPU {summary['cpu_pct']} %")
    return counts, summary


def test_a_stock_client_sees_only_odrive_traffic(netns, tmp_path):
    _counts, summary = _stock_run(netns, tmp_path)
    assert summary["final_gains"] == [60.0, 150.0] and summary["acks"] == GAINS    # its gains applied
    assert summary["security"]["mode"] == "none"


def test_a_stock_client_reads_a_cmac_drive_and_its_gains_are_refused(netns, tmp_path):
    from hil.security.keys import new_ring, write_key_file

    keys = tmp_path / "keys.json"
    write_key_file(keys, new_ring([0]))
    _counts, summary = _stock_run(netns, tmp_path, "security.mode=cmac", f"security.key_file={keys}")
    sec = summary["security"]
    assert sec["mode"] == "cmac" and sec["unpaired"] == GAINS                  # each refused, named unpaired
    assert sec["verified"] == sec["mac_fail"] == sec["freshness_fail"] == sec["malformed"] == 0
    assert not sec["alarm"] and summary["acks"] == 0 and summary["final_gains"] != [60.0, 150.0]
    assert summary["withheld"] >= 1          # (its Sync_Request: an extension, never sent to a stock client)


def test_the_drive_loads_the_get_iq_kernel_before_its_run():
    """_warm_window (before the first heartbeat) loads the kernel that gives a Get_Iq request its
    torque current: compiled at the first request on a cold numba cache, it stopped a stock
    client's real-time run for 373 ms."""
    import subprocess

    code = ("import can; from firmware_sim.drive import Drive; from hil.config import load_bench; "
            "from hil.models import bldc; "
            "b = load_bench('configs/bench/lockstep-virtual.yaml', ['bus.channel=warm-iq']); "
            "bus = can.Bus(**b['bus']); d = Drive(b, bus); before = bool(bldc.torque_current.signatures); "
            "d._warm_window(); print(before, bool(bldc.torque_current.signatures)); bus.shutdown()")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=HANG_S, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "True"]
