"""``HOST[:PORT]`` arguments of the lab commands, and closing a served connection."""

from __future__ import annotations

import asyncio
import contextlib

from twin.errors import ScenarioError


async def close_connection(writer: asyncio.StreamWriter) -> None:
    """Close a served connection, waiting at most 1 s each for the last bytes and the close."""
    with contextlib.suppress(Exception):
        if not writer.is_closing():
            await asyncio.wait_for(writer.drain(), 1.0)
        writer.close()
        await asyncio.wait_for(writer.wait_closed(), 1.0)


def parse_endpoint(text: str, default_port: int, option: str) -> tuple[str, int]:
    """``"host"``, ``"host:port"`` or ``"[v6::addr]:port"`` -> (host, port).

    Raises ScenarioError naming ``option`` for an empty host or a port outside 0..65535.
    """
    host, port = text.strip(), default_port
    if host.startswith("["):
        end = host.find("]")
        if end < 0:
            raise ScenarioError(option, text, "an IPv6 address must be closed with ']'")
        rest, host = host[end + 1:], host[1:end]
        if rest:
            if not rest.startswith(":"):
                raise ScenarioError(option, text, "expected HOST[:PORT]")
            port = _port(rest[1:], text, option)
    elif host.count(":") == 1:
        host, port_text = host.split(":")
        port = _port(port_text, text, option)
    if not host:
        raise ScenarioError(option, text, "expected HOST[:PORT] with a non-empty host")
    return host, port


def _port(text: str, whole: str, option: str) -> int:
    if not text.isdigit() or not 0 <= int(text) <= 65535:
        raise ScenarioError(option, whole, "the port must be an integer in 0..65535")
    return int(text)
