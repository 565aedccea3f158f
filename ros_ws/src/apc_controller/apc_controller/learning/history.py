"""Storage of the student's input: the last 50 normalised observations per environment.

Used by stage-2 training and by the deployed controller (a batch of one), so both feed the student
encoder the same way. After a reset the whole window is filled with the first observation.
"""

from __future__ import annotations

import torch

from apc_common.observation import HISTORY_LENGTH, OBS_DIM


class ObservationHistory:
    """A (num_envs, length, obs_dim) window, oldest first."""

    def __init__(self, num_envs: int, length: int = HISTORY_LENGTH, obs_dim: int = OBS_DIM) -> None:
        self.buffer = torch.zeros(num_envs, length, obs_dim)
        self._started = torch.zeros(num_envs, dtype=torch.bool)

    def push(self, obs: torch.Tensor, reset: torch.Tensor | None = None) -> torch.Tensor:
        """Append ``obs`` (num_envs, obs_dim); envs flagged in ``reset`` (or never pushed) restart their window."""
        fresh = ~self._started if reset is None else (reset.bool() | ~self._started)
        self.buffer[:, :-1] = self.buffer[:, 1:].clone()
        self.buffer[:, -1] = obs
        if fresh.any():
            self.buffer[fresh] = obs[fresh].unsqueeze(1).expand(-1, self.buffer.shape[1], -1)
        self._started[:] = True
        return self.buffer

    def state_dict(self) -> dict:
        """Copies of the window buffer and the per-env started flags (for checkpoints)."""
        return {"buffer": self.buffer.clone(), "started": self._started.clone()}

    def load_state_dict(self, state: dict) -> None:
        """Restore a :meth:`state_dict`; ValueError when its buffer shape differs from this history's."""
        if state["buffer"].shape != self.buffer.shape:
            raise ValueError(f"history of shape {tuple(state['buffer'].shape)} does not fit {tuple(self.buffer.shape)}")
        self.buffer = state["buffer"].clone()
        self._started = state["started"].clone()

    def reset(self, env_mask: torch.Tensor | None = None) -> None:
        """Forget the windows of all envs (or of those in ``env_mask``): their next push fills them."""
        if env_mask is None:
            self._started[:] = False
        else:
            self._started[env_mask] = False
