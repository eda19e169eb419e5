"""The DC step test over the bus (paper 001, section 3): the host's side of `hil identify --bench`."""

from __future__ import annotations

import time

import can
import numpy as np

from hil.host.link import DriveLink, DriveLost
from hil.protocol import codec as P


def capture_step(bench: dict, bus: can.BusABC, voltage: float) -> dict:
    """The DC step test over the bus: open-loop `voltage` (V) from the drive's initial state.

    Returns t (s, j * T for j = 1..D), ia (A), w (rad/s), the initial state x0 = (ia, w) at t = 0
    (all as measured by the drive and carried by its capture windows) and the frame counters.
    """
    link = DriveLink(bus, bench["node_id"], bench["link"]["bitrate"], bench["link"]["data_bitrate"])
    dt = bench["run"]["tuner"]["dt_s"]
    every = max(1, round(bench["link"]["capture_every_s"] / dt))
    link.wait_for("Heartbeat", bench["link"]["attach_timeout_s"])
    link.start_heartbeat(bench["link"]["host_heartbeat_period_s"])
    link.send("Bench_Host", {"Host_Mux": P.HOST_OPEN_LOOP, "Open_Loop_Voltage": float(voltage)})
    link.send("Set_Axis_State", {"Axis_Requested_State": P.OPEN_LOOP})
    asm = P.WindowAssembler()
    samples: dict[int, tuple[float, float]] = {}
    windows = 0
    try:
        while True:
            f = link.recv(0.05)
            if f is None:
                if time.monotonic() - link.last_rx_wall > bench["link"]["drive_timeout_s"]:
                    raise DriveLost(f"drive at node {bench['node_id']} went silent during the step test")
                continue
            if f.name == "Heartbeat" and f.signals["Trajectory_Done_Flag"] and windows:
                break
            if f.name in ("Bench_Drive", "Exact_Sample") and f.signals.get("Drive_Mux", 0) <= P.MUX_END:
                w = asm.feed(f)
                if w is not None:
                    windows += 1
                    n1 = w.states.shape[0]
                    for j in range(n1):
                        samples[w.end_sample - (n1 - 1 - j) * every] = (w.states[j, 2], w.states[j, 1])
    finally:
        link.stop_heartbeat()
    ks = sorted(samples)
    if not ks or ks[0] != 0:
        raise DriveLost("the step record does not start at sample 0: capture frames were lost")
    ia = np.array([samples[k][0] for k in ks[1:]])
    w = np.array([samples[k][1] for k in ks[1:]])
    t = np.arange(1, len(ks)) * every * dt
    return {"t": t, "ia": ia, "w": w, "x0": samples[0], "windows": windows,
            "lost_frames": asm.lost_frames + asm.lost_windows, "frames": dict(link.counters)}
