"""QTM's auto-discovery responder: UDP port 22226, as the RT protocol documentation describes it.

A client broadcasts a 10-byte discover packet ``<uint32 size = 10, uint32 type = 7>`` (both
little-endian) followed by the uint16 *big-endian* UDP port to answer to. QTM answers that port
on the sender's address with a command packet (type 1) holding the NUL-terminated text
``<host name>, QTM <major>.<minor> (build <n>), <k> cameras`` followed by the RT server's base
port as a big-endian uint16 (the legacy port; the little-endian RT port is base + 1).

The responder binds the serving address (``--host``): with the default 127.0.0.1 it answers only
discover packets sent to the loopback address (a LAN broadcast never reaches it; bind 0.0.0.0 for
that). Anything that is not a discover packet is ignored (counted), as QTM ignores it.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import struct
from dataclasses import dataclass

from twin.qtm import protocol as qp
from twin.qtm.identity import QTM_NAME

LOG = logging.getLogger("twin.lab.qtm")

DISCOVERY_PORT = 22226
DISCOVER_REQUEST = struct.Struct("<II")
BIG_ENDIAN_PORT = struct.Struct(">H")
DISCOVER_SIZE = DISCOVER_REQUEST.size + BIG_ENDIAN_PORT.size


@dataclass(frozen=True)
class DiscoveryInfo:
    """What the reply says: host name, QTM version text, camera count, RT base port."""

    host_name: str
    base_port: int
    cameras: int

    @property
    def text(self) -> str:
        return f"{self.host_name}, {QTM_NAME}, {self.cameras} cameras"


def encode_reply(info: DiscoveryInfo) -> bytes:
    """The discover response packet: command text with NUL, then the base port (big-endian)."""
    payload = info.text.encode("ascii", errors="replace") + b"\0"
    payload += BIG_ENDIAN_PORT.pack(info.base_port & 0xFFFF)
    return qp.HEADER.pack(qp.HEADER.size + len(payload), int(qp.PacketType.COMMAND)) + payload


def parse_request(datagram: bytes) -> int | None:
    """The response port of a discover packet; None for anything else."""
    if len(datagram) != DISCOVER_SIZE:
        return None
    size, kind = DISCOVER_REQUEST.unpack_from(datagram, 0)
    if size != DISCOVER_SIZE or kind != int(qp.PacketType.DISCOVER):
        return None
    (port,) = BIG_ENDIAN_PORT.unpack_from(datagram, DISCOVER_REQUEST.size)
    return port or None


class _Responder(asyncio.DatagramProtocol):
    def __init__(self, owner: DiscoveryResponder) -> None:
        self.owner = owner
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        port = parse_request(data)
        if port is None:
            self.owner.ignored += 1
            return
        self.owner.answered += 1
        LOG.info("qtm: discovery from %s, answering port %d", addr[0], port)
        if self.transport is not None:
            self.transport.sendto(encode_reply(self.owner.info), (addr[0], port))


class DiscoveryResponder:
    """``await start()`` binds (host, port) for UDP; ``close()`` stops it.

    host: the serving address; port: 22226 (0 picks a free one, for tests: see ``self.port``).
    """

    def __init__(self, host: str, info: DiscoveryInfo, port: int = DISCOVERY_PORT) -> None:
        self.host = host
        self.info = info
        self.port = port
        self.answered = 0
        self.ignored = 0
        self._transport: asyncio.DatagramTransport | None = None

    async def start(self) -> None:
        """Bind; raises OSError when the port is taken (the caller decides what that means)."""
        loop = asyncio.get_running_loop()
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Responder(self), local_addr=(self.host, self.port), family=family)
        self._transport = transport
        self.port = transport.get_extra_info("sockname")[1]
        LOG.info("qtm: discovery responder on %s:%d (base port %d)", self.host, self.port,
                 self.info.base_port)

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


def default_info(qtm_port: int, cameras: int) -> DiscoveryInfo:
    """The reply of a twin whose little-endian RT port is ``qtm_port``: base port = that - 1.

    Commas in the host name are dropped: clients split the text at its commas (qualisys-go
    requires exactly three parts).
    """
    host = socket.gethostname().replace(",", "")
    return DiscoveryInfo(f"{host} (khepera-twin)", max(qtm_port - 1, 0), cameras)
