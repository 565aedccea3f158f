"""Fixtures of the ROS tests: policy bundles, the test probe, and starting the two nodes with `ros2 run`.

Bundles: ``bundle_path`` is policies/apc32 when it exists (the trained APC policy), else a smoke
bundle made once per session with ``scripts/train.py --smoke`` (about 20 s). ``trained_bundle``
skips the behavioural tests until policies/apc32 exists (APC_TEST_TRAINED_POLICY overrides it).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ._util import REPO_ROOT, node_env

TRAINED_APC = REPO_ROOT / "policies" / "apc32"
TRAINED_PPO = REPO_ROOT / "policies" / "ppo"


def _is_bundle(path: Path) -> bool:
    return (path / "manifest.json").is_file() and (path / "weights.safetensors").is_file()


def _smoke_bundle(config: str, out: Path) -> Path:
    cmd = [
        sys.executable,
        str(REPO_ROOT / "scripts" / "train.py"),
        "--config",
        config,
        "--smoke",
        "--quiet",
        "--threads",
        "1",
        "--runs",
        str(out / "runs"),
        "--export",
        str(out / "bundle"),
    ]
    r = subprocess.run(cmd, env=node_env(), cwd=REPO_ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"smoke training failed:\n{r.stdout}\n{r.stderr}"
    assert _is_bundle(out / "bundle")
    return out / "bundle"


@pytest.fixture(scope="session")
def bundle_path(tmp_path_factory) -> Path:
    """An APC bundle (with student and predictor): the trained one if present, else a smoke one."""
    if _is_bundle(TRAINED_APC):
        return TRAINED_APC
    return _smoke_bundle("apc32", tmp_path_factory.mktemp("apc32_smoke"))


@pytest.fixture(scope="session")
def ppo_bundle(tmp_path_factory) -> Path:
    if _is_bundle(TRAINED_PPO):
        return TRAINED_PPO
    return _smoke_bundle("ppo", tmp_path_factory.mktemp("ppo_smoke"))


@pytest.fixture(scope="session")
def trained_bundle() -> Path:
    override = os.environ.get("APC_TEST_TRAINED_POLICY")
    path = Path(override) if override else TRAINED_APC
    if not _is_bundle(path):
        pytest.skip(f"needs the trained APC policy at {path} (not there yet: training exports it when done)")
    return path


def ros_args(params: dict, namespace: str | None = None, remap: dict[str, str] | None = None) -> list[str]:
    """``--ros-args [-r __ns:=NS] [-r from:=to ...] -p name:=value ...`` with ROS-style values (true/false, [a, b])."""

    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ",".join(fmt(x) for x in v) + "]"
        return str(v)

    args = ["--ros-args"]
    if namespace:
        args += ["-r", f"__ns:={namespace}"]
    for source, target in (remap or {}).items():
        args += ["-r", f"{source}:={target}"]
    for k, v in params.items():
        args += ["-p", f"{k}:={fmt(v)}"]
    return args


@pytest.fixture
def probe(request):
    """The test's ROS participant; ``@pytest.mark.probe_topics(...)`` picks what it records."""
    from ._probe import Probe

    marker = request.node.get_closest_marker("probe_topics")
    p = Probe(topics=marker.args if marker else None)
    yield p
    p.close()


def pytest_configure(config):
    config.addinivalue_line("markers", "probe_topics(*topics): the topics the probe fixture records")


@pytest.fixture
def stack(start_node):
    """Start the nodes: ``stack.sim(**params)``, ``stack.apc(policy_path, **params)``,
    ``stack.recorder(output, **params)``, ``stack.path_follower(**params)`` -> NodeProcess; each also
    takes ``namespace="/robot1"`` and ``remap={"/clock": "/robot1/clock"}`` (ROS remapping rules)."""

    def launch(package, executable, params, ready, timeout, namespace=None, remap=None):
        p = start_node(["ros2", "run", package, executable, *ros_args(params, namespace, remap)])
        if ready:
            p.wait_for_line(ready, timeout=timeout)
        return p

    class Stack:
        def sim(self, wait=True, namespace=None, remap=None, **params):
            return launch("apc_sim", "sim_node", params, wait and r"sim_node started", 60, namespace, remap)

        def apc(self, policy_path, wait=True, namespace=None, remap=None, **params):
            params = {"use_sim_time": True, "policy_path": str(policy_path), **params}
            return launch("apc_controller", "apc_node", params, wait and r"apc_node started", 90, namespace, remap)

        def recorder(self, output, wait=True, namespace=None, remap=None, **params):
            params = {"use_sim_time": True, "output": str(output), **params}
            ready = wait and r"recorder_node started"
            return launch("apc_controller", "recorder_node", params, ready, 60, namespace, remap)

        def path_follower(self, wait=True, namespace=None, remap=None, **params):
            ready = wait and r"path_follower started"
            return launch("apc_controller", "path_follower", params, ready, 60, namespace, remap)

    return Stack()
