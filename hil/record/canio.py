"""python-can plug-ins: `.mcap` files for can.Logger, can.LogReader and the can.logger command.

Registered through the entry points can.io.message_writer and can.io.message_reader.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

import can
from can.io.generic import MessageReader, MessageWriter

from hil.record.export import frames_of
from hil.record.reader import read_log
from hil.record.writer import Recorder


class MCAPWriter(MessageWriter):
    """Writes every received message to the record's /can/frames channel (direction rx)."""

    def __init__(self, file: Any, **kwargs: Any) -> None:
        # in process: python-can reads file_size() while logging (size-based rollover)
        self._rec = Recorder(file, node_id=kwargs.get("node_id"), background=False)

    def on_message_received(self, msg: can.Message) -> None:
        self._rec.frame("tx" if msg.is_rx is False else "rx", msg)
        self._rec.flush()

    def stop(self) -> None:
        self._rec.finish()

    def file_size(self) -> int:
        return self._rec.path.stat().st_size


class MCAPReader(MessageReader):
    """Yields the record's frames as can.Message, in order (a truncated file: up to the cut)."""

    def __init__(self, file: Any, **kwargs: Any) -> None:
        self._msgs = frames_of(read_log(file))

    def __iter__(self) -> Generator[can.Message, None, None]:
        yield from self._msgs

    def stop(self) -> None:
        pass
