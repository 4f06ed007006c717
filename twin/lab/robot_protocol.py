"""The robot command protocol, version 1: line-based ASCII over TCP (docs/robot-protocol.md).

Modelled on the Khepera's classic serial commands: an upper-case letter, comma-separated
integer arguments, a newline; the reply is the lower-case letter with its values. Wheel speeds
are integers in Khepera speed units (1 unit = 0.6781 mm/s), |v| <= 1200.

=========================  =====================  ==========================================
command                    reply                  meaning
=========================  =====================  ==========================================
``D,<left>,<right>``       ``d``                  set wheel speed set-points [speed units]
``E``                      ``e,<left>,<right>``   read measured wheel speeds [speed units]
``S``                      ``s``                  stop: both set-points to 0
``B``                      ``b,<ver>,<name>``     protocol version and server name (ping)
``T,<ms>``                 ``t,<ms>``             command timeout [ms]; 0 disables
anything else              ``!,<code>,<text>``    error; nothing changed
=========================  =====================  ==========================================
"""

from __future__ import annotations

from dataclasses import dataclass

from twin.errors import RobotProtocolError
from twin.robot.hardware import MAX_SPEED_UNITS

PROTOCOL_VERSION = 1
DEFAULT_ROBOT_PORT = 50000
"""Port of the robot server (the UNED Khepera IV lab server also listens on 50000)."""

MAX_LINE_BYTES = 64
"""Longest command line, newline excluded [bytes]; a longer one closes the connection."""

MAX_TIMEOUT_MS = 60_000
"""Longest command timeout the ``T`` command accepts [ms]."""

ERROR_CODES = ("unknown", "syntax", "range", "toolong", "busy", "denied", "robot")
"""``denied``: the client's address is not in the server's ``--allow`` list; ``robot``: a
libkhepera call failed (the texts below)."""

SET_FAILED_STOPPED = "kh4_set_speed failed: the wheels were stopped"
SET_FAILED_RETRYING = "kh4_set_speed failed and so did the stop: the server retries it"
GET_FAILED = "kh4_get_speed failed: no reading"
DENIED = "this address may not command the robot (--allow)"
"""Reply texts both servers send, byte for byte (``robot/khepera_server.c`` holds the same)."""

BLANKS = " \t"
"""What is stripped around a line and its fields (a trailing CR is removed before)."""


def quote(text: str) -> str:
    """A field echoed in an error text: ``'text'``, any byte outside printable ASCII as
    ``\\xHH`` (the servers refuse such lines before parsing, so they echo printable text)."""
    return "'" + "".join(c if " " <= c <= "~" else f"\\x{ord(c):02x}" for c in text) + "'"


def line_fault(raw: bytes) -> str | None:
    """Why the servers refuse a raw line (one trailing CR removed) before parsing it, or None:
    a byte >= 0x80 (``commands are ASCII``), else the first control byte (below 0x20 but
    tab, or 0x7f): a NUL would otherwise cut the line short in C."""
    if any(b >= 0x80 for b in raw):
        return "commands are ASCII"
    bad = next((b for b in raw if (b < 0x20 and b != 9) or b == 0x7F), None)
    if bad is not None:
        return f"control byte 0x{bad:02x}: commands are printable ASCII"
    return None


@dataclass(frozen=True)
class SetSpeeds:
    """``D,<left>,<right>``: wheel set-points [speed units]."""

    left: int
    right: int


@dataclass(frozen=True)
class ReadSpeeds:
    """``E``: read the measured wheel speeds."""


@dataclass(frozen=True)
class Stop:
    """``S``: both wheels to zero."""


@dataclass(frozen=True)
class Version:
    """``B``: protocol version and server name."""


@dataclass(frozen=True)
class SetTimeout:
    """``T,<ms>``: stop the wheels when no ``D`` arrives for ``ms`` milliseconds (0: never)."""

    ms: int


Command = SetSpeeds | ReadSpeeds | Stop | Version | SetTimeout


def _integer(text: str, name: str) -> int:
    body = text[1:] if text[:1] in "+-" else text
    if not body.isdigit() or not body.isascii() or len(body) > 6:
        raise RobotProtocolError("syntax", f"{name} = {quote(text)}: must be an integer")
    return int(text)


def _speed(text: str, name: str) -> int:
    value = _integer(text, name)
    if abs(value) > MAX_SPEED_UNITS:
        raise RobotProtocolError(
            "range", f"{name} = {value}: must be within +-{MAX_SPEED_UNITS} speed units"
        )
    return value


def _arity(fields: list[str], n: int, usage: str) -> None:
    if len(fields) != n + 1:
        raise RobotProtocolError("syntax", f"expected {usage}")


def parse_command(line: str) -> Command:
    """Parse one command line (without its newline; spaces and tabs around fields are
    allowed, and a CR or LF at the ends)."""
    fields = [f.strip(BLANKS) for f in line.strip(BLANKS + "\r\n").strip(BLANKS).split(",")]
    letter = fields[0]
    if letter == "D":
        _arity(fields, 2, "D,<left>,<right>")
        return SetSpeeds(_speed(fields[1], "left"), _speed(fields[2], "right"))
    if letter == "T":
        _arity(fields, 1, "T,<ms>")
        ms = _integer(fields[1], "ms")
        if not 0 <= ms <= MAX_TIMEOUT_MS:
            raise RobotProtocolError("range", f"ms = {ms}: must be within [0, {MAX_TIMEOUT_MS}]")
        return SetTimeout(ms)
    simple = {"E": ReadSpeeds, "S": Stop, "B": Version}
    if letter in simple:
        _arity(fields, 0, letter)
        return simple[letter]()
    raise RobotProtocolError("unknown", f"unknown command {quote(letter[:12])}")


def format_command(command: Command) -> str:
    """The line (newline included) that sends ``command``."""
    if isinstance(command, SetSpeeds):
        return f"D,{command.left},{command.right}\n"
    if isinstance(command, SetTimeout):
        return f"T,{command.ms}\n"
    return {ReadSpeeds: "E\n", Stop: "S\n", Version: "B\n"}[type(command)]


def format_error(code: str, text: str) -> str:
    """An error reply line; commas and newlines in ``text`` are replaced so it stays one field."""
    clean = text.replace(",", ";").replace("\n", " ").replace("\r", " ")
    return f"!,{code},{clean}\n"


def parse_reply(line: str) -> list[str]:
    """Split a reply line into fields; an error reply raises RobotProtocolError(code, text)."""
    fields = line.strip().split(",")
    if fields[0] == "!":
        code = fields[1] if len(fields) > 1 else "unknown"
        raise RobotProtocolError(code, ",".join(fields[2:]))
    return fields
