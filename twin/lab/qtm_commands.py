"""QTM RT command parsing, per-client frame selection, and the ``GetParameters`` XML.

Commands are case-insensitive words separated by spaces (``StreamFrames Frequency:50 6D``).
Frame selection follows the RT documentation: ``AllFrames`` sends every frame,
``FrequencyDivisor:n`` every n-th, ``Frequency:f`` approximately f Hz by skipping frames
(an accumulator adds f / f_source per source frame and sends when it reaches 1).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

from twin.errors import ProtocolError
from twin.lab.qtm_protocol import PROTOCOL_VERSION

STREAMABLE_COMPONENTS = ("6d", "all")
"""Components the twin can stream; ``All`` means every component the twin has, i.e. 6D."""

KNOWN_COMPONENTS = (
    "2d", "2dlin", "3d", "3dres", "3dnolabels", "3dnolabelsres", "analog", "analogsingle",
    "force", "forcesingle", "6d", "6dres", "6deuler", "6deulerres", "gazevector", "eyetracker",
    "image", "timecode", "skeleton", "skeleton:global", "all",
)

UNSUPPORTED_QTM_COMMANDS = (
    "takecontrol", "releasecontrol", "new", "close", "start", "stop", "load", "save",
    "loadproject", "getcapturec3d", "getcaptureqtm", "trig", "setqtmevent", "event",
    "reprocess", "led", "calibrate", "quit",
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


def parse_stream_frames(args: tuple[str, ...]) -> StreamRequest:
    """Parse the arguments of ``StreamFrames`` (already lower case).

    Raises ProtocolError naming the problem for UDP streaming, unknown or unsupported components,
    a bad rate, or no component at all.
    """
    if args == ("stop",):
        return StreamRequest(None)
    mode = StreamMode("allframes")
    components: list[str] = []
    for word in args:
        rate = parse_rate(word)
        if rate is not None:
            mode = rate
        elif word.startswith("udp"):
            raise ProtocolError("UDP streaming is not supported by the twin; stream over TCP")
        elif word.split(":", 1)[0] in KNOWN_COMPONENTS or word in KNOWN_COMPONENTS:
            if word not in STREAMABLE_COMPONENTS:
                raise ProtocolError(f"component {word} is not available (the twin streams 6D)")
            components.append(word)
        else:
            raise ProtocolError(f"unknown StreamFrames argument {word!r}")
    if not components:
        raise ProtocolError("StreamFrames needs a component (6D)")
    return StreamRequest(mode, tuple(components))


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


def parameters_xml(sections: tuple[str, ...], body_names: tuple[str, ...], frequency_hz: float,
                   capture_time_s: float) -> str:
    """The XML answer to ``GetParameters``: root ``QTM_Parameters_Ver_1.25``.

    sections: lower-case words among ``all``, ``general``, ``6d``.
    Clients find bodies with ``findall('*/Body/Name')``; the order is the data order.
    """
    root = ET.Element(f"QTM_Parameters_Ver_{PROTOCOL_VERSION}")
    if "all" in sections or "general" in sections:
        general = ET.SubElement(root, "General")
        ET.SubElement(general, "Frequency").text = f"{frequency_hz:g}"
        ET.SubElement(general, "Capture_Time").text = f"{capture_time_s:g}"
        ET.SubElement(general, "Start_On_External_Trigger").text = "false"
    if "all" in sections or "6d" in sections:
        six = ET.SubElement(root, "The_6D")
        for name in body_names:
            _body_xml(ET.SubElement(six, "Body"), name)
    return ET.tostring(root, encoding="unicode")


def _body_xml(body: ET.Element, name: str) -> None:
    ET.SubElement(body, "Name").text = name
    ET.SubElement(body, "Enabled").text = "true"
    ET.SubElement(body, "Color", R="255", G="0", B="0")
    ET.SubElement(body, "MaximumResidual").text = "10.000000"
    ET.SubElement(body, "MinimumMarkersInBody").text = "3"
    ET.SubElement(body, "BoneLengthTolerance").text = "5.000000"
    ET.SubElement(body, "Filter", Preset="No filter")
    ET.SubElement(body, "Points")
    ET.SubElement(body, "Data_origin", X="0.000000", Y="0.000000", Z="0.000000",
                  Relative_body="0").text = "0"
    ET.SubElement(body, "Data_orientation", R11="1.000000", R12="0.000000", R13="0.000000",
                  R21="0.000000", R22="1.000000", R23="0.000000", R31="0.000000",
                  R32="0.000000", R33="1.000000", Relative_body="0").text = "0"
