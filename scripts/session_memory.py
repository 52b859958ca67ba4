#!/usr/bin/env python3
"""Measures the resident memory an idle session costs a running `rowguard serve`.

Usage: scripts/session_memory.py PID http://127.0.0.1:8080 [SESSIONS] [PLANNER]

Opens SESSIONS sessions (default 1000), sends each three frames so that its belief and
planner state exist, leaves them idle, and prints the growth of the server's VmRSS per
session. Standard library only.
"""
import json
import sys
import urllib.request


def rss_kib(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def post(url, body):
    req = urllib.request.Request(
        url, data=json.dumps(body).encode(), headers={"content-type": "application/json"}
    )
    with urllib.request.urlopen(req) as r:
        return json.load(r)


def main():
    pid, base = int(sys.argv[1]), sys.argv[2].rstrip("/")
    n = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
    planner = sys.argv[4] if len(sys.argv) > 4 else "pomcp"
    create = {
        "planner": planner,
        "context": {"control": "all_way_stop", "ego_approach": "south", "ego_route": "straight"},
    }
    # Warm the allocator and any lazily built state with a few sessions first.
    for _ in range(20):
        post(f"{base}/v1/sessions", create)
    before = rss_kib(pid)
    for i in range(n):
        sid = post(f"{base}/v1/sessions", dict(create, settings={"seed": i}))["session_id"]
        for t in range(3):
            frame = {
                "timestamp_s": float(t),
                "ego": {"x": 1.75, "y": -30.0 + 4.0 * t, "speed": 4.0},
                "objects": {"objects": [
                    {"id": 1, "class": "vehicle", "x": 25.0 - 4.0 * t, "y": 1.75, "vx": -4.0}
                ]},
            }
            post(f"{base}/v1/sessions/{sid}/frames", frame)
    after = rss_kib(pid)
    per = (after - before) / n
    print(json.dumps({"planner": planner, "sessions": n, "rss_before_kib": before,
                      "rss_after_kib": after, "kib_per_session": round(per, 1)}))


if __name__ == "__main__":
    main()
