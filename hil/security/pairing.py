"""Pairing authenticators with the frames they authenticate, and the verdict on each frame: the
rules a receiver of classic CAN's split frames applies (docs/protocol.md, "Authenticated gains on
the wire"), shared by the drive emulator (firmware_sim.security, which acts on the verdicts) and
the audit (hil.record.reverify, which applies them again to a record offline).

An authenticator (the low 24 bits of a freshness value and a tag) is armed; a data frame (its
message number, its bytes, and for a sync its own full value) is tried against the armed ones,
newest first (at most MAX_ARMED): the value rebuilt from the 24 bits (or the sync's own, which
must also match them), refused at or below the last accepted or beyond the window, then the tag
checked. The first that verifies pairs with it: `accept(value)` (the caller persists it), the
receiver moves on, and the older armed ones leave. A failed try consumes nothing.

Every frame refused gets one verdict through `fail(reason, ref, auth_ref)`:
- a data frame no armed authenticator verified: by what the newest one no frame had tried before
  failed ("freshness_fail": a replay or a jump; "mac_fail"); "unpaired" when every armed one had
  been tried already (or none is armed);
- an authenticator that leaves without verifying anything (pushed out, or older than one that
  verified): by what it failed when first tried, "unpaired" when nothing tried it.
Refs are the caller's (a frame), passed back untouched. Imports nothing of ours but hil.security.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from hil.security.freshness import JUMP, MAC, REPLAY, Receiver
from hil.security.mac import Authenticator

MAX_ARMED = 4            # authenticators tried against a data frame (a forgery's odds: 4 x 2^-40)
LOW_MASK = (1 << 24) - 1


@dataclass
class Armed:
    """An authenticator waiting for its data frame."""

    bits: int          # the freshness value's low 24 bits
    tag: bytes
    ref: object        # the caller's (its frame)
    reason: str | None = None   # what it failed when a data frame first tried it (None: none has)


class Pairing:
    """The armed authenticators of one receiver and the verdicts on its frames (module docstring)."""

    def __init__(self, receiver: Receiver, authenticator: Authenticator,
                 fail: Callable[[str, object, object | None], None],
                 accept: Callable[[int], None] | None = None, max_armed: int = MAX_ARMED):
        self.receiver = receiver
        self.authenticator = authenticator
        self.fail = fail
        self.accept = accept
        self.max_armed = max_armed
        self.armed: list[Armed] = []

    def auth(self, bits: int, tag: bytes, ref: object) -> None:
        """An authenticator: armed for the data frame that follows it."""
        self.armed.append(Armed(bits, bytes(tag), ref))
        if len(self.armed) > self.max_armed:
            self._leave(self.armed.pop(0))

    def data(self, message: int, payload: bytes, ref: object, full: int | None = None) -> tuple[int, object] | None:
        """A data frame (full: a sync's own value): (the value it verified with, the
        authenticator's ref), or None when refused (its verdict given to `fail`)."""
        first = None    # (authenticator, reason) of the newest one no frame had tried
        for i in range(len(self.armed) - 1, -1, -1):
            a = self.armed[i]
            if full is None:
                value, why = self.receiver.check(a.bits)
            else:
                value, why = self.receiver.check(full, full=True)
                if why is None and value & LOW_MASK != a.bits:
                    why = MAC        # (an authenticator for another value)
            if why is None and self.authenticator.verify(message, payload, value, a.tag):
                if self.accept is not None:
                    self.accept(value)        # (persisted before the receiver moves)
                self.receiver.accept(value)
                for old in self.armed[:i]:
                    self._leave(old)
                del self.armed[:i + 1]
                return value, a.ref
            reason = "freshness_fail" if why in (REPLAY, JUMP) else "mac_fail"
            if first is None and a.reason is None:
                first = (a, reason)
            a.reason = a.reason or reason
        if first is None:
            self.fail("unpaired", ref, None)
        else:
            self.fail(first[1], ref, first[0].ref)
        return None

    def _leave(self, a: Armed) -> None:
        self.fail(a.reason or "unpaired", a.ref, None)

    def pending(self) -> list[tuple[str, object]]:
        """(the verdict it would get, ref) of each authenticator still armed."""
        return [(a.reason or "unpaired", a.ref) for a in self.armed]
