"""Shared fixtures."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from hil.sysinfo import netns_problem

NETNS = Path(__file__).resolve().parents[1] / "scripts" / "netns-bus.sh"


@pytest.fixture(scope="module")
def netns(request):
    """A network namespace of this module's own (scripts/netns-bus.sh up), deleted after it: the
    cross-process bus's multicast stays on its loopback. Needs root and `ip netns`."""
    reason = netns_problem()
    if reason:
        pytest.skip(reason)
    name = f"hil{os.getpid()}{request.module.__name__.rsplit('_', 1)[-1][:6]}"
    r = subprocess.run([str(NETNS), "up", name], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot create network namespace {name}: {r.stderr.strip()}")
    yield name
    subprocess.run([str(NETNS), "down", name], capture_output=True, text=True)
    assert name not in subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
