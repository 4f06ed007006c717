"""An asyncio TCP server speaking enough QTM RT protocol 1.25 for the stock ``qtm-rt`` client.

Handshake, as QTM does it: on accept the server sends ``QTM RT Interface connected``; then it
answers ``Version n.n``, ``QTMVersion``, ``ByteOrder``, ``GetState`` (an event packet),
``GetParameters [All|General|6D]`` (XML), ``GetCurrentFrame 6D`` (the next frame),
``StreamFrames AllFrames|Frequency:f|FrequencyDivisor:n 6D`` (no text reply: frames follow) and
``StreamFrames Stop``. Anything else gets an error packet (``Parse error`` for unknown words).

A producer calls :meth:`QtmServer.publish` once per MoCap frame. ``publish`` and ``finish`` are
thread-safe: they may be called from any thread (or from the server's loop) and never block.
Each client's outgoing bytes are bounded (``max_buffered_bytes``): a client that does not read
loses frames (counted and logged), it never slows the producer or other clients. A header whose
size field is below 8 or above 16 KiB closes that connection after an error packet (the byte
stream cannot be re-synchronised); every other bad input (non-ASCII or unknown commands, bad
arguments, packet types a client must not send) gets an error packet and the connection stays
open. A client that vanishes is dropped with a log line. At most ``max_clients``
clients are served at once; one more gets ``Connection refused. Max number of clients reached.``
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from dataclasses import dataclass, field

from twin.errors import ProtocolError
from twin.lab import qtm_protocol as qp
from twin.lab.endpoints import close_connection
from twin.lab.qtm_commands import (
    UNSUPPORTED_QTM_COMMANDS,
    FrameSelector,
    parameters_xml,
    parse_stream_frames,
    split_command,
)

LOG = logging.getLogger("twin.lab.qtm")

DEFAULT_QTM_PORT = 22223
EVENT_CONNECTED = 1
EVENT_CAPTURE_STARTED = 3
FULL_MESSAGE = "Connection refused. Max number of clients reached."


@dataclass(frozen=True)
class QtmServerConfig:
    """Settings of the twin's QTM RT server.

    host: address to bind (loopback unless told otherwise).
    port: TCP port; 0 picks a free one (see ``QtmServer.port`` after ``start``).
    body_names: rigid bodies in data order (``GetParameters 6D``).
    frequency_hz: rate at which the producer publishes frames [Hz].
    capture_time_s: length of the "measurement" reported in the General settings [s].
    max_clients: simultaneous connections served (QTM itself allows 10).
    max_buffered_bytes: unsent bytes per client before frames to it are dropped [bytes].
    qtm_version: text of the ``QTMVersion`` answer.
    """

    host: str = "127.0.0.1"
    port: int = DEFAULT_QTM_PORT
    body_names: tuple[str, ...] = ("khepera",)
    frequency_hz: float = 100.0
    capture_time_s: float = 0.0
    max_clients: int = 10
    max_buffered_bytes: int = 64 * 1024
    qtm_version: str = "QTM Version is 2024.2 (khepera-twin)"


@dataclass
class ServerStats:
    """Counters for tests and the log."""

    accepted: int = 0
    refused: int = 0
    frames_published: int = 0
    frames_sent: int = 0
    frames_dropped: int = 0
    errors_sent: int = 0
    protocol_closes: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)


class _Client:
    """One connection: its transport, protocol version and stream selection."""

    def __init__(self, server: QtmServer, writer: asyncio.StreamWriter) -> None:
        self.server = server
        self.writer = writer
        peer = writer.get_extra_info("peername")
        self.name = f"{peer[0]}:{peer[1]}" if isinstance(peer, tuple) else str(peer)
        self.selector: FrameSelector | None = None
        self.want_current = False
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
        if self.buffered() > 4 * self.server.config.max_buffered_bytes:
            LOG.warning("qtm: %s does not read its replies; closing", self.name)
            self.writer.close()
            return
        self.writer.write(data)

    def error(self, text: str) -> None:
        self.server.stats.errors_sent += 1
        LOG.info("qtm: %s: error reply: %s", self.name, text)
        self.send(qp.encode_error(text))

    def offer_frame(self, data: bytes) -> None:
        """Write a frame unless this client's buffer is full (then drop and count it)."""
        if self.closing:
            return
        if self.buffered() > self.server.config.max_buffered_bytes:
            self.dropped += 1
            self.server.stats.frames_dropped += 1
            if self.dropped == 1 or self.dropped % 100 == 0:
                LOG.warning("qtm: %s is not reading; %d frames dropped", self.name, self.dropped)
            return
        self.server.stats.frames_sent += 1
        self.writer.write(data)


