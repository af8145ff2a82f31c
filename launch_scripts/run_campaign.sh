#!/usr/bin/env bash
# The main job (installs everything into .venv first); offline Monte Carlo map until the DDS campaign lands.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/launch_scripts/setup_env.sh"
cd "$ROOT"
exec sstp mc-map --out runs/mc-map "$@"
