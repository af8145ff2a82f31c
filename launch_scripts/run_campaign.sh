#!/usr/bin/env bash
# The main job: an SSTP campaign over DDS (NS, PS emulator, recorder and supervisor as separate
# ROS 2 processes), default config/verification2.yaml, into a fresh runs/campaign-<time>/.
# Installs everything into .venv first. Extra arguments go to `sstp campaign`
# (e.g. --config config/verification1_peak_du.yaml, --time-scale 1, --out DIR --resume,
# --live [PORT]: watch it in Foxglove at ws://127.0.0.1:PORT, default 8765).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/launch_scripts/setup_env.sh"
cd "$ROOT"
out=(--out "runs/campaign-$(date +%Y%m%d-%H%M%S)")
for arg in "$@"; do [ "$arg" = "--out" ] && out=(); done
exec sstp campaign "${out[@]}" "$@"
