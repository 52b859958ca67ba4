"""`ResumingSession` against a real server that is killed and restarted on the same ports:
the session is gone (UNAVAILABLE while nothing listens, then NOT_FOUND), and the caller
gets a decision, marked resumed, from a session re-created with the same id and its
last frames replayed. Over both transports."""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

import pytest

from conftest import RECORDING, serve
from rowguard_client import (AlreadyExists, AsyncGrpcClient, AsyncResumingSession,
                             GrpcClient, NotFound, RestClient, ResumingSession,
                             new_session_id, read_recording)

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
