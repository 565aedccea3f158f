"""The allocation prior (DAgger on the oracle allocation controller) and the student trained under it."""

import numpy as np
import pytest
import torch

from apc_controller.learning.bundle import dummy_observations
from apc_controller.learning.config import make_config
from apc_controller.learning.imitation import ImitationConfig, imitate_allocation
from apc_controller.learning.runners import StudentTrainer, build_actor, make_env_config


def test_imitation_fits_the_allocation_controller():
    torch.manual_seed(0)
    cfg = make_config("apc32_smoke")
    actor = build_actor(cfg.stage1.runner, dummy_observations())
    before = [p.detach().clone() for p in actor.parameters()]
    losses = []
    figures = imitate_allocation(
        actor,
        make_env_config({"episode_length_s": 2.0}),
        ImitationConfig(iterations=6, num_envs=16, steps_per_iteration=16, epochs=8, mini_batch_size=64),
        3,
        log=lambda _, f: losses.append(f["imitation/loss"]),
    )
    assert len(losses) == 6 and np.all(np.isfinite(losses)) and figures["imitation/loss"] == losses[-1]
    assert losses[-1] < 0.5 * losses[0]  # the mean-squared action error falls as it learns the expert
    assert any(not torch.equal(a, b) for a, b in zip(before, actor.parameters()))


def test_stage2_refuses_an_unknown_acting_controller():
    cfg = make_config("apc32_smoke")
    cfg.stage2.acting_controller = "nobody"
    actor = build_actor(cfg.stage1.runner, dummy_observations())
    with pytest.raises(ValueError, match="acting_controller"):
        StudentTrainer(actor, cfg.latent_dim, cfg.stage2, 4)
