"""Closes the envs the tests create (``scripts/env.sh`` puts the packages' sources on the path)."""

import pytest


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
