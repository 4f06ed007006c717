"""The QTM RT data and settings commands of :class:`~twin.qtm.server.QtmServer`.

``Version [n.n]``, ``QTMVersion``, ``ByteOrder``, ``GetState`` / ``GetLastEvent``,
``GetParameters``, ``GetCurrentFrame``, ``StreamFrames`` and ``GetCaptureC3D`` (``GetCapture``
before 1.8) / ``GetCaptureQTM``; each takes (server, client, lower-case arguments) and answers
or raises ProtocolError (sent as an error packet).

``GetCaptureC3D`` answers ``Sending capture`` and then a C3D-file packet (type 5) holding the
newest stopped or saved capture (``export.c3d_bytes``), or the error ``No capture to get``.
``GetCaptureQTM`` is answered as QTM answers when it cannot send the file: the error ``Error
sending QTM file`` (the twin writes no .qtm files), or ``No capture to get``.
"""

from __future__ import annotations

import logging
from typing import Any

from twin.errors import ProtocolError
from twin.qtm import protocol as qp
from twin.qtm.commands import FrameSelector, parse_stream_frames, parse_version
from twin.qtm.components import is_component_word, legacy_components, parse_components
from twin.qtm.connection import QtmClient
from twin.qtm.export import c3d_bytes
from twin.qtm.params import ParameterSource, parameters_xml, requested_sections
from twin.qtm.state import STATE_EVENT, Phase

LOG = logging.getLogger("twin.lab.qtm")


def version(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    if not args:
        client.reply(f"Version is {client.version[0]}.{client.version[1]}")
        return
    client.version = parse_version(args)
    client.reply(f"Version set to {client.version[0]}.{client.version[1]}")


def qtmversion(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    client.reply(server.config.qtm_version)


def byteorder(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    client.reply("Byte order is little endian")


def getstate(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    client.send(qp.encode_event(STATE_EVENT[server.measurement.phase]))


def getparameters(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    sections = requested_sections(args)
    cfg = server.config
    source = ParameterSource(cfg.frequency_hz, cfg.capture_time_s,
                             server.measurement.wait_for_trigger, server.markers.sets,
                             getattr(server, "external_time_base", False))
    client.send(qp.encode_xml(parameters_xml(sections, source, client.version)))


def getcurrentframe(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    others = [word for word in args if not is_component_word(word)]
    if others:
        raise ProtocolError(f"Parse error: GetCurrentFrame takes components, not {others[0]!r}")
    components = parse_components(args)
    if not (server.running and server.measurement.streaming):
        client.send(qp.encode_no_more_data())
    else:
        client.current = legacy_components(components, client.version)


def streamframes(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    request = parse_stream_frames(args)
    if request.mode is None:
        client.selector = None
        client.stop_udp()
        LOG.info("qtm: %s stopped streaming", client.name)
        return
    if request.udp is not None:
        client.stream_to_udp(*request.udp)
    else:
        client.stop_udp()
    client.selector = FrameSelector(request.mode, server.config.frequency_hz)
    client.components = legacy_components(request.components, client.version)
    LOG.info("qtm: %s streams %s %g %s%s", client.name, request.mode.kind, request.mode.value,
             " ".join(request.components), f" over UDP to {client.udp[1]}" if client.udp
             else "")
    if not (server.running and server.measurement.streaming):
        client.no_more_data()


def _saved_capture(server: Any) -> Any:
    """The newest capture that has ended (stopped or saved), else None."""
    if server.measurement.phase not in (Phase.STOPPED, Phase.SAVED):
        return None
    return server.last_capture


def getcapturec3d(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    capture = _saved_capture(server)
    if capture is None:
        raise ProtocolError("No capture to get")
    data = c3d_bytes(capture, server.markers.sets)
    client.reply("Sending capture")
    client.send(qp.encode_packet(qp.PacketType.C3D_FILE, data))
    LOG.info("qtm: %s fetched the capture as C3D (%d frames, %d bytes)", client.name,
             len(capture.frames), len(data))


def getcaptureqtm(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    if _saved_capture(server) is None:
        raise ProtocolError("No capture to get")
    LOG.info("qtm: %s asked for the capture as a .qtm file; the twin writes none", client.name)
    raise ProtocolError("Error sending QTM file")


HANDLERS = {
    "getcapturec3d": getcapturec3d, "getcapture": getcapturec3d,
    "getcaptureqtm": getcaptureqtm,
    "version": version, "qtmversion": qtmversion, "byteorder": byteorder, "getstate": getstate,
    "getlastevent": getstate, "getparameters": getparameters,
    "getcurrentframe": getcurrentframe, "streamframes": streamframes,
}
"""Data and settings commands by lower-case word; they get the lower-case arguments."""
