#!/usr/bin/env bash
# Installs what the project needs on a fresh machine; safe to re-run (it only does what is missing).
#   bash scripts/setup.sh          Rust toolchain check + Python venv (.venv) from requirements.txt
# Sourced by scripts/test.sh and scripts/main.sh; sets VENV_PY.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

need_apt=()
command -v cc >/dev/null 2>&1 || need_apt+=(gcc)
# The deployment tests: network namespaces (ip netns) and the test certificates (scripts/make_certs.sh).
command -v ip >/dev/null 2>&1 || need_apt+=(iproute2)
command -v openssl >/dev/null 2>&1 || need_apt+=(openssl)
# libclang for bindgen: the `fmi` crate (rust-fmi), the FMU's second importer in the tests.
ls /usr/lib/llvm-*/lib/libclang.so* /usr/lib/x86_64-linux-gnu/libclang*.so* >/dev/null 2>&1 || need_apt+=(libclang-dev)
command -v cargo >/dev/null 2>&1 || { echo "setup: cargo not found: install a Rust toolchain (rustup) first" >&2; exit 1; }
PY="${PYTHON:-}"
if [ -z "$PY" ]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PY="$cand"; break
    fi
  done
fi
if [ -z "$PY" ]; then
  need_apt+=(python3.11 python3.11-venv)
  PY=python3.11
elif ! "$PY" -c 'import venv, ensurepip' >/dev/null 2>&1; then
  need_apt+=(python3.11-venv)
fi
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: apt-get install ${need_apt[*]}"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}"
fi

VENV="$ROOT/.venv"
STAMP="$VENV/.requirements.sha256"
want="$(sha256sum "$ROOT/requirements.txt" | cut -d' ' -f1)"
if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$STAMP" 2>/dev/null)" != "$want" ]; then
  echo "setup: creating $VENV from requirements.txt (pinned)"
  rm -rf "$VENV"
  "$PY" -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-input -r "$ROOT/requirements.txt"
  echo "$want" > "$STAMP"
fi
# The simulator nodes of the bridge (bridge/python), editable, without dependencies (all pinned above).
if ! "$VENV/bin/python" -c 'import preimpact_nodes' >/dev/null 2>&1; then
  echo "setup: installing bridge/python (preimpact_nodes) into $VENV"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-input --no-deps \
    --no-build-isolation -e "$ROOT/bridge/python"
fi
VENV_PY="$VENV/bin/python"
export VENV_PY
