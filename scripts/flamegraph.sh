#!/usr/bin/env bash
# A flame graph of the server under load: the server pinned to core 0, rowguard-load to
# core 1, perf sampling the server's threads with DWARF call graphs.
#
#   scripts/flamegraph.sh [PLANNER] [OUT.svg]      (defaults: fsm, docs/figures/flamegraph-fsm.svg)
#
# Needs perf (Debian's linux-perf) and inferno (`cargo install inferno`).
set -euo pipefail
planner=${1:-fsm}
out=${2:-docs/figures/flamegraph-$planner.svg}
cargo build --release -p rowguard -p rowguard-load
work=$(mktemp -d)
taskset -c 0 target/release/rowguard serve --grpc-addr 127.0.0.1:52151 --http-addr 127.0.0.1:58180 \
  --warm-up false > "$work/serve.log" 2>&1 &
server=$!
trap 'kill $server 2>/dev/null || true; rm -rf "$work"' EXIT
sleep 2
# A first pass builds the sessions' models (QMDP solves its contexts), outside the profile.
taskset -c 1 target/release/rowguard-load --target http://127.0.0.1:52151 --planner "$planner" \
  --concurrency 16 --no-progress > /dev/null
taskset -c 1 target/release/rowguard-load --target http://127.0.0.1:52151 --planner "$planner" \
  --concurrency 16 --duration 12 --no-progress > /dev/null &
load=$!
sleep 1
perf record -F 499 --call-graph dwarf,16384 -p "$server" -o "$work/perf.data" -- sleep 8 2> /dev/null
wait $load
perf script -i "$work/perf.data" 2> /dev/null | inferno-collapse-perf > "$work/folded"
inferno-flamegraph --title "rowguard serve, $planner, 16 sessions, one core" --minwidth 0.25 \
  < "$work/folded" > "$out"
echo "wrote $out"
