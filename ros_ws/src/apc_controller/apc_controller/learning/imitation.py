"""The prior of stage 1: the actor imitates the allocation controller (DAgger) before PPO takes over.

PPO from scratch does not find the coordinated leg poses that sideways force and push rejection need
(docs/findings.md); the model-based allocation controller has them by construction. Here the actor
(teacher encoder + policy, or the policy alone for PPO) learns the oracle allocation controller's actions
(it reads the true disturbance and thruster health, as the teacher encoder does) on the states the actor
itself visits: per iteration each env is driven by the expert with probability beta (falling linearly
to 0) and by the actor's mean action otherwise, every visited state is labelled with the expert's
action, and the actor is fitted by mean-squared error on the samples of the last few iterations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict

from apc_common import robot_spec as spec
from apc_controller.allocation.controller import AllocationPolicy
from apc_controller.learning.models import APCActor
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig


@dataclass
class ImitationConfig:
    """DAgger from the allocation controller (0 iterations: PPO from scratch)."""

    iterations: int = 0
    num_envs: int = 256
    steps_per_iteration: int = 48
    expert_mix_iterations: int = 60  # beta falls from 1 to 0 over these
    replay_iterations: int = 6  # samples of the last this-many iterations are fitted
    epochs: int = 3
    mini_batch_size: int = 4096
    learning_rate: float = 1e-3


def _observations(obs: np.ndarray, privileged: np.ndarray) -> TensorDict:
    return TensorDict(
        {
            "policy": torch.as_tensor(obs, dtype=torch.float32),
            "privileged": torch.as_tensor(privileged, dtype=torch.float32),
        },
        batch_size=[len(obs)],
    )


def imitate_allocation(
    actor: APCActor,
    env_cfg: EnvConfig,
    cfg: ImitationConfig,
    seed: int,
    nthread: int | None = None,
    log=None,
) -> dict:
    """Fit ``actor`` (in place) to the oracle allocation controller; returns the last iteration's figures.
    ``log(iteration, figures)`` is called after every iteration."""
    rng = np.random.default_rng(seed)
    env = BatchedAmphibiousEnv(cfg.num_envs, env_cfg, seed=seed, nthread=nthread)
    expert = AllocationPolicy().controller(cfg.num_envs)
    parameters = [p for name, p in actor.named_parameters() if "std" not in name]
    optimizer = torch.optim.Adam(parameters, lr=cfg.learning_rate)
    ring: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    figures: dict = {}
    obs = env.obs
    try:
        for iteration in range(cfg.iterations):
            start = time.monotonic()
            beta = max(0.0, 1.0 - iteration / max(cfg.expert_mix_iterations, 1))
            expert_driven = rng.random(cfg.num_envs) < beta
            batch_obs, batch_priv, batch_target = [], [], []
            for _ in range(cfg.steps_per_iteration):
                privileged = env.privileged.copy()
                target = spec.clip_action(expert.step(obs, privileged).actions)
                td = _observations(obs, privileged)
                with torch.no_grad():
                    actor.update_normalization(td)
                    own = actor(td).numpy().astype(np.float64)
                batch_obs.append(obs.copy())
                batch_priv.append(privileged)
                batch_target.append(target)
                action = np.where(expert_driven[:, None], target, own)
                obs, _, terminated, truncated, _ = env.step(action)
                done = terminated | truncated
                if done.any():
                    expert.reset(done)
            ring.append((np.concatenate(batch_obs), np.concatenate(batch_priv), np.concatenate(batch_target)))
            ring = ring[-cfg.replay_iterations :]
            data_obs, data_priv, data_target = (np.concatenate(part) for part in zip(*ring))
            target_t = torch.as_tensor(data_target, dtype=torch.float32)
            td_all = _observations(data_obs, data_priv)
            losses = []
            for _ in range(cfg.epochs):
                order = torch.randperm(len(target_t))
                for first in range(0, len(order), cfg.mini_batch_size):
                    index = order[first : first + cfg.mini_batch_size]
                    loss = torch.mean((actor(td_all[index]) - target_t[index]) ** 2)
                    optimizer.zero_grad()
                    loss.backward()
                    optimizer.step()
                    losses.append(loss.item())
            figures = {
                "imitation/loss": float(np.mean(losses)),
                "imitation/expert_fraction": float(expert_driven.mean()),
                "imitation/seconds": time.monotonic() - start,
            }
            if log is not None:
                log(iteration, figures)
    finally:
        env.close()
    return figures
