"""The shipped land gait (policies/walk) in the batched env: it walks forward on flat ground when told
to, stands when told to, and the swimming evaluations leave it out."""

from pathlib import Path

import numpy as np
import pytest

from apc_controller.evaluation import walking
from apc_controller.learning.bundle import PolicyBundle, is_land_gait, swimming_policies

POLICIES = Path(__file__).resolve().parents[2] / "policies"


@pytest.fixture(scope="module")
def walk_bundle() -> PolicyBundle:
    assert (POLICIES / "walk" / "manifest.json").is_file(), "the land gait is shipped in policies/walk"
    return PolicyBundle(POLICIES / "walk")


def _held(bundle, name, episodes=4):
    protocol = walking.WalkingProtocol(held_episodes=episodes, episode_length_s=8.0, seed=123)
    flat = walking.flat_ground_config(walking.training_env_config(bundle.manifest))
    return walking.evaluate_held(bundle, flat, protocol, only=(name,))[name]


def test_walks_forward_on_flat_ground(walk_bundle):
    result = _held(walk_bundle, "forward_0.5")
    print(result)
    assert result["falls"] == 0
    assert result["gain"][0] > 0.6  # policies/WALKING.md has the full protocol's figure
    assert abs(result["mean_velocity"][1]) < 0.15  # and goes straight


def test_stands_when_told_to(walk_bundle):
    result = _held(walk_bundle, "stand")
    print(result)
    assert result["falls"] == 0
    assert result["planar_speed_mps"] < 0.15


def test_swimming_evaluations_leave_the_gait_out(walk_bundle):
    assert is_land_gait(walk_bundle.manifest)
    assert "walk" not in swimming_policies(POLICIES)
    assert "apc32" in swimming_policies(POLICIES)
    assert not is_land_gait(PolicyBundle(POLICIES / "apc32").manifest)
    np.testing.assert_equal(walk_bundle.latent_dim, 0)
