#!/usr/bin/env bash
# The long fuzz runs (not CI; CI runs the smoke in fuzz-entry/tests/corpus.rs): every cargo-fuzz
# target of fuzz/ for SECONDS each (default 120), with libFuzzer on the nightly toolchain. The
# corpus is kept in fuzz/corpus/TARGET between runs (not in git); a crash is copied to
# fuzz/regressions/TARGET/, which the CI smoke then runs for ever. Prints per target the
# executions, their rate and the corpus size; exits 1 if any target crashed.
#
#   scripts/fuzz.sh [SECONDS] [TARGET ...]
#
# FUZZ_RUNS=N stops each target after N executions instead (SECONDS is then its time cap);
# FUZZ_SANITIZER=none builds without AddressSanitizer (default `address`): the fuzzed decoders
# are safe Rust, which ASan has nothing to find in, and run 2-10x faster without it (panics,
# aborts, timeouts and the 2 GiB memory limit are caught either way).
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-120}"
shift || true
if ! [[ "$secs" =~ ^[1-9][0-9]*$ ]]; then
    echo "fuzz: SECONDS must be a whole number above 0, got '$secs'" >&2
    exit 2
fi
if ! command -v cargo-fuzz >/dev/null; then
    cargo install cargo-fuzz --locked
fi
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    for f in fuzz/fuzz_targets/*.rs; do targets+=("$(basename "$f" .rs)"); done
fi
# the smoke's seeds (valid inputs of each format) start every corpus
FUZZ_WRITE_SEEDS="$PWD/fuzz/corpus" cargo test -q -p fuzz-entry --test corpus seeds_are_written_out_when_asked
logs="$(mktemp -d)"
crashed=0
printf '%-16s %14s %10s %8s  %s\n' target executions exec/s corpus result
for t in "${targets[@]}"; do
    mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
    result=ok
    runs=()
    if [ -n "${FUZZ_RUNS:-}" ]; then runs=(-runs="$FUZZ_RUNS"); fi
    # built first, so the rate is the fuzzing's alone
    (cd fuzz && cargo +nightly fuzz build -s "${FUZZ_SANITIZER:-address}" "$t") > "$logs/$t.build.log" 2>&1
    started=$(date +%s)
    # 2 GiB: a decoder that wants more for any input is a finding too
    if ! (cd fuzz && cargo +nightly fuzz run -s "${FUZZ_SANITIZER:-address}" "$t" "corpus/$t" -- "${runs[@]}" \
        -max_total_time="$secs" -rss_limit_mb=2048 -print_final_stats=1 \
        -artifact_prefix="artifacts/$t/") > "$logs/$t.log" 2>&1; then
        result="CRASH (log: $logs/$t.log)"
        crashed=1
        mkdir -p "fuzz/regressions/$t"
        cp fuzz/artifacts/"$t"/* "fuzz/regressions/$t/" 2>/dev/null || true
    fi
    execs=$(grep -o 'stat::number_of_executed_units: [0-9]*' "$logs/$t.log" | tail -1 | awk '{print $2}')
    took=$(( $(date +%s) - started ))
    rate=$(( ${execs:-0} / (took > 0 ? took : 1) ))
    printf '%-16s %14s %10s %8s  %s\n' "$t" "${execs:-?}" "$rate" "$(ls "fuzz/corpus/$t" | wc -l)" "$result"
done
exit "$crashed"
