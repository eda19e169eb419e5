"""A slow machine on a fast one: cgroups that give a process a fraction of a core.

`CpuShare(F)` makes two cgroup v1 `cpu` groups, host and drive, each limited to a fraction F of
a core (where the kernel has cgroup v2 only, one `cpu.max` group each). A SCHED_FIFO process is
limited by the real-time throttle, `cpu.rt_runtime_us` of `cpu.rt_period_us` with a 1 ms period;
an ordinary one by the CFS quota, `cpu.cfs_quota_us` of `cpu.cfs_period_us` (the kernel's
smallest quota is 1 ms, so the period is 1 ms / F: 2.5 ms at F = 0.4). The real-time groups
together may hold at most the parent's share (0.95 of a core here): F <= 0.47 for the two.
`wrap(side, cmd)` runs cmd inside a group; `throttled()` says how often and how long the kernel
held each group back. Needs root.

  python benchmarks/cpushare.py 0.4 -- hil simulate --json   # one command under a share, for a look
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

V1 = Path("/sys/fs/cgroup/cpu")
V2 = Path("/sys/fs/cgroup")
RT_PERIOD_US = 1000
CFS_MIN_QUOTA_US = 1000


class CpuShare:
    def __init__(self, share: float, tag: str | None = None, sides=("host", "drive")):
        if not 0 < share <= 1:
            raise ValueError(f"--cpu-share must be in (0, 1], got {share}")
        if os.geteuid() != 0:
            raise PermissionError("--cpu-share needs root (it makes cgroups)")
        self.share = share
        tag = tag or f"hilshare{os.getpid()}"
        self.v1 = (V1 / "cpu.rt_runtime_us").exists()
        if not self.v1 and not (V2 / "cgroup.controllers").exists():
            raise OSError("no cgroup cpu controller here (neither v1 /sys/fs/cgroup/cpu nor v2)")
        self.groups = {s: (V1 if self.v1 else V2) / f"{tag}-{s}" for s in sides}
        try:
            for g in self.groups.values():
                g.mkdir(exist_ok=True)
                self._limit(g)
        except OSError:
            self.remove()
            raise

    def _limit(self, g: Path) -> None:
        period = max(RT_PERIOD_US, round(CFS_MIN_QUOTA_US / self.share))
        quota = round(self.share * period)
        if not self.v1:
            (g / "cpu.max").write_text(f"{quota} {period}\n")
            return
        (g / "cpu.cfs_period_us").write_text(f"{period}\n")
        (g / "cpu.cfs_quota_us").write_text(f"{quota}\n")
        (g / "cpu.rt_period_us").write_text(f"{RT_PERIOD_US}\n")
        try:
            (g / "cpu.rt_runtime_us").write_text(f"{round(self.share * RT_PERIOD_US)}\n")
        except OSError as e:
            raise OSError(f"{g}/cpu.rt_runtime_us: {e} (the real-time groups together may hold at most the "
                          "parent's cpu.rt_runtime_us / cpu.rt_period_us)") from None

    def settings(self) -> dict:
        g = next(iter(self.groups.values()))
        if not self.v1:
            return {"cgroup": "v2", "cpu.max": (g / "cpu.max").read_text().strip()}
        return {"cgroup": "v1", **{f: int((g / f).read_text()) for f in
                                   ("cpu.cfs_quota_us", "cpu.cfs_period_us", "cpu.rt_runtime_us", "cpu.rt_period_us")}}

    def wrap(self, side: str, cmd: list[str]) -> list[str]:
        """cmd, run inside the side's group (its children too)."""
        return ["sh", "-c", f'echo $$ > {self.groups[side]}/cgroup.procs && exec "$@"', "sh", *cmd]

    def throttled(self) -> dict:
        """Per side: periods throttled and the time held back (ms), from cpu.stat."""
        out = {}
        for side, g in self.groups.items():
            stat = dict(line.split() for line in (g / "cpu.stat").read_text().splitlines() if line.strip())
            ns = int(stat.get("throttled_time", 0)) if self.v1 else int(stat.get("throttled_usec", 0)) * 1000
            out[side] = {"nr_throttled": int(stat.get("nr_throttled", 0)), "throttled_ms": round(ns / 1e6, 1)}
        return out

    def remove(self) -> None:
        for g in self.groups.values():
            if g.exists():
                for pid in (g / "cgroup.procs").read_text().split():   # strays back to the root group
                    try:
                        (g.parent / "cgroup.procs").write_text(pid)
                    except OSError:
                        pass
                try:
                    g.rmdir()
                except OSError:
                    pass


def main(argv: list[str]) -> int:
    if len(argv) < 3 or argv[1] != "--":
        print(__doc__, file=sys.stderr)
        return 2
    cs = CpuShare(float(argv[0]), sides=("host",))
    try:
        return subprocess.call(cs.wrap("host", argv[2:]))
    finally:
        print(cs.throttled(), file=sys.stderr)
        cs.remove()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
