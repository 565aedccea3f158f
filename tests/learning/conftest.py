"""Fixtures for the learning tests: one smoke-trained pipeline per session (real PPO, real stage 2)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def smoke_bundles(tmp_path_factory) -> dict[str, Path]:
    """Run ``scripts/train.py --smoke`` for APC and PPO; returns {name: bundle dir}."""
    root = tmp_path_factory.mktemp("smoke")
    bundles = {}
    for config in ("apc32", "ppo"):
        out = root / "policies" / config
        result = subprocess.run(
            [
                sys.executable,
                str(REPO / "scripts" / "train.py"),
                "--config",
                config,
                "--smoke",
                "--quiet",
                "--runs",
                str(root / "runs"),
                "--export",
                str(out),
                "--threads",
                "1",
            ],
            capture_output=True,
            text=True,
            timeout=240,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
        bundles[config] = out
    bundles["runs"] = root / "runs"
    return bundles
