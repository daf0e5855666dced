#!/usr/bin/env bash
# Runs every test of the project (the README's test command; .ci/run calls exactly this).
# Installs what it needs first (scripts/setup.sh). Builds each Cargo profile once: dev for the
# tests and the CLI the Python oracle tests call; release for the FMU binary only (cargo xtask
# fmu); clippy's check pass.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
source scripts/setup.sh

step() { printf '\n==> %s\n' "$*"; }

step "format and lints (Rust)"
cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
step "API docs (rustdoc: every intra-doc link resolves, no stray HTML)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

step "format, lints and types (Python)"
"$ROOT/.venv/bin/ruff" format --check scripts tests/python bridge/python
"$ROOT/.venv/bin/ruff" check scripts tests/python bridge/python
"$ROOT/.venv/bin/mypy" scripts tests/python bridge/python

step "package the FMUs (target/fmu/PreImpact.fmu, PreImpact-fmi3.fmu)"
cargo xtask fmu

step "Rust tests"
cargo build --workspace --locked --all-targets
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --workspace --locked --no-fail-fast
else
  cargo test --workspace --locked --no-fail-fast
fi
cargo test --workspace --locked --doc

step "Python tests (Pinocchio, MuJoCo, Drake oracles; the FMUs under fmpy, ctypes and MuJoCo; the bridge and its nodes)"
PREIMPACT_BIN="$ROOT/target/debug/preimpact" PREIMPACT_BRIDGE_BIN="$ROOT/target/debug/preimpact-bridge" \
  "$ROOT/.venv/bin/python" -m pytest tests/python -q -p no:cacheprovider
