"""Robot command protocol: parsing, range checks, formatting, replies."""

from __future__ import annotations

import pytest

from twin.lab import robot_protocol as rp


@pytest.mark.parametrize(
    ("line", "command"),
    [
        ("D,100,-200", rp.SetSpeeds(100, -200)),
        ("D, +1200 , -1200", rp.SetSpeeds(1200, -1200)),
        ("D,0,0\r", rp.SetSpeeds(0, 0)),
        ("E", rp.ReadSpeeds()),
        ("S", rp.Stop()),
        ("B", rp.Version()),
        ("T,250", rp.SetTimeout(250)),
        ("T,0", rp.SetTimeout(0)),
    ],
)
def test_parse_command(line, command):
    assert rp.parse_command(line) == command


@pytest.mark.parametrize(
    ("line", "code", "text"),
    [
        ("D,1201,0", "range", "left = 1201"),
        ("D,0,-1201", "range", "right = -1201"),
        ("D,1.5,0", "syntax", "left = '1.5'"),
        ("D,100", "syntax", "D,<left>,<right>"),
        ("D,1,2,3", "syntax", "D,<left>,<right>"),
        ("D,,", "syntax", "integer"),
        ("E,1", "syntax", "expected E"),
        ("T,-1", "range", "ms = -1"),
        ("T,99999", "range", "ms = 99999"),
        ("X", "unknown", "'X'"),
        ("d,1,1", "unknown", "'d'"),
        ("", "unknown", "''"),
    ],
)
def test_parse_command_refuses(line, code, text):
    with pytest.raises(rp.RobotProtocolError) as info:
        rp.parse_command(line)
    assert info.value.code == code
    assert text in info.value.message


@pytest.mark.parametrize(
    "command",
    [rp.SetSpeeds(-5, 7), rp.ReadSpeeds(), rp.Stop(), rp.Version(), rp.SetTimeout(300)],
)
def test_format_then_parse_is_identity(command):
    line = rp.format_command(command)
    assert line.endswith("\n")
    assert rp.parse_command(line[:-1]) == command


def test_error_reply_round_trip_keeps_one_field():
    line = rp.format_error("range", "left = 2000, too fast\n")
    assert line.count("\n") == 1 and line.count(",") == 2
    with pytest.raises(rp.RobotProtocolError) as info:
        rp.parse_reply(line)
    assert info.value.code == "range"
    assert "left = 2000" in info.value.message


def test_parse_reply_fields():
    assert rp.parse_reply("e,12,-34\n") == ["e", "12", "-34"]
