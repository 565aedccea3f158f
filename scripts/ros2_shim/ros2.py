#!/usr/bin/env python3
# APC_ROS2_SHIM: minimal stand-in for the `ros2` command (PyPI has no ros2cli).
"""Minimal ``ros2`` command for a venv built from the ROS 2 Jazzy PyPI wheels.

scripts/setup.sh installs this file as ``$VENV/bin/ros2`` only when ``import ros2cli`` fails.
If a real ros2cli becomes importable later (e.g. /opt/ros/jazzy sourced), this shim hands over
to it, so it never shadows the real command.

Implemented:
  ros2 run <package> <executable> [args...]   (ament index; exec's <prefix>/lib/<package>/<exe>)
  ros2 pkg list | prefix <package> | executables [<package>]
Anything else exits 2 and says so.
"""

import os
import sys

MISSING_VERBS = (
    'topic',
    'node',
    'bag',
    'launch',
    'param',
    'service',
    'action',
    'interface',
    'doctor',
    'daemon',
    'lifecycle',
    'component',
    'multicast',
)


def _real_ros2cli():
    try:
        from ros2cli.cli import main  # noqa: F401
    except ImportError:
        return None
    return main


def _packages():
    from ament_index_python.packages import get_packages_with_prefixes

    return dict(sorted(get_packages_with_prefixes().items()))


def _executables(pkg, prefix):
    d = os.path.join(prefix, 'lib', pkg)
    try:
        names = sorted(os.listdir(d))
    except OSError:
        return []
    return [n for n in names if os.path.isfile(os.path.join(d, n)) and os.access(os.path.join(d, n), os.X_OK)]


def _usage(out=sys.stderr):
    print(
        'usage: ros2 run <package> <executable> [args...]\n'
        '       ros2 pkg list | prefix <package> | executables [<package>]\n'
        '(minimal ros2 shim of this project: ros2cli is not on PyPI; not available here: '
        + ', '.join(MISSING_VERBS)
        + ')',
        file=out,
    )


def cmd_run(argv):
    """``ros2 run <package> <executable> [args...]``: exec the executable; returns 1 or 2 on a usage error."""
    if argv and argv[0] in ('-h', '--help'):
        _usage(sys.stdout)
        return 0
    # Ignore ros2 run options we do not implement (e.g. --prefix) rather than misparse them.
    if len(argv) < 2 or argv[0].startswith('-'):
        _usage()
        return 2
    pkg, exe, rest = argv[0], argv[1], argv[2:]
    pkgs = _packages()
    if pkg not in pkgs:
        print(
            f"Package '{pkg}' not found in the ament index "
            f"(AMENT_PREFIX_PATH; did you source scripts/env.sh?). Known packages:",
            file=sys.stderr,
        )
        for p in pkgs:
            print(f'  {p}', file=sys.stderr)
        return 1
    exes = _executables(pkg, pkgs[pkg])
    if exe not in exes:
        print(
            f"No executable '{exe}' in package '{pkg}' ({os.path.join(pkgs[pkg], 'lib', pkg)}). "
            f"Executables of '{pkg}':",
            file=sys.stderr,
        )
        for e in exes:
            print(f'  {e}', file=sys.stderr)
        if not exes:
            print('  (none)', file=sys.stderr)
        return 1
    path = os.path.join(pkgs[pkg], 'lib', pkg, exe)
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(path, [path] + rest)  # replaces this process: signals reach the node directly


def cmd_pkg(argv):
    """``ros2 pkg list | prefix <package> | executables [<package>]``; returns the exit status."""
    pkgs = _packages()
    if argv[:1] == ['list']:
        for p in pkgs:
            print(p)
        return 0
    if argv[:1] == ['prefix'] and len(argv) == 2:
        if argv[1] not in pkgs:
            print(f"Package not found: {argv[1]}", file=sys.stderr)
            return 1
        print(pkgs[argv[1]])
        return 0
    if argv[:1] == ['executables']:
        sel = argv[1:2] or list(pkgs)
        for p in sel:
            if p not in pkgs:
                print(f"Package not found: {p}", file=sys.stderr)
                return 1
            for e in _executables(p, pkgs[p]):
                print(f'{p} {e}')
        return 0
    print('ros2 pkg: only list, prefix <pkg> and executables [<pkg>] exist in this shim', file=sys.stderr)
    return 2


def main(argv=None):
    """Dispatch to a real ros2cli when importable, else to the shim's verbs; returns the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    real = _real_ros2cli()
    if real is not None:
        sys.argv = ['ros2'] + argv
        return real()
    if not argv or argv[0] in ('-h', '--help'):
        _usage(sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    verb, rest = argv[0], argv[1:]
    if verb == 'run':
        return cmd_run(rest)
    if verb == 'pkg':
        return cmd_pkg(rest)
    print(
        f"ros2 {verb}: not available in this project's minimal ros2 shim (no ros2cli on PyPI). "
        f"It implements only 'ros2 run' and 'ros2 pkg list|prefix|executables'; missing verbs: "
        + ', '.join(MISSING_VERBS)
        + '. Use a stock ROS 2 Jazzy install (/opt/ros/jazzy) for those.',
        file=sys.stderr,
    )
    return 2


if __name__ == '__main__':
    sys.exit(main())
