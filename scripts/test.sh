#!/usr/bin/env bash
# The whole test suite (pure model, ROS process-level tests, CLI, bench smoke run).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/venv.sh"
cd "$root"
exec "$root/.venv/bin/python" -m pytest -n 2 --dist loadgroup -p no:cacheprovider "$@"
