#!/usr/bin/env bash
# The main job (README): builds the release CLI; replays the recorded real Panda trajectory
# through the model (RNEA + Gaz friction), printing the per-joint torque residual; then runs the
# paper's experiment 1 (0.75 kg rotor, 3 impacts at each of 20/25/30 N, pre-configuration switched
# on at t = 40 s) in closed loop against the built-in rigid-body simulator with a table, printing
# each impact's peak force and peak joint torques.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
command -v cargo >/dev/null 2>&1 || { echo "main: cargo not found: install a Rust toolchain (rustup) first" >&2; exit 1; }
cargo build --release --locked -p preimpact --bin preimpact
BIN="$ROOT/target/release/preimpact"
echo "== replay-dynamics data/recording.csv (real Panda, Gaz et al. 2019)"
"$BIN" replay-dynamics data/recording.csv
echo "== paper experiment 1 in the built-in simulator (examples/paper_experiment_1.json)"
"$BIN" simulate --scenario examples/paper_experiment_1.json --duration 82
