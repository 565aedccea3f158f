"""ruff (configured in pyproject.toml) passes on the whole tree: lint rules and formatting."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _ruff() -> list[str]:
    exe = Path(sys.executable).with_name("ruff")
    if exe.is_file():
        return [str(exe)]
    found = shutil.which("ruff")
    if found is None:
        pytest.fail("ruff is not installed (it is pinned in requirements.lock)")
    return [found]


@pytest.mark.parametrize("command", [["check", "."], ["format", "--check", "."]], ids=["check", "format"])
def test_ruff_passes_on_the_whole_tree(command):
    result = subprocess.run([*_ruff(), *command], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, f"ruff {' '.join(command)}:\n{result.stdout[-6000:]}\n{result.stderr[-2000:]}"
