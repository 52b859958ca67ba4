#!/usr/bin/env bash
# Instructions the belief update executes, counted by valgrind's callgrind: a measure of
# a change to the hot path that, unlike a time, does not move with the machine's load
# (docs/PERFORMANCE.md). Runs 20 FSM scenarios of seed 7 under callgrind (about 20 s) and
# prints the program's total and the inclusive count of the particle filter's update (the
# figure to compare: the total varies by up to 0.4 % between runs of one binary, as the
# suite's threads share the work differently; the update by under 0.05 %).
# Usage: scripts/belief_instructions.sh [BIN] [OUT]
set -euo pipefail
bin=${1:-target/release/rowguard}
out=${2:-out/belief-instructions}
mkdir -p "$out"
valgrind --tool=callgrind --callgrind-out-file="$out/callgrind.out" \
  "$bin" suite --seed 7 --scenarios 20 --planners fsm --out "$out/suite" --no-figures \
  > /dev/null 2> "$out/valgrind.log"
grep "I   refs" "$out/valgrind.log" | sed 's/.*I   refs: */total /'
callgrind_annotate --inclusive=yes "$out/callgrind.out" 2> /dev/null \
  | grep -E "^ *[0-9,]+ .*ParticleFilter<S>::update \[" \
  | sed -E 's/^ *([0-9,]+) .*/ParticleFilter::update \1/'
