#!/usr/bin/env bash
# Instructions of one worst-case safety-core step (64 tracks x 64 detections, JPDA fallback),
# counted by valgrind's callgrind: deterministic for the same binary and inputs.
set -euo pipefail
cd "$(dirname "$0")/../.."
command -v valgrind >/dev/null || { echo "valgrind not found: apt-get install valgrind" >&2; exit 2; }
# the binary cargo names (older builds of the bench with other features leave more step-* files)
bin=$(cargo bench -p safety-core --bench step --no-run 2>&1 | grep -o 'target/release/deps/step-[0-9a-f]*' | head -n 1)
[ -x "$bin" ] || { echo "could not find the step bench binary in cargo's output" >&2; exit 2; }
out=$(mktemp -d)
valgrind --tool=callgrind --callgrind-out-file="$out/cg.out" --collect-atstart=no \
    --toggle-collect='step::worst_case_step' "$bin" callgrind >/dev/null 2>"$out/log"
total=$(grep -E '^(summary|totals):' "$out/cg.out" | head -n 1 | awk '{print $2}')
echo "instructions in worst_case_step (51 calls: 50 warm-up + 1): $total"
echo "per step: $((total / 51))"
rm -rf "$out"
