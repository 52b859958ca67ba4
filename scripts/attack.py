#!/usr/bin/env python3
"""The adversarial suite, long form: attacks a running `rowguard serve` the way issue 21
describes, beside a victim client, and prints what the victim saw and the server's RSS.

Usage: scripts/attack.py PID http://127.0.0.1:8080 ATTACKER_TOKEN VICTIM_TOKEN [SECONDS]

Start the server with two clients (a clients file `attacker:TOKEN` / `victim:TOKEN`).
Standard library only. Phases, each `SECONDS` long (default 20):

  idle       the victim alone: a default POMCP session at 1 Hz, health probed at 10 Hz
  cpu        30 attacker sessions at the worst settings allowed, each sending frames
  flood      half-open REST connections (up to the descriptor limit), then the victim
  ids        one attacker session sending 256 new object ids a frame at 20 Hz
  after      the attack over: RSS sampled until it settles (at most 60 s)

For each phase: the victim's p50/p99 and missed deadlines (degraded answers), health p99,
and the server's peak RSS.
"""
import json
import resource
import socket
import sys
import threading
import time
import urllib.error
import urllib.request


def rss_mib(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def call(base, method, path, token, body=None, timeout=30):
    req = urllib.request.Request(
        base + path,
        method=method,
        data=None if body is None else json.dumps(body).encode(),
        headers={"content-type": "application/json", "authorization": f"Bearer {token}"},
    )
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            body = r.read()
            is_json = r.headers.get("content-type", "").startswith("application/json")
            return r.status, json.loads(body) if is_json and body else None
    except urllib.error.HTTPError as e:
        return e.code, None
    except OSError:
        return 0, None


CONTEXT = {"control": "all_way_stop", "ego_approach": "south", "ego_route": "straight"}


def frame(t, ids=None):
    objects = [{"id": i, "class": "car", "x": 25.0 - (i % 50) * 0.2, "y": 1.75, "vx": -4.0, "vy": 0.0}
               for i in (ids if ids is not None else [7])]
    return {"timestamp_s": t, "ego": {"x": 1.75, "y": -30.0 + 0.5 * (t % 40), "speed": 4.0},
            "objects": {"objects": objects}}


def pct(values, q):
    if not values:
        return float("nan")
    v = sorted(values)
    return v[min(len(v) - 1, int(len(v) * q))]


class Phase:
    """The victim at 1 Hz and a health probe at 10 Hz for `seconds`, with RSS sampled."""

    def __init__(self, pid, base, victim, seconds):
        self.pid, self.base, self.victim, self.seconds = pid, base, victim, seconds

    def run(self, name):
        status, info = call(self.base, "POST", "/v1/sessions", self.victim,
                            {"planner": "pomcp", "context": CONTEXT})
        sid = info["session_id"] if status == 201 else None
        latencies, missed, failed, health, peak = [], 0, 0, [], rss_mib(self.pid)
        end = time.time() + self.seconds
        t = 0.0

        def probe():
            while time.time() < end:
                t0 = time.time()
                call(self.base, "GET", "/healthz", self.victim, timeout=10)
                health.append((time.time() - t0) * 1e3)
                time.sleep(0.1)

        prober = threading.Thread(target=probe)
        prober.start()
        while time.time() < end:
            t += 1.0
            t0 = time.time()
            s, d = call(self.base, "POST", f"/v1/sessions/{sid}/frames", self.victim, frame(t))
            if s == 200:
                latencies.append((time.time() - t0) * 1e3)
                missed += bool(d["degraded"])
            else:
                failed += 1
            peak = max(peak, rss_mib(self.pid))
            time.sleep(max(0.0, 1.0 - (time.time() - t0)))
        prober.join()
        if sid:
            call(self.base, "DELETE", f"/v1/sessions/{sid}", self.victim)
        print(f"{name:6} victim p50 {pct(latencies, 0.5):6.1f} ms p99 {pct(latencies, 0.99):6.1f} ms "
              f"missed {missed}/{len(latencies)} failed {failed}; health p99 {pct(health, 0.99):6.1f} ms "
              f"({len(health)} probes); peak RSS {peak:.0f} MiB", flush=True)
        return pct(latencies, 0.99)


def cpu_attack(base, token, stop):
    heavy = {"simulations": 100000, "max_depth": 100, "particles": 20000, "deadline_ms": 1000}
    sessions = []
    for _ in range(30):
        s, info = call(base, "POST", "/v1/sessions", token,
                       {"planner": "pomcp", "settings": heavy, "context": CONTEXT})
        if s == 201:
            sessions.append(info["session_id"])

    def hammer(sid):
        t = 0.0
        while not stop.is_set():
            t += 1.0
            call(base, "POST", f"/v1/sessions/{sid}/frames", token, frame(t), timeout=60)

    threads = [threading.Thread(target=hammer, args=(s,)) for s in sessions]
    for th in threads:
        th.start()
    return threads, sessions


def flood(base, count):
    host, port = base.split("//")[1].split(":")
    held = []
    for _ in range(count):
        try:
            s = socket.create_connection((host, int(port)), timeout=5)
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
            held.append(s)
        except OSError:
            break
    return held


def id_stream(base, token, stop):
    s, info = call(base, "POST", "/v1/sessions", token, {"planner": "fsm", "context": CONTEXT})
    sid = info["session_id"]

    def send():
        k, t = 0, 0.0
        while not stop.is_set():
            t += 0.05
            call(base, "POST", f"/v1/sessions/{sid}/frames", token,
                 frame(t, ids=range(k * 256, k * 256 + 256)))
            k += 1
            time.sleep(0.05)

    th = threading.Thread(target=send)
    th.start()
    return th, sid


def main():
    pid, base = int(sys.argv[1]), sys.argv[2].rstrip("/")
    attacker, victim = sys.argv[3], sys.argv[4]
    seconds = float(sys.argv[5]) if len(sys.argv) > 5 else 20.0
    phase = Phase(pid, base, victim, seconds)
    idle_rss = rss_mib(pid)
    print(f"idle RSS {idle_rss:.0f} MiB", flush=True)
    alone = phase.run("idle")

    stop = threading.Event()
    threads, sessions = cpu_attack(base, attacker, stop)
    attacked = phase.run("cpu")
    stop.set()
    for th in threads:
        th.join()
    for s in sessions:
        call(base, "DELETE", f"/v1/sessions/{s}", attacker)
    print(f"cpu    victim p99 under attack / alone: {attacked / alone:.2f}", flush=True)

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    held = flood(base, hard - 200)
    print(f"flood  {len(held)} half-open connections held", flush=True)
    phase.run("flood")
    for s in held:
        s.close()

    stop = threading.Event()
    th, sid = id_stream(base, attacker, stop)
    phase.run("ids")
    stop.set()
    th.join()
    call(base, "DELETE", f"/v1/sessions/{sid}", attacker)

    start = time.time()
    samples = []
    while time.time() - start < 60:
        samples.append(rss_mib(pid))
        if len(samples) > 5 and max(samples[-5:]) - min(samples[-5:]) < 1:
            break
        time.sleep(1)
    print(f"after  RSS {samples[-1]:.0f} MiB {time.time() - start:.0f} s after the attacks "
          f"({samples[-1] / idle_rss:.2f} x idle {idle_rss:.0f} MiB)", flush=True)


if __name__ == "__main__":
    main()
