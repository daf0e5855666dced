#!/usr/bin/env bash
# Benchmarks the whole control step (`cargo bench --bench controller`) and, in the same run, a
# Python baseline of the same formulation (Pinocchio + ProxQP, scripts/bench_controller_baseline.py);
# prints p50/p99 of both and the ratio of their medians.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/setup.sh
ours="$(cargo bench --locked --bench controller 2>/dev/null | tee /dev/stderr | grep '^controller step')" ||
  { echo "bench_controller: cargo bench printed no 'controller step' line" >&2; exit 1; }
base="$("$VENV_PY" scripts/bench_controller_baseline.py | tee /dev/stderr)"
p50() { sed -E 's/.*p50 +([0-9.]+) µs.*/\1/' <<<"$1"; }
awk -v a="$(p50 "$ours")" -v b="$(p50 "$base")" 'BEGIN {
  if (a !~ /^[0-9.]+$/ || b !~ /^[0-9.]+$/ || a + 0 <= 0) { print "bench_controller: could not read both p50 values" > "/dev/stderr"; exit 1 }
  printf "ratio (python baseline p50 / ours p50): %.1fx\n", b / a }'
