#!/usr/bin/env bash
# One idempotent set-up for the APC stack (ROS 2 Jazzy from PyPI wheels).
#
#   bash scripts/setup.sh          # check prerequisites, make/reuse the venv, build ros_ws
#   APC_SETUP_CHECK_ONLY=1 bash scripts/setup.sh   # only check the prerequisites
#
# What it does (each step is skipped when already done):
#   1. checks cmake, make, a C++ compiler and the Python headers; stops at once naming the
#      Debian package to install;
#   2. creates a venv keyed by the sha256 of requirements.lock OUTSIDE the clone:
#        ${APC_VENV_ROOT:-$HOME/.cache/apc-venvs}/<sha256[:16]>-py<X.Y>
#      installs requirements.lock into it (stamp file .apc-install-complete marks a finished
#      install; a venv without it is deleted and redone) and links it as <repo>/.venv;
#   3. rewrites the build-machine include dirs (/opt/python/cp3XX-...) hard-coded in the wheels'
#      share/*/cmake/export_*__rosidl_generator_pyExport.cmake to this interpreter's include dir
#      and numpy.get_include();
#   4. installs the minimal `ros2` shim (scripts/ros2_shim/ros2.py) as $VENV/bin/ros2 when no
#      real ros2cli is importable;
#   5. builds ros_ws with `colcon build --symlink-install` when ros_ws/src changed (stamp:
#      ros_ws/install/.apc-build-stamp).
#
# Environment overrides:
#   APC_PYTHON            interpreter to build the venv from (default: python3.12, see find_python)
#   APC_VENV_ROOT         where keyed venvs live (default: $HOME/.cache/apc-venvs)
#   APC_SETUP_CHECK_ONLY  1: run the prerequisite checks only, then exit
#   APC_FORCE_BUILD       1: rebuild ros_ws even if the stamp matches
#   APC_REQUIREMENTS      the pinned requirements to install instead of requirements.lock (e.g.
#                         requirements-robot.txt: the controller-only install, no torch or MuJoCo)

# Sourced? Run in a child bash so `set -e` and our variables do not leak into the caller.
if [[ "${BASH_SOURCE[0]}" != "$0" ]]; then
    bash "${BASH_SOURCE[0]}" "$@"
    return $?
fi

set -euo pipefail

_here="${BASH_SOURCE[0]%/*}"
[[ "$_here" == "${BASH_SOURCE[0]}" ]] && _here=.
REPO="$(cd "$_here/.." && pwd)"
LOCK="${APC_REQUIREMENTS:-$REPO/requirements.lock}"

say() { printf '[setup] %s\n' "$*"; }
die() { printf '[setup] ERROR: %s\n' "$*" >&2; exit 1; }

# ---------------------------------------------------------------------------------------------
# 1. Prerequisites (bash builtins only until the checks pass, so a bare PATH works).
# ---------------------------------------------------------------------------------------------
runs() { "$@" -c 'import sys' >/dev/null 2>&1; }

find_python() {
    local c
    if [[ -n "${APC_PYTHON:-}" ]]; then
        runs "$APC_PYTHON" && { echo "$APC_PYTHON"; return 0; }
        return 1
    fi
    # `command -v python3.12` can be a pyenv shim that only says "command not found": run it.
    if c="$(command -v python3.12 2>/dev/null)" && runs "$c"; then echo "$c"; return 0; fi
    for c in "$HOME"/.pyenv/versions/3.12*/bin/python3.12 /usr/local/bin/python3.12 /usr/bin/python3.12; do
        [[ -x "$c" ]] && runs "$c" && { echo "$c"; return 0; }
    done
    local v
    for v in 3.11 3.10; do
        if c="$(command -v "python$v" 2>/dev/null)" && runs "$c"; then echo "$c"; return 0; fi
        for c in "$HOME"/.pyenv/versions/$v*/bin/python$v /usr/bin/python$v; do
            [[ -x "$c" ]] && runs "$c" && { echo "$c"; return 0; }
        done
    done
    return 1
}

missing=()
if ! command -v cmake >/dev/null 2>&1; then
    missing+=("cmake not found on PATH -> sudo apt-get install cmake")
fi
if ! command -v make >/dev/null 2>&1; then
    missing+=("make not found on PATH -> sudo apt-get install make")
fi
if ! command -v g++ >/dev/null 2>&1 && ! command -v c++ >/dev/null 2>&1; then
    missing+=("no C++ compiler (g++ or c++) on PATH -> sudo apt-get install g++")
fi

