"""Opening a bus: `can.Bus(**config)`, with what a cross-process bus needs.

python-can's udp_multicast bus keeps the kernel's default socket receive buffer
(net.core.rmem_default, 208 KiB here: about 270 frames). A process that the scheduler holds off
for ~80 ms at 3,500 frames/s overflows it and the kernel drops frames, which the bench then
counts as lost. Every side (drive, host, passive recorder) asks for RECEIVE_BUFFER_BYTES instead
(the kernel caps it at net.core.rmem_max; raise that for more).

It also hands a process every datagram it sent itself (multicast loopback; python-can cannot turn
that off: receive_own_messages is unsupported), which a CAN controller does not do (nor
SocketCAN, by default). The drive sends ~2,900 frames/s in real time and woke up, read and
dropped each again. On IPv4 open_can sends through a socket of the process's own (an ephemeral
port) and gives the group's socket a classic BPF filter that drops, in the kernel, every datagram
from that port (OwnSender): the process is never woken for its own frames. Where the filter cannot
be attached (IPv6, where it is not measured here), NoEcho drops them after reading them.

Frames go out (DatagramSender) and come in (DatagramReceiver, where OwnSender's filter is on) as
python-can's own datagrams, without python-can's per-frame Python around them.
"""

from __future__ import annotations

import collections
import ctypes
import logging
import select
import socket
import struct
import time

import can
import msgpack

from hil import slower

RECEIVE_BUFFER_BYTES = 4 << 20
log = logging.getLogger("hil.bus")


ECHOES_KEPT = 1024   # own datagrams awaiting their echo (older ones are forgotten: an echo lost)


class NoEcho:
    """python-can's udp_multicast transport (GeneralPurposeUdpMulticastBus) without this process's
    own datagrams: each one sent is remembered (a multiset of their bytes, the last ECHOES_KEPT)
    and its first copy received is dropped unread. Another process's frame is never byte-equal to
    one of ours (its own ids, python-can's timestamp); if it were (a replay of our frame), one of the
    two identical copies is dropped and the other read, to the same effect."""

    def __init__(self, transport):
        self._transport = transport
        self._order: collections.deque[bytes] = collections.deque()
        self._pending: collections.Counter[bytes] = collections.Counter()
        self.echoes_dropped = 0

    def send(self, data: bytes, timeout: float | None = None) -> None:
        self._transport.send(data, timeout)
        self._order.append(data)
        self._pending[data] += 1
        if len(self._order) > ECHOES_KEPT:
            self._forget(self._order.popleft())

    def _forget(self, data: bytes) -> None:
        if self._pending[data] <= 1:
            del self._pending[data]
        else:
            self._pending[data] -= 1

    def recv(self, timeout: float | None):
        """The next datagram another process sent, within timeout (s; None: wait)."""
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            result = self._transport.recv(None if end is None else max(0.0, end - time.monotonic()))
            if not result or result[0] not in self._pending:
                return result
            self._forget(result[0])
            self._order.remove(result[0])   # (its first copy: the oldest of them, near the left)
            self.echoes_dropped += 1

    def __getattr__(self, name):
        return getattr(self._transport, name)


SO_ATTACH_FILTER = 26   # (Linux, asm-generic/socket.h; the socket module does not name it)


def _drop_from_port(port: int) -> list[tuple[int, int, int, int]]:
    """A classic BPF program for a UDP socket (the program sees the datagram from its UDP header):
    drop it when its source port is `port`, else accept it whole."""
    return [(0x28, 0, 0, 0),             # ldh [0]            the UDP source port
            (0x15, 0, 1, port),          # jeq #port, 0, 1
            (0x06, 0, 0, 0),             # ret #0             dropped
            (0x06, 0, 0, 0xFFFFFFFF)]    # ret #-1            accepted whole


