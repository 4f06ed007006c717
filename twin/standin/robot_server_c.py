"""The robot's own C server (``robot/khepera_server.c``, host build) behind the twin's wheels.

``CRobotServer`` has the interface of ``RobotServer`` (``start``, ``close``, ``port``,
``timeouts``, ``errors``, ``timeout_ms``, ``commanded``), but the protocol is served by the C
binary that runs on the Khepera, built against the libkhepera shim (``make -C robot host``).
The shim turns every ``kh4_set_speed`` / ``kh4_get_speed`` of the C code into one request on a
loopback socket, the *wheel bus*, which this module serves on the asyncio loop:

    C server --kh4_set_speed(l, r)--> "W,l,r" --> on_speeds(l, r) --> "w"
    C server --kh4_get_speed(&l, &r)--> "R"   --> read_speeds()   --> "r,l,r"
    C server --kh4_SetMode(m), kh4_SetPositionMargin, kh4_ConfigurePID, kh4_SetSpeedProfile
             --> "M,m" / "C,..." / "P,..." / "F,..." --> recorded in ``motor_calls``

so the twin's wheels do exactly what the C code commands, when it commands it. The counters
(``timeouts``, ``errors``, ``timeout_ms``) are read from the C server's own log lines on
stderr, which are also forwarded to this module's logger.
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import logging
import os
import re
import select
import subprocess
import threading
from pathlib import Path

from twin import paths
from twin.errors import CServerError
from twin.standin.robot_server import ReadSpeeds, RobotServerConfig, SpeedsCallback

LOG = logging.getLogger("twin.lab.robot_c")

C_SERVER = paths.REPO_ROOT / "robot" / "build" / "host" / "khepera-server"
"""The host build of the robot's server (``make -C robot host``)."""

_LISTENING = re.compile(r"listening on \S+:(\d+)")
_TIMEOUT_SET = re.compile(r": command timeout (\d+) ms")
_ERROR_LINES = ("non-ASCII line", "unknown command", "line over", "control byte")


def c_server_path() -> Path:
    """The host binary, or ``CServerError`` naming the command that builds it."""
    if not C_SERVER.is_file():
        raise CServerError(f"{C_SERVER} is missing: build it with `make -C robot host`")
    return C_SERVER