PY=""
if ! PY="$(find_python)"; then
    missing+=("no working python3.12 (nor 3.11/3.10) found -> sudo apt-get install python3.12 python3.12-venv python3.12-dev (Debian 12 has no python3.12 package: use pyenv, 'pyenv install 3.12', or set APC_PYTHON=/path/to/python3.12)")
else
    # One interpreter start: version, include dir, Python.h present?, venv+ensurepip present?
    info="$("$PY" -c 'import sys, sysconfig, os, importlib.util as u
inc = sysconfig.get_paths()["include"]
ok = all(u.find_spec(m) is not None for m in ("venv", "ensurepip"))
print("%d.%d" % sys.version_info[:2], int(os.path.isfile(os.path.join(inc, "Python.h"))), int(ok), inc)' 2>/dev/null || true)"
    read -r PYVER HAVE_H HAVE_VENV PYINC <<<"$info" || true
    if [[ -z "${PYVER:-}" ]]; then
        missing+=("python at $PY does not run properly")
    else
        if [[ "$PYVER" != "3.12" ]]; then
            say "WARNING: python3.12 not found; falling back to $PY (Python $PYVER)."
            say "WARNING: requirements.lock is pinned for Python 3.12; some pins may not exist for $PYVER."
        fi
        if [[ "$HAVE_H" != 1 ]]; then
            missing+=("Python headers missing ($PYINC/Python.h for $PY) -> sudo apt-get install python${PYVER}-dev (python3-dev for the system python); a pyenv python has them unless its install was broken: 'pyenv install --force $PYVER'")
        fi
        if [[ "$HAVE_VENV" != 1 ]]; then
            missing+=("python venv/ensurepip missing for $PY -> sudo apt-get install python${PYVER}-venv (python3-venv)")
        fi
    fi
fi

