"""The kernel's own packet loss on the netns bus (the non-deterministic alternative to the bench's
fault layer, docs/faults.md): `tc netem loss` on the namespace's loopback where the kernel has
netem, and nftables' random drop (scripts/netns-bus.sh loss) for kernels built without it (this
machine's: CONFIG_NET_SCH_NETEM is not set). The bench must see the loss and still complete.

Needs root and `ip netns` (skipped otherwise, like tests/test_bench_processes.py); each backend is
skipped, with the script's reason, where the kernel or the machine lacks it. Creates and deletes
its own namespace. The loss is the kernel's, so which frames are lost differs run to run: the
checks hold for any draw that loses a window frame, which at 2 % of ~3000 packets is all but
certain (P(no window frame lost) < 1e-20). No check on time: timeouts are hang guards.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
NETNS = ROOT / "scripts" / "netns-bus.sh"
LOCKSTEP = "configs/bench/lockstep-netns.yaml"
HANG_S = 600.0      # a guard against a hung process, never a speed check
NO_BACKEND = 3      # netns-bus.sh's exit status when the kernel / machine has no such loss


def _dropped(name: str) -> int:
    out = subprocess.run([str(NETNS), "stats", name], capture_output=True, text=True).stdout
    return (sum(int(n) for n in re.findall(r"\(dropped (\d+),", out))
            + sum(int(n) for n in re.findall(r"counter packets (\d+) bytes \d+ drop", out)))


@pytest.mark.parametrize("backend", ["netem", "nft"])
def test_kernel_loss_on_the_netns_bus_is_seen_by_the_bench_and_the_run_completes(netns, backend):
    args = ["netem", netns, "loss", "2%"] if backend == "netem" else ["loss", netns, "2"]
    r = subprocess.run([str(NETNS), *args], capture_output=True, text=True)
    if r.returncode == NO_BACKEND:
        pytest.skip(f"no {backend} here: {r.stderr.strip()}")
    assert r.returncode == 0, r.stderr
    assert _dropped(netns) == 0
    # 1 s of scenario (200 windows); a lost answer stalls the lockstep drive answer_timeout_s
    # (wall), 0.5 s here so that the few stalls stay short; the fault layer is not involved
    r = subprocess.run([str(NETNS), "exec", netns, str(BIN / "hil"), "bench", "--config", LOCKSTEP, "--spawn-drive",
                        "--json", "--set", "scenario.duration_s=1.0", "--set", "link.answer_timeout_s=0.5"],
                       capture_output=True, text=True, timeout=HANG_S, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    dropped = _dropped(netns)
    assert dropped > 0                                   # the kernel did lose packets
    assert "faults" not in out                           # ... and not the bench's fault layer
    # the drive ran to its end; its final metrics frame may be one the kernel lost, and sim_s is
    # then the end of the last window the host heard (seen in CI: 0.99209 s, the last tuning
    # instant 0.99505 s less the 2.96 ms answer latency): within two periods of the end
    assert out["done"] and 1.0 - 2 * 5e-3 <= out["sim_s"] <= 1.0
    assert out["frames"]["lost"] > 0 or out["incomplete_windows"] > 0
    assert out["cycles"] < 200     # of the 200 windows (fault-free: 200 cycles), the hurt ones were not tuned on
