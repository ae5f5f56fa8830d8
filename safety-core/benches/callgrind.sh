#!/usr/bin/env bash
# Instructions of one worst-case safety-core step (64 tracks x 64 detections, JPDA fallback),
# counted by valgrind's callgrind: deterministic for the same binary and inputs.
set -euo pipefail
cd "$(dirname "$0")/../.."
command -v valgrind >/dev/null || { echo "valgrind not found: apt-get install valgrind" >&2; exit 2; }
cargo bench -p safety-core --bench step --no-run 2>/dev/null
bin=$(ls -t target/release/deps/step-* | grep -v '\.d$' | head -n 1)
out=$(mktemp -d)
valgrind --tool=callgrind --callgrind-out-file="$out/cg.out" --collect-atstart=no \
    --toggle-collect='step::worst_case_step' "$bin" callgrind >/dev/null 2>"$out/log"
total=$(grep -E '^(summary|totals):' "$out/cg.out" | head -n 1 | awk '{print $2}')
echo "instructions in worst_case_step (51 calls: 50 warm-up + 1): $total"
echo "per step: $((total / 51))"
rm -rf "$out"