class _Log:
    """The C server's stderr, read without blocking by a thread and on demand (same lock), so
    a counter read after a reply already sees the log line written before that reply."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) | os.O_NONBLOCK)
        self.lock = threading.Lock()
        self.lines: list[str] = []
        self.closed = False
        self._partial = b""
        self.port: int | None = None
        self.timeouts = 0
        self.errors = 0
        self.timeout_ms: int | None = None
        self.thread = threading.Thread(target=self._run, name="c-robot-log", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.closed:
            with contextlib.suppress(OSError, ValueError):
                select.select([self.fd], [], [], 0.1)
            self.drain()

    def drain(self) -> None:
        with self.lock:
            while not self.closed:
                try:
                    chunk = os.read(self.fd, 65536)
                except BlockingIOError:
                    return
                except OSError:
                    chunk = b""
                if not chunk:
                    self.closed = True
                    return
                *complete, self._partial = (self._partial + chunk).split(b"\n")
                for raw in complete:
                    self._on_line(raw.decode("utf-8", errors="replace"))

    def _on_line(self, line: str) -> None:
        self.lines.append(line)
        LOG.info("%s", line)
        if self.port is None and (match := _LISTENING.search(line)):
            self.port = int(match.group(1))
        elif "timeout: wheels stopped" in line:
            self.timeouts += 1
        elif match := _TIMEOUT_SET.search(line):
            self.timeout_ms = int(match.group(1))
        elif any(word in line for word in _ERROR_LINES):
            self.errors += 1


class CRobotServer:
    """The C server as a child process, its shim's wheel bus served on the running loop."""

    def __init__(self, on_speeds: SpeedsCallback, read_speeds: ReadSpeeds,
                 config: RobotServerConfig | None = None) -> None:
        self.config = config or RobotServerConfig()
        self._on_speeds = on_speeds
        self._read_speeds = read_speeds
        self.port = self.config.port
        self.commanded: tuple[int, int] = (0, 0)
        self.motor_calls: list[str] = []
        """Every configuration request of the wheel bus in order (``"M,1"``, ``"P,10,5,1"``,
        ...): what the C server told the motor controller."""
        self.env: dict[str, str] = {}
        """Extra environment of the C server (tests: ``KH4_SHIM_FAIL``)."""
        self._bus: asyncio.base_events.Server | None = None
        self._process: subprocess.Popen | None = None
        self._log: _Log | None = None

    async def start(self, timeout_s: float = 5.0) -> None:
        """Serve the wheel bus, start the C server against it, wait until it listens."""
        binary = c_server_path()
        self._bus = await asyncio.start_server(self._serve_bus, "127.0.0.1", 0)
        bus_port = self._bus.sockets[0].getsockname()[1]
        command = [str(binary), "--host", self.config.host, "--port", str(self.config.port),
                   "--timeout-ms", str(self.config.timeout_ms),
                   "--idle-timeout-ms", str(max(1, round(self.config.idle_timeout_s * 1000))),
                   "--max-clients", str(self.config.max_clients), "--name", self.config.name]
        if self.config.allow:
            command += ["--allow", ",".join(self.config.allow)]
        env = {**os.environ, **self.env, "KH4_SHIM": f"127.0.0.1:{bus_port}"}
        self._process = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self._log = _Log(self._process.stderr.fileno())
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while self._log.port is None:
            self._log.drain()
            if self._process.poll() is not None or loop.time() > deadline:
                await self.close()
                tail = " / ".join(self._log.lines[-3:]) or "no output"
                raise CServerError(f"the C robot server did not start: {tail}")
            await asyncio.sleep(0.01)
        self.port = self._log.port
        LOG.info("robot: C server %s on %s:%d", binary.name, self.config.host, self.port)

    async def close(self) -> None:
        """SIGTERM: the C server sets the wheels to 0 (through the bus) and exits."""
        process = self._process
        if process is not None and process.poll() is None:
            process.terminate()
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 3.0
            while process.poll() is None and loop.time() < deadline:
                await asyncio.sleep(0.01)
            if process.poll() is None:
                process.kill()
                process.wait()
        if self._log is not None:
            self._log.drain()
            self._log.closed = True
            self._log.thread.join(1.0)
        if process is not None and process.stderr is not None:
            process.stderr.close()
        if self._bus is not None:
            self._bus.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._bus.wait_closed(), 1.0)
            self._bus = None

    # -- counters from the log ----------------------------------------------------------------
    def _counters(self) -> _Log:
        if self._log is None:
            raise CServerError("the C robot server is not running")
        self._log.drain()
        return self._log

    @property
    def timeouts(self) -> int:
        return self._counters().timeouts if self._log else 0

    @property
    def errors(self) -> int:
        return self._counters().errors if self._log else 0

    @property
    def timeout_ms(self) -> int:
        log = self._counters() if self._log else None
        if log is None or log.timeout_ms is None:
            return int(self.config.timeout_ms)
        return log.timeout_ms

    # -- the wheel bus ------------------------------------------------------------------------
    async def _serve_bus(self, reader: asyncio.StreamReader,
                         writer: asyncio.StreamWriter) -> None:
        try:
            while line := await reader.readline():
                writer.write(self._bus_reply(line.decode("ascii", errors="replace").strip()))
        except (ConnectionError, OSError):
            pass
        finally:
            writer.close()

    def _bus_reply(self, line: str) -> bytes:
        fields = line.split(",")
        if fields[0] == "W" and len(fields) == 3:
            left, right = int(fields[1]), int(fields[2])
            self.commanded = (left, right)
            self._on_speeds(left, right)
            return b"w\n"
        if fields[0] == "R":
            left, right = self._read_speeds()
            return f"r,{int(left)},{int(right)}\n".encode("ascii")
        if fields[0] in ("M", "C", "P", "F"):
            self.motor_calls.append(line)
            return fields[0].lower().encode("ascii") + b"\n"
        LOG.error("robot: wheel bus: unexpected line %r", line)
        return b"!\n"
