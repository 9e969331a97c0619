# Sourced by the launch scripts: make the repository ready to run on a fresh machine.
#   - .venv (Python 3.11) with sim_bridge, training and reemc_tools installed editable with
#     their pinned dependencies (created once, and again when reemc_tools imports from
#     elsewhere, e.g. a venv made before it moved out of launch_scripts/; REEMC_SKIP_SETUP=1
#     skips)
#   - target/release/policy_node (cargo build --release -p policy_node; a no-op when fresh;
#     REEMC_SKIP_BUILD=1 skips)
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${REEMC_VENV:-$REPO/.venv}"
PY="$VENV/bin/python"

_reemc_log() { printf '[setup] %s\n' "$*" >&2; }

if [[ "${REEMC_SKIP_SETUP:-0}" != 1 ]]; then
  if [[ ! -x "$PY" ]]; then
    BASE_PY="${PYTHON:-}"
    if [[ -z "$BASE_PY" ]]; then
      for c in python3.11 python3; do
        if command -v "$c" >/dev/null && "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
          BASE_PY="$c"; break
        fi
      done
    fi
    [[ -n "$BASE_PY" ]] || { echo "need Python 3.11 (set PYTHON=...)" >&2; exit 1; }
    _reemc_log "creating $VENV with $BASE_PY"
    "$BASE_PY" -m venv "$VENV"
    "$PY" -m pip install -q --upgrade "pip>=24"
  fi
  # reemc_tools must import from this checkout's reemc_tools/ (-P: not from the current folder,
  # where a folder of that name would import as a namespace package)
  if ! "$PY" -P -c 'import pathlib, sys, sim_bridge, reemc_train, reemc_tools, rosbags, pytest, mcap_ros2
sys.exit(pathlib.Path(reemc_tools.__file__ or "").resolve() != pathlib.Path(sys.argv[1]).resolve())' \
      "$REPO/reemc_tools/reemc_tools/__init__.py" 2>/dev/null; then
    _reemc_log "installing sim_bridge, training, reemc_tools (editable, pinned deps) into $VENV"
    PIPLOG="$VENV/pip-install.log"
    if ! "$PY" -m pip install -e "$REPO/sim_bridge[test,record]" -e "$REPO/training[dev]" \
        -e "$REPO/reemc_tools[test]" >"$PIPLOG" 2>&1; then
      tail -n 40 "$PIPLOG" >&2
      echo "pip install failed (full log: $PIPLOG)" >&2
      exit 1
    fi
  fi
fi
if [[ "${REEMC_SKIP_BUILD:-0}" != 1 ]]; then
  command -v cargo >/dev/null || { echo "need Rust (cargo) to build policy_node" >&2; exit 1; }
  _reemc_log "cargo build --release -p policy_node"
  (cd "$REPO" && nice -n "${REEMC_NICE:-0}" cargo build --release -q -p policy_node)
fi
export POLICY_NODE_BIN="${POLICY_NODE_BIN:-$REPO/target/release/policy_node}"
