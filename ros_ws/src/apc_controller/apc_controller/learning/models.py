"""The networks of adaptive propulsion control (Sec. III-C, IV-B of the paper).

- :class:`TeacherEncoder`: privileged p (7) -> latent z, MLP 2 x 32.
- :class:`APCActor`: an rsl-rl model (plugged into rsl-rl's PPO by class name): the policy MLP 2 x 32
  over [normalised 57-dim observation, z] -> 16 actions, z from the teacher encoder in stage 1.
- :class:`StudentEncoder`: 1-D CNN over the last 50 observations: Conv1d(57->32, k3, s2), Conv1d(32->32,
  k5, s1), flatten, Linear -> z' (the paper's; wider channels and a hidden head are options).
- :class:`Predictor`: latent -> p, MLP 2 x 32.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from rsl_rl.models import MLPModel
from rsl_rl.modules import MLP
from tensordict import TensorDict

from apc_common.observation import HISTORY_LENGTH, OBS_DIM, PRIVILEGED_DIM


class TeacherEncoder(nn.Module):
    """MLP mapping privileged information to the latent z."""

    def __init__(
        self,
        latent_dim: int = 32,
        hidden_dims: tuple[int, ...] = (32, 32),
        privileged_dim: int = PRIVILEGED_DIM,
        activation: str = "elu",
    ) -> None:
        super().__init__()
        self.mlp = MLP(privileged_dim, latent_dim, list(hidden_dims), activation)

    def forward(self, privileged: torch.Tensor) -> torch.Tensor:
        """Latent z (batch, latent_dim) from privileged p (batch, privileged_dim)."""
        return self.mlp(privileged)


class Predictor(nn.Module):
    """MLP reconstructing privileged information p from a latent (teacher's z or student's z')."""

    def __init__(
        self,
        latent_dim: int = 32,
        hidden_dims: tuple[int, ...] = (32, 32),
        privileged_dim: int = PRIVILEGED_DIM,
        activation: str = "elu",
    ) -> None:
        super().__init__()
        self.mlp = MLP(latent_dim, privileged_dim, list(hidden_dims), activation)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        """Predicted privileged p (batch, privileged_dim), in build_privileged's scaled units."""
        return self.mlp(latent)


class StudentEncoder(nn.Module):
    """The paper's 1-D CNN over time: history (batch, 50, 57) of normalised observations -> z'.

    The defaults are the paper's (Conv1d 32 k3 s2, Conv1d 32 k5 s1, flatten, Linear). ``channels`` and
    ``head_hidden_dims`` (ELU layers between the flattened features and z') give larger students, reported
    beside the paper's (policies/EVALUATION.md); :meth:`architecture` is what a bundle's manifest records.
    """

    ARCHITECTURE_KEYS = ("channels", "kernels", "strides", "head_hidden_dims")

    @classmethod
    def checked_architecture(cls, architecture: dict) -> dict:
        """Constructor arguments from plain data (a manifest's student_cfg, a training config), checked:
        keys from :data:`ARCHITECTURE_KEYS`, each a list of positive ints (two per convolution setting, at
        most 8 hidden head layers). Raises ValueError naming the bad entry; returns them as tuples."""
        if not isinstance(architecture, dict) or not set(architecture) <= set(cls.ARCHITECTURE_KEYS):
            raise ValueError(f"student_cfg must be a dict with keys from {cls.ARCHITECTURE_KEYS}, got {architecture!r}")
        for key, value in architecture.items():
            length_ok = isinstance(value, (list, tuple)) and (
                len(value) <= 8 if key == "head_hidden_dims" else len(value) == 2
            )  # two convolution layers
            if not length_ok or not all(type(n) is int and 0 < n <= 4096 for n in value):
                raise ValueError(
                    f"student_cfg.{key} must be a list of positive ints (two for the convolutions), got {value!r}"
                )
        return {key: tuple(value) for key, value in architecture.items()}

    def __init__(
        self,
        latent_dim: int = 32,
        obs_dim: int = OBS_DIM,
        history_length: int = HISTORY_LENGTH,
        channels: tuple[int, int] = (32, 32),
        kernels: tuple[int, int] = (3, 5),
        strides: tuple[int, int] = (2, 1),
        head_hidden_dims: tuple[int, ...] = (),
    ) -> None:
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv1d(obs_dim, channels[0], kernels[0], strides[0]),
            nn.ELU(),
            nn.Conv1d(channels[0], channels[1], kernels[1], strides[1]),
            nn.ELU(),
        )
        with torch.no_grad():
            flat = self.conv(torch.zeros(1, obs_dim, history_length)).numel()
        # No hidden layers: a single Linear named "head" (the paper's, and the shipped bundles' tensor names).
        self.head = (
            MLP(flat, latent_dim, list(head_hidden_dims), "elu") if head_hidden_dims else nn.Linear(flat, latent_dim)
        )
        self.history_length = history_length
        self._architecture = (channels, kernels, strides, head_hidden_dims)

    def architecture(self) -> dict:
        """The constructor arguments beyond the latent size (JSON-ready; see :data:`ARCHITECTURE_KEYS`)."""
        return {key: [int(n) for n in value] for key, value in zip(self.ARCHITECTURE_KEYS, self._architecture)}

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        """Latent z' (batch, latent_dim) from a history (batch, time, obs_dim), oldest first."""
        features = self.conv(history.transpose(1, 2))  # Conv1d wants (batch, channels=obs, time)
        return self.head(features.flatten(1))


