"""QTM command parsing, frame decimation and the GetParameters XML."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from twin.errors import ProtocolError
from twin.lab.qtm_commands import (
    FrameSelector,
    StreamMode,
    parameters_xml,
    parse_stream_frames,
    split_command,
)


def test_split_command_lowercases():
    assert split_command("StreamFrames  Frequency:50 6D\n") == (
        "streamframes", ("frequency:50", "6d"))
    assert split_command("   ") == ("", ())


@pytest.mark.parametrize(
    ("args", "mode"),
    [
        (("allframes", "6d"), StreamMode("allframes")),
        (("frequency:50", "6d"), StreamMode("frequency", 50.0)),
        (("frequencydivisor:4", "6d"), StreamMode("divisor", 4.0)),
        (("6d",), StreamMode("allframes")),
        (("all",), StreamMode("allframes")),
    ],
)
def test_parse_stream_frames(args, mode):
    assert parse_stream_frames(args).mode == mode


def test_parse_stream_frames_stop():
    assert parse_stream_frames(("stop",)).mode is None


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("allframes", "3d"), "component 3d"),
        (("frequency:abc", "6d"), "not a number"),
        (("frequency:-5", "6d"), "positive"),
        (("frequencydivisor:2.5", "6d"), "whole number"),
        (("allframes", "udp:4545", "6d"), "UDP"),
        (("allframes",), "needs a component"),
        (("allframes", "banana"), "unknown"),
    ],
)
def test_parse_stream_frames_refuses(args, message):
    with pytest.raises(ProtocolError, match=message):
        parse_stream_frames(args)


def _count(mode: StreamMode, n: int, source_hz: float = 100.0) -> list[int]:
    selector = FrameSelector(mode, source_hz)
    return [i for i in range(n) if selector.accept()]


def test_divisor_sends_every_nth_frame_starting_with_the_first():
    assert _count(StreamMode("divisor", 4), 12) == [0, 4, 8]


@pytest.mark.parametrize("rate", [1.0, 25.0, 30.0, 60.0, 99.0])
def test_frequency_approximates_the_rate(rate):
    sent = _count(StreamMode("frequency", rate), 1000)
    assert abs(len(sent) - rate * 10) <= 1
    assert sent[0] == 0


def test_frequency_above_source_sends_all():
    assert len(_count(StreamMode("frequency", 500.0), 50)) == 50
    assert len(_count(StreamMode("allframes"), 50)) == 50


def test_parameters_xml_lists_bodies_in_order():
    xml = ET.fromstring(parameters_xml(("6d",), ("khepera", "target & co"), 100.0, 0.0))
    assert xml.tag == "QTM_Parameters_Ver_1.25"
    names = [n.text for n in xml.findall("*/Body/Name")]
    assert names == ["khepera", "target & co"]
    assert xml.find("General") is None


def test_parameters_xml_all_has_general_frequency():
    xml = ET.fromstring(parameters_xml(("all",), ("khepera",), 200.0, 30.0))
    assert xml.find("General/Frequency").text == "200"
    assert len(xml.findall("The_6D/Body")) == 1
