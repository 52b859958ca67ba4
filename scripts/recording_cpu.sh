#!/usr/bin/env bash
# The recorder's share of the server's CPU (docs/PERFORMANCE.md, "Recording's cost"): the
# server pinned to core 0 with a recording directory, rowguard-load pinned to core 1, 16
# recorded sessions (`--record`, frames at RATE per second of scenario time: 1 gives the
# suite's 16-frame sessions, 10 a perception stack's pace and 160) of each planner for
# SECONDS; the CPU time (utime + stime,
# /proc/PID/task/*/stat) of the writer thread `rowguard-recorder` and of the whole server
# over each run, per decision. On a saturated core the throughput recording costs is the
# writer's share.
# Usage: scripts/recording_cpu.sh [OUT] [SECONDS] [RATE]
set -euo pipefail
out=${1:-out/recording-cpu}
seconds=${2:-8}
rate=${3:-1}
. "$(dirname "$0")/recording_server.sh"
start_recording_server 21151 21180
# Clock ticks of the writer thread and of the server: "writer total".
ticks() {
  python3 - "$server" <<'EOF'
import pathlib, sys
writer = total = 0
for task in pathlib.Path(f"/proc/{sys.argv[1]}/task").iterdir():
    try:
        stat = (task / "stat").read_text()
        name = (task / "comm").read_text().strip()
    except OSError:
        continue  # a thread that ended
    fields = stat[stat.rindex(")") + 2:].split()
    t = int(fields[11]) + int(fields[12])  # utime, stime
    total += t
    writer += t if name.startswith("rowguard-record") else 0
print(writer, total)
EOF
}
hz=$(getconf CLK_TCK)
printf 'planner decisions writer_us_per_decision server_us_per_decision writer_share\n'
for planner in fsm qmdp pomcp despot; do
  read -r w0 t0 < <(ticks)
  json="$out/$planner.json"
  taskset -c 1 target/release/rowguard-load --target http://127.0.0.1:21151 --planner "$planner" \
    --concurrency 16 --duration "$seconds" --no-progress --record --frame-rate "$rate" --json "$json" >/dev/null
  read -r w1 t1 < <(ticks)
  python3 -c 'import json, sys
r = json.load(open(sys.argv[1]))
assert not r.get("errors"), r["errors"]
n = r["decisions"]; hz = int(sys.argv[3]); w = int(sys.argv[4]); t = int(sys.argv[5])
print(sys.argv[2], n, round(w / hz / n * 1e6), round(t / hz / n * 1e6), f"{100 * w / t:.1f}%")' \
    "$json" "$planner" "$hz" "$((w1 - w0))" "$((t1 - t0))"
done
du -sh "$out/recordings"