class OwnSender:
    """python-can's udp_multicast transport sending through a socket of this process's own (an
    ephemeral port, the transport's hop limit), its group socket filtering out in the kernel every
    datagram from that port: this process's frames reach every other socket of the group, and
    never its own (no wake-up, no read, no copy)."""

    echoes_dropped = None   # (the kernel drops them uncounted)

    def __init__(self, transport):
        self._transport = transport
        self._socket = transport._socket
        self._out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._out.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", transport.hop_limit))
            self._out.bind(("", 0))
            program = _drop_from_port(self._out.getsockname()[1])
            self._program = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *i) for i in program))
            fprog = struct.pack("HL", len(program), ctypes.addressof(self._program))   # struct sock_fprog
            self._socket.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, fprog)
        except OSError:
            self._out.close()
            raise
        self._destination = transport._send_destination
        self._timeout: float | None = None

    def send(self, data: bytes, timeout: float | None = None) -> None:
        """Send data to every other socket of the group (as python-can's send, errors included)."""
        if timeout != self._timeout:
            self._timeout = timeout
            self._out.settimeout(timeout)
        try:
            if self._out.sendto(data, self._destination) < len(data):
                raise TimeoutError()
        except TimeoutError:
            raise can.CanTimeoutError() from None
        except OSError as error:
            raise can.CanOperationError("failed to send via socket") from error

    def shutdown(self) -> None:
        self._out.close()
        self._transport.shutdown()

    def __getattr__(self, name):
        return getattr(self._transport, name)


class DatagramSender:
    """Frames onto a udp_multicast bus as the very datagrams python-can's send would make of them,
    without a can.Message and a msgpack dict for each (about 6 us a frame in Python, 13 frames a
    capture window). python-can packs a frame as a map of its fields in a fixed order; for a given
    id, length and flags (timestamp 0, as the codec's frames have) every byte but the data's is
    the same, so the bytes before and after the data are made once, from pack_message itself
    (tests/test_bus_open.py compares the two on every frame kind)."""

    def __init__(self, bus: can.BusABC):
        from can.interfaces.udp_multicast.bus import CanProtocol
        self._transport = bus._multicast
        self._fd = bus.protocol == CanProtocol.CAN_FD
        self._around: dict[tuple, tuple[bytes, bytes]] = {}

    def send(self, arbitration_id: int, data: bytes, extended: bool, fd: bool) -> None:
        """Send one data frame (raises can.CanError as the bus's send does)."""
        key = (arbitration_id, len(data), extended, fd)
        around = self._around.get(key) or self._make(key)
        if slower.FACTOR > 1.0:
            slower.pay()   # (as the stretched bus.send)
        self._transport.send(around[0] + data + around[1], None)

    def sender(self, arbitration_id: int, n: int, extended: bool, fd: bool):
        """send for frames of this id, data length n and flags, with the lookups made once: a
        function data -> None (raises can.CanError as send; data of n bytes)."""
        key = (arbitration_id, n, extended, fd)
        before, after = self._around.get(key) or self._make(key)
        if slower.FACTOR > 1.0:
            return lambda data: self.send(arbitration_id, data, extended, fd)
        transport_send = self._transport.send
        return lambda data: transport_send(before + data + after, None)

    def _make(self, key: tuple) -> tuple[bytes, bytes]:
        from can.interfaces.udp_multicast.utils import pack_message
        arbitration_id, n, extended, fd = key
        if fd and not self._fd:
            raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
        marker = bytes(range(1, n + 1))   # (n <= 64: distinct from the bytes of every other field)
        blob = pack_message(can.Message(arbitration_id=arbitration_id, data=marker, is_extended_id=extended,
                                        is_fd=fd, bitrate_switch=fd, timestamp=0.0))
        at = blob.rindex(marker) if n else blob.rindex(b"\xa4data\xc4\x00") + 7
        self._around[key] = around = (blob[:at], blob[at + n:])
        return around


