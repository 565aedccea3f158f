#!/usr/bin/env bash
# README first command:  bash scripts/run_demo.sh [args for scripts/run_mission.py...]
# Sets up (idempotent), sources the environment, runs the mission. Until scripts/run_mission.py
# exists it says what exists so far and starts the two nodes briefly.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

bash scripts/setup.sh
# shellcheck disable=SC1091
source scripts/env.sh

if [ -f scripts/run_mission.py ]; then
    exec python scripts/run_mission.py "$@"
fi

echo "[demo] scripts/run_mission.py does not exist yet: the full mission is not written."
echo "[demo] What exists so far:"
ros2 pkg executables 2>/dev/null | grep "^apc_" | sed 's/^/[demo]   ros2 run /' || true
ls scripts/*.py 2>/dev/null | sed 's/^/[demo]   /' || true
echo "[demo] starting sim_node and apc_node for ${APC_DEMO_SECONDS:-5} s ..."
ros2 run apc_sim sim_node & sim_pid=$!
ros2 run apc_controller apc_node & apc_pid=$!
sleep "${APC_DEMO_SECONDS:-5}"
kill -INT "$sim_pid" "$apc_pid" 2>/dev/null || true
rc=0
wait "$sim_pid" || rc=$?
wait "$apc_pid" || rc=$?
echo "[demo] both nodes stopped (exit status $rc)"
exit "$rc"
