"""The QTM RT commands that control the measurement, for :class:`~twin.qtm.server.QtmServer`.

``TakeControl [password]``, ``ReleaseControl``, ``New``, ``Close``, ``Start [RTFromFile]``,
``Stop``, ``Load <file>``, ``Save <file> [Overwrite]``, ``Trig``, ``SetQTMEvent [label]`` (and
its pre-1.8 name ``Event``). Each handler takes (server, client, original words) and answers with
QTM's reply text (command packet) or an error packet; the state machine is ``qtm_state``. The
events a command causes are pushed to every client a little later (``EVENT_DELAY_S``, 0.2 s,
and 0.1 s apart): QTM's own take as long (a capture takes time to start), and the stock client
only sees an event it is already waiting for.
"""

from __future__ import annotations

import logging
from typing import Any

from twin.qtm.connection import QtmClient
from twin.qtm.export import target_path, write_tsv
from twin.qtm.state import NOT_MASTER, Outcome

LOG = logging.getLogger("twin.lab.qtm")


def _original(words: tuple[str, ...]) -> str:
    return " ".join(words).strip().strip('"')


def take_control(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    password = _original(words) or None
    server.apply(client, server.measurement.take_control(client, client.name, password))


def release_control(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    server.apply(client, server.measurement.release_control(client))


def _master(server: Any, client: QtmClient) -> bool:
    if server.measurement.master is client:
        return True
    client.error(NOT_MASTER)
    return False


def new(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    if _master(server, client):
        server.apply(client, server.measurement.new())


def close(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    if _master(server, client):
        server.apply(client, server.measurement.close())


def start(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    if not _master(server, client):
        return
    rest = [w.lower() for w in words]
    if rest not in ([], ["rtfromfile"]):
        client.error("Parse error")
        return
    server.apply(client, server.measurement.start(rt_from_file=bool(rest)))


def stop(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    if not _master(server, client):
        return
    if words:
        client.error("Parse error")
        return
    server.apply(client, server.measurement.stop())


def trig(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    if _master(server, client):
        server.apply(client, server.measurement.trig())


def load(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    if not _master(server, client):
        return
    name = _original(words)
    outcome = server.measurement.load(name)
    if outcome.error is None:
        LOG.info("qtm: %s loads %r: the twin's file is the scenario %r", client.name, name,
                 server.config.scenario_name)
    server.apply(client, outcome)


def save(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    if not _master(server, client):
        return
    overwrite = bool(words) and words[-1].lower() == "overwrite"
    name = _original(words[:-1] if overwrite else words)
    refusal = server.measurement.can_save()
    if refusal is None and not name:
        refusal = Outcome(None, "Missing file name")
    if refusal is not None or server.last_capture is None:
        server.apply(client, refusal or Outcome(None, "No measurement to save"))
        return
    try:
        path = target_path(server.config.save_dir, name, overwrite)
        write_tsv(server.last_capture, path)
    except OSError as error:
        LOG.warning("qtm: cannot save %r in %s: %s", name, server.config.save_dir, error)
        client.error("Failed to save measurement")
        return
    LOG.info("qtm: %s saved %d frames to %s", client.name, len(server.last_capture.frames), path)
    requested = target_path(server.config.save_dir, name, overwrite=True)
    reply = ("Measurement saved" if path == requested
             else f"Measurement saved as '{path.name[:-len('_6d.tsv')]}.qtm'")
    server.apply(client, server.measurement.saved(reply))


def set_qtm_event(server: Any, client: QtmClient, words: tuple[str, ...]) -> None:
    if not _master(server, client):
        return
    label = _original(words) or "Manual event"
    outcome = server.measurement.set_event(label)
    if outcome.error is None and server.capture is not None:
        server.capture.mark(label)
    server.apply(client, outcome)


HANDLERS = {
    "takecontrol": take_control, "releasecontrol": release_control, "new": new,
    "close": close, "start": start, "stop": stop, "trig": trig, "load": load, "save": save,
    "setqtmevent": set_qtm_event, "event": set_qtm_event,
}
"""Measurement commands by lower-case word; they get the arguments with their original case."""
