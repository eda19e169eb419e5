"""The host's side of the capture window: the WindowAssembler collects a window's frames
(classic Bench_Drive samples, Capture_FD parts or Exact_Sample frames, as hil.protocol.codec's
window_frames sends them) and yields complete windows, counting what the bus lost."""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np

# the window's layout in Bench_Drive and Capture_FD (drive-0.5.dbc, drive-0.6.dbc); hil.protocol.codec imports these
MUX_HEADER, MUX_END = 11, 12     # Bench_Drive multiplexer: Capture_Header, Capture_End (samples are 0-10)
MAX_CLASSIC_SAMPLES = 11
FD_PART0_SAMPLES = 6             # Capture_FD: samples 0-5 in part 0, 6-10 in part 1
_SAMPLE_FIELDS = ("Theta_Rel", "Speed", "Ia", "Ib", "Voltage")
_FD_NAMES = [[f"S{k}_{name}" for name in _SAMPLE_FIELDS] for k in range(MAX_CLASSIC_SAMPLES)]
# the signals of Capture_FD samples first..last-1 (five or more), flattened: one C call reads them
_FD_GETTERS = {(a, b): operator.itemgetter(*[n for k in range(a, b) for n in _FD_NAMES[k]])
               for a in (0, FD_PART0_SAMPLES) for b in range(a + 1, MAX_CLASSIC_SAMPLES + 1)}
Frame = object   # (hil.protocol.codec.Frame: this module is imported by the codec, so it does not import it)


@dataclass
class Window:
    seq: int
    end_sample: int
    states: np.ndarray   # (n+1, 5)
    u: np.ndarray        # (n,)
    clip_flags: int


