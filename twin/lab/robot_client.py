"""An asyncio client for the robot command protocol, plus a blocking last-resort stop."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from collections import deque

from twin.clock import WALL, Clock
from twin.lab import robot_protocol as rp

LOG = logging.getLogger("twin.lab.robot_client")


class RobotClient:
    """One connection to a robot endpoint; one request in flight at a time.

    Every method sends one command line and waits for its reply (``timeout_s`` [s]); an error
    reply raises ``RobotProtocolError``, a silent or closed robot raises ``ConnectionError``.
    """

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                 host: str, port: int, timeout_s: float) -> None:
        self._reader = reader
        self._writer = writer
        self._lock = asyncio.Lock()
        self.host = host
        self.port = port
        self.timeout_s = float(timeout_s)

    @classmethod
    async def connect(cls, host: str, port: int = rp.DEFAULT_ROBOT_PORT,
                      timeout_s: float = 2.0) -> RobotClient:
        """Open the TCP connection (TCP_NODELAY) and return the client."""
        reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), timeout_s)
        sock = writer.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return cls(reader, writer, host, port, timeout_s)

    async def request(self, command: rp.Command) -> list[str]:
        """Send ``command``; return the reply's fields (first is the reply letter)."""
        async with self._lock:
            self._writer.write(rp.format_command(command).encode("ascii"))
            try:
                line = await asyncio.wait_for(self._reader.readline(), self.timeout_s)
            except asyncio.TimeoutError as error:
                raise ConnectionError(
                    f"robot {self.host}:{self.port} did not answer within {self.timeout_s} s"
                ) from error
        if not line:
            raise ConnectionError(f"robot {self.host}:{self.port} closed the connection")
        return rp.parse_reply(line.decode("ascii", errors="replace"))

    async def set_speeds(self, left_units: int, right_units: int) -> None:
        """Wheel set-points [speed units], each within +-1200."""
        await self.request(rp.SetSpeeds(int(left_units), int(right_units)))

    async def stop(self) -> None:
        """Both wheels to zero."""
        await self.request(rp.Stop())

    async def read_speeds(self) -> tuple[int, int]:
        """Measured wheel speeds [speed units]."""
        fields = await self.request(rp.ReadSpeeds())
        return int(fields[1]), int(fields[2])

    async def version(self) -> tuple[int, str]:
        """(protocol version, server name)."""
        fields = await self.request(rp.Version())
        return int(fields[1]), ",".join(fields[2:])

    async def set_command_timeout(self, timeout_s: float) -> None:
        """On-robot command timeout [s] (0 disables): the robot stops if no D arrives in time."""
        await self.request(rp.SetTimeout(round(timeout_s * 1000)))

    async def close(self) -> None:
        """Close the connection (the robot stops if this client commanded the last speeds)."""
        with contextlib.suppress(Exception):
            self._writer.close()
            await asyncio.wait_for(self._writer.wait_closed(), 1.0)


class RobotStream:
    """Wheel commands without waiting: ``send`` writes ``D,<l>,<r>`` and ``E`` at once; a reader
    task pairs the replies (they come in order) with their send times.

    So a control loop keeps its deadlines whatever the link does; ``check()`` (call it every
    tick) raises when the robot refused a command, closed the connection, or left the oldest
    command unanswered for ``reply_timeout_s`` [s]. ``speeds`` is the newest ``e`` reply
    [speed units]; ``rtt_s`` the round-trip time of every ``D`` [s]; send and reply times are
    read on ``clock``.
    """

    def __init__(self, client: RobotClient, reply_timeout_s: float = 1.0,
                 clock: Clock = WALL) -> None:
        self.client = client
        self.clock = clock
        self.reply_timeout_s = float(reply_timeout_s)
        self.speeds: tuple[int, int] = (0, 0)
        self.rtt_s: list[float] = []
        self.error: Exception | None = None
        self._pending: deque[tuple[str, float]] = deque()
        self._stopped: asyncio.Future | None = None
        self._task: asyncio.Task | None = None

    def start(self) -> None:
        """Start the reply reader (on the running loop)."""
        self._task = asyncio.get_running_loop().create_task(self._read())

    def _write(self, command: rp.Command, expect: str) -> None:
        self.client._writer.write(rp.format_command(command).encode("ascii"))
        self._pending.append((expect, self.clock.now()))

    def send(self, left_units: int, right_units: int) -> None:
        """Queue ``D,<left>,<right>`` and ``E``; returns at once."""
        self._write(rp.SetSpeeds(int(left_units), int(right_units)), "d")
        self._write(rp.ReadSpeeds(), "e")

    def check(self) -> None:
        """Raise the first failure seen (error reply, closed link, reply timeout)."""
        if self.error is not None:
            raise self.error
        if self._pending and self.clock.now() - self._pending[0][1] > self.reply_timeout_s:
            raise ConnectionError(
                f"robot {self.client.host}:{self.client.port} has not answered for "
                f"{self.reply_timeout_s:g} s")

    async def stop(self, timeout_s: float = 1.0) -> bool:
        """Send ``S`` and wait for its ``s``; True if it came (False at once if the reader
        already failed: use a fresh connection then)."""
        if self.error is not None or self._task is None or self._task.done():
            return False
        self._stopped = asyncio.get_running_loop().create_future()
        self._write(rp.Stop(), "s")
        try:
            await asyncio.wait_for(asyncio.shield(self._stopped), timeout_s)
        except (asyncio.TimeoutError, ConnectionError, rp.RobotProtocolError):
            return False
        return True

    async def _read(self) -> None:
        reader = self.client._reader
        try:
            while True:
                line = await reader.readline()
                if not line:
                    raise ConnectionError(
                        f"robot {self.client.host}:{self.client.port} closed the connection")
                self._on_reply(line.decode("ascii", errors="replace"))
        except asyncio.CancelledError:
            raise
        except Exception as error:  # kept for check(); the loop decides what to do
            self.error = self.error or error
            if self._stopped is not None and not self._stopped.done():
                self._stopped.set_exception(error)

    def _on_reply(self, line: str) -> None:
        expect, sent = self._pending.popleft() if self._pending else ("?", self.clock.now())
        fields = rp.parse_reply(line)  # an error reply raises RobotProtocolError
        if fields[0] != expect:
            raise rp.RobotProtocolError("syntax", f"expected a {expect!r} reply, got {line!r}")
        if expect == "d":
            self.rtt_s.append(self.clock.now() - sent)
        elif expect == "e":
            self.speeds = (int(fields[1]), int(fields[2]))
        elif expect == "s" and self._stopped is not None and not self._stopped.done():
            self._stopped.set_result(True)

    async def close(self) -> None:
        """Stop the reader task (the connection stays with its client)."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(BaseException):
                await self._task


def send_stop_blocking(host: str, port: int, timeout_s: float = 1.0) -> bool:
    """Open a fresh connection and send ``S``; True if the robot answered ``s``.

    For ``finally`` blocks and signal handlers, where the event loop may be gone.
    """
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as sock:
            sock.sendall(rp.format_command(rp.Stop()).encode("ascii"))
            reply = sock.recv(64)
    except OSError as error:
        LOG.error("robot: blocking stop to %s:%d failed: %s", host, port, error)
        return False
    return reply.startswith(b"s")
