"""HOST[:PORT] parsing of the lab commands."""

from __future__ import annotations

import pytest

from twin.endpoints import parse_endpoint
from twin.errors import ScenarioError


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("192.168.1.20", ("192.168.1.20", 22223)),
        ("qtm-pc:4000", ("qtm-pc", 4000)),
        ("[::1]:50000", ("::1", 50000)),
        ("[fe80::2]", ("fe80::2", 22223)),
        (" localhost:0 ", ("localhost", 0)),
    ],
)
def test_parse_endpoint(text, expected):
    assert parse_endpoint(text, 22223, "--qtm") == expected


@pytest.mark.parametrize("text", ["", ":22223", "host:port", "host:70000", "[::1", "[::1]x"])
def test_parse_endpoint_refuses(text):
    with pytest.raises(ScenarioError) as info:
        parse_endpoint(text, 22223, "--robot")
    assert info.value.key == "--robot"
    assert info.value.value == text
