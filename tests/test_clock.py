"""The clocks: virtual time that jumps to the next deadline, over real loopback sockets."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from twin.clock import WALL, Clock, VirtualClock, require_loop_clock


def test_virtual_time_jumps_to_each_deadline_and_sleeps_exactly():
    clock = VirtualClock(start_s=100.0)

    async def main():
        woke = []
        for delay in (0.5, 0.25, 10.0):
            await clock.sleep(delay)
            woke.append(clock.now())
        await clock.sleep_until(111.0)
        await clock.sleep(-1.0)  # nothing to wait for
        return woke, asyncio.get_running_loop().time()

    started = time.perf_counter()
    woke, loop_time = clock.run(main())
    assert woke == [100.5, 100.75, 110.75] and clock.now() == loop_time == 111.0
    assert clock.now_ns() == 111 * 10**9 and clock.jumps == 4
    assert time.perf_counter() - started < 2.0  # 11 virtual seconds, no wall time to speak of


def test_a_timeout_fires_in_virtual_time_while_a_peer_is_silent():
    clock = VirtualClock()

    async def main():
        async def echo_late(reader, writer):
            while data := await reader.readline():
                await asyncio.sleep(0.5)
                writer.write(data)

        server = await asyncio.start_server(echo_late, "127.0.0.1", 0)
        reader, writer = await asyncio.open_connection(*server.sockets[0].getsockname()[:2])
        for _ in range(20):  # each round trip takes the server's 0.5 s, exactly
            writer.write(b"ping\n")
            assert await reader.readline() == b"ping\n"
        after_echoes = clock.now()
        with pytest.raises(asyncio.TimeoutError):
            await asyncio.wait_for(reader.readline(), 3.0)
        writer.close()
        server.close()
        return after_echoes, clock.now()

    after_echoes, after_timeout = clock.run(main())
    assert after_echoes == pytest.approx(10.0, abs=1e-9)
    assert after_timeout == pytest.approx(13.0, abs=1e-9)


def test_a_thread_takes_no_virtual_time_and_advance_is_a_stall():
    clock = VirtualClock()

    async def main():
        loop = asyncio.get_running_loop()
        timer = loop.create_task(asyncio.sleep(0.01))  # a timer that must not fire meanwhile
        before = clock.now()
        await loop.run_in_executor(None, time.sleep, 0.2)  # real time, no virtual time
        during_thread = clock.now() - before
        assert not timer.done()
        clock.advance(10.0)  # a computation that took 10 s
        await timer
        return during_thread, clock.now() - before

    during_thread, total = clock.run(main())
    assert during_thread == 0.0 and total == 10.0
    with pytest.raises(ValueError, match="only moves forward"):
        clock.advance(-1.0)


def test_the_loop_must_keep_the_clock_s_time():
    async def check(clock: Clock) -> None:
        require_loop_clock(clock)

    WALL.run(check(WALL))
    clock = VirtualClock()
    clock.run(check(clock))
    with pytest.raises(RuntimeError, match="is not the time of the running loop"):
        asyncio.run(check(clock))  # a virtual clock on a real loop
    with pytest.raises(RuntimeError, match="is not the time of the running loop"):
        clock.run(check(VirtualClock()))  # another virtual clock's loop
    with pytest.raises(RuntimeError, match="is not the time of the running loop"):
        clock.run(check(WALL))


def test_the_wall_clock_is_monotonic_time():
    before = time.monotonic()
    assert before <= WALL.now() <= time.monotonic()
    assert abs(WALL.now_ns() / 1e9 - time.monotonic()) < 0.01
    assert isinstance(WALL, Clock) and isinstance(VirtualClock(), Clock)

    async def main():
        start = WALL.now()
        await WALL.sleep_until(start + 0.02)
        return WALL.now() - start

    assert WALL.run(main()) >= 0.02


def test_a_call_from_another_thread_wakes_a_waiting_virtual_loop():
    clock = VirtualClock()

    async def main():
        loop = asyncio.get_running_loop()
        done = asyncio.Event()
        threading.Thread(target=lambda: loop.call_soon_threadsafe(done.set)).start()
        await done.wait()  # no timer at all: the loop blocks for real until the thread calls
        return clock.now()

    assert clock.run(main()) == 0.0
