"""QTM's discovery (UDP 22226) as the SDKs use it, on the loopback address only (no broadcast).

The responder binds a free port here (22226 may be another program's); the requests go to
127.0.0.1. qtm_rt's own ``Discover`` sends to 255.255.255.255, which this machine's network is
not ours to probe, so its send is redirected to the responder's loopback address: the request
bytes and the parsing of the reply are qtm_rt's.
"""

from __future__ import annotations

import asyncio
import re
import socket
import struct

import pytest
import qtm_rt
from qtm_rt import discovery as qtm_discovery

from twin.paths import DEFAULT_SCENARIO
from twin.qtm.discovery import (
    DiscoveryInfo,
    DiscoveryResponder,
    default_info,
    encode_reply,
    parse_request,
)
from twin.qtm.identity import QTM_NAME
from twin.scenario import load_scenario
from twin.standin.serve import ServeConfig, TwinServer

JS_RT_VERSION = re.compile(r"QTM (\d+)\.(\d+)(?: (?:Beta)|(?:Alpha))? \(build (\d+)\)")
"""qualisys-js-rt's parser of the QTM version (it crashes on anything else)."""

INFO = DiscoveryInfo("labpc (khepera-twin)", 22222, 4)


@pytest.fixture
def responder():
    async def start() -> DiscoveryResponder:
        server = DiscoveryResponder("127.0.0.1", INFO, port=0)
        await server.start()
        return server

    loop = asyncio.new_event_loop()
    server = loop.run_until_complete(start())
    yield loop, server
    server.close()
    loop.run_until_complete(asyncio.sleep(0))
    loop.close()


def test_reply_is_the_documented_packet():
    reply = encode_reply(INFO)
    size, kind = struct.unpack_from("<II", reply)
    text, port = reply[8:-3], struct.unpack(">H", reply[-2:])[0]
    assert (size, kind, reply[-3:-2], port) == (len(reply), 1, b"\0", 22222)
    assert text == f"labpc (khepera-twin), {QTM_NAME}, 4 cameras".encode()
    assert JS_RT_VERSION.search(text.decode())
    assert parse_request(struct.pack("<II", 10, 7) + struct.pack(">H", 4545)) == 4545
    assert parse_request(struct.pack("<II", 10, 1) + struct.pack(">H", 4545)) is None
    assert parse_request(b"reboot") is None
    parts = [part.strip() for part in reply[8:-2].decode().split(",")]  # qualisys-go's parse
    assert len(parts) == 3 and parts[1] == QTM_NAME and int(parts[2].split(" ")[0]) == 4


def test_host_names_with_commas_keep_three_parts(monkeypatch):
    monkeypatch.setattr(socket, "gethostname", lambda: "lab,pc")
    info = default_info(22223, 4)
    assert info.base_port == 22222 and info.text.count(",") == 2


def test_cpp_sdk_style_request_on_loopback_is_answered(responder):
    loop, server = responder
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.setblocking(False)  # the reply is awaited on the responder's own loop
    own_port = client.getsockname()[1]
    request = struct.pack("<II", 10, 7) + struct.pack(">H", own_port)  # DiscoverRTServer
    client.sendto(b"garbage", ("127.0.0.1", server.port))
    client.sendto(request, ("127.0.0.1", server.port))
    data, address = loop.run_until_complete(
        asyncio.wait_for(loop.sock_recvfrom(client, 2048), 5.0))
    client.close()
    # GetDiscoverResponseBasePort: size == 8 + strlen + 1 + 2, then ntohs
    text = data[8:].split(b"\0", 1)[0]
    assert struct.unpack_from("<I", data)[0] == 8 + len(text) + 1 + 2
    assert struct.unpack(">H", data[-2:])[0] == 22222 and address[0] == "127.0.0.1"
    assert (server.answered, server.ignored) == (1, 1)


def test_qtm_rt_discover_finds_the_stand_in(responder, monkeypatch):
    loop, server = responder
    original = qtm_discovery.QRTDiscoveryProtocol.send_discovery_packet

    def to_loopback(self):  # qtm_rt's packet, sent to the responder instead of broadcast
        sendto = self.transport.sendto
        self.transport.sendto = lambda data, _addr: sendto(data, ("127.0.0.1", server.port))
        try:
            original(self)
        finally:
            self.transport.sendto = sendto

    monkeypatch.setattr(qtm_discovery.QRTDiscoveryProtocol, "send_discovery_packet",
                        to_loopback)

    async def discover() -> list:
        return [response async for response in qtm_rt.Discover("127.0.0.1")]

    found = loop.run_until_complete(discover())
    assert len(found) == 1
    info, host, port = found[0]
    assert (host, port) == ("127.0.0.1", 22222)
    assert info == f"labpc (khepera-twin), {QTM_NAME}, 4 cameras".encode()


@pytest.mark.parametrize("enabled", [True, False], ids=["on", "no-discovery"])
def test_twin_serve_answers_on_its_serving_address_unless_switched_off(enabled, tmp_path):
    config = ServeConfig(qtm_port=0, robot_port=0, discovery_port=0 if enabled else None,
                         save_dir=tmp_path, linger_s=0.0)

    async def session():
        server = TwinServer(load_scenario(DEFAULT_SCENARIO, {"duration_s": 5.0}), config)
        await server.start()
        try:
            if server.discovery is None:
                return None
            loop = asyncio.get_running_loop()
            replies: asyncio.Queue = asyncio.Queue()
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Collect(replies), local_addr=("127.0.0.1", 0))
            own = transport.get_extra_info("sockname")[1]
            transport.sendto(struct.pack("<II", 10, 7) + struct.pack(">H", own),
                             ("127.0.0.1", server.discovery.port))
            data = await asyncio.wait_for(replies.get(), 5.0)
            transport.close()
            return data, server.qtm_port, server.discovery.host
        finally:
            await server.close()

    result = asyncio.run(session())
    if not enabled:
        assert result is None
        return
    data, qtm_port, host = result
    assert host == "127.0.0.1" and struct.unpack(">H", data[-2:])[0] == qtm_port - 1
    assert b"(khepera-twin), QTM " in data and data[8:].split(b"\0")[0].endswith(b"4 cameras")


class _Collect(asyncio.DatagramProtocol):
    def __init__(self, queue: asyncio.Queue) -> None:
        self.queue = queue

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.queue.put_nowait(data)