class QtmServer:
    """The twin's QTM RT server; ``await start()``, ``publish(frame)``, ``await close()``."""

    def __init__(self, config: QtmServerConfig | None = None) -> None:
        self.config = config or QtmServerConfig()
        self.stats = ServerStats()
        self._clients: set[_Client] = set()
        self._server: asyncio.base_events.Server | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._running = False
        self.port: int = self.config.port

    # -- lifecycle ---------------------------------------------------------------------------
    async def start(self) -> None:
        """Bind and listen; ``self.port`` is the bound port afterwards."""
        self._loop = asyncio.get_running_loop()
        self._server = await asyncio.start_server(
            self._handle, self.config.host, self.config.port, limit=qp.MAX_INCOMING_PACKET_BYTES
        )
        self.port = self._server.sockets[0].getsockname()[1]
        LOG.info("qtm: RT server on %s:%d, bodies %s at %g Hz", self.config.host, self.port,
                 ", ".join(self.config.body_names), self.config.frequency_hz)

    async def close(self) -> None:
        """Stop listening and drop every client."""
        if self._server is not None:
            self._server.close()
        for client in list(self._clients):
            client.writer.close()
        if self._server is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 2.0)

    @property
    def client_count(self) -> int:
        return len(self._clients)

    # -- producer side (thread-safe) ---------------------------------------------------------
    def publish(self, frame: qp.QtmFrame) -> None:
        """Hand one frame to every client whose stream mode selects it. Thread-safe."""
        if len(frame.bodies) != len(self.config.body_names):
            raise ProtocolError(
                f"frame has {len(frame.bodies)} bodies, the server announces "
                f"{len(self.config.body_names)} ({', '.join(self.config.body_names)})"
            )
        self._call(self._dispatch, qp.encode_frame(frame))

    def finish(self) -> None:
        """The measurement ended: streaming clients get a no-more-data packet. Thread-safe."""
        self._call(self._finish)

    def _call(self, function, *args) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is loop:
            function(*args)
        else:
            with contextlib.suppress(RuntimeError):  # loop closed between the check and now
                loop.call_soon_threadsafe(function, *args)

    def _dispatch(self, data: bytes) -> None:
        self._running = True
        self.stats.frames_published += 1
        for client in list(self._clients):
            current, client.want_current = client.want_current, False
            selected = client.selector is not None and client.selector.accept()
            if selected or current:
                client.offer_frame(data)

    def _finish(self) -> None:
        self._running = False
        for client in list(self._clients):
            if client.selector is not None:
                client.send(qp.encode_no_more_data())

    # -- connections -------------------------------------------------------------------------
    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        sock = writer.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _Client(self, writer)
        if len(self._clients) >= self.config.max_clients:
            self.stats.refused += 1
            LOG.warning("qtm: refusing %s: %d clients already", client.name, len(self._clients))
            writer.write(qp.encode_error(FULL_MESSAGE))
            await close_connection(writer)
            return
        self._clients.add(client)
        self.stats.accepted += 1
        LOG.info("qtm: %s connected (%d clients)", client.name, len(self._clients))
        try:
            writer.write(qp.encode_command(qp.WELCOME))
            await self._serve(client, reader)
        except (ConnectionError, OSError) as error:
            LOG.info("qtm: %s vanished: %s", client.name, error)
        except Exception:  # a bug must cost one connection, never the server
            LOG.exception("qtm: %s: unexpected error; closing it", client.name)
        finally:
            self._clients.discard(client)
            await close_connection(writer)
            LOG.info("qtm: %s disconnected (%d frames dropped)", client.name, client.dropped)

    async def _serve(self, client: _Client, reader: asyncio.StreamReader) -> None:
        packets = qp.PacketReader()
        while not client.closing:
            data = await reader.read(4096)
            if not data:
                return
            try:
                for kind, payload in packets.feed(data):
                    self._on_packet(client, kind, payload)
            except ProtocolError as error:
                self.stats.protocol_closes += 1
                client.error(str(error))
                LOG.warning("qtm: %s: %s; closing the connection", client.name, error)
                return

    def _on_packet(self, client: _Client, kind: int, payload: bytes) -> None:
        if kind == qp.PacketType.COMMAND:
            try:
                text = qp.decode_text(payload)
            except ProtocolError as error:
                client.error(f"Parse error: {error}")
                return
            self._on_command(client, text)
        elif kind == qp.PacketType.XML:
            client.error("Setting parameters failed")
        else:
            client.error(f"Unexpected packet type {kind} from client")

    def _on_command(self, client: _Client, text: str) -> None:
        word, args = split_command(text)
        handler = _HANDLERS.get(word)
        if handler is not None:
            try:
                handler(self, client, args)
            except ProtocolError as error:
                client.error(str(error))
        elif word in UNSUPPORTED_QTM_COMMANDS:
            client.error(f"Command not supported by the twin: {word}")
        else:
            client.error("Parse error")

    # -- command handlers --------------------------------------------------------------------
    def _cmd_version(self, client: _Client, args: tuple[str, ...]) -> None:
        if not args:
            client.send(qp.encode_command(f"Version is {qp.PROTOCOL_VERSION}"))
            return
        try:
            major, minor = (int(p) for p in args[0].split("."))
        except ValueError:
            client.error("Version NOT supported")
            return
        if major != 1 or not 1 <= minor <= 25:
            client.error("Version NOT supported")
            return
        client.send(qp.encode_command(f"Version set to {major}.{minor}"))

    def _cmd_qtmversion(self, client: _Client, args: tuple[str, ...]) -> None:
        client.send(qp.encode_command(self.config.qtm_version))

    def _cmd_byteorder(self, client: _Client, args: tuple[str, ...]) -> None:
        client.send(qp.encode_command("Byte order is little endian"))

    def _cmd_getstate(self, client: _Client, args: tuple[str, ...]) -> None:
        client.send(qp.encode_event(EVENT_CAPTURE_STARTED if self._running else EVENT_CONNECTED))

    def _cmd_getparameters(self, client: _Client, args: tuple[str, ...]) -> None:
        sections = args or ("all",)
        unknown = [s for s in sections if s not in ("all", "general", "6d")]
        if unknown:
            client.error(f"Parameters not available: {' '.join(unknown)}")
            return
        cfg = self.config
        xml = parameters_xml(sections, cfg.body_names, cfg.frequency_hz, cfg.capture_time_s)
        client.send(qp.encode_xml(xml))

    def _cmd_getcurrentframe(self, client: _Client, args: tuple[str, ...]) -> None:
        parse_stream_frames(("allframes", *args))  # same component check as StreamFrames
        if not self._running:
            client.send(qp.encode_no_more_data())
        else:
            client.want_current = True

    def _cmd_streamframes(self, client: _Client, args: tuple[str, ...]) -> None:
        request = parse_stream_frames(args)
        if request.mode is None:
            client.selector = None
            LOG.info("qtm: %s stopped streaming", client.name)
            return
        client.selector = FrameSelector(request.mode, self.config.frequency_hz)
        LOG.info("qtm: %s streams %s %g", client.name, request.mode.kind, request.mode.value)
        if not self._running:
            client.send(qp.encode_no_more_data())


_HANDLERS = {
    "version": QtmServer._cmd_version,
    "qtmversion": QtmServer._cmd_qtmversion,
    "byteorder": QtmServer._cmd_byteorder,
    "getstate": QtmServer._cmd_getstate,
    "getparameters": QtmServer._cmd_getparameters,
    "getcurrentframe": QtmServer._cmd_getcurrentframe,
    "streamframes": QtmServer._cmd_streamframes,
}

