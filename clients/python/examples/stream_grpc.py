#!/usr/bin/env python3
"""Opens a session over gRPC, streams a recorded scenario on one Drive stream, and prints
the decisions.

    python examples/stream_grpc.py [--target 127.0.0.1:50051] [examples/paper60-scenario0.jsonl]
"""
import argparse
import pathlib

from rowguard_client import GrpcClient, read_recording

HERE = pathlib.Path(__file__).resolve().parent


def run(target, recording):
    request, frames = read_recording(recording)
    with GrpcClient(target) as client:
        session = client.create_session(request)
        decisions = list(client.drive(session.session_id, frames))
        client.close_session(session.session_id)
    return session.session_id, decisions


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--target", default="127.0.0.1:50051")
    p.add_argument("recording", nargs="?", default=str(HERE / "paper60-scenario0.jsonl"))
    args = p.parse_args()
    session_id, decisions = run(args.target, args.recording)
    print(f"session {session_id}")
    for d in decisions:
        flag = " (degraded)" if d.degraded else ""
        print(f"frame {d.frame_index:3d}: {d.action:5s} confidence {d.confidence:.2f}{flag}  {d.reason}")


if __name__ == "__main__":
    main()
