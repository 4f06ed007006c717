"""``twin serve`` (``TwinServer``) in virtual time for tests, and a stock ``qtm-rt`` client's
look at its 6D stream."""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from typing import Any

import qtm_rt

from twin.clock import Clock, elapse
from twin.scenario import Scenario
from twin.standin.serve import ServeConfig, TwinServer


async def start_serve(scenario: Scenario, clock: Clock,
                      **config: Any) -> tuple[TwinServer, asyncio.Task]:
    """A started ``TwinServer`` of ``scenario`` on free loopback ports (linger 0.1 s, no
    discovery; ``config`` adds ``ServeConfig`` fields) and the task running it."""
    server = TwinServer(scenario, ServeConfig(qtm_port=0, robot_port=0, linger_s=0.1,
                                              discovery_port=None, **config), clock)
    await server.start()
    return server, asyncio.get_running_loop().create_task(server.run())


async def stream_6d(port: int, components: Sequence[str], seconds: float) -> tuple[str, list]:
    """The 6D parameters (XML) and the packets ``components`` streamed for ``seconds`` [s] of
    the clock, through the stock ``qtm_rt`` client on 127.0.0.1:``port``."""
    connection = await qtm_rt.connect("127.0.0.1", port)
    xml = await connection.get_parameters(["6d"])
    got: list = []
    await connection.stream_frames(components=list(components), on_packet=got.append)
    await elapse(seconds)
    await connection.stream_frames_stop()
    connection.disconnect()
    return xml, got
