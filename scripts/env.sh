# Source me (bash):  source scripts/env.sh     (after bash scripts/setup.sh)
#
# - activates <repo>/.venv (a link to the keyed venv made by scripts/setup.sh)
# - sources ros_ws/install/setup.bash (with set +u: colcon's scripts use unbound variables)
# - AMENT_PREFIX_PATH gets the venv prefix (rosidl typesupports and the wheels' packages live there)
# - ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless already set (set SUBNET for two machines)
# - RMW_IMPLEMENTATION=rmw_fastrtps_cpp (the only RMW shipped in the PyPI wheels)
# - PYTHONPATH gets the repo root and the ament_python package sources
# Exports APC_REPO_ROOT and APC_VENV.

_apc_src="${BASH_SOURCE[0]:-$0}"
_apc_dir="${_apc_src%/*}"
[ "$_apc_dir" = "$_apc_src" ] && _apc_dir=.
APC_REPO_ROOT="$(cd "$_apc_dir/.." && pwd)"
export APC_REPO_ROOT
unset _apc_src _apc_dir

if [ ! -x "$APC_REPO_ROOT/.venv/bin/python" ] || [ ! -f "$APC_REPO_ROOT/ros_ws/install/setup.bash" ]; then
    echo "[env] $APC_REPO_ROOT is not set up yet: run 'bash scripts/setup.sh' first" >&2
    return 1 2>/dev/null || exit 1
fi

_apc_opts="$-"
set +eu

# shellcheck disable=SC1091
. "$APC_REPO_ROOT/.venv/bin/activate"
APC_VENV="$(cd "$APC_REPO_ROOT/.venv/" && pwd -P)"
export APC_VENV
# shellcheck disable=SC1091
. "$APC_REPO_ROOT/ros_ws/install/setup.bash"

case ":${AMENT_PREFIX_PATH:-}:" in
    *":$APC_VENV:"*|*":$APC_REPO_ROOT/.venv:"*) ;;
    *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$APC_VENV" ;;
esac
case ":${CMAKE_PREFIX_PATH:-}:" in
    *":$APC_VENV:"*) ;;
    *) export CMAKE_PREFIX_PATH="${CMAKE_PREFIX_PATH:+$CMAKE_PREFIX_PATH:}$APC_VENV" ;;
esac

if [ -z "${ROS_AUTOMATIC_DISCOVERY_RANGE+x}" ]; then
    export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
fi
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp

for _apc_p in "$APC_REPO_ROOT/ros_ws/src/apc_controller" "$APC_REPO_ROOT/ros_ws/src/apc_sim" "$APC_REPO_ROOT/ros_ws/src/apc_common" "$APC_REPO_ROOT"; do
    case ":${PYTHONPATH:-}:" in
        *":$_apc_p:"*) ;;
        *) export PYTHONPATH="$_apc_p${PYTHONPATH:+:$PYTHONPATH}" ;;
    esac
done
unset _apc_p

case "$_apc_opts" in *e*) set -e ;; esac
case "$_apc_opts" in *u*) set -u ;; esac
unset _apc_opts
