#!/usr/bin/env bash
# Recording's cost in decision throughput at 16 sessions (docs/PERFORMANCE.md, "Recording"):
# the server pinned to core 0 with a recording directory, rowguard-load pinned to core 1,
# each planner without and with --record (settings.record on every session), interleaved,
# REPS times, frames at RATE per second of scenario time (1: the suite's 16-frame sessions,
# 10: a perception stack's pace). Admission at capacity is off so that no session is
# refused mid-run.
# Usage: scripts/recording_cost.sh [OUT] [REPS] [SECONDS] [RATE]
set -euo pipefail
out=${1:-out/recording-cost}
reps=${2:-3}
seconds=${3:-8}
rate=${4:-1}
. "$(dirname "$0")/recording_server.sh"
start_recording_server 21051 21080
printf 'planner recorded rep decisions/s p50_ms p99_ms misses\n'
for rep in $(seq 1 "$reps"); do
  for planner in fsm qmdp pomcp despot; do
    for record in no yes; do
      flag=""; [ "$record" = yes ] && flag="--record"
      json="$out/$planner-$record-$rep.json"
      taskset -c 1 target/release/rowguard-load --target http://127.0.0.1:21051 --planner "$planner" \
        --concurrency 16 --duration "$seconds" --no-progress $flag --frame-rate "$rate" --json "$json" >/dev/null
      python3 -c 'import json, sys
r = json.load(open(sys.argv[1]))
assert not r.get("errors"), r["errors"]
print(*sys.argv[2:], round(r["decisions_per_s"]), r["latency_ms"]["p50"], r["latency_ms"]["p99"], r["deadline_misses"])' \
        "$json" "$planner" "$record" "$rep"
    done
  done
done
du -sh "$out/recordings"
