"""Bus budget: bits per frame with worst-case bit stuffing, and the load of the bench's traffic.

Classic CAN (ISO 11898-1): a base-format data frame has 47 + 8 n bits; the 34 + 8 n bits from
SOF to the end of the CRC are stuffed, at worst one stuff bit per 4 bits after the first, so
floor((34 + 8 n - 1) / 4) more. Extended format: 67 + 8 n bits, 54 + 8 n stuffed. CAN FD: the
arbitration phase at the nominal bitrate and, with bit-rate switch, the data phase (ESI, DLC,
data, stuff count, CRC 17 or 21 bits with fixed stuff bits) at the data bitrate; dynamic
stuffing at worst before the CRC field.
"""

from __future__ import annotations

import functools
import math

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def fd_length(n: int) -> int:
    """Smallest CAN FD data length that holds n bytes."""
    for length in FD_LENGTHS:
        if length >= n:
            return length
    raise ValueError(f"a CAN FD frame holds at most 64 bytes, got {n}")


@functools.lru_cache(maxsize=256)   # (a host accounts every frame it sends and receives: a few shapes)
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


def _fd(link: dict) -> bool:
    return link.get("frames", "classic") == "fd"


def window_frames_spec(link: dict, window_samples: int) -> list[tuple[int, bool, bool]]:
    """(bytes, extended, fd) of each frame of one capture window at a link's settings."""
    if link["quantization"] == "exact":
        return [(8, False, False)] + [(64, True, True)] * window_samples
    if _fd(link):
        return [(64, True, True)] * 2
    return [(8, False, False)] * (window_samples + 2)


def answer_frames_spec(link: dict, authenticated: bool = False) -> list[tuple[int, bool, bool]]:
    """(bytes, extended, fd) of each frame of the host's answer: Answer_FD on a CAN FD link, else
    Gains_Seq, the gains (Set_Vel_Gains, or Exact_Gains with quantisation off) and Cycle_Done.
    authenticated (security.mode cmac): Answer_FD_Auth (48 bytes), or a 29-bit Gains_Auth in
    place of Gains_Seq. The schedule (answer_latency_s, the axes' contention) prices the answer
    unauthenticated whatever the mode, so that authentication leaves a lockstep run unchanged:
    the authenticated answer's extra bus time comes out of link.host_allowance_s (docs/protocol.md);
    the load (axis_traffic) prices the frames sent."""
    if _fd(link):
        return [(48 if authenticated else 24, True, True)]
    if link["quantization"] == "exact":
        return [(8, authenticated, False), (16, True, True), (8, False, False)]
    return [(8, authenticated, False), (8, False, False), (8, False, False)]


def frames_time_s(link: dict, spec: list[tuple[int, bool, bool]]) -> float:
    """Worst-case bus time (s) of frames given as (bytes, extended, fd)."""
    return sum(frame_time_s(n, link["bitrate"], extended=ext, fd=fd, data_bitrate=link["data_bitrate"])
               for n, ext, fd in spec)


def answer_latency_s(link: dict, window_samples: int, contention_s: float = 0.0) -> float:
    """Modelled time (s) from a tuning instant to the arrival of the host's answer at the drive:
    the capture window's frames, the host allowance, and the answer's frames, each at worst-case
    stuffing, plus `contention_s`, the other axes' frames that can win the bus ahead of this
    axis's (axes_contention_s). link: a bench config's link section."""
    return (frames_time_s(link, window_frames_spec(link, window_samples)) + link["host_allowance_s"]
            + frames_time_s(link, answer_frames_spec(link)) + contention_s)


def answer_latency_steps(link: dict, window_samples: int, dt: float, contention_s: float = 0.0) -> int:
    """answer_latency_s in whole samples of dt (s), rounded up: the drive applies gains on a sample."""
    return math.ceil(answer_latency_s(link, window_samples, contention_s) / dt - 1e-9)


def axis_traffic(link: dict, tuner: dict, security: dict | None = None) -> dict[str, tuple[float, int, bool, bool]]:
    """Frames of one axis per tuning period: {message: (count, bytes, extended, fd)}, count as
    frames of that size (the window and the answer as their frames at the link's settings; with
    security.mode cmac the authenticated answer and, on classic CAN, the periodic sync)."""
    period = tuner["period_s"]
    n1 = round(tuner["window_s"] / tuner["dt_s"]) + 1
    auth = (security or {}).get("mode") == "cmac"
    per: dict[str, tuple[float, int, bool, bool]] = {}
    for name, spec in (("Capture window", window_frames_spec(link, n1)), ("Answer", answer_frames_spec(link, auth))):
        for n, ext, fd in sorted(set(spec)):
            kind = f"{'FD' if fd else 'classic'} {n} B{', 29-bit' if ext else ''}"
            per[f"{name} ({kind})"] = (spec.count((n, ext, fd)), n, ext, fd)
    if not _fd(link) or link["quantization"] == "exact":   # (on CAN FD the ack rides in the next window)
        per["Gains_Ack"] = (1, 8, False, False)
    per["Heartbeat + Encoder_Estimates"] = (period / link["heartbeat_period_s"] + period / link["encoder_period_s"],
                                            8, False, False)
    per["Host_Heartbeat"] = (period / link["host_heartbeat_period_s"], 8, False, False)
    per["Metrics"] = (1 / link["metrics_every"], 8, False, False)
    if auth and not _fd(link):   # a Freshness_Sync and its Gains_Auth every sync_period_s
        per["Freshness_Sync + Gains_Auth"] = (2 * period / security["sync_period_s"], 8, True, False)
    return per


