"""The live scene of `serve --foxglove-addr`: a WebSocket client speaking the Foxglove
protocol (`foxglove.sdk.v1`, with the `websockets` package) reads the advertised
channel, subscribes, and decodes scene updates of the session it follows with the schema
the server advertised."""
from __future__ import annotations

import asyncio
import base64
import json
import socket
import struct
from typing import Any

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.asyncio.client import connect

from conftest import RECORDING, serve, stop
from rowguard_client import AsyncGrpcClient, read_recording


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def scene_class(channel: dict[str, Any]) -> Any:
    """The protobuf class of `channel`'s messages, from the schema it advertised."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


@pytest.mark.asyncio
async def test_a_viewer_reads_the_advertised_scene_of_the_followed_session() -> None:
    port = free_port()
    proc, (grpc_addr, _) = serve("--foxglove-addr", f"127.0.0.1:{port}")
    try:
        async with connect(f"ws://127.0.0.1:{port}",
                           subprotocols=["foxglove.sdk.v1"]) as ws:  # type: ignore[list-item]
            channel = None
            while channel is None:
                op = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if op["op"] == "advertise":
                    channel = next(c for c in op["channels"] if c["topic"] == "/rowguard/scene")
            assert channel["encoding"] == "protobuf"
            assert channel["schemaName"] == "foxglove.SceneUpdate"
            SceneUpdate = scene_class(channel)
            await ws.send(json.dumps({"op": "subscribe",
                                      "subscriptions": [{"id": 7, "channelId": channel["id"]}]}))
            request, frames = read_recording(RECORDING)
            request["settings"] = dict(request.get("settings") or {}, backlog="queue")
            async with AsyncGrpcClient(grpc_addr) as client:
                session = await client.create_session(request)
                # The subscription may land after the first frames: drive until one comes.
                updates: list[Any] = []
                for f in frames:
                    await client.decide(session.session_id, f)
                    try:
                        while True:
                            data = await asyncio.wait_for(ws.recv(), 0.05)
                            if isinstance(data, bytes) and data[0] == 0x01:
                                (sub,) = struct.unpack_from("<I", data, 1)
                                assert sub == 7
                                updates.append(SceneUpdate.FromString(data[13:]))
                    except TimeoutError:
                        pass
                    if len(updates) >= 3:
                        break
    finally:
        stop(proc)
    assert updates, "no scene update arrived"
    update = updates[-1]
    ids = {e.id for e in update.entities}
    assert {"junction", "ego", "road_users", "decision"} <= ids, ids
    junction = next(e for e in update.entities if e.id == "junction")
    assert len(junction.lines) >= 8 and all(e.frame_id == "junction" for e in update.entities)
    said = next(e for e in update.entities if e.id == "decision")
    assert any(word in said.texts[0].text for word in ("STOP", "YIELD", "GO"))
    ego = next(e for e in update.entities if e.id == "ego")
    assert ego.cubes and ego.cubes[0].size.x == pytest.approx(4.5)
