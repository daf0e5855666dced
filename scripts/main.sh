#!/usr/bin/env bash
# The main job (README): the paper's experiments 1 and 2 (0.75 kg and 1.5 kg rotor; per phase, without and
# with pre-configuration, three sequences of three impacts at 20/25/30 N) in MuJoCo, through preimpact-bridge
# (Zenoh, lock-step) and PreImpact.fmu, each after a calibration in the same scene whose identified restitution
# and force⇄impulse map go to the FMU as parameters; writes results/<experiment>/summary.json, summary.md and
# figure.png, and results/gains_check/ (the paper's gains tried first). Then the real Panda recording through
# the model (RNEA + Gaz friction) and through the bridge (replay node).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
command -v cargo >/dev/null 2>&1 || { echo "main: cargo not found: install a Rust toolchain (rustup) first" >&2; exit 1; }
source scripts/setup.sh  # the venv, and libclang for the bridge's FMU importer (bindgen)
echo "== building the CLI, the bridge and the FMU"
cargo build --release --locked -p preimpact --bin preimpact
# The bridge in the dev profile: its dependencies (zenoh) are optimised there too (Cargo.toml), and the
# test command builds the same profile, so zenoh is built once per machine.
cargo build --locked -p preimpact-bridge --bin preimpact-bridge
cargo xtask fmu
BIN="$ROOT/target/release/preimpact"
export PREIMPACT_BIN="$BIN" PREIMPACT_BRIDGE_BIN="$ROOT/target/debug/preimpact-bridge"
echo "== the paper's experiments in MuJoCo through preimpact-bridge and PreImpact.fmu (results/)"
"$VENV_PY" -m preimpact_nodes.experiment run --out results
echo "== replay-dynamics data/recording.csv (real Panda, Gaz et al. 2019)"
"$BIN" replay-dynamics data/recording.csv
echo "== the real recording through preimpact-bridge (replay node, examples/bridge_replay.json)"
"$VENV_PY" -m preimpact_nodes.launch --run-file examples/bridge_replay.json --node replay_node \
  --node-arg=--recording=data/recording.csv --node-arg=--preimpact-bin="$BIN" --out results/bridge/replay
