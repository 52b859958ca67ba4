"""A session recorded by the server is an MCAP file that the standard Python reader
(`mcap`, with `mcap-protobuf-support` for the protobuf channels) decodes in full."""
from __future__ import annotations

import json
import pathlib
import time
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from conftest import RECORDING, serve, stop
from rowguard_client import GrpcClient, read_recording

TOPICS = {"/rowguard/session", "/rowguard/frame", "/rowguard/decision", "/rowguard/step",
          "/rowguard/event", "/rowguard/scene"}


def finished(directory: pathlib.Path) -> pathlib.Path:
    """The one recording in `directory`, once the server has written its summary."""
    until = time.monotonic() + 10
    while True:
        files = list(directory.glob("*.mcap"))
        if files:
            with open(files[0], "rb") as f:
                try:
                    if make_reader(f).get_summary() is not None:
                        return files[0]
                except McapError:
                    pass  # still being written: no footer yet
        assert time.monotonic() < until, "the recording was not finished"
        time.sleep(0.05)


def test_every_channel_of_a_recording_decodes(tmp_path: pathlib.Path) -> None:
    proc, (grpc_addr, _) = serve("--record-dir", str(tmp_path))
    try:
        request, frames = read_recording(RECORDING)
        request["settings"] = dict(request.get("settings") or {}, record=True, backlog="queue")
        with GrpcClient(grpc_addr) as client:
            session = client.create_session(request)
            assert session.settings.record
            answers = [client.decide(session.session_id, f) for f in frames]
            # A retry of the last frame is answered as it was, and recorded as an event.
            again = client.decide(session.session_id, frames[-1])
            assert again.frame_index == answers[-1].frame_index
            client.close_session(session.session_id)
        path = finished(tmp_path)
    finally:
        stop(proc)
    decoded: dict[str, list[Any]] = {t: [] for t in TOPICS}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        assert {c.topic for c in summary.channels.values()} == TOPICS
        for schema, channel, message, proto in reader.iter_decoded_messages(
                topics=["/rowguard/frame", "/rowguard/decision", "/rowguard/step",
                        "/rowguard/scene"]):
            assert channel.message_encoding == "protobuf" and schema is not None
            decoded[channel.topic].append(proto)
        for _, channel, message in reader.iter_messages(
                topics=["/rowguard/session", "/rowguard/event"]):
            assert channel.message_encoding == "json"
            decoded[channel.topic].append(json.loads(message.data))
    assert all(decoded[t] for t in TOPICS), {t: len(v) for t, v in decoded.items()}
    (header,) = decoded["/rowguard/session"]
    assert header["format"] == "rowguard-recording/2"
    assert header["session_id"] == session.session_id and header["planner"] == "qmdp"
    assert [f.timestamp_s for f in decoded["/rowguard/frame"]] == \
        [f["timestamp_s"] for f in frames]
    recorded = decoded["/rowguard/decision"]
    assert len(recorded) == len(answers) + 1
    assert [d.frame_index for d in recorded[:-1]] == [a.frame_index for a in answers]
    assert [d.confidence for d in recorded[:-1]] == [a.confidence for a in answers]
    assert [s.frame_index for s in decoded["/rowguard/step"]] == \
        [a.frame_index for a in answers]
    assert all(s.belief.particles > 0 for s in decoded["/rowguard/step"])
    assert {"kind": "retried", "timestamp_s": frames[-1]["timestamp_s"]} in \
        decoded["/rowguard/event"]
    with open(path, "rb") as f:
        metadata = list(make_reader(f).iter_metadata())
    assert [(m.name, m.metadata["complete"]) for m in metadata] == \
        [("rowguard.recording", "true")]
    # One foxglove.SceneUpdate per answer, the junction in the first, each answer as text.
    scenes = decoded["/rowguard/scene"]
    assert len(scenes) == len(recorded)
    assert any(e.id == "junction" and e.lines for e in scenes[0].entities)
    said = [next(e for e in s.entities if e.id == "decision").texts[0].text for s in scenes]
    # What decided each answer, as its explanation says it (the reason ends with the same).
    assert all(d.explanation.text and d.reason.endswith(d.explanation.text) for d in recorded)
    assert all(any(d.explanation.text in text for text in said) for d in recorded)
