import asyncio
import time

from rtvla.clock import RealClock, VirtualClock


def test_virtual_time_advances_only_when_all_wait_and_runs_fast():
    clock = VirtualClock()
    order = []

    async def worker(name, period, n):
        timer = clock.timer()
        for k in range(1, n + 1):
            await timer.wait_until(k * period)
            order.append((round(clock.now(), 9), name))

    async def main():
        await asyncio.gather(worker("a", 0.002, 5000), worker("b", 0.5, 20))
        return clock.now()

    wall = time.perf_counter()
    end = clock.run(main)
    wall = time.perf_counter() - wall
    assert abs(end - 10.0) < 1e-9
    assert wall < 10.0 / 5  # far faster than real time (generous)
    assert [t for t, _ in order] == sorted(t for t, _ in order)
    assert sum(1 for _, n in order if n == "b") == 20


def test_virtual_clock_is_deterministic():
    def run():
        clock = VirtualClock()
        log = []

        async def sleeper(i):
            for k in range(50):
                await clock.sleep_until(clock.now() + 0.001 * ((i * 7 + k * 3) % 11 + 1))
                log.append((i, round(clock.now(), 12)))

        async def main():
            await asyncio.gather(*(sleeper(i) for i in range(4)))

        clock.run(main)
        return log

    assert run() == run()


def test_virtual_loop_refuses_executors():
    clock = VirtualClock()

    async def main():
        loop = asyncio.get_running_loop()
        try:
            await loop.run_in_executor(None, time.sleep, 0)
        except RuntimeError as exc:
            return str(exc)
        return None

    assert "inline" in clock.run(main)


def test_real_clock_deadline_timer_wakes_at_deadlines():
    clock = RealClock()

    async def main():
        timer = clock.timer()
        start = clock.now() + 0.01
        late = []
        for k in range(50):
            await timer.wait_until(start + k * 0.004)
            late.append(clock.now() - (start + k * 0.004))
        timer.close()
        return late

    late = clock.run(main)
    assert min(late) >= 0.0  # never early
    assert sorted(late)[len(late) // 2] < 0.02  # median generous by far more than 10x
