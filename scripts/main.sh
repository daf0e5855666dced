#!/usr/bin/env bash
# The main job (README): builds the release CLI and replays the recorded real Panda trajectory
# through the model (RNEA + Gaz friction), printing the per-joint torque residual, then prints the
# model terms at the recording's first pose. Later issues make this the paper's experiment.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
command -v cargo >/dev/null 2>&1 || { echo "main: cargo not found: install a Rust toolchain (rustup) first" >&2; exit 1; }
cargo build --release --locked -p preimpact --bin preimpact
BIN="$ROOT/target/release/preimpact"
echo "== replay-dynamics data/recording.csv (real Panda, Gaz et al. 2019)"
"$BIN" replay-dynamics data/recording.csv
echo "== model at the recording's first pose, 1.5 kg rotor at the TCP"
"$BIN" model --q=-0.9584,0.5622,-1.4576,-2.2141,-2.5711,3.0661,-0.164597 \
  --payload-mass 1.5 --payload-com 0,0,0.05
