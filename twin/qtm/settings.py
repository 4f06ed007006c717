"""``SetParameters``: the General settings a script changes before a capture, as QTM answers them.

A client sends an XML packet ``<QTM_Settings><General>...</General></QTM_Settings>`` (what the
C++ SDK's ``SetGeneralSettings`` / ``SetExtTimeBaseSettings`` and qtm-rt's ``send_xml`` send).
QTM answers the command string ``Setting parameters succeeded``, or the error string ``Setting
parameters failed``; a client without control gets ``You must be master to change settings``.
Every value is checked before any is applied (all or nothing); the reason for a failure goes to
the log, the client gets QTM's words.

What takes effect in the twin:

- ``Capture_Time`` [s] (>= 0, 0 = until Stop): the length of the next capture.
- ``Start_On_External_Trigger`` and ``Start_On_Trigger_NO/NC/Software``: any of them true makes
  a ``Start`` wait for ``Trig``; all false, a ``Start`` captures at once.
- ``External_Time_Base/Enabled``: reported back by ``GetParameters General``; the frames stay on
  the twin's own clock (it has no sync input). The other External_Time_Base values and the
  ``*Processing_Actions`` blocks are accepted when well formed and have no effect (logged).
- ``Frequency`` [Hz]: accepted when it equals the frame rate; another rate fails, because the
  scenario's ``mocap.rate_hz`` fixes the simulated cameras' rate.

Any other section (``Image``, ``Force``, ``The_6D``, ...) fails: the twin has none to change.
Settings cannot change during a capture (QTM refuses as well).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import xml.etree.ElementTree as ET
from typing import Any

from twin.errors import ProtocolError
from twin.qtm.state import Phase

LOG = logging.getLogger("twin.lab.qtm")

SUCCEEDED = "Setting parameters succeeded"
FAILED = "Setting parameters failed"
NOT_MASTER = "You must be master to change settings"
TRIGGERS = ("Start_On_External_Trigger", "Start_On_Trigger_NO", "Start_On_Trigger_NC",
            "Start_On_Trigger_Software")
NO_EFFECT = ("Processing_Actions", "RealTime_Processing_Actions", "Reprocessing_Actions",
             "External_Timestamp", "EulerAngles", "Camera_System")


@dataclasses.dataclass(frozen=True)
class GeneralChange:
    """The checked changes of one SetParameters (None: not given)."""

    capture_time_s: float | None = None
    wait_for_trigger: bool | None = None
    external_time_base: bool | None = None
    ignored: tuple[str, ...] = ()


def _bool(element: ET.Element, where: str) -> bool:
    text = (element.text or "").strip().lower()
    if text not in ("true", "false"):
        raise ProtocolError(f"{where}: {element.text!r} is not True or False")
    return text == "true"


def _number(element: ET.Element, where: str) -> float:
    try:
        value = float((element.text or "").strip())
    except ValueError as error:
        raise ProtocolError(f"{where}: {element.text!r} is not a number") from error
    if not math.isfinite(value) or value < 0:
        raise ProtocolError(f"{where}: {value!r} must be finite and >= 0")
    return value


def parse_general(text: str, frequency_hz: float) -> GeneralChange:
    """Check a ``QTM_Settings`` document; ProtocolError naming the element and the rule."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as error:
        raise ProtocolError(f"SetParameters: not XML ({error})") from error
    if root.tag != "QTM_Settings":
        raise ProtocolError(f"SetParameters: root {root.tag!r} is not QTM_Settings")
    others = [child.tag for child in root if child.tag != "General"]
    if others or root.find("General") is None:
        raise ProtocolError(f"SetParameters: the twin changes General settings only, not "
                            f"{', '.join(others) or 'an empty document'}")
    values: dict[str, Any] = {}
    ignored: list[str] = []
    triggers: list[bool] = []
    for child in root.find("General"):
        where = f"General/{child.tag}"
        if child.tag == "Capture_Time":
            values["capture_time_s"] = _number(child, where)
        elif child.tag == "Frequency":
            if abs(_number(child, where) - frequency_hz) > 1e-6:
                raise ProtocolError(f"{where}: {child.text} Hz; the twin's cameras run at the "
                                    f"scenario's mocap.rate_hz = {frequency_hz:g} Hz")
        elif child.tag in TRIGGERS:
            triggers.append(_bool(child, where))
        elif child.tag == "External_Time_Base":
            enabled = child.find("Enabled")
            if enabled is not None:
                values["external_time_base"] = _bool(enabled, f"{where}/Enabled")
            ignored += [f"{where}/{c.tag}" for c in child if c.tag != "Enabled"]
        elif child.tag in NO_EFFECT:
            ignored.append(where)
        else:
            raise ProtocolError(f"{where}: not a setting the twin can change")
    if triggers:
        values["wait_for_trigger"] = any(triggers)
    return GeneralChange(**values, ignored=tuple(ignored))


def set_parameters(server: Any, client: Any, payload: bytes) -> None:
    """Answer one XML packet: check, apply, reply in QTM's words."""
    if server.measurement.master is not client:
        client.error(NOT_MASTER)
        return
    try:
        if server.measurement.phase in (Phase.CAPTURING, Phase.WAITING):
            raise ProtocolError("SetParameters: a capture is running")
        text = payload.split(b"\0", 1)[0].decode("utf-8")
        change = parse_general(text, server.config.frequency_hz)
    except (ProtocolError, UnicodeDecodeError) as error:
        LOG.warning("qtm: %s: %s", client.name, error)
        client.error(FAILED)
        return
    apply_change(server, change)
    LOG.info("qtm: %s set %s%s", client.name, change,
             f" (no effect in the twin: {', '.join(change.ignored)})" if change.ignored else "")
    client.reply(SUCCEEDED)


def apply_change(server: Any, change: GeneralChange) -> None:
    """Put a checked change into effect on the server."""
    if change.capture_time_s is not None:
        server.config = dataclasses.replace(server.config, capture_time_s=change.capture_time_s)
    if change.wait_for_trigger is not None:
        server.measurement.wait_for_trigger = change.wait_for_trigger
    if change.external_time_base is not None:
        server.external_time_base = change.external_time_base
