"""The QTM RT data and settings commands of :class:`~twin.qtm.server.QtmServer`.

``Version [n.n]``, ``QTMVersion``, ``ByteOrder``, ``GetState`` / ``GetLastEvent``,
``GetParameters``, ``GetCurrentFrame`` and ``StreamFrames``; each takes (server, client,
lower-case arguments) and answers or raises ProtocolError (sent as an error packet).
"""

from __future__ import annotations

import logging
from typing import Any

from twin.errors import ProtocolError
from twin.qtm import protocol as qp
from twin.qtm.commands import FrameSelector, parse_stream_frames, parse_version
from twin.qtm.components import is_component_word, parse_components
from twin.qtm.connection import QtmClient
from twin.qtm.params import ParameterSource, parameters_xml, requested_sections
from twin.qtm.state import STATE_EVENT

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
    source = ParameterSource(cfg.frequency_hz, cfg.capture_time_s, cfg.wait_for_trigger,
                             server.markers.sets)
    client.send(qp.encode_xml(parameters_xml(sections, source, client.version)))


def getcurrentframe(server: Any, client: QtmClient, args: tuple[str, ...]) -> None:
    others = [word for word in args if not is_component_word(word)]
    if others:
        raise ProtocolError(f"Parse error: GetCurrentFrame takes components, not {others[0]!r}")
    components = parse_components(args)
    if not (server.running and server.measurement.streaming):
        client.send(qp.encode_no_more_data())
    else:
        client.current = components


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
    client.components = request.components
    LOG.info("qtm: %s streams %s %g %s%s", client.name, request.mode.kind, request.mode.value,
             " ".join(request.components), f" over UDP to {client.udp[1]}" if client.udp
             else "")
    if not (server.running and server.measurement.streaming):
        client.no_more_data()


HANDLERS = {
    "version": version, "qtmversion": qtmversion, "byteorder": byteorder, "getstate": getstate,
    "getlastevent": getstate, "getparameters": getparameters,
    "getcurrentframe": getcurrentframe, "streamframes": streamframes,
}
"""Data and settings commands by lower-case word; they get the lower-case arguments."""
