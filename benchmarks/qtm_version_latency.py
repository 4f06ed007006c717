"""Does the older C++ SDK's ``GetQTMVersion`` get its answer within 255 us from ``twin serve``?

    .venv/bin/python benchmarks/qtm_version_latency.py            # 200 requests
    .venv/bin/python benchmarks/qtm_version_latency.py --count 500 --stream

The ``rt_protocol_1.25``-era SDK passes the reply buffer's length (255) as the timeout of its
``select`` [us], so a reply that is not readable 255 us after the command was sent is missed (and
later read as the answer to the next command). This client does what the SDK does: a blocking
TCP socket with TCP_NODELAY, ``Version 1.25``, then per request ``send(QTMVersion)`` and
``select`` with a 255 us timeout. It runs in its own process against a real ``twin serve`` child
process (default scenario, 100 Hz MoCap, clock not started: the server publishes pre-start
frames the whole time). ``--stream`` also keeps a second client streaming 6D at 100 Hz.

``--baseline`` serves the same requests from a bare asyncio server (a child process that only
answers every command with the version text, through the same StreamReader path as the twin's
server) - the floor this machine's scheduling sets for any Python asyncio server.

Printed: requests answered within 255 us (with a 95 % Wilson interval), the latency from send
to readable [us] (min, median, 90th, 99th percentile, max; late replies are waited for and
counted), and the 1-minute load average. A timing figure, not a test: it depends on the machine.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import select
import socket
import struct
import subprocess
import sys
import time

READY = re.compile(r"ready qtm=\S+:(\d+) robot=\S+:(\d+)")
SDK_TIMEOUT_S = 255e-6


def _send(sock: socket.socket, text: str) -> None:
    data = text.encode() + b"\0"
    sock.sendall(struct.pack("<II", 8 + len(data), 1) + data)


def _packet(sock: socket.socket) -> tuple[int, bytes]:
    head = b""
    while len(head) < 8:
        head += sock.recv(8 - len(head))
    size, kind = struct.unpack("<II", head)
    body = b""
    while len(body) < size - 8:
        body += sock.recv(size - 8 - len(body))
    return kind, body


def _connect(port: int) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    _packet(sock)  # welcome
    _send(sock, "Version 1.25")
    assert _packet(sock) == (1, b"Version set to 1.25\0")
    return sock


BASELINE = """
import asyncio, struct, sys
REPLY = b"QTM Version is 2024.2 (build 21400)\\0"
async def handle(reader, writer):
    sock = writer.get_extra_info("socket")
    import socket; sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    writer.write(struct.pack("<II", 35, 1) + b"QTM RT Interface connected\\0")
    buffer = b""
    while data := await reader.read(4096):
        buffer += data
        while len(buffer) >= 8 and len(buffer) >= struct.unpack_from("<I", buffer)[0]:
            size = struct.unpack_from("<I", buffer)[0]
            text, buffer = buffer[8:size], buffer[size:]
            reply = b"Version set to 1.25\\0" if text.startswith(b"Version") else REPLY
            writer.write(struct.pack("<II", 8 + len(reply), 1) + reply)
async def main():
    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    print("twin serve: ready qtm=127.0.0.1:%d robot=127.0.0.1:0" % port, flush=True)
    await server.serve_forever()
asyncio.run(main())
"""


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k / n."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def measure(port: int, count: int, pause_s: float) -> list[tuple[bool, float]]:
    sock = _connect(port)
    results = []
    for _ in range(count):
        start = time.perf_counter()
        _send(sock, "QTMVersion")
        ready, _, _ = select.select([sock], [], [], SDK_TIMEOUT_S)
        in_time = bool(ready)
        if not ready:
            select.select([sock], [], [], 1.0)
        latency = time.perf_counter() - start
        kind, body = _packet(sock)
        assert kind == 1 and body.startswith(b"QTM Version is "), body
        results.append((in_time, latency))
        time.sleep(pause_s)
    sock.close()
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--pause-s", type=float, default=0.01, help="between requests [s]")
    parser.add_argument("--stream", action="store_true", help="a second client streams 6D")
    parser.add_argument("--baseline", action="store_true",
                        help="a bare asyncio server instead of twin serve (the machine's floor)")
    args = parser.parse_args()
    argv = [sys.executable, "-c", "import sys; from twin.cli import main; sys.exit(main())",
            "serve", "--qtm-port", "0", "--robot-port", "0", "--no-discovery", "--quiet",
            "--set", "duration_s=600"]
    if args.baseline:
        argv, args.stream = [sys.executable, "-c", BASELINE], False
    server = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        match = READY.search(server.stdout.readline())
        assert match, "no ready line from twin serve"
        port = int(match[1])
        streamer = None
        if args.stream:
            streamer = _connect(port)
            _send(streamer, "StreamFrames AllFrames 6D")
        time.sleep(0.5)
        results = measure(port, args.count, args.pause_s)
    finally:
        server.terminate()
        server.wait(timeout=20)
    ok = sum(1 for in_time, _ in results if in_time)
    strict = sum(1 for _, latency in results if latency <= SDK_TIMEOUT_S)
    low, high = wilson(ok, len(results))
    us = sorted(latency * 1e6 for _, latency in results)

    def pct(q: float) -> float:
        return us[min(len(us) - 1, int(q * len(us)))]

    print(f"GetQTMVersion within 255 us: {ok} of {len(results)} "
          f"({100 * ok / len(results):.1f} %, 95 % CI {100 * low:.1f} ... {100 * high:.1f} %)"
          f"{' with a 6D stream running' if args.stream else ''}"
          f"{' (bare asyncio baseline server)' if args.baseline else ''}")
    print(f"readable within 255 us of the send by the client's own clock: {strict} of "
          f"{len(results)} (the SDK's select also passes a reply that arrives while the client "
          "itself waits for the CPU)")
    print(f"latency send -> readable [us]: min {us[0]:.0f}, median {pct(0.5):.0f}, "
          f"p90 {pct(0.9):.0f}, p99 {pct(0.99):.0f}, max {us[-1]:.0f}")
    print(f"load average (1 min): {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
