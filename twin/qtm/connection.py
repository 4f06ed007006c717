"""One RT client connection of the twin's QTM server: transport, protocol version, stream choice.

Replies go over TCP. Frames go over TCP, or over UDP to ``(address, port)`` after
``StreamFrames ... UDP[:address]:port`` (a non-blocking datagram socket: a datagram that cannot
be sent is dropped and counted, as UDP loses it). A target given as a name is resolved once, in
the background (``loop.getaddrinfo``, in the address family of the client's TCP connection),
never per frame nor blocking the loop; frames offered
before the address is known are dropped and counted, and a name that does not resolve gets an
error packet and ends the UDP stream. A client whose TCP buffer holds more than
``max_buffered_bytes`` loses frames, and one that stops reading its replies altogether is closed.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import socket
from typing import Any

from twin.clock import WALL, Clock
from twin.qtm import protocol as qp
from twin.qtm.commands import FrameSelector

LOG = logging.getLogger("twin.lab.qtm")

EVENT_MIN_VERSION = {13: (1, 10), 16: (1, 17), 11: (1, 8), 12: (1, 8)}
"""Events a client only gets from the protocol version that introduced them."""


class QtmClient:
    """One connection: its transport, protocol version and stream selection."""

    def __init__(self, stats: Any, writer: asyncio.StreamWriter, max_buffered: int,
                 clock: Clock = WALL) -> None:
        self.stats = stats
        self.last_packet_s = clock.now()  # when the last whole packet came in [s]
        self.idle_closed = False  # the server ended it for sending nothing
        self.writer = writer
        self.max_buffered = max_buffered
        peer = writer.get_extra_info("peername")
        self.host = peer[0] if isinstance(peer, tuple) else "127.0.0.1"
        self.name = f"{peer[0]} ({peer[1]})" if isinstance(peer, tuple) else str(peer)
        self.version: tuple[int, int] = (1, 25)
        self.selector: FrameSelector | None = None
        self.components: tuple[str, ...] = ()
        self.current: tuple[str, ...] | None = None  # GetCurrentFrame waiting for a frame
        self.udp: tuple[socket.socket, tuple[Any, ...] | None] | None = None
        self._resolving: asyncio.Task | None = None
        self.dropped = 0

    @property
    def closing(self) -> bool:
        return self.writer.is_closing()

    def buffered(self) -> int:
        transport = self.writer.transport
        return 0 if transport is None else transport.get_write_buffer_size()

    def send(self, data: bytes) -> None:
        """Write a reply; a client that stopped reading long ago is disconnected."""
        if self.closing:
            return
        if self.buffered() > 4 * self.max_buffered:
            LOG.warning("qtm: %s does not read its replies; closing", self.name)
            self.writer.close()
            return
        self.writer.write(data)

    def reply(self, text: str) -> None:
        self.send(qp.encode_command(text))

    def error(self, text: str) -> None:
        self.stats.errors_sent += 1
        LOG.info("qtm: %s: error reply: %s", self.name, text)
        self.send(qp.encode_error(text))

    def event(self, number: int) -> None:
        if self.version >= EVENT_MIN_VERSION.get(number, (1, 0)):
            self.send(qp.encode_event(number))

    def stream_to_udp(self, address: str | None, port: int) -> None:
        """Frames of this stream go by UDP to ``address`` (default: the client's) and ``port``;
        a name is resolved once, in the background (see the module docstring)."""
        self.stop_udp()
        host = address or self.host
        try:
            literal = ipaddress.ip_address(host)
        except ValueError:
            self._resolving = asyncio.get_running_loop().create_task(self._resolve(host, port))
            return
        family = socket.AF_INET6 if literal.version == 6 else socket.AF_INET
        self._open_udp(family, (host, port))

    def _open_udp(self, family: int, target: tuple[Any, ...]) -> None:
        sock = socket.socket(family, socket.SOCK_DGRAM)
        sock.setblocking(False)
        self.udp = (sock, target)

    async def _resolve(self, host: str, port: int) -> None:
        """The one look-up of a UDP target name; the stream waits for it."""
        loop = asyncio.get_running_loop()
        self.udp = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM), None)  # frames: dropped
        try:
            family = socket.AF_INET6 if ":" in self.host else socket.AF_INET  # the client's
            found = await loop.getaddrinfo(host, port, family=family, type=socket.SOCK_DGRAM)
        except OSError as error:
            self.stop_udp()
            self.error(f"Cannot resolve UDP address {host!r}: {error.strerror or error}")
            self.selector = None
            return
        family, _, _, _, target = found[0]
        self.udp[0].close()
        self._open_udp(family, target)
        LOG.info("qtm: %s: UDP frames go to %s (%s)", self.name, host, target[0])

    def stop_udp(self) -> None:
        if self._resolving is not None and self._resolving is not asyncio.current_task():
            self._resolving.cancel()
        self._resolving = None
        if self.udp is not None:
            with contextlib.suppress(OSError):
                self.udp[0].close()
            self.udp = None

    def offer_frame(self, data: bytes) -> None:
        """Send a frame unless the link is full (then drop and count it)."""
        if self.closing:
            return
        if self.udp is not None:
            if self.udp[1] is None:  # the target's name is still being resolved
                self._drop()
                return
            try:
                self.udp[0].sendto(data, self.udp[1])
            except OSError:
                self._drop()
                return
        elif self.buffered() > self.max_buffered:
            self._drop()
            return
        else:
            self.writer.write(data)
        self.stats.frames_sent += 1

    def no_more_data(self) -> None:
        """The no-more-data marker, on the channel the frames use."""
        if self.udp is not None:
            self.offer_frame(qp.encode_no_more_data())
        else:
            self.send(qp.encode_no_more_data())

    def _drop(self) -> None:
        self.dropped += 1
        self.stats.frames_dropped += 1
        if self.dropped == 1 or self.dropped % 100 == 0:
            LOG.warning("qtm: %s is not reading; %d frames dropped", self.name, self.dropped)
