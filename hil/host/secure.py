"""The host's side of authenticated gains (security.mode cmac, issue 25): every gains frame goes
out with its AES-128-CMAC and a freshness value never used before under the drive's key.

`GainsSigner` holds one drive's key (host_to_drive), its `Sender` (hil.security.freshness: the
epoch kept beside the key file, raised at each start, fsync'd before the first value goes out)
and the values' plan (hil.protocol.secure): gains number g take counter 2 g + 1, the sync before
them 2 g. On classic CAN each gains frame goes after its Gains_Auth (in place of Gains_Seq), and
a Freshness_Sync (after its own Gains_Auth) at the start, every security.sync_period_s and when
the drive asks (Sync_Request, at most one per REQUEST_MIN_S); on CAN FD each answer with gains
is one Answer_FD_Auth. The host stops with the Sender's error before a counter or an epoch would
be used twice (CounterExhausted, EpochExhausted: a RuntimeError, one line from the CLI).

`SecureHost` is a `Host` that sends its gains so; `make_host` makes one or the other from the
bench's security section. No key reaches a log, a record, a summary or an error: the summary
names the epoch and counts only.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from hil.host.axis import Host
from hil.protocol import codec as P
from hil.protocol import secure as S
from hil.security.freshness import FreshnessError, Sender, epoch_file
from hil.security.keys import load_key_file
from hil.security.mac import TAG_BITS_CLASSIC, TAG_BITS_FD, Authenticator

log = logging.getLogger("hil.host")

REQUEST_MIN_S = 0.1    # syncs the drive asks for: at most one this often (wall clock, s)


class GainsSigner:
    """One drive's key, freshness values and syncs (module docstring). It outlives a Host when
    the drive restarts (Hosts._reattach hands it on), so that the values go on rising."""

    def __init__(self, bench: dict):
        sec = bench["security"]
        self.node = bench["node_id"]
        key = load_key_file(sec["key_file"]).get(self.node, "host_to_drive")
        self.classic = Authenticator(key, TAG_BITS_CLASSIC)
        self.fd = Authenticator(key, TAG_BITS_FD)
        self.epoch_path = epoch_file(sec["key_file"], "host_to_drive", self.node)
        self.sync_period_s = sec["sync_period_s"]
        self.fd_link = bench["link"]["frames"] == "fd"
        self.sender: Sender | None = None
        self.g = 0                       # the unwrapped number of the next gains
        self.synced_g: int | None = None   # the g whose sync value (counter 2 g) is spent
        self.last_sync: float | None = None
        self.counts = {"tagged": 0, "syncs": 0, "sync_requests": 0}

    def start(self) -> None:
        """Raise the epoch (once per signer: a Host made again for a restarted drive goes on)."""
        if self.sender is None:
            self.sender = Sender.start(self.epoch_path)
            log.info("node %d: authenticated gains, epoch %d", self.node, self.sender.epoch)

    def _value(self, counter: int) -> int:
        """The value of `counter` in this epoch (counters only rise; the Sender refuses 2^32)."""
        s = self.sender
        if counter < s.counter:
            raise FreshnessError(f"freshness counter {counter} of node {self.node} is already used")
        s.counter = counter
        return s.next()

    def _number(self, seq: int) -> int:
        """The unwrapped gains number of the 16-bit seq: g itself when they agree (they do: both
        count the gains sent), else the next one with those low bits."""
        return self.g + ((seq - self.g) & 0xFFFF)

    def send_pair(self, link, seq: int, name: str, signals: dict) -> None:
        """Gains number seq (Set_Vel_Gains or Exact_Gains with `signals`) after its Gains_Auth."""
        g = self._number(seq)
        value = self._value(S.gains_counter(g))
        self.g = g + 1
        tag = self.classic.tag(S.DATA_ID[name], S.payload(name, signals), value)
        link.send("Gains_Auth", S.auth_signals(value, tag))
        link.send(name, signals)
        self.counts["tagged"] += 1

    def send_fd_answer(self, link, window_seq: int, seq: int, kp: float, ki: float) -> None:
        """Gains number seq for window window_seq in one Answer_FD_Auth."""
        g = self._number(seq)
        value = self._value(S.gains_counter(g))
        self.g = g + 1
        link.send("Answer_FD_Auth", S.fd_answer_signals(window_seq, 0, seq, kp, ki, value, self.fd))
        self.counts["tagged"] += 1

    def sync(self, link) -> bool:
        """A Freshness_Sync (after its Gains_Auth) with the next sync value; False when there is
        none to send (CAN FD, or one went out since the last gains)."""
        if self.fd_link or self.synced_g == self.g:
            return False
        value = self._value(S.sync_counter(self.g))
        signals = S.sync_signals(value)
        tag = self.classic.tag(S.DATA_ID["Freshness_Sync"], S.payload("Freshness_Sync", signals), value)
        link.send("Gains_Auth", S.auth_signals(value, tag))
        link.send("Freshness_Sync", signals)
        self.synced_g = self.g
        self.last_sync = time.monotonic()
        self.counts["syncs"] += 1
        return True

    def due(self) -> bool:
        """Whether the periodic sync is due."""
        return not self.fd_link and (self.last_sync is None or time.monotonic() - self.last_sync >= self.sync_period_s)

    def requested(self, link, f: P.Frame) -> None:
        """The drive asks for a sync (it refused a frame): one, unless one went out just now."""
        self.counts["sync_requests"] += 1
        if self.last_sync is None or time.monotonic() - self.last_sync >= REQUEST_MIN_S:
            self.sync(link)

    def summary(self) -> dict:
        s = self.sender
        return {"mode": "cmac", "epoch": s.epoch if s else None, "next_counter": s.counter if s else None,
                **self.counts}


class SecureHost(Host):
    """A Host whose gains go out authenticated (security.mode cmac)."""

    def __init__(self, bench: dict, bus, recorder=None, signer: GainsSigner | None = None):
        super().__init__(bench, bus, recorder=recorder)
        self.signer = signer if signer is not None else GainsSigner(bench)

    def _announce_numbering(self) -> None:
        """At the start (and when the start command goes again): the epoch raised, then, on
        classic CAN, the full freshness value (a Freshness_Sync) instead of a Gains_Seq."""
        self.signer.start()
        self.signer.sync(self.link)

    def _send_gains(self, seq: int, window_seq: int, gains) -> None:
        """Gains number seq as Host._send_gains sends them, authenticated: Gains_Auth then
        Set_Vel_Gains (or Exact_Gains), or one Answer_FD_Auth on a CAN FD link."""
        exact = self.link_cfg["quantization"] == "exact"
        if self.fd_answer:
            kp, ki = (float(g) if exact else float(np.float32(g)) for g in gains)
            self.signer.send_fd_answer(self.link, window_seq, seq, kp, ki)
            return
        if exact:
            name, signals = "Exact_Gains", {"X_Kp": float(gains[0]), "X_Ki": float(gains[1])}
        else:
            name, signals = "Set_Vel_Gains", {"Vel_Gain": gains[0], "Vel_Integrator_Gain": gains[1]}
        self.signer.send_pair(self.link, seq, name, signals)

    def _on_frame(self, f: P.Frame) -> bool:
        if f.name == "Sync_Request":
            self.signer.requested(self.link, f)
            return False
        return super()._on_frame(f)

    def _answer(self, w: P.Window) -> None:
        super()._answer(w)
        if self.signer.due():     # (after the answer: never between a gains frame and its authenticator)
            self.signer.sync(self.link)

    def summary(self) -> dict:
        return {**super().summary(), "security": self.signer.summary()}


def make_host(bench: dict, bus, recorder=None, previous: Host | None = None) -> Host:
    """The Host of one axis: a SecureHost with security.mode cmac (handed the signer of
    `previous`, the Host of the same drive before it restarted), else a Host."""
    if (bench.get("security") or {}).get("mode") != "cmac":
        return Host(bench, bus, recorder=recorder)
    return SecureHost(bench, bus, recorder=recorder, signer=getattr(previous, "signer", None))
