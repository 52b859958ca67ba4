#!/usr/bin/env bash
# Instructions a session's decisions execute, counted by valgrind's callgrind: a measure
# of a change to the hot path that, unlike a time, does not move with the machine's load
# (docs/PERFORMANCE.md). Runs SCENARIOS scenarios of seed 7 under PLANNER in callgrind and
# prints the program's total and the inclusive counts of a whole decision
# (SessionPipeline::step), its belief update (ParticleFilter::update) and its plan. The
# total varies by up to 0.4 % between runs of one binary, as the suite's threads share the
# work differently; the decision's parts by up to 0.1 % between two builds of one source.
# The FSM's plan prints no line: callgrind lists it only as a call.
# Usage: scripts/decision_instructions.sh [BIN] [OUT] [PLANNER] [SCENARIOS]
set -euo pipefail
bin=${1:-target/release/rowguard}
out=${2:-out/decision-instructions}
planner=${3:-fsm}
scenarios=${4:-20}
mkdir -p "$out"
valgrind --tool=callgrind --callgrind-out-file="$out/callgrind.out" \
  "$bin" suite --seed 7 --scenarios "$scenarios" --planners "$planner" --out "$out/suite" \
  --no-figures > /dev/null 2> "$out/valgrind.log"
grep "I   refs" "$out/valgrind.log" | sed 's/.*I   refs: */total /'
callgrind_annotate --inclusive=yes "$out/callgrind.out" 2> /dev/null \
  | grep -E "^ *[0-9,]+ .*(SessionPipeline::step|ParticleFilter<S>::update|Planner<M>>::plan) \[" \
  | sed -E 's/^ *([0-9,]+) .*(SessionPipeline::step|ParticleFilter<S>::update|Planner<M>>::plan) \[.*/\2 \1/'
