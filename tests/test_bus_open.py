"""Every side opens its bus through hil.bus.open: a udp_multicast bus gets a receive buffer
large enough for a scheduler's hiccup, a virtual bus is left as it is."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import yaml

from hil.bus.open import RECEIVE_BUFFER_BYTES, open_can, receive_buffer_bytes

ROOT = Path(__file__).resolve().parents[1]
NETNS_BUS = yaml.safe_load((ROOT / "configs/bus/netns-udp.yaml").read_text())


def test_a_virtual_bus_is_opened_as_python_can_opens_it():
    bus = open_can({"interface": "virtual", "channel": "open-test"})
    try:
        assert isinstance(bus, can.BusABC) and receive_buffer_bytes(bus) is None
    finally:
        bus.shutdown()


def test_a_udp_multicast_bus_gets_the_large_receive_buffer(netns):
    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    code = ("import json, sys; from hil.bus.open import open_can, receive_buffer_bytes; "
            "import can; cfg = json.loads(sys.argv[1]); b = open_can(cfg); p = can.Bus(**cfg); "
            "print(receive_buffer_bytes(b), receive_buffer_bytes(p)); b.shutdown(); p.shutdown()")
    r = subprocess.run([str(ROOT / "scripts/netns-bus.sh"), "exec", netns, sys.executable, "-c", code,
                        json.dumps(NETNS_BUS)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    ours, plain = map(int, r.stdout.split())
    assert ours == 2 * min(RECEIVE_BUFFER_BYTES, rmem_max) > plain   # (Linux reports twice the size asked)
