"""scripts/reproduce_paper.py --quick end to end, and the pure parts of the paper reproduction."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from apc_controller.evaluation import paper, paper_report

REPO = Path(__file__).resolve().parents[2]
FIGURES = ("fig4_velocity_tracking", "fig5_adaptation", "fig6_circle", "fig7_line", "fig8_tsne")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory) -> Path:
    if not all((REPO / "policies" / name / "manifest.json").is_file() for name in ("apc32", "ppo")):
        pytest.skip("needs the shipped apc32 and ppo bundles")
    out = tmp_path_factory.mktemp("paper")
    run = subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "reproduce_paper.py"),
            "--quick",
            "--out",
            str(out),
            "--policies",
            "apc32",
            "ppo",
        ],
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return out


def test_quick_run_writes_every_table_and_figure(quick_results):
    for name in FIGURES:
        data = (quick_results / f"{name}.png").read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 20_000, f"{name}.png is not a drawn PNG"
    results = json.loads((quick_results / "results.json").read_text())
    assert set(results["tracking"]) == {"apc32", "ppo"}
    assert set(results["tracking"]["apc32"]) == {"0", "50"}
    for name, levels in results["tracking"].items():
        for level, cell in levels.items():
            reward, half = cell["total_reward_per_step"]
            assert math.isfinite(reward) and half >= 0.0, (name, level, cell)
            assert 0.0 <= cell["tracking"][0] <= 1.0
    assert "disturbance_mae_n" in results["tracking"]["apc32"]["50"]
    assert "disturbance_mae_n" not in results["tracking"]["ppo"]["50"]  # PPO estimates nothing
    assert results["faults"]["apc32"]["failures"] >= 1
    assert "identified_fraction" not in results["faults"]["ppo"]
    assert 0.0 <= results["faults"]["ppo"]["tracking_with_fault"][0] <= 1.0
    latents = results["latents"]
    assert latents["conditions"] == list(paper.LATENT_CONDITIONS) and latents["samples"] > 0
    assert -1.0 <= latents["silhouette"] <= 1.0
    assert set(results["path_following"]) == {"apc32", "ppo"}
    if results["snapshots"] == "fig6_snapshots.png":  # rendered offscreen where GL works
        assert (quick_results / "fig6_snapshots.png").read_bytes().startswith(PNG_MAGIC)
    else:
        assert results["snapshots"].startswith("not rendered: offscreen rendering unavailable")
        assert not (quick_results / "fig6_snapshots.png").exists()


def test_quick_tables_agree_with_the_stored_numbers(quick_results):
    results = json.loads((quick_results / "results.json").read_text())
    with open(quick_results / "table2.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4  # 2 policies x 2 levels
    for row in rows:
        cell = results["tracking"][row["policy"]][f"{float(row['disturbance_n']):g}"]
        assert float(row["reward_per_step"]) == pytest.approx(cell["total_reward_per_step"][0], rel=1e-9)
        assert float(row["paper_reward_per_step"]) == paper.PAPER_TABLE2[float(row["disturbance_n"])][row["policy"]]
    table = (quick_results / "table2.md").read_text()
    apc_0 = results["tracking"]["apc32"]["0"]["total_reward_per_step"][0]
    assert f"| 0 | {apc_0:.2f} / 9.51 |" in table  # ours beside the paper's Table II
    with open(quick_results / "table2_faults.csv") as f:
        assert [r["policy"] for r in csv.DictReader(f)] == ["apc32", "ppo"]


def test_separability_tells_distinct_clusters_from_noise():
    rng = np.random.default_rng(0)
    labels = np.repeat(np.arange(3), 40)
    episode = np.tile(np.arange(4), 30)
    clustered = rng.normal(size=(120, 8)) * 0.1 + np.eye(8)[labels] * 5.0
    noise = rng.normal(size=(120, 8))
    good, bad = paper.separability(clustered, labels, episode), paper.separability(noise, labels, episode)
    assert good["nearest_centroid_accuracy"] == 1.0 and good["silhouette"] > 0.8
    assert bad["nearest_centroid_accuracy"] < 0.7 and bad["silhouette"] < 0.2
    assert good["chance_accuracy"] == pytest.approx(1 / 3)


def test_comparison_names_the_order_and_the_gap():
    def cell(reward: float, mae: float | None = None) -> dict:
        result = {"total_reward_per_step": (reward, 0.01), "tracking": (0.9, 0.01)}
        if mae is not None:
            result["disturbance_mae_n"] = mae
        return result

    results = {
        "tracking": {
            "apc32": {"0": cell(7.0, 2.0), "80": cell(5.0, 6.0)},
            "ppo": {"0": cell(6.0), "80": cell(5.5)},
            "apc32_wo_re": {"0": cell(6.5, 3.0), "80": cell(5.2, 7.0)},
        }
    }
    lines = paper_report.comparison(results)
    assert "- 0 N, reward order: ours apc32 > apc32_wo_re > ppo; paper apc32 > apc32_wo_re > ppo (same)" in lines
    assert any(line.startswith("- 80 N, reward order: ours ppo > apc32_wo_re > apc32; paper") for line in lines)
    assert "- 0 N, APC 32 minus PPO reward/step: ours +1.000; paper +3.01" in lines
    assert "- apc32: reward/step at 80 N is 71% of 0 N's (paper 87%)" in lines
    assert "- 80 N, Err(A) 6.00 N vs Err(w) 7.00 N (paper 12.12 vs 8.90)" in lines


def test_the_paper_runs_are_deterministic_for_a_seed():
    from apc_controller.learning.bundle import PolicyBundle

    bundle_dir = REPO / "policies" / "apc32"
    if not (bundle_dir / "manifest.json").is_file():
        pytest.skip("needs the shipped apc32 bundle")
    bundle = PolicyBundle(bundle_dir)
    runs = [paper.trace(bundle, paper.ADAPTATION_SCENARIO, 3.0, seed=11) for _ in range(2)]
    for key in ("lin_vel_mps", "force_estimate_n", "health_estimate", "latent", "joint_pos_rad"):
        np.testing.assert_array_equal(runs[0][key], runs[1][key], err_msg=key)
    other = paper.trace(bundle, paper.ADAPTATION_SCENARIO, 3.0, seed=12)
    assert not np.array_equal(runs[0]["lin_vel_mps"], other["lin_vel_mps"])  # the seed matters
    # the scripted push reaches the estimate: along world x from 2 s, estimated within 10 N after 1 s
    late = runs[0]["time_s"] >= 2.8
    true_n, estimate_n = runs[0]["disturbance_body_n"][late], runs[0]["force_estimate_n"][late]
    assert np.linalg.norm(true_n, axis=1).min() > 30.0
    assert np.linalg.norm(estimate_n - true_n, axis=1).mean() < 15.0
