"""The measurement state machine (QTM's replies and events) and the Save export's file names."""

from __future__ import annotations

import math

import pytest

from twin.errors import ProtocolError
from twin.qtm import protocol as qp
from twin.qtm.export import Capture, target_path, write_tsv
from twin.qtm.state import STATE_EVENT, Event, Measurement, Phase


def test_capture_round_trip():
    m = Measurement()
    assert m.phase == Phase.PREVIEW and m.streaming
    assert m.new().reply == "Already connected"
    start = m.start(rt_from_file=False)
    assert (start.reply, start.events, start.capture) == ("Starting measurement",
                                                          (Event.CAPTURE_STARTED,), True)
    assert m.set_event("x").reply == "Event set"
    assert m.stop().events == (Event.CAPTURE_STOPPED,) and m.phase == Phase.STOPPED
    assert not m.streaming
    assert m.new().error == "The previous measurement has not been saved or closed"
    assert m.load("a.qtm").error == "Current measurement not saved"
    assert m.can_save() is None
    assert m.saved("Measurement saved").events == (Event.CAPTURE_SAVED,)
    new = m.new()
    assert (new.reply, new.events, new.new_clock) == ("Creating new connection",
                                                      (Event.CONNECTED,), True)


def test_trigger_and_rt_from_file():
    m = Measurement(wait_for_trigger=True)
    assert m.start(False).events == (Event.WAITING_FOR_TRIGGER,) and m.phase == Phase.WAITING
    assert m.trig().events == (Event.TRIGGER, Event.CAPTURE_STARTED)
    assert m.trig().error == "QTM not waiting for trig"
    assert m.end_of_data().events == (Event.CAPTURE_STOPPED,)
    m.saved("Measurement saved")
    assert m.start(True).events == (Event.RT_FROM_FILE_STARTED,)
    assert m.new().error.startswith("RT from file running")
    assert m.stop().events == (Event.RT_FROM_FILE_STOPPED,) and m.phase == Phase.FILE
    closed = m.close()
    assert (closed.reply, closed.events) == ("Closing file", (Event.CONNECTION_CLOSED,))
    assert m.close().reply == "No connection to close"


def test_load_from_preview_closes_the_camera_connection():
    m = Measurement()
    loaded = m.load("Demo.qtm")
    assert (loaded.reply, loaded.events) == ("Measurement loaded", (Event.CONNECTION_CLOSED,))
    assert m.loaded == "Demo.qtm" and STATE_EVENT[m.phase] == Event.RT_FROM_FILE_STOPPED


def test_control():
    m, a, b = Measurement(password="pw"), object(), object()
    assert m.take_control(a, "a", "no").error == "Wrong or missing password"
    assert m.take_control(a, "a", "pw").reply == "You are now master"
    assert m.take_control(b, "b", "pw").error.endswith("is already master")
    assert m.release_control(b).reply == "You are already a regular client"
    m.forget(a)
    assert m.master is None


@pytest.mark.parametrize(("name", "rule"), [
    ("C:\\data\\run.qtm", "without folders or drive"), ("../run", "without folders"),
    ("sub/run", "without folders"), (".hidden_6d", "must not start with a dot"),
    ("bad\x07name", "control characters"), ("tab\tname", "control characters"),
    ("x" * 300, "300 characters, at most 200"), (".qtm", "must not start with a dot")])
def test_save_refuses_names_outside_the_folder_hidden_or_too_long(tmp_path, name, rule):
    with pytest.raises(ProtocolError, match=rule):
        target_path(tmp_path, name, False)
    assert list(tmp_path.iterdir()) == []


def test_save_never_overwrites_unless_told(tmp_path):
    capture = Capture(100.0, ("khepera",))
    for n in range(3):
        body = qp.occluded_body() if n == 1 else qp.pose_to_body6d(0.1 * n, 0.0, 0.058, 0.5)
        capture.add(n + 40, (n + 39) * 10_000, (body,), (0.2,))
    capture.mark("hit")
    first = write_tsv(capture, target_path(tmp_path, "run.qtm", False))
    second = write_tsv(capture, target_path(tmp_path, '"run"', False))
    assert (first.name, second.name) == ("run_6d.tsv", "run_1_6d.tsv")
    assert target_path(tmp_path, "run.qtm", True) == first
    lines = first.read_text().splitlines()
    assert lines[0] == "NO_OF_FRAMES\t3" and "EVENT\thit\t3\t0.020" in lines
    rows = [line.split("\t") for line in lines[lines.index(next(
        x for x in lines if x.startswith("Frame\t"))) + 1:]]
    assert [r[:2] for r in rows] == [["1", "0.00000"], ["2", "0.01000"], ["3", "0.02000"]]
    assert rows[1][2] == "NaN" and float(rows[2][2]) == 200.0
    assert float(rows[2][7]) == math.degrees(0.5).__round__(3)
