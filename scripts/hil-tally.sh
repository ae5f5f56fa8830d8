#!/usr/bin/env bash
# Runs the HIL scenarios of the test suite N times each (`hil run --can shm`, release build, as
# tests/tests/hil_scenarios.rs runs them) and prints the tally: per scenario the runs whose
# verdicts all passed, and every failed verdict with how often it failed. Not part of CI (about
# 35 s a run, N × 6 runs); issue 22 asks for 10 of 10 on this machine.
#
#   scripts/hil-tally.sh [N] [SCENARIO ...]
#
# N: 10; scenarios: the suite's six runs (its coverage grid, a file the test writes, aside).
# Each run's run.mcap is deleted after it is judged unless KEEP_RECORDINGS is set.
#
# Exit status 0 only when every run of every scenario passed.
set -euo pipefail
cd "$(dirname "$0")/.."
n="${1:-10}"
shift || true
if ! [[ "$n" =~ ^[1-9][0-9]*$ ]]; then
    echo "hil-tally: N must be a whole number above 0, got '$n'" >&2
    exit 2
fi
# name|arguments of `hil run` (the suite's runs: tests/tests/hil_scenarios.rs)
all=(
    "multi-object|--scenario multi-object"
    "no-hazard|--scenario no-hazard"
    "digs-varied|--scenario digs-varied"
    "worker-at-bucket|--scenario worker-at-bucket"
    "kill-safety-core|--scenario single-object --duration 9 --kill-safety-at 4"
    "materials|--scenario materials"
)
runs=()
if [ $# -gt 0 ]; then
    for s in "$@"; do
        found=""
        for r in "${all[@]}"; do
            [ "${r%%|*}" = "$s" ] && found="$r"
        done
        [ -n "$found" ] || { echo "hil-tally: unknown scenario '$s' (one of: ${all[*]%%|*})" >&2; exit 2; }
        runs+=("$found")
    done
else
    runs=("${all[@]}")
fi
cargo build --release --workspace --bins
export PATH="$PWD/target/release:$PATH"
out="runs/tally-$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$out"
for k in $(seq 1 "$n"); do
    for r in "${runs[@]}"; do
        name="${r%%|*}"
        # shellcheck disable=SC2086
        if hil run --can shm --out "$out/$name-$k" ${r#*|} > "$out/$name-$k.log" 2>&1; then
            echo "run $k/$n $name: pass"
        else
            echo "run $k/$n $name: FAIL (see $out/$name-$k.log)"
        fi
        # a run's recording is 0.1-0.7 GB: kept only when asked for (its report stays)
        [ -n "${KEEP_RECORDINGS:-}" ] || rm -f "$out/$name-$k/run.mcap"

    done
done
python3 - "$out" "$n" "${runs[@]%%|*}" <<'EOF'
import json, sys, collections, os
out, n, names = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
ok_all = True
print(f"\ntally over {n} runs each ({out}):")
for name in names:
    passed, failed = 0, collections.Counter()
    for k in range(1, n + 1):
        path = os.path.join(out, f"{name}-{k}", "report.json")
        try:
            verdicts = json.load(open(path))["verdicts"]
        except (OSError, ValueError, KeyError) as e:
            failed[f"no report ({e.__class__.__name__})"] += 1
            continue
        bad = [v["name"] for v in verdicts if v["outcome"] == "fail"]
        passed += not bad
        failed.update(bad)
    ok_all &= passed == n
    print(f"  {name:<20} {passed:>3} of {n} passed")
    for verdict, times in failed.most_common():
        print(f"      {times} x {verdict}")
sys.exit(0 if ok_all else 1)
EOF