def axes_contention_s(link: dict, axes: list[dict]) -> list[float]:
    """For each axis (node_id, window_offset_s, run), the worst-case time (s) by which the other
    axes' frames delay its answer on a shared bus (lower id wins arbitration, and node_id << 5 |
    command makes every frame of a lower node win). The axis's window and answer are laid on
    the period's timeline: each waits out the window and answer spans of every lower node that it
    meets (modulo the tuning period), and their periodic frames (a heartbeat and encoder
    estimates each, sent at its own tuning instants' phase), the host allowance running meanwhile;
    on top, one frame of the longest kind already on the bus when it starts (frames are not
    pre-empted). With gains taking effect at the instant the capture is the latency L before the
    axis's offset: the smallest L whose answer is through within L."""
    if len(axes) < 2:
        return [0.0] * len(axes)
    busy: list[tuple[int, float, float]] = []   # (node, start, length) of the spans laid so far
    out = [0.0] * len(axes)
    for i in sorted(range(len(axes)), key=lambda i: axes[i]["node_id"]):
        out[i], spans = _place(link, axes[i], axes[i]["window_offset_s"], busy)
        busy += spans
    return out


def stagger_offsets(link: dict, axes: list[dict]) -> list[float]:
    """Window offsets (s) for axes (node_id, run) that leave each axis the least contention: in
    node order, each axis takes the offset (on a grid of period / 100, in whole samples) whose
    answer the lower nodes delay least, the nearer to i / n of the period on a tie."""
    n = len(axes)
    period, dt = axes[0]["run"]["tuner"]["period_s"], axes[0]["run"]["tuner"]["dt_s"]
    grid = max(1, round(period / 100 / dt)) * dt
    offsets = [0.0] * n
    busy: list[tuple[int, float, float]] = []
    for rank, i in enumerate(sorted(range(n), key=lambda i: axes[i]["node_id"])):
        nominal = rank * period / n
        best = None
        for k in range(round(period / grid)) if rank else [0]:
            off = k * grid
            c, spans = _place(link, axes[i], off, busy, limit=best[0] if best else None)
            if c is None:
                continue
            d = abs(off - nominal)
            key = (round(c, 9), min(d, period - d))
            if best is None or key < best[:2]:
                best = (*key, off, spans)
        offsets[i] = best[2]
        busy += best[3]
    return offsets


def _place(link: dict, a: dict, offset: float, busy: list, limit: float | None = None):
    """(contention_s, the spans it occupies) of axis a at window offset `offset` (s) among the
    busy spans of the axes laid so far; (None, None) once the contention passes `limit`."""
    tuner = a["run"]["tuner"]
    period = tuner["period_s"]
    window = frames_time_s(link, window_frames_spec(link, round(tuner["window_s"] / tuner["dt_s"]) + 1))
    answer = frames_time_s(link, answer_frames_spec(link))
    base = window + link["host_allowance_s"] + answer
    extra = max(frame_time_s(b, link["bitrate"], extended=e, fd=f, data_bitrate=link["data_bitrate"])
                for b, e, f in window_frames_spec(link, MAX_SAMPLES) + answer_frames_spec(link))
    lower = [(s, length) for node, s, length in busy if node < a["node_id"]]
    at_instant = link["gains_take_effect"] == "at_instant"

    def through(latency: float) -> tuple[float, float, float]:
        capture = offset - latency if at_instant else offset
        w_end = _send(capture, window, lower, period)
        return capture, w_end, _send(w_end + link["host_allowance_s"], answer, lower, period)

    # with gains at the instant the drive takes the window the modelled latency L early: the
    # smallest L (in steps of 5 samples) whose answer is through within L; on arrival, what it takes
    latency = base + extra
    while True:
        capture, w_end, a_end = through(latency)
        took = a_end - capture + extra
        if not at_instant or took <= latency + 1e-12 or latency >= period:
            break
        if limit is not None and latency - base > limit:
            return None, None
        latency += 5 * tuner["dt_s"]
    worst = max(latency, took) if at_instant else took
    spans = [(a["node_id"], capture % period, w_end - capture), (a["node_id"], (a_end - answer) % period, answer),
             # its heartbeat and encoder estimates, sent at its own instants (the offset's phase)
             (a["node_id"], offset % period, 2 * frame_time_s(8, link["bitrate"]))]
    return worst - base, spans


MAX_SAMPLES = 11


def _send(t: float, need: float, busy: list[tuple[float, float]], period: float) -> float:
    """When `need` s of frames queued at t are through, yielding to the busy spans (start, length)
    (modulo period) of nodes that win arbitration."""
    if sum(length for _s, length in busy) >= period:
        return math.inf
    for _ in range(8 * len(busy) + 8):   # (each pass leaves a span or reaches the next: a period is few passes)
        if need <= 1e-12:
            return t
        inside = [length - (t - s) % period for s, length in busy if (t - s) % period < length - 1e-12]
        if inside:
            t += max(inside)
            continue
        gap = min(((s - t) % period or period for s, _l in busy), default=math.inf)
        step = min(gap, need)
        t += step
        need -= step
    return math.inf
