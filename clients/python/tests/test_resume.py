"""`ResumingSession` against a real server that is killed and restarted on the same ports:
the session is gone (UNAVAILABLE while nothing listens, then NOT_FOUND), and the caller
gets a decision, marked resumed, from a session re-created with the same id and its
last frames replayed; a re-creation refused at capacity is tried again after the
server's Retry-After. Over both transports."""
from __future__ import annotations

import asyncio
import threading
import time
from typing import Any, Callable, Iterator

import pytest

from conftest import RECORDING, serve
from rowguard_client import (AlreadyExists, AsyncGrpcClient, AsyncResumingSession,
                             GrpcClient, NotFound, ResourceExhausted, RestClient,
                             ResumingSession, new_session_id, read_recording)

HISTORY = 4


def clients() -> list[tuple[str, Callable[[tuple[str, str]], Any]]]:
    return [("grpc", lambda a: GrpcClient(a[0])), ("rest", lambda a: RestClient("http://" + a[1]))]


@pytest.mark.parametrize("name,make", clients(), ids=[n for n, _ in clients()])
def test_a_session_resumes_after_its_server_restarts(
        name: str, make: Callable[[tuple[str, str]], Any]) -> None:
    request, frames = read_recording(RECORDING)
    proc, addresses = serve()
    restarted = None
    try:
        with make(addresses) as client:
            session = ResumingSession(client, request, history=HISTORY)
            assert len(session.session_id) == 32
            # The id is the caller's: the server opened the session under it.
            assert client.session(session.session_id).session_id == session.session_id
            before = [session.decide(f) for f in frames[:6]]
            assert not any(d.resumed for d in before)

            proc.kill()
            proc.wait()
            # Nothing listens for a while: the next frame waits (UNAVAILABLE, retried),
            # then finds a server that has never heard of the session (NOT_FOUND).
            started: list[Any] = []
            later = threading.Timer(0.5, lambda: started.append(
                serve(grpc=addresses[0], http=addresses[1])[0]))
            later.start()
            t0 = time.monotonic()
            resumed = session.decide(frames[6])
            later.join()
            restarted = started[0]
            assert time.monotonic() - t0 >= 0.4
            assert resumed.resumed and session.recreated == 1
            # The new server holds the replayed frames and the new one.
            assert client.session(session.session_id).frames == HISTORY + 1
            after = [session.decide(f) for f in frames[7:]]
            # Resumed until as many frames were decided as were replayed.
            assert [d.resumed for d in after] == [True] * (HISTORY - 1) + [False] * (
                len(after) - HISTORY + 1)
            session.close()
            with pytest.raises(NotFound):
                client.session(session.session_id)
    finally:
        for p in (proc, restarted):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()


@pytest.mark.asyncio
async def test_an_async_session_resumes_after_its_server_restarts() -> None:
    request, frames = read_recording(RECORDING)
    proc, addresses = serve()
    restarted = None
    try:
        async with AsyncGrpcClient(addresses[0]) as client:
            session = await AsyncResumingSession.open(client, request, history=HISTORY)
            for f in frames[:6]:
                assert not (await session.decide(f)).resumed
            proc.kill()
            proc.wait()
            restarted = serve(grpc=addresses[0], http=addresses[1])[0]
            assert (await session.decide(frames[6])).resumed
            assert session.recreated == 1
            assert (await client.session(session.session_id)).frames == HISTORY + 1
            await session.close()
            with pytest.raises(NotFound):
                await client.session(session.session_id)
    finally:
        for p in (proc, restarted):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()


@pytest.mark.parametrize("name,make", clients(), ids=[n for n, _ in clients()])
def test_a_chosen_id_in_use_is_refused_not_adopted(
        name: str, make: Callable[[tuple[str, str]], Any], server: tuple[str, str]) -> None:
    request, _ = read_recording(RECORDING)
    taken = new_session_id()
    with make((server[0], server[1].removeprefix("http://"))) as client:
        assert client.create_session({**request, "session_id": taken}).session_id == taken
        with pytest.raises(AlreadyExists) as e:
            ResumingSession(client, {**request, "session_id": taken})
        assert e.value.code == "already_exists"
        client.close_session(taken)


@pytest.fixture
def fresh() -> Iterator[tuple[str, str]]:
    """(gRPC, REST) addresses of a server of the test's own, whose sessions no other test
    shares: admission counts a client's sessions."""
    proc, addresses = serve()
    yield addresses
    if proc.poll() is None:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("name,make", clients(), ids=[n for n, _ in clients()])
def test_a_recreation_refused_at_capacity_is_tried_again(
        name: str, make: Callable[[tuple[str, str]], Any], fresh: tuple[str, str]) -> None:
    request, frames = read_recording(RECORDING)
    with make(fresh) as client:
        session = ResumingSession(client, request, history=HISTORY)
        for f in frames[:2]:
            session.decide(f)
        # The session is gone, and its client holds as many sessions as a client may
        # before any is answered (16): the re-creation is refused at capacity.
        client.close_session(session.session_id)
        waiting = [client.create_session({**request, "session_id": new_session_id()})
                   for _ in range(16)]
        with pytest.raises(ResourceExhausted, match="at capacity"):
            client.create_session({**request, "session_id": new_session_id()})
        # Half a second on they are closed, and there is room again.
        later = threading.Timer(0.5, lambda: [client.close_session(s.session_id)
                                              for s in waiting])
        later.start()
        t0 = time.monotonic()
        resumed = session.decide(frames[2])
        later.join()
        # Tried again after the server's Retry-After (1 s), not at once.
        assert time.monotonic() - t0 >= 1.0
        assert resumed.resumed and session.recreated == 1
        session.close()


@pytest.mark.asyncio
async def test_an_async_recreation_refused_at_capacity_is_tried_again(
        fresh: tuple[str, str]) -> None:
    request, frames = read_recording(RECORDING)
    async with AsyncGrpcClient(fresh[0]) as client:
        session = await AsyncResumingSession.open(client, request, history=HISTORY)
        for f in frames[:2]:
            await session.decide(f)
        await client.close_session(session.session_id)
        waiting = [await client.create_session({**request, "session_id": new_session_id()})
                   for _ in range(16)]

        async def room_later() -> None:
            await asyncio.sleep(0.5)
            for s in waiting:
                await client.close_session(s.session_id)
        t0 = time.monotonic()
        resumed, _ = await asyncio.gather(session.decide(frames[2]), room_later())
        assert time.monotonic() - t0 >= 1.0
        assert resumed.resumed and session.recreated == 1
        await session.close()
