"""`rowguard-ros2bag`: play a ROS 2 bag through a rowguard server, or write a synthetic
bag from a rowguard recording.

    rowguard-ros2bag play BAG --junction J.yaml --target HOST:PORT --out DIR
    rowguard-ros2bag synth RECORDING.jsonl --junction J.yaml --out BAG
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

from rowguard_client import GrpcClient, RowguardError, read_recording

from . import config
from .bag import BagError, read_frames
from .mapping import MappingError
from .messages import PREDICTED_OBJECTS, TRACKED_OBJECTS
from .play import play, write_csv, write_mcap
from .synth import write_bag


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rowguard-ros2bag", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("play", help="drive a session with a bag's frames")
    run.add_argument("bag", type=pathlib.Path, help="the bag's folder (MCAP or sqlite3)")
    run.add_argument("--junction", type=pathlib.Path, required=True,
                     help="the junction file (YAML: origin, context, ...)")
    run.add_argument("--target", default="127.0.0.1:50051", help="the server's gRPC address")
    run.add_argument("--token", help="bearer token, if the server wants one")
    run.add_argument("--out", type=pathlib.Path, required=True,
                     help="folder for decisions.csv and decisions.mcap")
    run.add_argument("--pointcloud", action="store_true",
                     help="send the point cloud (for the service to fuse) instead of objects")
    run.add_argument("--record", action="store_true",
                     help="ask the server to record the session too (serve --record-dir)")
    syn = sub.add_parser("synth", help="write a bag from a rowguard recording")
    syn.add_argument("recording", type=pathlib.Path, help="`rowguard record` JSON lines")
    syn.add_argument("--junction", type=pathlib.Path, required=True)
    syn.add_argument("--out", type=pathlib.Path, required=True, help="the new bag's folder")
    syn.add_argument("--objects", choices=["tracked", "predicted"], default="tracked")
    syn.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    return p


def run(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    junction = config.load(args.junction)
    if args.command == "synth":
        _, recorded = read_recording(args.recording)
        kind = TRACKED_OBJECTS if args.objects == "tracked" else PREDICTED_OBJECTS
        n = write_bag(args.out, recorded, junction, objects_type=kind, storage=args.storage)
        print(f"{n} frames written to {args.out}")
        return 0
    frames = read_frames(args.bag, junction, use_pointcloud=args.pointcloud)
    request = junction.session_request()
    if args.record:
        request["settings"] = {**(request.get("settings") or {}), "record": True}
    args.out.mkdir(parents=True, exist_ok=True)
    with GrpcClient(args.target, token=args.token) as client:
        played = play(client, frames, request)
    write_csv(args.out / "decisions.csv", played)
    write_mcap(args.out / "decisions.mcap", played)
    counts: dict[str, int] = {}
    for d in played.decisions:
        counts[d.action] = counts.get(d.action, 0) + 1
    print(json.dumps({"session_id": played.session_id, "frames": len(frames.frames),
                      "objects_topic": frames.objects_topic, "objects_type": frames.objects_type,
                      "odometry_topic": frames.odometry_topic,
                      "skipped": dict(frames.skipped), "actions": counts}))
    return 0


def main() -> None:
    try:
        sys.exit(run(sys.argv[1:]))
    except (config.ConfigError, BagError, MappingError, RowguardError, OSError) as e:
        print(f"rowguard-ros2bag: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
