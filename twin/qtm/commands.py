"""QTM RT command parsing (rates, components, UDP targets, versions) and frame selection.

Commands are case-insensitive words separated by spaces (``StreamFrames Frequency:50 6D``).
Frame selection follows the RT documentation: ``AllFrames`` sends every frame,
``FrequencyDivisor:n`` every n-th, ``Frequency:f`` approximately f Hz by skipping frames
(an accumulator adds f / f_source per source frame and sends when it reaches 1).
``UDP[:address]:port`` sends the frames over UDP instead of the TCP connection.
"""

from __future__ import annotations

from dataclasses import dataclass

from twin.errors import ProtocolError
from twin.qtm.components import is_component_word, parse_components

MIN_VERSION = (1, 1)
MAX_VERSION = (1, 25)
"""Protocol versions the twin speaks: 1.1 (QTM's oldest on the little-endian port; 1.0 is the
legacy base port's) to 1.25 (what the stock ``qtm-rt`` 3.x asks for)."""

VERSION_REFUSED = "Version NOT supported"
"""QTM's answer to a ``Version`` it does not speak (an error packet)."""

MIN_UDP_PORT = 1023

UNSUPPORTED_QTM_COMMANDS = (
    "loadproject", "reprocess", "led", "calibrate", "quit",
)
"""Real QTM commands the twin does not implement: answered with an error packet."""


@dataclass(frozen=True)
class StreamMode:
    """How often a client wants frames.

    kind: ``"allframes"``, ``"frequency"`` or ``"divisor"``.
    value: target rate [Hz] for ``frequency``, integer divisor for ``divisor``, 1 otherwise.
    """

    kind: str
    value: float = 1.0


@dataclass(frozen=True)
class StreamRequest:
    """A parsed ``StreamFrames`` command; ``mode`` is None for ``StreamFrames Stop``."""

    mode: StreamMode | None
    components: tuple[str, ...] = ()
    udp: tuple[str | None, int] | None = None  # (address or None = the client's, port)


def split_command(text: str) -> tuple[str, tuple[str, ...]]:
    """(lower-case command word, lower-case arguments); ('', ()) for blank text."""
    words = text.strip().lower().split()
    if not words:
        return "", ()
    return words[0], tuple(words[1:])


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError as error:
        raise ProtocolError(f"{what}: {text!r} is not a number") from error
    if not value > 0 or value == float("inf"):
        raise ProtocolError(f"{what}: {text!r} must be a positive finite number")
    return value


def parse_rate(word: str) -> StreamMode | None:
    """``allframes``, ``frequency:f`` or ``frequencydivisor:n`` -> StreamMode; else None."""
    if word == "allframes":
        return StreamMode("allframes")
    if word.startswith("frequencydivisor:"):
        value = _number(word.split(":", 1)[1], "FrequencyDivisor")
        if value != int(value):
            raise ProtocolError(f"FrequencyDivisor: {value:g} must be a whole number")
        return StreamMode("divisor", float(int(value)))
    if word.startswith("frequency:"):
        return StreamMode("frequency", _number(word.split(":", 1)[1], "Frequency"))
    return None


def parse_udp(word: str) -> tuple[str | None, int]:
    """``udp:port`` or ``udp:address:port`` -> (address or None, port); ProtocolError if bad."""
    parts = word.split(":")
    if len(parts) not in (2, 3) or not parts[-1].isdigit():
        raise ProtocolError(f"UDP streaming: {word!r} is not UDP[:address]:port")
    port = int(parts[-1])
    if not MIN_UDP_PORT <= port <= 65535:
        raise ProtocolError(f"UDP streaming: port {port} outside {MIN_UDP_PORT}..65535")
    address = parts[1] if len(parts) == 3 else None
    if address == "":
        raise ProtocolError(f"UDP streaming: {word!r} has an empty address")
    return address, port


def parse_stream_frames(args: tuple[str, ...]) -> StreamRequest:
    """Parse the arguments of ``StreamFrames`` (already lower case).

    Raises ProtocolError naming the problem: an unsupported component, a bad rate or UDP target,
    an unknown word, or no component at all.
    """
    if args == ("stop",):
        return StreamRequest(None)
    mode = StreamMode("allframes")
    udp = None
    words: list[str] = []
    for word in args:
        rate = parse_rate(word)
        if rate is not None:
            mode = rate
        elif word.startswith("udp"):
            udp = parse_udp(word)
        elif is_component_word(word):
            words.append(word)
        else:
            raise ProtocolError(f"unknown StreamFrames argument {word!r}")
    return StreamRequest(mode, parse_components(words), udp)


def parse_version(args: tuple[str, ...]) -> tuple[int, int]:
    """``Version 1.19`` -> (1, 19); ProtocolError ``Version NOT supported`` outside 1.1 ... 1.25.

    The refusal is QTM's exact text: Qualisys' C++ SDK shows it to the user as the reason.
    """
    try:
        major, minor = (int(p) for p in args[0].split("."))
    except (ValueError, IndexError) as error:
        raise ProtocolError(VERSION_REFUSED) from error
    if not MIN_VERSION <= (major, minor) <= MAX_VERSION:
        raise ProtocolError(VERSION_REFUSED)
    return major, minor


class FrameSelector:
    """Decide, source frame by source frame, whether a client gets it.

    source_rate_hz: rate at which frames are published [Hz].
    """

    def __init__(self, mode: StreamMode, source_rate_hz: float) -> None:
        self.mode = mode
        self.source_rate_hz = float(source_rate_hz)
        self._count = 0
        self._credit = 1.0  # the first frame is always sent

    def accept(self) -> bool:
        """True if the next source frame goes to this client."""
        kind, value = self.mode.kind, self.mode.value
        self._count += 1
        if kind == "divisor":
            return (self._count - 1) % int(value) == 0
        if kind == "frequency" and value < self.source_rate_hz:
            send = self._credit >= 1.0 - 1e-9
            if send:
                self._credit -= 1.0
            self._credit += value / self.source_rate_hz
            return send
        return True
