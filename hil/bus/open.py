"""Opening a bus: `can.Bus(**config)`, with the receive buffer a cross-process bus needs.

python-can's udp_multicast bus keeps the kernel's default socket receive buffer
(net.core.rmem_default, 208 KiB here: about 270 frames). A process that the scheduler holds off
for ~80 ms at 3,500 frames/s overflows it and the kernel drops frames, which the bench then
counts as lost. Every side (drive, host, passive recorder) asks for RECEIVE_BUFFER_BYTES instead
(the kernel caps it at net.core.rmem_max; raise that for more).
"""

from __future__ import annotations

import logging
import socket

import can

RECEIVE_BUFFER_BYTES = 4 << 20
log = logging.getLogger("hil.bus")


def open_can(config: dict) -> can.BusABC:
    """can.Bus(**config); a udp_multicast bus's socket with a RECEIVE_BUFFER_BYTES receive buffer."""
    bus = can.Bus(**config)
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)   # (python-can's udp_multicast)
    if isinstance(sock, socket.socket):
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        except OSError as e:
            log.warning("udp_multicast: receive buffer of %d bytes refused (%s): frames may be dropped under load",
                        RECEIVE_BUFFER_BYTES, e)
    return bus


def receive_buffer_bytes(bus: can.BusABC) -> int | None:
    """The kernel's receive buffer of a udp_multicast bus's socket (bytes; Linux reports twice the
    size asked for), None for another bus."""
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) if isinstance(sock, socket.socket) else None
