#!/usr/bin/env bash
# The service's capacity on one core (docs/PERFORMANCE.md): the server pinned to core 0,
# the load client to core 1, 16 sessions per planner (or SESSIONS), an 8 s run after a 2 s
# pass of 16 sessions that builds the planner's cached contexts. Prints the client's
# summary line per planner and keeps its table and JSON in OUT.
# Usage: scripts/load_pinned.sh [SERVER_BIN] [OUT] [PLANNERS] [SESSIONS]
set -euo pipefail
server=${1:-target/release/rowguard}
out=${2:-out/load-pinned}
planners=${3:-fsm,qmdp,pomcp,despot}
sessions=${4:-16}
load=target/release/rowguard-load
grpc=127.0.0.1:50061
http=127.0.0.1:8061
mkdir -p "$out"
for p in ${planners//,/ }; do
  taskset -c 0 "$server" serve --warm-up false --grpc-addr "$grpc" --http-addr "$http" \
    > "$out/server-$p.log" 2>&1 &
  pid=$!
  trap 'kill $pid 2> /dev/null || true' EXIT
  for _ in $(seq 100); do
    curl -sf "http://$http/readyz" > /dev/null && break
    sleep 0.2
  done
  taskset -c 1 "$load" --target "http://$grpc" --planner "$p" --concurrency 16 --duration 2 \
    > /dev/null
  taskset -c 1 "$load" --target "http://$grpc" --planner "$p" --concurrency "$sessions" --duration 8 \
    --json "$out/$p.json" > "$out/$p.txt"
  kill "$pid"
  wait "$pid" 2> /dev/null || true
  echo "$p: $(head -1 "$out/$p.txt")"
done
