# Sourced by scripts/recording_cost.sh and scripts/recording_cpu.sh: starts the server
# pinned to core 0 with a recording directory under $out (emptied first), on gRPC port $1
# and REST port $2, admission at capacity and the per-session frame-rate limit off (no
# session refused mid-run), warmed up; waits until it is ready. Sets $server (its pid) and
# kills it on exit.
start_recording_server() {
  mkdir -p "$out"
  rm -rf "$out/recordings"
  taskset -c 0 target/release/rowguard serve --grpc-addr "127.0.0.1:$1" --http-addr "127.0.0.1:$2" \
    --warm-up true --admit-below 0 --frame-rate-hz 0 --record-dir "$out/recordings" >"$out/server.log" 2>&1 &
  server=$!
  trap 'kill $server 2>/dev/null || true' EXIT
  until curl -sf "http://127.0.0.1:$2/readyz" >/dev/null; do
    kill -0 "$server" 2>/dev/null || { cat "$out/server.log" >&2; exit 1; }
    sleep 0.5
  done
}
