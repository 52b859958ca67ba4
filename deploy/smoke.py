#!/usr/bin/env python3
"""Smoke test of a running rowguard container from the host: grpc.health.v1 reports
SERVING, and one REST frame gets a decision.

    python deploy/smoke.py GRPC_HOST:PORT http://REST_HOST:PORT
"""
import json
import sys
import time
import urllib.request

import grpc


def health(target):
    channel = grpc.insecure_channel(target)
    # grpc.health.v1.HealthCheckRequest{service: ""} is the empty message; the reply's
    # field 1 is the status, SERVING = 1, encoded as b"\\x08\\x01".
    check = channel.unary_unary(
        "/grpc.health.v1.Health/Check",
        request_serializer=lambda _: b"",
        response_deserializer=lambda b: b,
    )
    for _ in range(50):
        try:
            if check(None, timeout=2) == b"\x08\x01":
                return
        except grpc.RpcError:
            pass
        time.sleep(0.2)
    raise SystemExit(f"{target}: health never reported SERVING")


def post(url, body):
    req = urllib.request.Request(url, data=json.dumps(body).encode(),
                                 headers={"content-type": "application/json"})
    with urllib.request.urlopen(req, timeout=10) as r:
        return json.load(r)


def main():
    grpc_target, rest = sys.argv[1], sys.argv[2].rstrip("/")
    health(grpc_target)
    print(f"{grpc_target}: SERVING")
    session = post(f"{rest}/v1/sessions", {
        "planner": "qmdp",
        "context": {"control": "all_way_stop", "ego_approach": "south", "ego_route": "straight"},
    })
    decision = post(f"{rest}/v1/sessions/{session['session_id']}/frames", {
        "timestamp_s": 0.0,
        "ego": {"x": 1.75, "y": -30.0, "speed": 8.0},
        "objects": {"objects": [{"id": 1, "class": "vehicle", "x": 25.0, "y": 1.75, "vx": -8.0}]},
    })
    assert decision["action"] in ("STOP", "YIELD", "GO"), decision
    assert decision["frame_index"] == 0, decision
    print(f"{rest}: {decision['action']} with confidence {decision['confidence']:.2f}")


if __name__ == "__main__":
    main()
