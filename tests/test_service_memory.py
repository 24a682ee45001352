"""service.memory.IdleRelease: memory goes back once the service is idle, not between requests
that follow each other, and never for work that freed nothing worth releasing."""

from __future__ import annotations

import asyncio
import threading

import pytest

from service.memory import IdleRelease

DELAY_S = 0.05


class CountingRelease:
    def __init__(self) -> None:
        self.calls = 0
        self.done = threading.Event()

    def __call__(self) -> None:
        self.calls += 1
        self.done.set()


def _run(scenario) -> int:
    release = CountingRelease()

    async def main() -> None:
        await scenario(IdleRelease(DELAY_S, release))
        await asyncio.sleep(4 * DELAY_S)
        await asyncio.get_running_loop().run_in_executor(None, lambda: None)

    asyncio.run(main())
    return release.calls


def test_work_that_freed_memory_is_released_once_after_the_delay():
    async def scenario(idle: IdleRelease) -> None:
        idle.hold()
        idle.let_go(dirty=True)

    assert _run(scenario) == 1


def test_requests_that_follow_each_other_put_the_release_off_until_the_last():
    seen_before_the_end: list[int] = []

    async def scenario(idle: IdleRelease) -> None:
        for _ in range(4):
            idle.hold()
            idle.let_go(dirty=True)
            await asyncio.sleep(DELAY_S / 5)
            idle.hold()  # the next request arrives within the delay
            seen_before_the_end.append(idle._waiting is None)
            idle.let_go(dirty=True)

    assert _run(scenario) == 1
    assert all(seen_before_the_end)


def test_nothing_is_released_while_a_job_still_holds_it():
    async def scenario(idle: IdleRelease) -> None:
        idle.hold()  # a job whose request has already gone
        idle.hold()
        idle.let_go(dirty=True)
        await asyncio.sleep(3 * DELAY_S)
        assert idle._waiting is None
        idle.let_go(dirty=False)  # the job ends: the request's dirt still counts

    assert _run(scenario) == 1


def test_work_that_freed_nothing_worth_releasing_releases_nothing():
    async def scenario(idle: IdleRelease) -> None:
        idle.hold()
        idle.let_go(dirty=False)

    assert _run(scenario) == 0


def test_a_negative_delay_is_refused():
    with pytest.raises(ValueError, match="delay_s"):
        IdleRelease(-1.0)
