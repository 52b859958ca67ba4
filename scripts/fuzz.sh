#!/usr/bin/env bash
# Seeds the corpus from the suite and runs each fuzz target for SECONDS (default 600)
# on one core, printing libFuzzer's final statistics. Needs cargo-fuzz
# (`cargo install cargo-fuzz`); RUSTC_BOOTSTRAP lets the stable toolchain take the
# sanitizer-coverage flags.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-600}"
shift || true
targets=("${@:-frame_protobuf frame_json}")
cargo run --release --quiet --example fuzz_corpus -- fuzz/corpus
for target in ${targets[@]}; do
  RUSTC_BOOTSTRAP=1 cargo fuzz build -s none -a "$target"
  RUSTC_BOOTSTRAP=1 cargo fuzz run -s none -a "$target" "fuzz/corpus/$target" -- \
    -max_total_time="$seconds" -max_len=65536 -timeout=10 -rss_limit_mb=2048 \
    -print_final_stats=1 2>&1 | tee "fuzz/$target.log" | grep -E '^(stat::|#[0-9]+ +DONE|==|SUMMARY|Done )' || true
  if ls "fuzz/artifacts/$target"/* >/dev/null 2>&1; then
    echo "$target: crashes in fuzz/artifacts/$target" >&2
    exit 1
  fi
done
