"""QTM command parsing (rates, components, UDP, versions) and frame decimation."""

from __future__ import annotations

import pytest

from twin.errors import ProtocolError
from twin.qtm.commands import (
    FrameSelector,
    StreamMode,
    parse_stream_frames,
    parse_version,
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
        (("allframes", "2d"), "component 2d is not available"),
        (("allframes", "analog:1,2", "6d"), "component analog:1,2 is not available"),
        (("allframes", "udp:80", "6d"), "port 80 outside"),
        (("allframes", "udp:", "6d"), "not UDP"),
        (("frequency:abc", "6d"), "not a number"),
        (("frequency:-5", "6d"), "positive"),
        (("frequencydivisor:2.5", "6d"), "whole number"),
        (("allframes",), "a component is needed"),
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


def test_components_any_combination_in_request_order_without_duplicates():
    request = parse_stream_frames(("frequency:50", "6deuler", "3d", "6d", "6deuler", "3dres"))
    assert request.components == ("6deuler", "3d", "6d", "3dres")
    assert len(parse_stream_frames(("all",)).components) == 8


def test_udp_targets():
    assert parse_stream_frames(("allframes", "udp:4545", "6d")).udp == (None, 4545)
    assert parse_stream_frames(("udp:127.0.0.1:4545", "6d")).udp == ("127.0.0.1", 4545)
    assert parse_stream_frames(("allframes", "6d")).udp is None


@pytest.mark.parametrize("text", ["1.1", "1.7", "1.8", "1.19", "1.25"])
def test_versions_accepted(text):
    assert parse_version((text,)) == tuple(int(p) for p in text.split("."))


@pytest.mark.parametrize("text", ["1.0", "1.26", "2.0", "one", "1.x"])
def test_versions_refused_in_qtms_words(text):
    with pytest.raises(ProtocolError) as caught:
        parse_version((text,))
    assert str(caught.value) == "Version NOT supported"
