"""The robustness table: perturbed plants paired against nominal on the same seed, and the script that
writes the per-policy results and ROBUSTNESS.md."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from apc_controller.evaluation.robustness import evaluate_robustness, nominal_weight_n, perturbations
from apc_controller.learning.bundle import PolicyBundle

REPO = Path(__file__).resolve().parents[2]
BUNDLE = REPO / "policies" / "ppo"  # cheapest shipped policy (no student)


def test_rows_are_the_issue_perturbations_with_a_sealed_hull():
    """Mass changes keep the hull's volume: x0.9 is +10 % of the nominal weight buoyant, x1.1 -10 %."""
    weight = nominal_weight_n()
    assert 400.0 < weight < 600.0
    rows = perturbations(weight)
    assert next(iter(rows)) == "nominal" and rows["nominal"] == {}
    assert rows["mass x0.9 (+10 % W buoyant)"] == {"mass_scale": 0.9, "buoyancy_offset_n": pytest.approx(0.1 * weight)}
    assert rows["latency 40 ms"] == {"actuation_latency_steps": 2}
    together = rows["all: 40 ms, mass x0.9, gain x0.8, drag x1.2"]
    assert together["actuation_latency_steps"] == 2 and together["drag_scale"] == 1.2
    assert together["thrust_gain"] == (0.8,) * 4


def test_pairing_against_nominal_on_the_same_seed():
    """The nominal plant given explicitly pairs to a difference of exactly 0; a 40 ms latency changes the
    episodes (same seed: the same commands, so the difference is the plant's alone)."""
    rows = {"nominal": {}, "explicit nominal": {"drag_scale": 1.0}, "latency 40 ms": {"actuation_latency_steps": 2}}
    result = evaluate_robustness(PolicyBundle(BUNDLE), (0.0,), episodes=2, seed=7, rows=rows)
    cells = {name: row["0"] for name, row in result["rows"].items()}
    assert cells["nominal"]["difference_from_nominal"] == (0.0, 0.0)
    assert cells["explicit nominal"]["per_episode_tracking"] == cells["nominal"]["per_episode_tracking"]
    assert cells["explicit nominal"]["difference_from_nominal"][0] == 0.0
    late = np.asarray(cells["latency 40 ms"]["per_episode_tracking"])
    assert not np.allclose(late, cells["nominal"]["per_episode_tracking"])
    diff = cells["latency 40 ms"]["difference_from_nominal"][0]
    assert diff == pytest.approx(float(np.mean(late - np.asarray(cells["nominal"]["per_episode_tracking"]))))
    with pytest.raises(ValueError, match="nominal"):
        evaluate_robustness(PolicyBundle(BUNDLE), (0.0,), 2, 7, rows={"latency": {"actuation_latency_steps": 1}})


def test_script_writes_the_policy_results_and_the_table(tmp_path):
    """scripts/robustness.py on one bundle and one row: its robustness.json beside the bundle, and
    ROBUSTNESS.md with both rows; --report-only rebuilds the same table; an unknown row is refused."""
    root = tmp_path / "policies"
    shutil.copytree(BUNDLE, root / "ppo")
    command = [sys.executable, str(REPO / "scripts" / "robustness.py"), "--root", str(root)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    run = [*command, "--episodes", "2", "--levels", "0", "--rows", "thrust gain x0.8", "--threads", "1"]
    subprocess.run(run, check=True, capture_output=True, text=True, timeout=600, env=env)
    result = json.loads((root / "ppo" / "robustness.json").read_text())
    assert list(result["rows"]) == ["nominal", "thrust gain x0.8"]
    assert result["episodes"] == 2 and result["levels_n"] == [0.0]
    table = (root / "ROBUSTNESS.md").read_text()
    assert "| perturbation | ppo |" in table and "| thrust gain x0.8 | " in table and "Δ" in table
    (root / "ROBUSTNESS.md").unlink()
    subprocess.run([*command, "--report-only"], check=True, capture_output=True, timeout=300, env=env)
    assert (root / "ROBUSTNESS.md").read_text() == table
    bad = subprocess.run([*command, "--rows", "gravity x2"], capture_output=True, text=True, timeout=300, env=env)
    assert bad.returncode == 2 and "unknown rows" in bad.stderr