class DatagramReceiver:
    """bus.recv for python-can's udp_multicast bus (IPv4, OwnSender's) without BusABC.recv's loop
    and can.Message's checks: a poll (none with timeout 0) and a recvmsg on the group socket, kept
    non-blocking, where python-can's recv makes a select.select and a recvmsg (12-15 us a frame
    less here, at the 3,200 frames/s of six axes: docs/protocol.md). Each frame is the can.Message
    python-can's recv makes of the datagram: the same fields, the kernel's receive time
    (SO_TIMESTAMPNS) its timestamp. A frame the DBC does not admit is the codec's to reject and
    count; a datagram that is no python-can frame raises can.CanOperationError, as python-can's
    recv does."""

    def __init__(self, bus: can.BusABC, transport):
        from can.interfaces.udp_multicast.bus import CanProtocol
        self._socket = transport._socket
        self._socket.setblocking(False)   # (OwnSender sends through a socket of its own)
        self._poll = select.poll()
        self._poll.register(self._socket, select.POLLIN)
        self._size, self._ancillary = transport.max_buffer, transport.received_ancillary_buffer_size
        self._stamp = struct.Struct(transport.received_timestamp_struct).unpack
        self._fd = bus.protocol == CanProtocol.CAN_FD

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame, or None after timeout (s; None: wait) without one."""
        end = None if timeout is None else time.monotonic() + timeout
        left = timeout
        while True:
            if (left is None or left > 0.0) and not self._poll.poll(None if left is None else left * 1e3):
                return None
            try:
                data, ancillary, _flags, _sender = self._socket.recvmsg(self._size, self._ancillary)
            except BlockingIOError:   # (nothing there: timeout 0, or the frame polled for went to another reader)
                if end is None or (left := end - time.monotonic()) > 0.0:
                    continue
                return None
            except OSError as e:
                raise can.CanOperationError(f"Failed to receive from IP/UDP socket: {e}") from e
            try:
                seconds, nanoseconds = self._stamp(ancillary[0][2])
                fields = msgpack.unpackb(data, raw=False)
                fields["timestamp"] = seconds + nanoseconds * 1.0e-9
                m = can.Message(check=False, **fields)
            except Exception as e:
                raise can.CanOperationError("could not unpack received message") from e
            if self._fd or not m.is_fd:   # (an FD frame on a classic bus is not this bus's: python-can drops it)
                return m
            if end is not None:
                left = max(0.0, end - time.monotonic())


def datagram_sender(bus: can.BusABC) -> DatagramSender | None:
    """A DatagramSender for python-can's own udp_multicast bus (as open_can opens it), None for any
    other bus (virtual, SocketCAN, a fault layer or a shared bus in front of it)."""
    from can.interfaces.udp_multicast import UdpMulticastBus
    return DatagramSender(bus) if type(bus) is UdpMulticastBus else None


def open_can(config: dict) -> can.BusABC:
    """can.Bus(**config); a udp_multicast bus's socket with a RECEIVE_BUFFER_BYTES receive buffer,
    and without this process's own datagrams (OwnSender on IPv4, else NoEcho), read by a
    DatagramReceiver where OwnSender's kernel filter drops them. Under HIL_SLOWER (hil.slower) the
    bus pays the thread's stretch before each send and each receive."""
    bus = can.Bus(**config)
    transport = getattr(bus, "_multicast", None)   # (python-can's udp_multicast)
    sock = getattr(transport, "_socket", None)
    if isinstance(sock, socket.socket):
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        except OSError as e:
            log.warning("udp_multicast: receive buffer of %d bytes refused (%s): frames may be dropped under load",
                        RECEIVE_BUFFER_BYTES, e)
        bus._multicast = _without_echoes(transport, sock)
        if isinstance(bus._multicast, OwnSender) and transport.timestamp_nanosecond:
            # (the group socket is OwnSender's to read only: its sends go through a socket of their own)
            bus.recv = DatagramReceiver(bus, transport).recv
    if slower.FACTOR > 1.0:
        _stretched(bus)
    return bus


def _stretched(bus: can.BusABC) -> None:
    """bus.send and bus.recv, each after hil.slower.pay(): what the thread did since its last
    frame or wait takes FACTOR times its CPU time before the bus sees it."""
    send, recv = bus.send, bus.recv

    def stretched_send(msg, timeout=None):
        slower.pay()
        return send(msg, timeout)

    def stretched_recv(timeout=None):
        slower.pay()
        return recv(timeout)

    bus.send, bus.recv = stretched_send, stretched_recv


def _without_echoes(transport, sock: socket.socket):
    """OwnSender where the kernel takes its filter (IPv4), NoEcho otherwise."""
    if sock.family == socket.AF_INET:
        try:
            return OwnSender(transport)
        except OSError as e:
            log.info("udp_multicast: no kernel filter for this process's own frames (%s): dropped on receipt", e)
    return NoEcho(transport)


def receive_buffer_bytes(bus: can.BusABC) -> int | None:
    """The kernel's receive buffer of a udp_multicast bus's socket (bytes; Linux reports twice the
    size asked for), None for another bus."""
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)   # (through NoEcho too)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) if isinstance(sock, socket.socket) else None
