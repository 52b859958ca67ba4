"""The asyncio gRPC client against a real server: the same results as the synchronous
clients, the same errors, an async context manager, and frames from an async iterable."""
from __future__ import annotations

import asyncio
from typing import AsyncIterator

import pytest

import post_rest
from conftest import RECORDING
from rowguard_client import (AsyncGrpcClient, DeadlineExceeded, Frame, InvalidArgument,
                             NotFound, read_recording)
from test_client import without_timings


@pytest.mark.asyncio
async def test_async_drive_gives_what_rest_gives(server: tuple[str, str]) -> None:
    request, frames = read_recording(RECORDING)
    _, by_rest = post_rest.run(server[1], RECORDING)

    async def arriving() -> AsyncIterator[Frame]:
        for f in frames:
            await asyncio.sleep(0)
            yield f
    async with AsyncGrpcClient(server[0]) as client:
        session = await client.create_session(request)
        by_grpc = [d async for d in client.drive(session.session_id, arriving())]
        assert [without_timings(d) for d in by_grpc] == [without_timings(d) for d in by_rest]
        assert (await client.session(session.session_id)).frames == len(frames)
        assert session.session_id in {s.session_id for s in await client.list_sessions()}
        assert (await client.close_session(session.session_id)).frames == len(frames)


@pytest.mark.asyncio
async def test_async_errors_and_timeouts(server: tuple[str, str], silent_address: str) -> None:
    request, frames = read_recording(RECORDING)
    async with AsyncGrpcClient(server[0]) as client:
        with pytest.raises(NotFound) as e:
            await client.decide("0" * 32, frames[0])
        assert e.value.code == "not_found"
        session = await client.create_session(request)
        bad = dict(frames[0], ego=dict(frames[0]["ego"], x=float("nan")))
        with pytest.raises(InvalidArgument) as i:
            await client.decide(session.session_id, bad)  # type: ignore[arg-type]
        assert "frame.ego.x" in i.value.message
        # Many sessions decided concurrently on one channel.
        sessions = [await client.create_session(request) for _ in range(8)]
        answers = await asyncio.gather(*(client.decide(s.session_id, frames[0])
                                         for s in sessions))
        assert [a.frame_index for a in answers] == [0] * 8
        assert len({without_timings(a) for a in answers}) == 1
        planners = await client.planners()
        assert [p.planner for p in planners] == ["fsm", "qmdp", "pomcp", "despot"]
    # A server that accepts and never answers: the call gives up at its timeout.
    async with AsyncGrpcClient(silent_address) as unreachable:
        with pytest.raises(DeadlineExceeded):
            await unreachable.planners(timeout=0.2)
