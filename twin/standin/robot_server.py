"""The robot command endpoint: an asyncio TCP server for the protocol of ``robot_protocol``.

It plays the small server that runs on the Khepera: ``D`` commands go to ``on_speeds(left,
right)`` [speed units]; ``E`` answers from ``read_speeds()``. Safety, as the spec requires:
the wheels stop (``on_speeds(0, 0)``) when the command timeout expires without a ``D``, and
when the client that sent the last non-zero ``D`` disconnects. ``on_speeds`` and
``read_speeds`` are called on the server's event loop thread and must not block.

The command timeout belongs to each connection: it starts at the server's (which must be
positive), ``T,<ms>`` changes the sender's own, and the one in force is that of the connection
that commands the wheels (sent the last non-zero ``D``). So a client that does not command the
wheels cannot loosen (or switch off) the timeout of the one that does.

Who may connect: the addresses of ``RobotServerConfig.allow`` (``--allow``), loopback only when
none is given; any other gets one ``!,denied,...`` reply, a log line, and is closed. A line
with a byte outside printable ASCII (tab and one trailing CR excepted) is refused whole
(``robot_protocol.line_fault``), and every reply is byte for byte the C server's
(``robot/khepera_server.c``; tests/test_robot_parity.py). A callback that raises is a failed
libkhepera call: ``!,robot,...``, and a failed set is followed by a stop (tried 3 times).
A connection that sends no whole line for ``idle_timeout_s`` is closed (unless it commands the
wheels: its own command timeout stops them first), so idle connections cannot hold every slot.
Timers (command timeout, idle timeout) run on the injected clock's loop.

Log lines about one client's bad input are rate-limited: the first ``LOG_BURST`` of each kind,
then one summary when it disconnects (a client that pipelines 200 000 bad lines costs a few
lines of log, not thousands).
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import socket
from collections.abc import Callable
from dataclasses import dataclass

from twin.clock import WALL, Clock, require_loop_clock
from twin.endpoints import close_connection
from twin.errors import ScenarioError
from twin.lab import robot_protocol as rp

LOG = logging.getLogger("twin.lab.robot")
LOG_BURST = 5
"""Log lines per kind of bad input per connection; the rest are counted and summarised."""


@dataclass(frozen=True)
class RobotServerConfig:
    """Settings of the robot endpoint.

    host: address to bind (loopback unless told otherwise); port: TCP port, 0 picks a free one.
    timeout_ms: initial command timeout of every connection [ms], in 1..60000; a client
        changes its own with ``T``.
    max_clients: simultaneous connections; one more gets ``!,busy,...`` and is closed.
    name: server name in the ``B`` reply (no commas).
    allow: the client addresses that may connect (numeric IPv4 / IPv6); empty: loopback only.
    idle_timeout_s: a connection that sent no whole line for this long is closed [s].
    """

    host: str = "127.0.0.1"
    port: int = rp.DEFAULT_ROBOT_PORT
    timeout_ms: int = 1000
    max_clients: int = 10
    name: str = "khepera-twin"
    allow: tuple[str, ...] = ()
    idle_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        timeout = self.timeout_ms
        if isinstance(timeout, bool) or not isinstance(timeout, int) or not (
                1 <= timeout <= rp.MAX_TIMEOUT_MS):
            raise ScenarioError("--robot-timeout-ms", timeout,
                                f"must be an integer in 1..{rp.MAX_TIMEOUT_MS} ms: the robot's "
                                "own safety timeout cannot be switched off")
        if not 0 <= self.port <= 65535:
            raise ScenarioError("--robot-port", self.port, "must be in 0..65535")
        for address in self.allow:
            try:
                ipaddress.ip_address(address)
            except ValueError:
                raise ScenarioError("--allow", address, "must be a numeric IPv4 or IPv6 "
                                    "address") from None

    def allows(self, host: str) -> bool:
        """Whether a client at ``host`` (numeric) may connect: one of ``allow``, or loopback
        when ``allow`` is empty. IPv4-mapped IPv6 addresses count as their IPv4 address."""
        try:
            address = ipaddress.ip_address(host.split("%")[0])
        except ValueError:
            return False
        if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
            address = address.ipv4_mapped
        if not self.allow:
            return address.is_loopback
        return any(address == _unmapped(a) for a in self.allow)


def _unmapped(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    address = ipaddress.ip_address(text)
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        return address.ipv4_mapped
    return address


SpeedsCallback = Callable[[int, int], None]
ReadSpeeds = Callable[[], tuple[int, int]]


class RobotServer:
    """``await start()``; ``await close()``; ``port`` is the bound port after ``start``."""

    def __init__(self, on_speeds: SpeedsCallback, read_speeds: ReadSpeeds,
                 config: RobotServerConfig | None = None, clock: Clock = WALL) -> None:
        self.config = config or RobotServerConfig()
        self.clock = clock
        self.idle_closes = 0
        self._on_speeds = on_speeds
        self._read_speeds = read_speeds
        self.port = self.config.port
        self.commanded: tuple[int, int] = (0, 0)
        self.timeouts = 0
        self.errors = 0
        self._owner: object | None = None  # connection that sent the last non-zero D
        self._timeouts_ms: dict[object, int] = {}  # each connection's own command timeout
        self._last_timeout_ms = int(self.config.timeout_ms)
        self._timer: asyncio.TimerHandle | None = None
        self._clients: set[object] = set()
        self._server: asyncio.base_events.Server | None = None
        self._all_gone: asyncio.Event | None = None  # set when the last client has gone

    async def start(self) -> None:
        """Bind and listen."""
        require_loop_clock(self.clock)
        self._server = await asyncio.start_server(self._handle, self.config.host,
                                                  self.config.port)
        self.port = self._server.sockets[0].getsockname()[1]
        LOG.info("robot: command server on %s:%d (timeout %d ms)", self.config.host, self.port,
                 self.timeout_ms)

    async def close(self) -> None:
        """Stop the wheels, stop listening, drop every client."""
        self._apply(0, 0, None, "server closing")
        if self._timer is not None:
            self._timer.cancel()
        if self._server is not None:
            self._server.close()
            for writer in list(self._clients):
                writer.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 2.0)
            if self._clients:  # each handler ends its connection (and logs its summary)
                self._all_gone = asyncio.Event()
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self._all_gone.wait(), 2.0)

    @property
    def client_count(self) -> int:
        return len(self._clients)

    @property
    def timeout_ms(self) -> int:
        """The command timeout in force [ms]: the commanding connection's (0: none); while no
        one commands, the one last set by any client (the server's until then)."""
        if self._owner is not None:
            return self._timeouts_ms.get(self._owner, self.config.timeout_ms)
        return self._last_timeout_ms

    def timeout_of(self, connection: object) -> int:
        """A connection's own command timeout [ms]."""
        return self._timeouts_ms.get(connection, self.config.timeout_ms)

    # -- wheel state --------------------------------------------------------------------------
    def _apply(self, left: int, right: int, owner: object | None, why: str = "") -> None:
        changed = (left, right) != self.commanded
        self.commanded = (left, right)
        self._owner = owner if (left or right) else None
        self._on_speeds(left, right)
        if why and changed:
            LOG.warning("robot: wheels stopped: %s", why)

    def _arm_timer(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self.timeout_ms > 0 and self.commanded != (0, 0):
            loop = asyncio.get_running_loop()
            self._timer = loop.call_later(self.timeout_ms / 1000.0, self._expire)

    def _expire(self) -> None:
        self._timer = None
        self.timeouts += 1
        ms = self.timeout_ms
        self._apply(0, 0, None, f"no D command for {ms} ms")

    # -- connections --------------------------------------------------------------------------
    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        name = f"{peer[0]}:{peer[1]}" if isinstance(peer, tuple) else str(peer)
        sock = writer.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if not self.config.allows(peer[0] if isinstance(peer, tuple) else ""):
            LOG.warning("robot: refusing %s: not in --allow%s", name,
                        "" if self.config.allow else " (loopback only)")
            writer.write(rp.format_error("denied", rp.DENIED).encode())
            await close_connection(writer)
            return
        if len(self._clients) >= self.config.max_clients:
            LOG.warning("robot: refusing %s: %d clients already", name, len(self._clients))
            writer.write(rp.format_error("busy", "too many clients").encode())
            await close_connection(writer)
            return
        self._clients.add(writer)
        self._timeouts_ms[writer] = self.config.timeout_ms
        LOG.info("robot: %s connected (%d clients)", name, len(self._clients))
        noise = _Noise(name)
        try:
            await self._serve(reader, writer, name, noise)
        except (ConnectionError, OSError) as error:
            LOG.info("robot: %s vanished: %s", name, error)
        except Exception:  # a bug must cost one connection, never the server
            LOG.exception("robot: %s: unexpected error; closing it", name)
        finally:
            self._clients.discard(writer)
            if self._owner is writer:
                self._apply(0, 0, None, f"commanding client {name} disconnected")
                self._arm_timer()
            self._timeouts_ms.pop(writer, None)
            noise.summarise()
            await close_connection(writer)
            LOG.info("robot: %s disconnected", name)
            if not self._clients and self._all_gone is not None:
                self._all_gone.set()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                     name: str, noise: _Noise) -> None:
        idle = _Idle(self.clock.now())
        watch = asyncio.ensure_future(self._idle_watch(reader, writer, idle))
        try:
            await self._receive(reader, writer, name, noise, idle)
        finally:
            watch.cancel()

    async def _receive(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                       name: str, noise: _Noise, idle: _Idle) -> None:
        buffer = b""
        while not writer.is_closing():
            data = await reader.read(1024)
            if not data:
                if idle.closed:
                    self.idle_closes += 1
                    LOG.warning("robot: %s sent no line for %g s; closing the idle connection",
                                name, self.config.idle_timeout_s)
                return
            buffer += data
            *lines, buffer = buffer.split(b"\n")
            if lines:
                idle.last_line_s = self.clock.now()
            for raw in lines:
                raw = raw[:-1] if raw.endswith(b"\r") else raw  # one CR, as the C server
                if len(raw) > rp.MAX_LINE_BYTES:
                    await self._too_long(reader, writer, name)
                    return
                reply = self._on_line(raw, writer, noise)
                if writer.is_closing():  # the peer left: writing on would log once per reply
                    return
                if reply:
                    writer.write(reply.encode("ascii"))
            if len(buffer) - buffer.endswith(b"\r") > rp.MAX_LINE_BYTES:
                await self._too_long(reader, writer, name)
                return
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(writer.drain(), 1.0)

    async def _idle_watch(self, reader: asyncio.StreamReader, writer: object,
                          idle: _Idle) -> None:
        """End the connection (EOF to its reader) once it sent no whole line for
        ``idle_timeout_s``; the commanding connection is spared (its command timeout acts
        first). One timer per connection, as the QTM server has, not one per read."""
        idle_s = self.config.idle_timeout_s
        while True:
            due_s = idle.last_line_s + idle_s
            now_s = self.clock.now()
            if now_s >= due_s:
                if self._owner is not writer:
                    idle.closed = True
                    reader.feed_eof()
                    return
                due_s = now_s + idle_s
            await self.clock.sleep_until(due_s)

    LINGER_S = 1.0
    """After ``toolong`` the connection is shut down for writing and drained this long for
    the peer's close, so it ends with a FIN (the C server does the same), not an RST."""

    async def _too_long(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                        name: str) -> None:
        self.errors += 1
        LOG.warning("robot: %s: line over %d bytes; closing", name, rp.MAX_LINE_BYTES)
        writer.write(rp.format_error("toolong", f"lines are at most {rp.MAX_LINE_BYTES} bytes")
                     .encode("ascii"))
        with contextlib.suppress(Exception):
            await asyncio.wait_for(writer.drain(), self.LINGER_S)
            if writer.can_write_eof():
                writer.write_eof()
            loop = asyncio.get_running_loop()
            end = loop.time() + self.LINGER_S
            while await asyncio.wait_for(reader.read(4096), max(0.0, end - loop.time())):
                pass

    def _on_line(self, raw: bytes, writer: object, noise: _Noise) -> str:
        fault = rp.line_fault(raw)
        if fault is not None:
            self.errors += 1
            noise.log("syntax" if raw.isascii() else "non-ASCII",
                      f"{fault}: {raw[:20]!r}")
            return rp.format_error("syntax", fault)
        if not raw.strip(rp.BLANKS.encode()):
            return ""
        try:
            command = rp.parse_command(raw.decode("ascii"))
        except rp.RobotProtocolError as error:
            self.errors += 1
            noise.log(error.code, str(error))
            return rp.format_error(error.code, error.message)
        return self._execute(command, writer)

    STOP_TRIES = 3
    """A failed stop is tried this often (the C server's STOP_TRIES)."""

    def _set_or_stop(self, left: int, right: int, owner: object | None) -> str | None:
        """The set-points through ``on_speeds``; None, or the failure's reply text (a failed
        set is followed by a stop, tried ``STOP_TRIES`` times)."""
        try:
            if left or right:
                self._apply(left, right, owner)
                return None
        except Exception as error:  # a failed libkhepera call on a robot
            LOG.error("robot: kh4_set_speed(%d, %d) failed (%s); stopping the wheels", left,
                      right, error)
        for _ in range(self.STOP_TRIES):
            try:
                self._apply(0, 0, None)
                return None if not (left or right) else rp.SET_FAILED_STOPPED
            except Exception as error:
                LOG.error("robot: kh4_set_speed(0, 0) failed: %s", error)
        return rp.SET_FAILED_RETRYING

    def _execute(self, command: rp.Command, writer: object) -> str:
        if isinstance(command, rp.SetSpeeds | rp.Stop):
            left, right = ((command.left, command.right) if isinstance(command, rp.SetSpeeds)
                           else (0, 0))
            failure = self._set_or_stop(left, right, writer)
            self._arm_timer()
            if failure is not None:
                return rp.format_error("robot", failure)
            return "d\n" if isinstance(command, rp.SetSpeeds) else "s\n"
        if isinstance(command, rp.ReadSpeeds):
            try:
                left, right = self._read_speeds()
            except Exception as error:
                LOG.error("robot: kh4_get_speed failed: %s", error)
                return rp.format_error("robot", rp.GET_FAILED)
            return f"e,{int(left)},{int(right)}\n"
        if isinstance(command, rp.SetTimeout):
            self._timeouts_ms[writer] = command.ms  # the sender's own; in force while it commands
            self._last_timeout_ms = command.ms
            if self._owner is writer or self._owner is None:
                self._arm_timer()
            return f"t,{command.ms}\n"
        return f"b,{rp.PROTOCOL_VERSION},{self.config.name}\n"


@dataclass
class _Idle:
    """One connection's idle state: when its last whole line came in [s], and whether the
    server ended it for sending none."""

    last_line_s: float
    closed: bool = False


class _Noise:
    """Rate-limited logging of one connection's bad input: ``LOG_BURST`` lines per kind, then
    a count when the connection ends."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.counts: dict[str, int] = {}

    def log(self, kind: str, message: str) -> None:
        count = self.counts.get(kind, 0) + 1
        self.counts[kind] = count
        if count <= LOG_BURST:
            LOG.info("robot: %s: %s", self.name, message)
        if count == LOG_BURST:
            LOG.info("robot: %s: further %s errors are counted, not logged", self.name, kind)

    def summarise(self) -> None:
        extra = {k: n - LOG_BURST for k, n in self.counts.items() if n > LOG_BURST}
        if extra:
            shown = ", ".join(f"{n} more {k}" for k, n in sorted(extra.items()))
            LOG.warning("robot: %s: %s (not logged)", self.name, shown)


ROBOT_SERVERS = ("python", "c")
"""Who serves the robot protocol: this module, or the robot's own C server on the shim."""


def make_robot_server(kind: str, on_speeds: SpeedsCallback, read_speeds: ReadSpeeds,
                      config: RobotServerConfig | None = None,
                      clock: Clock = WALL) -> RobotServer:
    """``RobotServer`` (``kind="python"``) or the C server of ``robot/`` behind the same
    interface (``kind="c"``, ``robot_server_c.CRobotServer``), calling the same callbacks.
    The C server is a process with its own clock: it runs on the wall clock only."""
    if kind == "c":
        if clock is not WALL:
            raise ValueError(f"the C robot server keeps its own wall clock, not {clock!r}")
        from twin.standin.robot_server_c import CRobotServer

        return CRobotServer(on_speeds, read_speeds, config)  # type: ignore[return-value]
    if kind != "python":
        from twin.errors import ScenarioError

        raise ScenarioError("robot_server", kind, f"must be one of {', '.join(ROBOT_SERVERS)}")
    return RobotServer(on_speeds, read_speeds, config, clock)
