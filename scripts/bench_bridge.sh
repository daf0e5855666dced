#!/usr/bin/env bash
# Bridge benchmarks (README, "Bridge figures"): codec cost, plain zenoh ping-pong vs the lock-step round trip
# through preimpact-bridge + PreImpact.fmu for each zenoh configuration variant, and the closed-loop MuJoCo
# real-time factor. Builds the release bridge (zenoh's release build takes 10–16 min the first time), the
# pong baseline and the FMU. Arguments go to scripts/bench_bridge.py (--steps, --repeat, --variants, --json).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/setup.sh
cargo build --release --locked -p preimpact-bridge --bin preimpact-bridge --example pong
cargo xtask fmu
exec "$VENV_PY" scripts/bench_bridge.py "$@"
