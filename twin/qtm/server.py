"""An asyncio TCP server speaking the QTM RT protocol 1.8 ... 1.25 as the stock ``qtm-rt`` sees it.

Handshake, as QTM does it: on accept the server sends ``QTM RT Interface connected``; then it
answers ``Version n.n``, ``QTMVersion``, ``ByteOrder``, ``GetState`` (an event packet; its
pre-1.10 name ``GetLastEvent`` too), ``GetParameters [All|General|3D|6D]`` (XML in the layout of
the client's version, ``qtm_params``), ``GetCurrentFrame <components>`` (the next frame),
``StreamFrames AllFrames|Frequency:f|FrequencyDivisor:n [UDP[:address]:port] <components>``
(no text reply: frames follow; components in ``qtm_components``) and ``StreamFrames Stop``; the
measurement commands (``TakeControl`` ... ``Save``) are in ``qtm_control`` on the state machine
of ``qtm_state``. Anything else gets an error packet (``Parse error`` for unknown words).

The server numbers the frames on its capture clock: frame k of a measurement has number k and
timestamp round((k - 1) 10^6 / f) us (exactly 10,000 us steps at 100 Hz); ``New`` and
``Start RTFromFile`` restart it at 1. A producer calls :meth:`QtmServer.publish` once per MoCap
frame (its numbers are replaced); ``publish`` and ``finish`` are thread-safe and never block.
Frames go out only while the measurement streams (preview, capture, RT from file).
Each client's outgoing bytes are bounded (``max_buffered_bytes``): a client that does not read
loses frames (counted and logged), it never slows the producer or other clients. A header whose
size field is below 8 or above 16 KiB closes that connection after an error packet (the byte
stream cannot be re-synchronised); every other bad input gets an error packet and the connection
stays open. At most ``max_clients`` clients are served at once; one more gets ``Connection
refused. Max number of clients reached.`` A connection that sent no whole packet for
``idle_timeout_s`` and neither streams nor holds control is closed (slowloris). On ``close``
every client gets QTM Shutting Down. Time (event delays, idle timeouts) is the injected clock's.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import socket
from collections.abc import Callable

from twin.clock import WALL, Clock, require_loop_clock
from twin.endpoints import close_connection
from twin.errors import ProtocolError
from twin.qtm import protocol as qp
from twin.qtm.commands import UNSUPPORTED_QTM_COMMANDS, split_command
from twin.qtm.components import encode_data
from twin.qtm.config import DEFAULT_QTM_PORT, QtmServerConfig, ServerStats
from twin.qtm.connection import QtmClient
from twin.qtm.control import HANDLERS as CONTROL_HANDLERS
from twin.qtm.export import Capture
from twin.qtm.markers import MarkerFrame, MarkerModel, MarkerNoise, marker_sets_for
from twin.qtm.queries import HANDLERS as QUERY_HANDLERS
from twin.qtm.settings import set_parameters
from twin.qtm.state import Event, Measurement, Outcome, Phase

LOG = logging.getLogger("twin.lab.qtm")

__all__ = ["DEFAULT_QTM_PORT", "MarkerNoise", "QtmServer", "QtmServerConfig", "ServerStats"]

FULL_MESSAGE = "Connection refused. Max number of clients reached."
EVENT_DELAY_S = 0.2
EVENT_SPACING_S = 0.1
"""Delay of a pushed event after the command reply, and between the events of one command [s]:
the stock client sees only an event it is already waiting for, and re-arms its wait one loop
iteration after the previous event (see ``qtm_control``)."""


class QtmServer:
    """The twin's QTM RT server; ``await start()``, ``publish(frame)``, ``await close()``.

    on_start: called on the loop when a capture or RT from file starts (``twin serve`` starts
    the scenario clock then). clock: the time of the loop it serves on.
    """

    def __init__(self, config: QtmServerConfig | None = None,
                 on_start: Callable[[], None] | None = None, clock: Clock = WALL) -> None:
        self.config = config or QtmServerConfig()
        self.clock = clock
        self.stats = ServerStats()
        self.measurement = Measurement(self.config.wait_for_trigger, self.config.password)
        self.markers = MarkerModel(marker_sets_for(self.config.body_names),
                                   self.config.marker_noise)
        self.on_start = on_start
        self.capture: Capture | None = None
        self.last_capture: Capture | None = None
        self._clients: set[QtmClient] = set()
        self._count_changed: asyncio.Condition | None = None
        self._server: asyncio.base_events.Server | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._running = False
        self._streaming = self.measurement.streaming  # as of the last change
        self._number = 0
        self._sequence = 0
        self.port: int = self.config.port

    # -- lifecycle ---------------------------------------------------------------------------
    async def start(self) -> None:
        """Bind and listen; ``self.port`` is the bound port afterwards."""
        require_loop_clock(self.clock)
        self._loop = asyncio.get_running_loop()
        self._server = await asyncio.start_server(
            self._handle, self.config.host, self.config.port, limit=qp.MAX_INCOMING_PACKET_BYTES
        )
        self.port = self._server.sockets[0].getsockname()[1]
        LOG.info("qtm: RT server on %s:%d, bodies %s at %g Hz", self.config.host, self.port,
                 ", ".join(self.config.body_names), self.config.frequency_hz)

    async def close(self) -> None:
        """Tell every client QTM is shutting down, stop listening and drop them."""
        if self._server is not None:
            self._server.close()
        for client in list(self._clients):
            client.event(Event.QTM_SHUTTING_DOWN)
            client.stop_udp()
            client.writer.close()
        if self._server is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 2.0)
        with contextlib.suppress(asyncio.TimeoutError):  # each handler ends its connection
            await asyncio.wait_for(self.wait_client_count(0), 2.0)

    @property
    def client_count(self) -> int:
        return len(self._clients)

    async def wait_client_count(self, count: int) -> None:
        """Return once exactly ``count`` clients are connected (on the server's loop)."""
        if self._count_changed is None:
            self._count_changed = asyncio.Condition()
        async with self._count_changed:
            await self._count_changed.wait_for(lambda: len(self._clients) == count)

    async def _count_change(self) -> None:
        if self._count_changed is not None:
            async with self._count_changed:
                self._count_changed.notify_all()

    @property
    def running(self) -> bool:
        """True while a producer publishes (until ``finish``)."""
        return self._running

    @property
    def frame_number(self) -> int:
        """Number of the newest frame on the capture clock (0 before the first)."""
        return self._number

    # -- producer side (thread-safe) ---------------------------------------------------------
    def publish(self, frame: qp.QtmFrame) -> None:
        """Hand one frame to every client whose stream mode selects it. Thread-safe."""
        if len(frame.bodies) != len(self.config.body_names):
            raise ProtocolError(
                f"frame has {len(frame.bodies)} bodies, the server announces "
                f"{len(self.config.body_names)} ({', '.join(self.config.body_names)})"
            )
        self._call(self._dispatch, frame)

    def finish(self) -> None:
        """The data ended (scenario over): a capture stops, streams get no-more-data."""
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

    def _dispatch(self, frame: qp.QtmFrame) -> None:
        if not self.measurement.streaming:
            return
        self._running = True
        self._number += 1
        self._sequence += 1
        self.stats.frames_published += 1
        stamp = round((self._number - 1) * 1e6 / self.config.frequency_hz)
        frame = dataclasses.replace(frame, timestamp_us=stamp, frame_number=self._number)
        sequence, marker_frames = self._sequence, []

        def markers() -> MarkerFrame:  # only computed when a component or the capture needs it
            if not marker_frames:
                marker_frames.append(self.markers.measure(sequence, frame.bodies))
            return marker_frames[0]

        packets: dict[tuple[str, ...], bytes] = {}
        for client in list(self._clients):
            current, client.current = client.current, None
            selected = client.selector is not None and client.selector.accept()
            for components in ((client.components,) if selected else ()) + (
                    (current,) if current else ()):
                if components not in packets:
                    packets[components] = encode_data(frame, components, markers)
                client.offer_frame(packets[components])
        if self.capture is not None:
            self.capture.add(self._number, stamp, frame.bodies, markers().body_residuals_mm)
            limit = self.config.capture_time_s * self.config.frequency_hz
            if 0 < limit <= len(self.capture.frames):
                self.apply(None, self.measurement.end_of_data())

    def _finish(self) -> None:
        self._running = False
        self.apply(None, self.measurement.end_of_data())  # a capture stops: no-more-data sent
        if self.measurement.streaming:  # preview: the frames stop all the same
            for client in list(self._clients):
                if client.selector is not None:
                    client.no_more_data()

    # -- measurement changes -----------------------------------------------------------------
    def apply(self, client: QtmClient | None, outcome: Outcome) -> None:
        """Answer ``client`` (if any), apply the clock and capture changes, push the events."""
        if client is not None:
            if outcome.error is not None:
                client.error(outcome.error)
            else:
                client.reply(outcome.reply or "")
        if outcome.error is not None:
            return
        if outcome.new_clock:
            self._number = 0
        if outcome.capture:
            self.capture = Capture(self.config.frequency_hz, self.config.body_names)
        elif self.capture is not None and self.measurement.phase != Phase.CAPTURING:
            self.last_capture, self.capture = self.capture, None
        if self._streaming and not self.measurement.streaming:  # the frames stop
            for other in list(self._clients):
                if other.selector is not None:
                    other.no_more_data()
        self._streaming = self.measurement.streaming
        for i, number in enumerate(outcome.events):
            self._loop.call_later(EVENT_DELAY_S + EVENT_SPACING_S * i, self._push_event, number)
        if outcome.events:
            LOG.info("qtm: measurement %s", self.measurement.phase.value)
            playing = self.measurement.phase in (Phase.CAPTURING, Phase.PLAYING)
            if playing and self.on_start is not None:
                self.on_start()

    def _push_event(self, number: int) -> None:
        for client in list(self._clients):
            self.stats.events_sent += 1
            client.event(number)

    # -- connections -------------------------------------------------------------------------
    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        sock = writer.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = QtmClient(self.stats, writer, self.config.max_buffered_bytes, self.clock)
        if len(self._clients) >= self.config.max_clients:
            self.stats.refused += 1
            LOG.warning("qtm: refusing %s: %d clients already", client.name, len(self._clients))
            writer.write(qp.encode_error(FULL_MESSAGE))
            await close_connection(writer)
            return
        self._clients.add(client)
        self.stats.accepted += 1
        await self._count_change()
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
            self.measurement.forget(client)
            client.stop_udp()
            await close_connection(writer)
            await self._count_change()
            LOG.info("qtm: %s disconnected (%d frames dropped)", client.name, client.dropped)

    def _busy(self, client: QtmClient) -> bool:
        """A client that waits for frames or events with reason: it streams, awaits a frame,
        or holds control (a capture it started may run for minutes)."""
        return (client.selector is not None or client.current is not None
                or self.measurement.master is client)

    async def _idle_watch(self, client: QtmClient, reader: asyncio.StreamReader) -> None:
        """End the connection (EOF to its reader) once the client has sent no packet for
        ``idle_timeout_s`` and is not busy. One timer per connection, not one per read: a
        ``wait_for`` around every read costs the command replies about 0.1 ms."""
        idle_s = self.config.idle_timeout_s
        while True:
            due_s = client.last_packet_s + idle_s
            now_s = self.clock.now()
            if now_s >= due_s:
                if not self._busy(client):
                    client.idle_closed = True
                    reader.feed_eof()
                    return
                due_s = now_s + idle_s
            await self.clock.sleep_until(due_s)

    async def _serve(self, client: QtmClient, reader: asyncio.StreamReader) -> None:
        packets = qp.PacketReader()
        watch = asyncio.ensure_future(self._idle_watch(client, reader))
        try:
            await self._receive(client, reader, packets)
        finally:
            watch.cancel()

    async def _receive(self, client: QtmClient, reader: asyncio.StreamReader,
                       packets: qp.PacketReader) -> None:
        while not client.closing:
            data = await reader.read(4096)
            if not data:
                if client.idle_closed:
                    self.stats.idle_closes += 1
                    LOG.warning("qtm: %s sent no command for %g s; closing the idle connection",
                                client.name, self.config.idle_timeout_s)
                return
            try:
                for kind, payload in packets.feed(data):
                    client.last_packet_s = self.clock.now()
                    self._on_packet(client, kind, payload)
            except ProtocolError as error:
                self.stats.protocol_closes += 1
                client.error(str(error))
                LOG.warning("qtm: %s: %s; closing the connection", client.name, error)
                return

    def _on_packet(self, client: QtmClient, kind: int, payload: bytes) -> None:
        if kind == qp.PacketType.COMMAND:
            try:
                text = qp.decode_text(payload)
            except ProtocolError as error:
                client.error(f"Parse error: {error}")
                return
            self._on_command(client, text)
        elif kind == qp.PacketType.XML:
            set_parameters(self, client, payload)
        else:
            client.error(f"Unexpected packet type {kind} from client")

    def _on_command(self, client: QtmClient, text: str) -> None:
        word, args = split_command(text)
        handler = QUERY_HANDLERS.get(word)
        try:
            if handler is not None:
                handler(self, client, args)
            elif word in CONTROL_HANDLERS:
                CONTROL_HANDLERS[word](self, client, tuple(text.strip().split()[1:]))
            elif word in UNSUPPORTED_QTM_COMMANDS:
                client.error(f"Command not supported by the twin: {word}")
            else:
                client.error("Parse error")
        except ProtocolError as error:
            client.error(str(error))
