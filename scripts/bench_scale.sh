#!/usr/bin/env bash
# One bridge serving 1, 2, 4, 8 robots through a zenoh router, each against its own MuJoCo node (README,
# "Deployments"; scripts/bench_scale.py says what it prints). Builds the release bridge (zenoh's release build
# takes 10–16 min the first time) and the FMU. Arguments go to scripts/bench_scale.py (--robots, --steps,
# --direct, --json).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/setup.sh
cargo build --release --locked -p preimpact-bridge --bin preimpact-bridge
cargo xtask fmu
exec "$VENV_PY" scripts/bench_scale.py "$@"
