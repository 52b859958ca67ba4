#!/usr/bin/env python3
"""Times frames at the largest settings a session may ask for, against a running server.

Usage: scripts/worst_settings.py http://127.0.0.1:8080 [TOKEN]

For each case it opens a session, sends eight frames back to back over REST and prints the
wall time of each (client side) with the server's belief and plan times: a frame answered
at its deadline whose successor is not delayed means the uninterruptible work (belief
update, DESPOT's scenarios) fits the deadline. Standard library only.
"""
import json
import sys
import time
import urllib.error
import urllib.request

BASE = sys.argv[1].rstrip("/")
TOKEN = sys.argv[2] if len(sys.argv) > 2 else None
CONTEXT = {"control": "uncontrolled", "ego_approach": "south", "ego_route": "straight"}


def call(method, path, body=None):
    headers = {"content-type": "application/json"}
    if TOKEN:
        headers["authorization"] = f"Bearer {TOKEN}"
    req = urllib.request.Request(BASE + path, method=method, headers=headers,
                                 data=None if body is None else json.dumps(body).encode())
    try:
        with urllib.request.urlopen(req, timeout=120) as r:
            return r.status, json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"null")


def frame(t):
    return {"timestamp_s": t, "ego": {"x": 1.75, "y": -30.0 + 2 * t, "speed": 4.0},
            "objects": {"objects": [
                {"id": 1, "class": "car", "x": 30.0 - 5 * t, "y": 1.75, "vx": -5.0, "vy": 0.0},
                {"id": 2, "class": "car", "x": -1.75, "y": 35.0 - 4 * t, "vx": 0.0, "vy": -4.0},
                {"id": 3, "class": "car", "x": -40.0 + 6 * t, "y": -1.75, "vx": 6.0, "vy": 0.0}]}}


CASES = [
    ("pomcp", {}),
    ("pomcp", {"particles": 20000}),
    ("qmdp", {"particles": 20000}),
    ("pomcp", {"simulations": 100000, "max_depth": 100, "particles": 20000}),
    ("despot", {"scenarios": 500, "max_depth": 100, "simulations": 100000, "particles": 20000}),
    ("despot", {"scenarios": 500, "max_depth": 100, "simulations": 100000, "deadline_ms": 1000}),
]

for planner, settings in CASES:
    s, info = call("POST", "/v1/sessions", {"planner": planner, "settings": settings, "context": CONTEXT})
    if s != 201:
        print(planner, settings, s, info)
        continue
    sid, rows = info["session_id"], []
    for k in range(8):
        t0 = time.time()
        s, d = call("POST", f"/v1/sessions/{sid}/frames", frame(1.0 + 0.5 * k))
        wall = (time.time() - t0) * 1e3
        tm = d["timings"] if s == 200 else {}
        rows.append(f"{wall:.0f}" + ("*" if s == 200 and d["degraded"] else ""))
    print(f"{planner:6} {json.dumps(settings):90} ms: {' '.join(rows)}  (* deadline fallback)")
    call("DELETE", f"/v1/sessions/{sid}")
