#!/usr/bin/env bash
# README first command:  bash scripts/run_demo.sh [args for scripts/run_mission.py...]
# Sets up (idempotent), sources the environment, runs the mission (scripts/run_mission.py).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

bash scripts/setup.sh
# shellcheck disable=SC1091
source scripts/env.sh
exec python scripts/run_mission.py "$@"