class WindowAssembler:
    """Host side: collects the frames of capture windows and yields complete ones.

    Counts frames lost: a window whose header announced N samples but did not complete before
    the next header (lost_frames: its missing frames), or a gap in window sequence numbers
    (lost_windows). Window frames that arrive without their header (it was lost) are orphans:
    they arrived, so frames_lost() does not count them. A frame repeated on the bus (the same id
    and bytes as one of the window's) is counted as repeated_frames and otherwise ignored.
    """

    def __init__(self):
        self._cur = None
        self.last_seq = None
        self.lost_frames = 0
        self.lost_windows = 0
        self.orphan_frames = 0
        self.incomplete_windows = 0      # windows announced (or inferred) that never completed
        self._incomplete: list[int] = []  # their sequence numbers, not yet taken by the host
        self._inferred = None            # the last sequence number inferred for a headerless window
        self.inferred: set[int] = set()  # windows inferred from their end frame (their header lost)
        self.repeated_frames = 0
        self._recent: set = set()        # (id, bytes) of the frames of the window being assembled
        self._window_frames = MAX_CLASSIC_SAMPLES + 2   # frames per window (header included), as last seen

    def frames_lost(self) -> int:
        """Frames that never arrived: those missing from announced windows, plus the frames of
        windows never announced (sized as the last window seen) that did not arrive as orphans."""
        return self.lost_frames + max(0, self.lost_windows * self._window_frames - self.orphan_frames)

    def feed(self, f: Frame) -> Window | None:
        s = f.signals
        key = (f.raw.arbitration_id, bytes(f.raw.data))
        if key in self._recent:
            self.repeated_frames += 1
            return None
        if f.name == "Bench_Drive" and s["Drive_Mux"] == MUX_HEADER:
            self._recent = {key}
            self._abandon()
            if self.last_seq is not None:
                gap = (s["Window_Seq"] - self.last_seq - 1) & 0xFFFF
                self.lost_windows += gap
            self.last_seq = s["Window_Seq"]
            self._inferred = None
            n1 = int(s["N_Samples"])
            self._window_frames = n1 + 2
            self._cur = {"seq": s["Window_Seq"], "end": int(s["End_Sample"]), "n1": n1, "clip": s["Clip_Flags"],
                         "rows": {}, "theta_end": None, "integral": None, "exact": False}
            return None
        if f.name == "Capture_FD":
            return self._feed_fd(f, key)
        c = self._cur
        if c is None:
            if self.last_seq is not None and (f.name == "Exact_Sample" or (
                    f.name == "Bench_Drive" and s["Drive_Mux"] <= MUX_END)):
                self.orphan_frames += 1  # a window frame whose header we never saw (before any: not attached yet)
                if f.name == "Bench_Drive" and s["Drive_Mux"] == MUX_END:
                    # the end of a window whose header was lost: it is the one after the last we know
                    seq = ((self.last_seq if self._inferred is None else self._inferred) + 1) & 0xFFFF
                    self._inferred = seq
                    self.inferred.add(seq)
                    self._mark_incomplete(seq)
            self._recent.add(key)
            return None
        self._recent.add(key)
        if f.name == "Exact_Sample":
            c["exact"] = True
            self._window_frames = c["n1"] + 1
            k = int(s["X_Index"])
            c["rows"][k] = (s["X_Theta"], s["X_Speed"], s["X_Ia"], s["X_Ib"], s["X_Integral"], s["X_Voltage"])
        elif s["Drive_Mux"] < MAX_CLASSIC_SAMPLES:
            c["rows"][int(s["Drive_Mux"])] = (s["Theta_Rel"], s["Speed"], s["Ia"], s["Ib"], None, s["Voltage"])
        elif s["Drive_Mux"] == MUX_END:
            c["theta_end"], c["integral"] = s["Theta_End"], s["Integral"]
            c["fine"] = (s["Ia_Fine"], s["Ib_Fine"])
            if len(c["rows"]) < c["n1"]:   # the end came, some samples did not
                self._abandon()
                return None
        else:
            return None
        return self._complete()

    def _feed_fd(self, f: Frame, key) -> Window | None:
        """A Capture_FD frame: part 0 opens a window (as a header with samples 0-5), part 1
        (samples 6-10 and the end) completes the window of the same number."""
        s = f.signals
        if s["Fd_Part"] == 0:
            self._recent = {key}
            self._abandon()
            if self.last_seq is not None:
                self.lost_windows += (s["Fd_Window_Seq"] - self.last_seq - 1) & 0xFFFF
            self.last_seq = s["Fd_Window_Seq"]
            self._inferred = None
            n1 = int(s["Fd_N_Samples"])
            self._window_frames = 2
            self._cur = {"seq": s["Fd_Window_Seq"], "end": int(s["Fd_End_Sample"]), "n1": n1,
                         "clip": s["Fd_Clip_Flags"], "rows": {}, "theta_end": None, "integral": None,
                         "exact": False, "fd": True, "part0": _fd_values(s, 0, min(n1, FD_PART0_SAMPLES))}
            return None
        c = self._cur
        seq = s["Fd_End_Window_Seq"]
        if c is None or c.get("fd") is not True or c["seq"] != seq:
            if self.last_seq is not None:   # its first part was lost: that window is incomplete
                self._abandon()
                self.lost_windows += (seq - self.last_seq - 1) & 0xFFFF
                self.lost_frames += 1
                self.last_seq = seq
                self._mark_incomplete(seq)
            self._recent.add(key)
            return None
        self._recent.add(key)
        self._cur = None
        n1 = c["n1"]
        # samples' Theta_Rel, Speed, Ia, Ib, Voltage, row by row (_SAMPLE_FIELDS)
        values = np.array(c["part0"] + _fd_values(s, FD_PART0_SAMPLES, n1)).reshape(n1, 5)
        states = np.empty((n1, 5))
        states[:, 0] = s["Fd_Theta_End"] + values[:, 0]
        states[:, 1:4] = values[:, 1:4]
        states[:, 4] = s["Fd_Integral"]
        states[-1, 2:4] += (s["Fd_Ia_Fine"], s["Fd_Ib_Fine"])   # the window ends on currents to 1.25 mA
        return Window(seq=c["seq"], end_sample=c["end"], states=states, u=values[:-1, 4].copy(),
                      clip_flags=c["clip"])

    def _complete(self) -> Window | None:
        """The window being assembled (classic or exact frames), once every frame is in."""
        c = self._cur
        n1 = c["n1"]
        if len(c["rows"]) < n1 or (not c["exact"] and c["theta_end"] is None):
            return None
        states = np.empty((n1, 5))
        u = np.empty(n1 - 1)
        for k in range(n1):
            r = c["rows"][k]
            if c["exact"]:
                states[k] = r[:5]
            else:
                states[k] = (c["theta_end"] + r[0], r[1], r[2], r[3], c["integral"])
            if k < n1 - 1:
                u[k] = r[5]
        if not c["exact"]:
            states[-1, 2:4] += c["fine"]     # the window ends on currents to 1.25 mA
        self._cur = None
        return Window(seq=c["seq"], end_sample=c["end"], states=states, u=u, clip_flags=c["clip"])

    def _abandon(self) -> None:
        """The window being assembled will not complete: its missing frames counted lost."""
        c = self._cur
        if c is not None:
            expected = c["n1"] + (0 if c["exact"] else 1)
            got = len(c["rows"]) + (1 if c["theta_end"] is not None else 0)
            self.lost_frames += 1 if c.get("fd") else max(expected - got, 1)
            self._cur = None
            self._mark_incomplete(c["seq"])

    def _mark_incomplete(self, seq: int) -> None:
        self.incomplete_windows += 1
        self._incomplete.append(seq)

    def abandon_open(self) -> None:
        """Give up the window being assembled (the drive said it is done sending it)."""
        self._abandon()

    def take_incomplete(self) -> list[int]:
        """Sequence numbers of windows found incomplete since the last call (never tuned on)."""
        out, self._incomplete = self._incomplete, []
        return out


def _fd_values(signals: dict, first: int, last: int) -> list:
    """The values of Capture_FD samples first..last-1 (their _SAMPLE_FIELDS), in order."""
    return list(_FD_GETTERS[first, last](signals)) if last > first else []
