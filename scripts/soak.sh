#!/usr/bin/env bash
# A bounded soak test on loopback: starts `rowguard serve`, measures its capacity with the
# load client (closed loop, CONCURRENCY sessions, 20 s), then runs at 80 % of it for
# SECONDS (default 600) with a timeline point every 30 s: latency, throughput, errors and
# the server's resident memory. Stops by itself; fails if a session fails or if the
# server's memory grows by more than GROWTH_MIB (default 32) from the first point to the
# last. Writes target/soak/{capacity,soak}.json.
#
#   scripts/soak.sh [SECONDS] [PLANNERS]       e.g. scripts/soak.sh 600 fsm,qmdp,pomcp,despot
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-600}"
planners="${2:-fsm,qmdp,pomcp,despot}"
concurrency="${CONCURRENCY:-16}"
growth="${GROWTH_MIB:-32}"
out=target/soak
mkdir -p "$out"
cargo build --release --quiet --bin rowguard
cargo build --release --quiet -p rowguard-load --bin rowguard-load

target/release/rowguard serve --grpc-addr 127.0.0.1:0 --http-addr 127.0.0.1:0 \
  2> "$out/server.log" &
server=$!
trap 'kill -TERM $server 2>/dev/null || true' EXIT
for _ in $(seq 1 600); do
  grep -q "warm-up done" "$out/server.log" && break
  sleep 0.1
done
grpc=$(grep -o 'grpc_addr=[^ ]*' "$out/server.log" | head -1 | cut -d= -f2)
echo "server pid $server on $grpc"

target/release/rowguard-load --target "http://$grpc" --planner "$planners" \
  --concurrency "$concurrency" --duration 20 --no-progress --json "$out/capacity.json" >/dev/null
capacity=$(python3 -c "import json;print(json.load(open('$out/capacity.json'))['decisions_per_s'])")
rate=$(python3 -c "print(round(0.8*$capacity, 1))")
echo "capacity $capacity decisions/s; soaking at $rate for $seconds s"

target/release/rowguard-load --target "http://$grpc" --planner "$planners" \
  --concurrency "$concurrency" --rate "$rate" --duration "$seconds" --timeline-s 30 \
  --server-pid "$server" --no-progress --json "$out/soak.json" >/dev/null

python3 - "$out/soak.json" "$growth" "$capacity" <<'PY'
import json, sys
report, growth, capacity = json.load(open(sys.argv[1])), float(sys.argv[2]), float(sys.argv[3])
points = report["timeline"]
print(f"| t (s) | decisions/s | p50 (ms) | p99 (ms) | max (ms) | errors | server RSS (MiB) |")
print(f"|---|---|---|---|---|---|---|")
for p in points:
    l = p["latency_ms"]
    print(f"| {p['t_s']:.0f} | {p['decisions_per_s']:.0f} | {l['p50']:.2f} | {l['p99']:.2f} | "
          f"{l['max']:.1f} | {p['errors']} | {p['server_rss_mib']:.1f} |")
rss = [p["server_rss_mib"] for p in points]
grew = rss[-1] - rss[0]
print(f"\ncapacity {capacity:.0f}/s; soak {report['decisions']} decisions at "
      f"{report['decisions_per_s']:.0f}/s, p50 {report['latency_ms']['p50']:.2f} ms, "
      f"p99 {report['latency_ms']['p99']:.2f} ms, max {report['latency_ms']['max']:.1f} ms, "
      f"{report['deadline_misses']} deadline misses, errors {report['errors']}; "
      f"RSS {rss[0]:.1f} -> {rss[-1]:.1f} MiB (peak {max(rss):.1f}), growth {grew:+.1f} MiB "
      f"against a bound of {growth:.0f}")
ok = not report["errors"] and grew <= growth
sys.exit(0 if ok else 1)
PY
