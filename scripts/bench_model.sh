#!/usr/bin/env bash
# Benchmarks the model terms (FK + TCP Jacobian + M + g) and, in the same run, the Pinocchio
# baseline through its Python bindings; prints p50/p99 of both and their ratio.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/setup.sh
ours="$(cargo bench --locked --bench model 2>/dev/null | tee /dev/stderr | grep '^fk+J+M+g')"
base="$("$VENV_PY" scripts/bench_pinocchio.py | tee /dev/stderr)"
p50() { sed -E 's/.*p50 +([0-9.]+) ns.*/\1/' <<<"$1"; }
awk -v a="$(p50 "$ours")" -v b="$(p50 "$base")" 'BEGIN { printf "ratio (pinocchio-python p50 / ours p50): %.1fx\n", b / a }'
