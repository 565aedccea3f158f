"""Shared pytest set-up for the APC tests (real processes, real rclpy and Fast DDS).

- Each test run gets its own ROS_DOMAIN_ID (1..100), picked from the pid and reserved with an
  flock on /tmp/apc-ros-domain-<id>.lock for the whole session, so parallel runs on one machine
  do not cross-talk. It is written to os.environ, so every child process inherits it.
  Set APC_TEST_DOMAIN_ID to force one.
- ``node_env()`` / ``NodeProcess`` start child processes (e.g. ``ros2 run ...``) with the sourced
  environment and read their output in the background; ``wait_for`` polls a condition.
"""

import fcntl
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

_domain_lock = None


def _reserve_domain_id():
    global _domain_lock
    forced = os.environ.get('APC_TEST_DOMAIN_ID')
    if forced:
        return int(forced)
    start = os.getpid() % 100
    for k in range(100):
        dom = 1 + (start + k) % 100
        f = open(f'/tmp/apc-ros-domain-{dom}.lock', 'a')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _domain_lock = f  # held until this process exits
        return dom
    return 1 + start


def pytest_configure(config):
    # Before any test imports rclpy: the whole session and its children share this domain.
    if 'APC_TEST_DOMAIN_ASSIGNED' not in os.environ:
        os.environ['ROS_DOMAIN_ID'] = str(_reserve_domain_id())
        os.environ['APC_TEST_DOMAIN_ASSIGNED'] = '1'
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    os.environ['PYTHONUNBUFFERED'] = '1'
    os.environ['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    os.environ['RCUTILS_COLORIZED_OUTPUT'] = '0'


def pytest_report_header(config):
    return (
        f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')} "
        f"RMW_IMPLEMENTATION={os.environ.get('RMW_IMPLEMENTATION')}"
    )


def require_sourced_env():
    if not os.environ.get('AMENT_PREFIX_PATH') or 'APC_REPO_ROOT' not in os.environ:
        pytest.skip('environment not sourced: run the tests through bash scripts/test.sh', allow_module_level=True)


@pytest.fixture(scope='session')
def ros_domain_id():
    """The ROS_DOMAIN_ID of this test run (already in os.environ)."""
    return int(os.environ['ROS_DOMAIN_ID'])


@pytest.fixture(scope='session')
def sourced_env():
    require_sourced_env()
    return node_env()


def node_env(**extra):
    """The current (sourced) environment for a child process, plus ``extra``."""
    env = dict(os.environ)
    env.update({k: str(v) for k, v in extra.items()})
    return env


def wait_for(predicate, timeout=10.0, interval=0.05, what='condition'):
    """Poll ``predicate()`` until truthy; return its value or raise AssertionError on timeout."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:.1f} s waiting for {what}')
        time.sleep(interval)


class NodeProcess:
    """A child process (stdout+stderr merged) whose output lines are collected in a thread."""

    def __init__(self, cmd, env=None, cwd=None):
        self.cmd = list(cmd)
        self.lines = []
        self._lock = threading.Lock()
        self.proc = subprocess.Popen(
            self.cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env if env is not None else node_env(),
            cwd=cwd or REPO_ROOT,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            with self._lock:
                self.lines.append(line.rstrip('\n'))

    @property
    def output(self):
        with self._lock:
            return '\n'.join(self.lines)

    def wait_for_line(self, pattern, timeout=20.0):
        rx = re.compile(pattern)

        def found():
            with self._lock:
                for ln in self.lines:
                    if rx.search(ln):
                        return ln
            if self.proc.poll() is not None:
                self._reader.join(1.0)
                raise AssertionError(
                    f'{self.cmd} exited ({self.proc.returncode}) before printing {pattern!r}; output:\n{self.output}'
                )
            return None

        try:
            return wait_for(found, timeout=timeout, what=f'{pattern!r} from {self.cmd}')
        except AssertionError as e:
            raise AssertionError(f'{e}\noutput so far:\n{self.output}') from None

    def send_signal(self, sig):
        self.proc.send_signal(sig)

    def wait(self, timeout=15.0):
        rc = self.proc.wait(timeout=timeout)
        self._reader.join(2.0)
        return rc

    def kill(self):
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, 9)
            except ProcessLookupError:
                pass
            self.proc.wait(5)


@pytest.fixture
def start_node():
    """``start_node(cmd, **env) -> NodeProcess``; every process is killed at teardown."""
    procs = []

    def _start(cmd, **extra_env):
        p = NodeProcess(cmd, env=node_env(**extra_env))
        procs.append(p)
        return p

    yield _start
    for p in procs:
        p.kill()


PYTHON = sys.executable
