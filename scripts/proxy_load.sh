#!/usr/bin/env bash
# What the proxy costs: rowguard-load against one replica directly and through nginx
# running deploy/proxy/nginx.conf (every upstream entry pointed at that same replica, so
# that only the hop differs), over gRPC and REST, unpaced and at a fixed rate.
# Usage: scripts/proxy_load.sh [SECONDS per run] [OUT dir]   (docs/PERFORMANCE.md)
# Needs target/release/{rowguard,rowguard-load} (cargo build --release --workspace) and
# nginx (Debian's package).
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-15}
out=${2:-target/proxy-load}
mkdir -p "$out/nginx"
nginx=$(command -v nginx || echo /usr/sbin/nginx)
G=25051 H=28081 PG=25061 PH=28091

target/release/rowguard serve --grpc-addr 127.0.0.1:$G --http-addr 127.0.0.1:$H \
  >"$out/replica.log" 2>&1 &
replica=$!
sed -e "s/rowguard-[123]:50051/127.0.0.1:$G/; s/rowguard-[123]:8080/127.0.0.1:$H/" \
    -e "s/listen 50051/listen 127.0.0.1:$PG/; s/listen 8080/listen 127.0.0.1:$PH/" \
    deploy/proxy/nginx.conf >"$out/nginx/nginx.conf"
"$nginx" -p "$out/nginx" -c "$PWD/$out/nginx/nginx.conf" -g 'daemon off;' 2>"$out/nginx.log" &
proxy=$!
trap 'kill -TERM $proxy $replica 2>/dev/null || true' EXIT
until curl -sf "http://127.0.0.1:$H/readyz" >/dev/null; do sleep 0.2; done
until curl -sf "http://127.0.0.1:$PH/readyz" >/dev/null; do sleep 0.2; done

run() { # name transport port rate
  local rate=()
  [ "$4" != "-" ] && rate=(--rate "$4")
  target/release/rowguard-load --target "http://127.0.0.1:$3" --transport "$2" \
    --planner fsm --concurrency 16 --duration "$secs" --no-progress "${rate[@]}" \
    --json "$out/$1.json" >/dev/null
  python3 - "$out/$1.json" "$1" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
l = r["latency_ms"]
print(f"| {sys.argv[2]} | {r['decisions']} | {r['decisions_per_s']:.0f} | {l['p50']:.3f} | {l['p99']:.3f} | {sum(r['errors'].values())} |")
PY
}
echo "| run | decisions | decisions/s | p50 (ms) | p99 (ms) | failed sessions |"
echo "|---|---|---|---|---|---|"
for t in grpc rest; do
  port=$G; pport=$PG
  [ $t = rest ] && port=$H && pport=$PH
  run "$t-direct" $t $port -
  run "$t-proxy" $t $pport -
  run "$t-direct-400hz" $t $port 400
  run "$t-proxy-400hz" $t $pport 400
done
