"""The real-time settings of a Linux HIL rig, for one side of the bench (drive or host).

A bench config may carry, for each side, under `realtime`:

    realtime:
      drive: {cpu_affinity: [1], sched_fifo_priority: 50, lock_memory: true}
      host:  {cpu_affinity: [0], sched_fifo_priority: 40, lock_memory: true}

- cpu_affinity: the CPUs the process may run on (os.sched_setaffinity), e.g. one core each;
- sched_fifo_priority: 1-99, the process runs SCHED_FIFO at that priority (os.sched_setscheduler):
  it preempts every ordinary process, so a busy neighbour cannot delay it;
- lock_memory: mlockall(MCL_CURRENT | MCL_FUTURE): no page of the process is swapped or faulted
  out in the middle of a cycle.

All are off by default. `apply` applies those that are set, each when the OS permits (root, or
CAP_SYS_NICE / CAP_IPC_LOCK, or a big enough RLIMIT_RTPRIO / RLIMIT_MEMLOCK); one it cannot
apply is reported as one line on stderr naming the setting and the OS error, and the run goes on
without it. Whatever the config, each side also freezes its heap for its run (freeze_heap,
thaw_heap).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import sys

MCL_CURRENT = 1   # <sys/mman.h> on Linux
MCL_FUTURE = 2
SETTINGS = ("cpu_affinity", "sched_fifo_priority", "lock_memory")
DEFAULTS = {"cpu_affinity": None, "sched_fifo_priority": None, "lock_memory": False}


def _affinity(cpus: list[int]) -> None:
    if not hasattr(os, "sched_setaffinity"):
        raise OSError("os.sched_setaffinity is not available on this OS")
    os.sched_setaffinity(0, set(cpus))


def _fifo(priority: int) -> None:
    if not hasattr(os, "sched_setscheduler"):
        raise OSError("os.sched_setscheduler is not available on this OS")
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def _lock_memory(on: bool) -> None:
    if not on:
        return
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    if not hasattr(libc, "mlockall"):
        raise OSError("the C library has no mlockall")
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


_APPLY = {"cpu_affinity": _affinity, "sched_fifo_priority": _fifo, "lock_memory": _lock_memory}


def apply(settings: dict | None, side: str, prog: str, stream=None) -> dict[str, str]:
    """Apply the realtime settings of one side ("drive" or "host") to this process.

    Returns {setting: "applied" or the error} for each setting that is set; prints one line on
    `stream` (stderr) per setting not applied: `PROG: realtime.SIDE.SETTING=VALUE not applied: ERROR`.
    Never raises for a refused setting: the run goes on without it.
    """
    stream = sys.stderr if stream is None else stream
    out: dict[str, str] = {}
    for key in SETTINGS:
        value = (settings or {}).get(key, DEFAULTS[key])
        if value is None or (key == "lock_memory" and not value):
            continue
        try:
            _APPLY[key](value)
        except (OSError, ValueError, OverflowError) as e:
            out[key] = f"{type(e).__name__}: {e}"
            print(f"{prog}: realtime.{side}.{key}={_show(value)} not applied: {e}", file=stream)
        else:
            out[key] = "applied"
    return out


def _show(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list):
        return "[" + ",".join(str(v) for v in value) + "]"
    return str(value)


def freeze_heap() -> None:
    """Collect, then move every object alive to the collector's permanent generation (gc.freeze),
    before a run: its full collections then walk what the run made, not start-up's numba, numpy and
    cantools objects. Unfrozen, one took 17-55 ms (arm6-realtime-netns-fd's host, 1 to 3 a run),
    and one inside a run is a deadline missed on every axis."""
    gc.collect()
    gc.freeze()


def thaw_heap() -> None:
    """After a run: the frozen objects are collectable again (a process that runs again, a test
    suite, does not keep every run's garbage)."""
    gc.unfreeze()
