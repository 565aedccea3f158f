"""rsl-rl-lib ``VecEnv`` over :class:`~apc_sim.batched_env.BatchedAmphibiousEnv` (torch on CPU).

Observation groups (TensorDict):
  "policy":     the 57-dim proprioceptive observation (noisy, as deployed)
  "privileged": p = disturbance force in the body frame / 50 N (3) + thruster health (4)
The runner's ``obs_groups`` maps the actor to ["policy", "privileged"] (the teacher encoder reads
"privileged"), the critic to both, and the PPO baseline's actor to ["policy"] only.
"""

from __future__ import annotations

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from apc_common import robot_spec as spec
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig
from apc_sim.world_processes import Scenario


class AmphibiousVecEnv(VecEnv):
    """The batched env as rsl-rl expects it: tensors, dones, time-outs, episode logs."""

    def __init__(
        self,
        num_envs: int,
        cfg: EnvConfig | None = None,
        seed: int = 0,
        nthread: int | None = None,
        scenario: Scenario | None = None,
    ) -> None:
        self.env = BatchedAmphibiousEnv(num_envs, cfg, seed=seed, nthread=nthread, scenario=scenario)
        self.cfg = self.env.cfg
        self.num_envs = num_envs
        self.num_actions = spec.NUM_ACTIONS
        self.max_episode_length = self.cfg.episode_length_steps
        self.device = "cpu"
        self._episode_sums: dict[str, np.ndarray] = {}
        self._episode_tracking = np.zeros(num_envs)
        self.last_log: dict[str, float] = {}

    @property
    def episode_length_buf(self) -> torch.Tensor:
        """Policy steps elapsed in each env's episode (num_envs,), sharing memory with the env."""
        return torch.from_numpy(self.env.episode_step)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl-rl may randomise episode starts; the env's world clock follows.
        self.env.episode_step[:] = np.asarray(value.cpu().numpy(), dtype=np.int64) % self.max_episode_length

    def get_observations(self) -> TensorDict:
        """Copies of the current "policy" (N, 57) and "privileged" (N, 7) observation groups."""
        return TensorDict(
            {
                "policy": torch.from_numpy(self.env.obs.copy()),
                "privileged": torch.from_numpy(self.env.privileged.copy()),
            },
            batch_size=[self.num_envs],
        )

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """One policy step: (observations, scaled rewards, dones, extras with time-outs and the step's log)."""
        _, reward_total, terminated, truncated, info = self.env.step(actions.detach().cpu().numpy())
        done = terminated | truncated
        terms = info["reward_terms"]
        for name, value in terms.items():
            self._episode_sums.setdefault(name, np.zeros(self.num_envs))
            self._episode_sums[name] += value
        self._episode_tracking += info["tracking"]
        log = {f"/reward/{name}": float(value.mean()) for name, value in terms.items()}
        log["/metrics/tracking_step"] = float(info["tracking"].mean())
        log["/metrics/termination_rate"] = float(terminated.mean())
        ended = np.flatnonzero(done)
        if ended.size:
            lengths = np.maximum(info["episode_step"][ended], 1)
            log["/episode/tracking_mean"] = float((self._episode_tracking[ended] / lengths).mean())
            log["/episode/length_steps"] = float(lengths.mean())
            for name in self._episode_sums:
                self._episode_sums[name][ended] = 0.0
            self._episode_tracking[ended] = 0.0
        self.last_log = log
        extras = {"time_outs": torch.from_numpy(truncated), "log": log}
        rewards = torch.from_numpy((reward_total * self.cfg.reward_scale).astype(np.float32))
        return self.get_observations(), rewards, torch.from_numpy(done), extras

    def get_state(self) -> dict:
        """The batched env's state plus the running episode sums behind the episode logs."""
        return {
            "env": self.env.get_state(),
            "episode_sums": {k: v.copy() for k, v in self._episode_sums.items()},
            "episode_tracking": self._episode_tracking.copy(),
        }

    def set_task_config(self, cfg: EnvConfig) -> None:
        """:meth:`BatchedAmphibiousEnv.set_task_config` (a curriculum's next phase)."""
        self.env.set_task_config(cfg)
        self.cfg = self.env.cfg

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`'s result (ValueError if it does not fit this env)."""
        self.env.set_state(state["env"])
        self._episode_sums = {k: np.asarray(v, float).copy() for k, v in state["episode_sums"].items()}
        self._episode_tracking = np.asarray(state["episode_tracking"], float).copy()

    def close(self) -> None:
        """Stop the batched env's rollout thread pool."""
        self.env.close()
