"""Storage of the student's input: the last 50 observations per environment, in numpy (no torch).

The one window for stage-2 training, the torch controller (:class:`~apc_controller.learning.bundle.
BundleController`, which stores normalised observations) and the torch-free ONNX controller
(:class:`~apc_controller.deploy.onnx_policy.OnnxController`, which stores the observations and lets the
graph normalise them), so every one of them feeds the student encoder the same way. After a reset the
whole window is filled with the first observation. Torch callers pass CPU tensors (read without a copy)
and wrap the returned window with ``torch.from_numpy`` (a view, no copy).
"""

from __future__ import annotations

import numpy as np

from apc_common.observation import HISTORY_LENGTH, OBS_DIM


class ObservationHistory:
    """A (num_envs, length, obs_dim) float32 window, oldest first."""

    def __init__(self, num_envs: int, length: int = HISTORY_LENGTH, obs_dim: int = OBS_DIM) -> None:
        self.buffer = np.zeros((num_envs, length, obs_dim), dtype=np.float32)
        self._started = np.zeros(num_envs, dtype=bool)

    def push(self, obs, reset=None) -> np.ndarray:
        """Append ``obs`` (num_envs, obs_dim); envs flagged in ``reset`` (or never pushed) restart their
        window. Returns the window itself (not a copy: the next push changes it)."""
        obs = np.asarray(obs, dtype=np.float32)
        fresh = ~self._started if reset is None else (np.asarray(reset, dtype=bool) | ~self._started)
        self.buffer[:, :-1] = self.buffer[:, 1:]  # numpy copies overlapping ranges as if through a temporary
        self.buffer[:, -1] = obs
        if fresh.any():
            self.buffer[fresh] = obs[fresh][:, None, :]
        self._started[:] = True
        return self.buffer

    def state_dict(self) -> dict:
        """Copies of the window buffer and the per-env started flags (for checkpoints)."""
        return {"buffer": self.buffer.copy(), "started": self._started.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Restore a :meth:`state_dict` (numpy arrays or CPU tensors); ValueError when its buffer shape
        differs from this history's."""
        buffer = np.asarray(state["buffer"], dtype=np.float32).copy()
        if buffer.shape != self.buffer.shape:
            raise ValueError(f"history of shape {tuple(buffer.shape)} does not fit {tuple(self.buffer.shape)}")
        self.buffer = buffer
        self._started = np.asarray(state["started"], dtype=bool).copy()

    def reset(self, env_mask=None) -> None:
        """Forget the windows of all envs (or of those in ``env_mask``): their next push fills them."""
        if env_mask is None:
            self._started[:] = False
        else:
            self._started[np.asarray(env_mask, dtype=bool)] = False
