"""Bus budget: bits per frame with worst-case bit stuffing, and the load of the bench's traffic.

Classic CAN (ISO 11898-1): a base-format data frame has 47 + 8 n bits; the 34 + 8 n bits from
SOF to the end of the CRC are stuffed, at worst one stuff bit per 4 bits after the first, so
floor((34 + 8 n - 1) / 4) more. Extended format: 67 + 8 n bits, 54 + 8 n stuffed. CAN FD: the
arbitration phase at the nominal bitrate and, with bit-rate switch, the data phase (ESI, DLC,
data, stuff count, CRC 17 or 21 bits with fixed stuff bits) at the data bitrate; dynamic
stuffing at worst before the CRC field.
"""

from __future__ import annotations

import math

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def fd_length(n: int) -> int:
    """Smallest CAN FD data length that holds n bytes."""
    for length in FD_LENGTHS:
        if length >= n:
            return length
    raise ValueError(f"a CAN FD frame holds at most 64 bytes, got {n}")


def frame_time_s(n_bytes: int, bitrate: float, *, extended: bool = False, fd: bool = False,
                 data_bitrate: float | None = None) -> float:
    """Worst-case (maximally stuffed) transmission time of one data frame (s), interframe space included."""
    if not fd:
        if n_bytes > 8:
            raise ValueError(f"a classic CAN frame holds at most 8 bytes, got {n_bytes}")
        fixed = (67 if extended else 47) + 8 * n_bytes
        stuffed = (54 if extended else 34) + 8 * n_bytes
        return (fixed + (stuffed - 1) // 4) / bitrate
    n = fd_length(n_bytes)
    dbr = data_bitrate or bitrate
    arb = 1 + 11 + 1 + 1 + 1 + 1 + 1 + (18 + 1 if extended else 0)   # SOF id RRS IDE FDF res BRS (+ id ext, SRR)
    crc = 17 if n <= 16 else 21
    data_phase = 1 + 4 + 8 * n + 4                                   # ESI DLC data stuff-count
    dyn_stuff = (arb + data_phase - 4 - 1) // 4                      # dynamic stuffing before the stuff count
    fixed_stuff = math.ceil((4 + crc) / 4)                           # one fixed stuff bit per 4 bits
    tail = 1 + 1 + 1 + 7 + 3                                         # CRC delim, ACK, ACK delim, EOF, IFS
    nominal_bits = arb + tail + dyn_stuff * (arb / (arb + data_phase))
    data_bits = data_phase + crc + fixed_stuff + dyn_stuff * (data_phase / (arb + data_phase))
    return nominal_bits / bitrate + data_bits / dbr


def load_table(per_period: dict[str, tuple[int, int, bool, bool]], period_s: float, bitrate: float,
               data_bitrate: float | None = None) -> dict:
    """Load of traffic given as {message: (frames per period, bytes, extended, fd)}.

    Returns per-message frames/s, worst-case bits/s and percent of the bus, and the total.
    """
    rows = {}
    total = 0.0
    for name, (count, n_bytes, ext, fd) in per_period.items():
        t = frame_time_s(n_bytes, bitrate, extended=ext, fd=fd, data_bitrate=data_bitrate)
        busy = count * t / period_s
        total += busy
        rows[name] = {"frames_per_s": count / period_s, "frame_us": t * 1e6, "load_pct": 100.0 * busy}
    return {"messages": rows, "total_load_pct": 100.0 * total, "bitrate": bitrate, "period_s": period_s}


def answer_latency_s(link: dict, window_samples: int) -> float:
    """Modelled time (s) from a tuning instant to the arrival of the host's answer at the drive:
    the capture window's frames, the host allowance, and the answer's frames (Gains_Seq, the gains,
    Cycle_Done), each at worst-case stuffing. link: a bench config's link section."""
    br, dbr = link["bitrate"], link["data_bitrate"]
    exact = link["quantization"] == "exact"
    if exact:
        window = frame_time_s(8, br) + window_samples * frame_time_s(64, br, extended=True, fd=True,
                                                                      data_bitrate=dbr)
        answer = 2 * frame_time_s(8, br) + frame_time_s(16, br, extended=True, fd=True, data_bitrate=dbr)
    else:
        window = (window_samples + 2) * frame_time_s(8, br)
        answer = 3 * frame_time_s(8, br)
    return window + link["host_allowance_s"] + answer


def answer_latency_steps(link: dict, window_samples: int, dt: float) -> int:
    """answer_latency_s in whole samples of dt (s), rounded up: the drive applies gains on a sample."""
    return math.ceil(answer_latency_s(link, window_samples) / dt - 1e-9)
