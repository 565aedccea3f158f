"""`ros2 run` starts the nodes; they exit 0 on SIGINT and SIGTERM; unknown names are listed."""

import os
import shutil
import signal
import subprocess

import pytest
from conftest import node_env, require_sourced_env

require_sourced_env()

NODES = [('apc_sim', 'sim_node'), ('apc_controller', 'apc_node'), ('apc_controller', 'path_follower')]


def _is_shim():
    exe = shutil.which('ros2')
    if exe is None:
        return False
    with open(exe, 'rb') as f:
        return b'APC_ROS2_SHIM' in f.read(4096)


def test_ros2_on_path():
    assert shutil.which('ros2'), 'no ros2 command on PATH (scripts/setup.sh installs the shim)'


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('pkg,exe', NODES, ids=[n[1] for n in NODES])
def test_node_starts_and_exits_0_on_signal(start_node, pkg, exe, sig):
    p = start_node(['ros2', 'run', pkg, exe])
    p.wait_for_line(rf'{exe} started', timeout=40)
    p.send_signal(sig)
    rc = p.wait(timeout=20)
    assert rc == 0, f'{pkg}/{exe} exited {rc} on {sig.name}; output:\n{p.output}'


def _run(*args):
    return subprocess.run(['ros2', *args], env=node_env(), capture_output=True, text=True, timeout=60)


def test_unknown_package_lists_known_packages():
    r = _run('run', 'no_such_package_xyz', 'whatever')
    assert r.returncode != 0
    out = r.stdout + r.stderr
    for pkg in ('apc_sim', 'apc_controller', 'apc_msgs'):
        assert pkg in out, out


def test_unknown_executable_lists_package_executables():
    r = _run('run', 'apc_sim', 'no_such_executable_xyz')
    assert r.returncode != 0
    assert 'sim_node' in r.stdout + r.stderr


@pytest.mark.skipif(not _is_shim(), reason='a real ros2cli is installed')
def test_shim_other_verbs_say_not_available():
    r = _run('topic', 'list')
    assert r.returncode == 2
    err = r.stderr.lower()
    assert 'not available' in err and 'shim' in err
    for verb in ('topic', 'node', 'bag', 'launch', 'param', 'service'):
        assert verb in err


@pytest.mark.skipif(not _is_shim(), reason='a real ros2cli is installed')
def test_shim_uses_execv_so_pid_is_the_node():
    # os.execv: the pid we signal is the node itself (no wrapper process in between).
    import sys

    code = 'import os,sys; print(os.getpid(), flush=True)'
    # a throwaway executable in a fake ament prefix
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        os.makedirs(f'{d}/share/ament_index/resource_index/packages')
        open(f'{d}/share/ament_index/resource_index/packages/apc_fake_pkg', 'w').close()
        os.makedirs(f'{d}/lib/apc_fake_pkg')
        exe = f'{d}/lib/apc_fake_pkg/pid'
        with open(exe, 'w') as f:
            f.write(f'#!{sys.executable}\n{code}\n')
        os.chmod(exe, 0o755)
        env = node_env(AMENT_PREFIX_PATH=f"{d}:{os.environ['AMENT_PREFIX_PATH']}")
        p = subprocess.Popen(['ros2', 'run', 'apc_fake_pkg', 'pid'], env=env, stdout=subprocess.PIPE, text=True)
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 0
        assert int(out.split()[0]) == p.pid
