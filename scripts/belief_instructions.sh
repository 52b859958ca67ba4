#!/usr/bin/env bash
# Instructions the belief update executes under the FSM, counted by valgrind's callgrind
# (docs/PERFORMANCE.md): scripts/decision_instructions.sh for 20 FSM scenarios of seed 7.
# Its ParticleFilter::update line is the figure to compare.
# Usage: scripts/belief_instructions.sh [BIN] [OUT]
set -euo pipefail
exec "$(dirname "$0")/decision_instructions.sh" "${1:-target/release/rowguard}" \
  "${2:-out/belief-instructions}" fsm 20