class APCActor(MLPModel):
    """rsl-rl actor: policy MLP over [normalised observation, latent].

    The latent comes from the teacher encoder (stage 1, trained jointly by PPO) or, when
    :attr:`latent_override` is set, from outside (stage 2: the student's z'). ``latent_dim=0`` gives
    the plain PPO baseline's input (same code path, no latent).
    """

    def __init__(
        self,
        obs: TensorDict,
        obs_groups: dict[str, list[str]],
        obs_set: str,
        output_dim: int,
        hidden_dims: tuple[int, ...] | list[int] = (32, 32),
        activation: str = "elu",
        obs_normalization: bool = True,
        distribution_cfg: dict | None = None,
        latent_dim: int = 32,
        encoder_hidden_dims: tuple[int, ...] | list[int] = (32, 32),
        privileged_group: str = "privileged",
    ) -> None:
        self._latent_dim = latent_dim  # plain int: read by _get_latent_dim inside super().__init__
        self._privileged_group = privileged_group
        super().__init__(
            obs, obs_groups, obs_set, output_dim, hidden_dims, activation, obs_normalization, distribution_cfg
        )
        self.teacher_encoder = (
            TeacherEncoder(latent_dim, tuple(encoder_hidden_dims), obs[privileged_group].shape[-1], activation)
            if latent_dim
            else None
        )
        self.latent_override: torch.Tensor | None = None

    def _get_obs_dim(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str) -> tuple[list[str], int]:
        # The normaliser and the proprioceptive part see every group but the privileged one.
        groups = [g for g in obs_groups[obs_set] if g != self._privileged_group]
        return groups, sum(obs[g].shape[-1] for g in groups)

    def _get_latent_dim(self) -> int:
        return self.obs_dim + self._latent_dim

    def normalised_observation(self, obs: TensorDict) -> torch.Tensor:
        """The normalised proprioceptive observation (what the student's history stores)."""
        return self.obs_normalizer(torch.cat([obs[g] for g in self.obs_groups], dim=-1))

    def latent(self, obs: TensorDict) -> torch.Tensor:
        """The teacher's latent z from the privileged group."""
        return self.teacher_encoder(obs[self._privileged_group])

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state=None) -> torch.Tensor:
        """The policy MLP's input: [normalised observation, z] (z' when :attr:`latent_override` is set)."""
        proprio = self.normalised_observation(obs)
        if not self._latent_dim:
            return proprio
        z = self.latent_override if self.latent_override is not None else self.latent(obs)
        return torch.cat([proprio, z], dim=-1)
