#!/usr/bin/env bash
# Where the recorder's time goes (docs/PERFORMANCE.md, "Recording's cost"): the server
# pinned to core 0 with a recording directory, 16 recorded FSM sessions from rowguard-load
# pinned to core 1 at RATE frames a second, and the writer thread `rowguard-recorder`
# watched for 7 s: MODE perf (`perf record --call-graph dwarf`, then the report by
# inclusive share) or strace (`strace -c`, its system calls counted).
# Usage: scripts/recording_profile.sh [OUT] [MODE] [RATE]
set -euo pipefail
out=${1:-out/recording-profile}
mode=${2:-perf}
rate=${3:-10}
. "$(dirname "$0")/recording_server.sh"
start_recording_server 21251 21280
tid=$(grep -l rowguard-record /proc/"$server"/task/*/comm | head -1 | cut -d/ -f5)
taskset -c 1 target/release/rowguard-load --target http://127.0.0.1:21251 --planner fsm \
  --concurrency 16 --duration 10 --no-progress --record --frame-rate "$rate" >/dev/null &
load=$!
sleep 1
case "$mode" in
  perf)
    perf record -F 1000 --call-graph dwarf,16384 -t "$tid" -o "$out/perf.data" -- sleep 7 >/dev/null 2>&1
    wait "$load"
    perf report -i "$out/perf.data" --children --stdio --percent-limit 2 -g none 2>/dev/null | grep '%'
    ;;
  strace)
    timeout 7 strace -c -p "$tid" -o "$out/strace.txt" || true
    wait "$load"
    cat "$out/strace.txt"
    echo "files: $(ls "$out/recordings" | wc -l)"
    ;;
  *) echo "MODE is perf or strace, got $mode" >&2; exit 2 ;;
esac
