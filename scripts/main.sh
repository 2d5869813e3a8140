#!/usr/bin/env bash
# The main job end to end: the paper's two studies through the ROS node graph, into a fresh folder.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/venv.sh"
mkdir -p "$root/runs"
out="$root/runs/study-$(date +%Y%m%d-%H%M%S)"
"$root/.venv/bin/excavator" study --out "$out" "$@"
