"""Makes ``apc_sim`` importable without the colcon workspace and closes the envs the tests create."""
import sys
from pathlib import Path

import pytest

try:
    import apc_sim  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "ros_ws" / "src" / "apc_sim"))
    import apc_sim  # noqa: F401


@pytest.fixture
def make_env():
    """``make_env(num_envs, cfg=None, seed=0, scenario=..., level=True)``; every env is closed at teardown."""
    from ._simutil import new_env

    envs = []

    def _make(*args, **kwargs):
        env = new_env(*args, **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()
