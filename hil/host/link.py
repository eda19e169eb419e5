"""The host side of one drive on a bus: send, receive, decode, count, heartbeat.

Only `can.Bus(**bus_config)` is used, so virtual, udp_multicast and socketcan (vcan0, can0)
work unchanged. Frames the host sent itself (udp_multicast echoes them) and other nodes' frames
are ignored; frames that fail to decode are counted as rejected and never acted on. The link
speaks its bench's link.protocol (hil.protocol.codec: odrive-0.5 or odrive-0.6).
"""

from __future__ import annotations

import logging
import time

import can

from hil.bus.open import datagram_sender
from hil.protocol import codec as P
from hil.protocol.budget import frame_time_s

log = logging.getLogger("hil.host")


class DriveLost(RuntimeError):
    """The drive stopped answering."""


class ProtocolMismatch(DriveLost):
    """The drive speaks another CAN Simple than link.protocol says (one line: what was found, what to set)."""


class DriveLink:
    def __init__(self, bus: can.BusABC, node_id: int, bitrate: float, data_bitrate: float | None = None,
                 protocol: str = P.DEFAULT_PROTOCOL):
        self.bus = bus
        self.codec = P.Codec(node_id, protocol)
        # udp_multicast (no fault layer): frames sent as python-can's datagrams, without a can.Message
        # each, while nothing records them (hil.bus.open.DatagramSender)
        self.datagrams = datagram_sender(bus)
        self.bitrate = bitrate
        self.data_bitrate = data_bitrate
        self.counters = {"tx": 0, "rx": 0, "rejected": 0, "ignored": 0, "tx_errors": 0}
        self.busy_s = 0.0          # worst-case bus time of every frame seen (s)
        self.last_rx_wall = time.monotonic()   # (s, monotonic) moved on by the host's busy time: see excuse
        self._hb_task = None
        self.version_requests = 0  # attach's Get_Version requests (in counters["tx"] too)
        self.on_frame = None       # optional callback(direction, can.Message, name, signals) for recorders

    def excuse(self, busy_s: float) -> None:
        """The host did not listen for busy_s (s), busy with a frame: the drive's silence is
        counted in listening time, so a slow cycle (a cold numba cache) is not a silent drive."""
        self.last_rx_wall += busy_s

    def _account(self, m: can.Message) -> None:
        self.busy_s += frame_time_s(len(m.data), self.bitrate, extended=m.is_extended_id, fd=m.is_fd,
                                    data_bitrate=self.data_bitrate)

    def send(self, name: str, signals: dict | None = None) -> None:
        """Send message `name` with `signals`; a frame the bus refuses is lost and counted."""
        lay = self.codec.layout(name)
        data = lay.packer.encode(signals or {}) if lay.length else b""
        if self.datagrams is not None and not self.on_frame:
            arbitration_id = self.codec.id_of(lay)
            try:
                self.datagrams.send(arbitration_id, data, lay.extended, lay.fd)
            except can.CanError as e:
                self._not_sent(arbitration_id, e)
                return
            self.counters["tx"] += 1
            self.busy_s += frame_time_s(len(data), self.bitrate, extended=lay.extended, fd=lay.fd,
                                        data_bitrate=self.data_bitrate)
            return
        m = self.codec.message(lay, data)
        try:
            self.bus.send(m)
        except can.CanError as e:
            self._not_sent(m.arbitration_id, e)
            return
        self.counters["tx"] += 1
        self._account(m)
        if self.on_frame:
            self.on_frame("tx", m, name, signals or {})

    def _not_sent(self, arbitration_id: int, e: can.CanError) -> None:
        """Refused by the bus (a full queue, a dropped datagram): lost, counted."""
        self.counters["tx_errors"] += 1
        log.warning("frame 0x%X not sent: %s", arbitration_id, e)

    def recv(self, timeout: float) -> P.Frame | None:
        """The next decoded frame from the drive, or None after `timeout` (s) without one."""
        t_end = time.monotonic() + timeout
        while True:
            m = self.bus.recv(max(0.0, t_end - time.monotonic()))
            if m is None:
                return None
            f = self.accept(m)
            if f is not None:
                return f

    def accept(self, m: can.Message) -> P.Frame | None:
        """Decode, count and record one received frame; None for a rejected one (counted, logged)
        or another node's or sender's, or a request (counted as ignored: a drive sends no remote frames)."""
        if m.is_remote_frame:
            self.counters["ignored"] += 1
            return None
        try:
            f = self.codec.decode(m, sender="Drive")
        except P.ProtocolError as e:
            self.counters["rejected"] += 1
            log.warning("rejected frame 0x%X: %s", m.arbitration_id, e)
            return None
        if f is None:
            self.counters["ignored"] += 1
            return None
        self.counters["rx"] += 1
        self._account(m)
        self.last_rx_wall = time.monotonic()
        if self.on_frame:
            self.on_frame("rx", m, f.name, f.signals)
        return f

    def request(self, name: str) -> None:
        """A remote frame asking the drive for message `name` (Get_Version, Get_Error, Get_Iq, ...)."""
        lay = self.codec.layout(name)
        m = can.Message(arbitration_id=self.codec.arbitration_id(name), is_extended_id=lay.extended,
                        is_remote_frame=True, dlc=lay.length)
        try:
            self.bus.send(m)
        except can.CanError as e:
            self.counters["tx_errors"] += 1
            log.warning("request for %s not sent: %s", name, e)
            return
        self.counters["tx"] += 1
        self._account(m)
        if self.on_frame:
            self.on_frame("tx", m, name, {"remote": True})

    def request_version(self) -> None:
        """A remote frame on command 0x00: Get_Version in ODrive 0.6 (0.5.6 ignores it: CANopen NMT).
        Sent by id, whatever the link's protocol (0.5's DBC has no message 0x00); counted in the
        host's frames (tx) and bus time like any frame it sends, recorded, and in version_requests."""
        m = can.Message(arbitration_id=self.codec.node << P.NODE_SHIFT, is_extended_id=False, is_remote_frame=True,
                        dlc=8)
        try:
            self.bus.send(m)
        except can.CanError as e:
            self.counters["tx_errors"] += 1
            log.warning("Get_Version request not sent: %s", e)
            return
        self.version_requests += 1
        self.counters["tx"] += 1
        self._account(m)
        if self.on_frame:
            self.on_frame("tx", m, "Get_Version", {"remote": True})

    def start_heartbeat(self, period_s: float) -> None:
        """Host_Heartbeat every period_s through python-can's periodic sender."""
        m = self.codec.encode("Bench_Host", {"Host_Mux": P.HOST_HEARTBEAT, "Host_Counter": 0, "Host_State": 1})
        self._hb_task = self.bus.send_periodic(m, period_s)

    def stop_heartbeat(self) -> None:
        if self._hb_task is not None:
            self._hb_task.stop()
            self._hb_task = None

    def wait_for(self, name: str, timeout: float, predicate=None) -> P.Frame:
        """The first frame named `name` (matching predicate) within timeout s, else DriveLost."""
        t_end = time.monotonic() + timeout
        while True:
            left = t_end - time.monotonic()
            if left <= 0:
                raise DriveLost(f"no {name} from node {self.codec.node} within {timeout} s")
            f = self.recv(left)
            if f is not None and f.name == name and (predicate is None or predicate(f)):
                return f
