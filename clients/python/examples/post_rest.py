#!/usr/bin/env python3
"""Opens a session over REST, posts a recorded scenario frame by frame, and prints the
decisions. Standard library only (plus this package).

    python examples/post_rest.py [--base http://127.0.0.1:8080] [examples/paper60-scenario0.jsonl]
"""
import argparse
import pathlib

from rowguard_client import RestClient, read_recording

HERE = pathlib.Path(__file__).resolve().parent


def run(base, recording):
    request, frames = read_recording(recording)
    with RestClient(base) as client:
        session = client.create_session(request)
        decisions = [client.decide(session.session_id, f) for f in frames]
        client.close_session(session.session_id)
    return session.session_id, decisions


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", default="http://127.0.0.1:8080")
    p.add_argument("recording", nargs="?", default=str(HERE / "paper60-scenario0.jsonl"))
    args = p.parse_args()
    session_id, decisions = run(args.base, args.recording)
    print(f"session {session_id}")
    for d in decisions:
        flag = " (degraded)" if d.degraded else ""
        print(f"frame {d.frame_index:3d}: {d.action:5s} confidence {d.confidence:.2f}{flag}  {d.reason}")


if __name__ == "__main__":
    main()