if (( ${#missing[@]} )); then
    printf '[setup] ERROR: missing prerequisites, nothing was changed:\n' >&2
    for m in "${missing[@]}"; do printf '[setup]   - %s\n' "$m" >&2; done
    exit 1
fi
say "prerequisites OK (cmake, make, C++ compiler, $PY = Python $PYVER with headers)"
if [[ "${APC_SETUP_CHECK_ONLY:-0}" == 1 ]]; then
    exit 0
fi

did_work=0

# ---------------------------------------------------------------------------------------------
# 2. Keyed venv outside the clone.
# ---------------------------------------------------------------------------------------------
[[ -f "$LOCK" ]] || die "requirements file not found: $LOCK"
lock_hash="$(sha256sum "$LOCK" | cut -c1-16)"
VENV_ROOT="${APC_VENV_ROOT:-$HOME/.cache/apc-venvs}"
VENV="$VENV_ROOT/${lock_hash}-py${PYVER}"
STAMP="$VENV/.apc-install-complete"
mkdir -p "$VENV_ROOT"

exec 8>"$VENV.lock"
flock 8   # two set-ups at once (other clones, CI) wait for each other here
if [[ ! -f "$STAMP" ]]; then
    did_work=1
    if [[ -e "$VENV" ]]; then
        say "venv $VENV is incomplete (no stamp): recreating it"
        rm -rf "$VENV"
    fi
    say "creating venv $VENV from $PY"
    "$PY" -m venv "$VENV"
    say "installing ${LOCK##*/} (a few minutes from a cold pip cache; torch is large)"
    "$VENV/bin/python" -m pip install --disable-pip-version-check -q -r "$LOCK"
    printf 'lock_sha256=%s\npython=%s\ndate=%s\n' "$(sha256sum "$LOCK" | cut -d' ' -f1)" "$PY" "$(date -u +%FT%TZ)" >"$STAMP"
fi

# 3. CMake export-path fix for the wheels' rosidl_generator_py export files (idempotent).
fix_files=()
for f in "$VENV"/share/*/cmake/export_*__rosidl_generator_pyExport.cmake; do
    [[ -f "$f" ]] || continue
    grep -q '/opt/python/cp3' "$f" && fix_files+=("$f")
done
if (( ${#fix_files[@]} )); then
    did_work=1
    np_inc="$("$VENV/bin/python" -c 'import numpy; print(numpy.get_include())')"
    py_inc="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
    [[ -f "$py_inc/Python.h" && -d "$np_inc" ]] || die "bad include dirs: '$py_inc' '$np_inc'"
    sed -i -E \
        -e "s#/opt/python/cp3[0-9]+-cp3[0-9]+/lib/python3\.[0-9]+/site-packages/numpy/(_core|core)/include#${np_inc}#g" \
        -e "s#/opt/python/cp3[0-9]+-cp3[0-9]+/include/python3\.[0-9]+#${py_inc}#g" \
        "${fix_files[@]}"
    if grep -l '/opt/python/cp3' "${fix_files[@]}" >/dev/null 2>&1; then
        die "some export files still name /opt/python after the fix: $(grep -l '/opt/python/cp3' "${fix_files[@]}" | tr '\n' ' ')"
    fi
    say "fixed include dirs in ${#fix_files[@]} rosidl_generator_py CMake export files"
fi

# 4. ros2 shim (only when no real ros2cli is importable in the venv).
SHIM_SRC="$REPO/scripts/ros2_shim/ros2.py"
SHIM_DST="$VENV/bin/ros2"
if "$VENV/bin/python" -c 'import ros2cli' >/dev/null 2>&1; then
    if [[ -f "$SHIM_DST" ]] && grep -q 'APC_ROS2_SHIM' "$SHIM_DST"; then
        rm -f "$SHIM_DST"; did_work=1; say "real ros2cli found: removed the ros2 shim"
    fi
else
    want="$(printf '#!%s\n' "$VENV/bin/python"; tail -n +2 "$SHIM_SRC")"
    if [[ ! -f "$SHIM_DST" ]] || [[ "$(cat "$SHIM_DST")" != "$want" ]]; then
        if [[ -e "$SHIM_DST" ]] && ! grep -q 'APC_ROS2_SHIM' "$SHIM_DST"; then
            say "leaving existing non-shim $SHIM_DST alone"
        else
            printf '%s\n' "$want" >"$SHIM_DST.tmp" && chmod 755 "$SHIM_DST.tmp" && mv -f "$SHIM_DST.tmp" "$SHIM_DST"
            did_work=1; say "installed the minimal ros2 shim as $SHIM_DST (ros2 run only)"
        fi
    fi
fi
exec 8>&-

# .venv link in the repo (gitignored).
if [[ "$(readlink "$REPO/.venv" 2>/dev/null || true)" != "$VENV" ]]; then
    if [[ -e "$REPO/.venv" && ! -L "$REPO/.venv" ]]; then
        die "$REPO/.venv exists and is not a symlink; remove it and rerun"
    fi
    ln -sfn "$VENV" "$REPO/.venv"
    did_work=1; say "linked .venv -> $VENV"
fi

# ---------------------------------------------------------------------------------------------
# 5. colcon build of ros_ws when its sources changed.
# ---------------------------------------------------------------------------------------------
WS="$REPO/ros_ws"
BUILD_STAMP="$WS/install/.apc-build-stamp"
mkdir -p "$WS/build"
exec 9>"$WS/build/.apc-build.lock"
flock 9
# Stamp: every path under src, size+mtime of every file except Python modules (with
# --symlink-install their edits need no rebuild; setup.py is kept), the venv and this recipe.
src_sig() {
    {
        echo "venv=$VENV recipe=1"
        cd "$WS/src" && find . \( -name __pycache__ -o -name '*.egg-info' -o -name .pytest_cache \) -prune -o \
            \( -type f -name '*.py' ! -name setup.py -printf 'P %p\n' \) -o \( -type f -printf 'F %p %s %T@\n' \) \
            -o \( -type l -printf 'L %p %l\n' \) | LC_ALL=C sort
    } | sha256sum | cut -d' ' -f1
}
sig="$(src_sig)"
if [[ "${APC_FORCE_BUILD:-0}" != 1 && -f "$BUILD_STAMP" && -f "$WS/install/setup.bash" && "$(cat "$BUILD_STAMP")" == "$sig" ]]; then
    :
else
    did_work=1
    say "building ros_ws (colcon build --symlink-install)"
    (
        cd "$WS"
        export VIRTUAL_ENV="$VENV"
        export PATH="$VENV/bin:$PATH"
        export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
        export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
        unset PYTHONHOME
        "$VENV/bin/colcon" --log-base "$WS/log" build --symlink-install \
            --build-base "$WS/build" --install-base "$WS/install" \
            --event-handlers console_cohesion+ summary+ desktop_notification- \
            --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF
    ) || die "colcon build failed (see ros_ws/log/latest_build)"
    # Recompute after the build (setup.py develop may touch the tree).
    src_sig >"$BUILD_STAMP"
    say "ros_ws built"
fi
exec 9>&-

if (( did_work )); then
    say "done: venv $VENV, workspace $WS/install"
else
    say "nothing to do: venv $VENV is complete and ros_ws is up to date"
fi
say "next: source scripts/env.sh"
