#!/usr/bin/env bash
# The main job (README): builds the release CLI; replays the recorded real Panda trajectory
# through the model (RNEA + Gaz friction), printing the per-joint torque residual; then runs the
# paper's experiment 1 (0.75 kg rotor, 3 impacts at each of 20/25/30 N, pre-configuration switched
# on at t = 40 s) in closed loop against the built-in rigid-body simulator with a table, printing
# each impact's peak force and peak joint torques; then the same controller as PreImpact.fmu through
# preimpact-bridge (Zenoh, lock-step) against the MuJoCo node with one impact, and against the replay
# node streaming the real recording (examples/bridge_*.json), printing the loops' statistics.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
command -v cargo >/dev/null 2>&1 || { echo "main: cargo not found: install a Rust toolchain (rustup) first" >&2; exit 1; }
source scripts/setup.sh  # the venv, and libclang for the bridge's FMU importer (bindgen)
cargo build --release --locked -p preimpact --bin preimpact
# The bridge in the dev profile: its dependencies (zenoh) are optimised there too (Cargo.toml), and the
# test command builds the same profile, so zenoh is built once per machine.
cargo build --locked -p preimpact-bridge --bin preimpact-bridge
cargo xtask fmu
BIN="$ROOT/target/release/preimpact"
echo "== replay-dynamics data/recording.csv (real Panda, Gaz et al. 2019)"
"$BIN" replay-dynamics data/recording.csv
echo "== paper experiment 1 in the built-in simulator (examples/paper_experiment_1.json)"
"$BIN" simulate --scenario examples/paper_experiment_1.json --duration 82
echo "== PreImpact.fmu through preimpact-bridge against the MuJoCo node (examples/bridge_mujoco_impact.json)"
export PREIMPACT_BRIDGE_BIN="$ROOT/target/debug/preimpact-bridge"
"$VENV_PY" -m preimpact_nodes.launch --run-file examples/bridge_mujoco_impact.json --node mujoco_node \
  --out results/bridge/mujoco
echo "== the real recording through preimpact-bridge (replay node, examples/bridge_replay.json)"
"$VENV_PY" -m preimpact_nodes.launch --run-file examples/bridge_replay.json --node replay_node \
  --node-arg=--recording=data/recording.csv --node-arg=--preimpact-bin="$BIN" --out results/bridge/replay
