"""Policy bundles: ``weights.safetensors`` + ``manifest.json``, loaded without unpickling anything.

A bundle holds the actor (observation normaliser, policy MLP, and the teacher encoder it was trained
with), and for APC the student encoder and the predictor. The manifest carries the architecture, the
observation layout and action scaling it was trained for, the SHA-256 of the weights, and the training
record. Loading refuses a bundle whose weights do not match the hash, whose tensors do not match the
architecture, or whose observation layout differs from this code's.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from tensordict import TensorDict

from apc_common import robot_spec as spec
from apc_common.observation import OBS_DIM, PRIVILEGED_DIM, split_privileged
from apc_controller.controller_step import PolicyOutput
from apc_controller.fault_latch import FaultLatch
from apc_controller.learning.history import ObservationHistory

# The torch-free part of the bundle format (files, hashes, interface) lives in manifest.py; its names
# stay importable from here.
from apc_controller.learning.manifest import (  # noqa: F401
    BUNDLE_FORMAT,
    MANIFEST_FILE,
    WEIGHTS_FILE,
    BundleError,
    file_sha256,
    interface_differences,
    interface_signature,
    is_estimator_only,
    is_land_gait,
    read_verified_manifest,
    swimming_policies,
)
from apc_controller.learning.manifest import field_error as _field_error
from apc_controller.learning.manifest import required_field as _required
from apc_controller.learning.models import APCActor, Predictor, StudentEncoder

#: The policy kinds a manifest may declare: "apc" (student encoder and predictor, latent_dim > 0) and
#: "ppo" (the domain-randomisation baseline: no latent, no student, no predictor).
KNOWN_KINDS = ("apc", "ppo")
#: The observation groups an actor may read: those of the training env (and of :func:`dummy_observations`).
OBSERVATION_GROUPS = ("policy", "privileged")
#: The keys of a manifest's actor_cfg: APCActor's constructor arguments, plus the class name rsl-rl recorded.
ACTOR_CFG_KEYS = (
    "class_name",
    "hidden_dims",
    "activation",
    "obs_normalization",
    "distribution_cfg",
    "latent_dim",
    "encoder_hidden_dims",
)
#: The output distributions actor_cfg.distribution_cfg may name. rsl-rl imports whatever its class_name
#: says and the weights' hash does not cover the manifest, so only these rsl-rl classes are allowed.
DISTRIBUTIONS = ("GaussianDistribution", "HeteroscedasticGaussianDistribution", "BetaDistribution")
#: Bound on latent and layer sizes (the student's own bound): a damaged size must not allocate gigabytes.
MAX_LAYER_SIZE = 4096


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


def _size(value: object, field: str, path: Path, minimum: int) -> int:
    """An int in [minimum, MAX_LAYER_SIZE] (JSON floats and booleans are refused, not truncated)."""
    if type(value) is not int or not minimum <= value <= MAX_LAYER_SIZE:
        raise _field_error(path, field, f"must be an int in [{minimum}, {MAX_LAYER_SIZE}]", value)
    return value


def _layer_sizes(value: object, field: str, path: Path) -> list[int]:
    if not isinstance(value, list) or not 1 <= len(value) <= 8:
        raise _field_error(path, field, "must be a list of 1 to 8 layer sizes", value)
    return [_size(size, f"{field}[{k}]", path, 1) for k, size in enumerate(value)]


def _flag(manifest: dict, field: str, path: Path) -> bool:
    value = _required(manifest, field, path)
    if not isinstance(value, bool):
        raise _field_error(path, field, "must be true or false", value)
    return value


def _obs_groups(value: object, path: Path) -> dict:
    """obs_groups: a dict whose "actor" entry (the groups the policy reads) lists known groups."""
    if not isinstance(value, dict):
        raise _field_error(path, "obs_groups", "must be a dict of observation group lists", value)
    actor = value.get("actor")
    if (
        not isinstance(actor, list)
        or not actor
        or not all(isinstance(group, str) and group in OBSERVATION_GROUPS for group in actor)
    ):
        raise _field_error(
            path, "obs_groups.actor", f"must be a non-empty list of groups from {list(OBSERVATION_GROUPS)}", actor
        )
    return value


def _actor_cfg(value: object, latent_dim: int, path: Path) -> dict:
    """actor_cfg: APCActor's keyword arguments, each of the type it takes; its latent_dim is the manifest's."""
    if not isinstance(value, dict):
        raise _field_error(path, "actor_cfg", "must be a dict of actor settings", value)
    unknown = sorted(str(key) for key in value if key not in ACTOR_CFG_KEYS)
    if unknown:
        raise _field_error(path, "actor_cfg", f"has unknown keys {unknown} (known: {list(ACTOR_CFG_KEYS)})")
    for key in ("hidden_dims", "encoder_hidden_dims"):
        if key in value:
            _layer_sizes(value[key], f"actor_cfg.{key}", path)
    if "activation" in value and not isinstance(value["activation"], str):
        raise _field_error(path, "actor_cfg.activation", "must be a string", value["activation"])
    if "obs_normalization" in value and not isinstance(value["obs_normalization"], bool):
        raise _field_error(path, "actor_cfg.obs_normalization", "must be true or false", value["obs_normalization"])
    if "class_name" in value and not isinstance(value["class_name"], str):
        raise _field_error(path, "actor_cfg.class_name", "must be a string", value["class_name"])
    if value.get("latent_dim") != latent_dim or type(value.get("latent_dim")) is not int:
        raise _field_error(
            path, "actor_cfg.latent_dim", f"must equal latent_dim ({latent_dim})", value.get("latent_dim")
        )
    distribution = value.get("distribution_cfg")
    if distribution is not None and (
        not isinstance(distribution, dict) or distribution.get("class_name") not in DISTRIBUTIONS
    ):
        raise _field_error(
            path,
            "actor_cfg.distribution_cfg",
            f"must be null or a dict with class_name from {list(DISTRIBUTIONS)}",
            distribution,
        )
    return value


@dataclass(frozen=True)
class _ManifestFields:
    kind: str
    latent_dim: int
    has_student: bool
    has_predictor: bool
    actor_cfg: dict
    obs_groups: dict


def _checked_fields(manifest: dict, path: Path) -> _ManifestFields:
    """The manifest fields the loader builds the networks from, each checked for presence, type, range
    and consistency with the others; BundleError naming the bundle and the field otherwise."""
    kind = _required(manifest, "kind", path)
    if not isinstance(kind, str) or kind not in KNOWN_KINDS:
        raise _field_error(path, "kind", f"must be one of {list(KNOWN_KINDS)}", kind)
    latent_dim = _size(_required(manifest, "latent_dim", path), "latent_dim", path, 0)
    has_student, has_predictor = _flag(manifest, "has_student", path), _flag(manifest, "has_predictor", path)
    if kind == "apc" and latent_dim == 0:
        raise _field_error(path, "latent_dim", "must be > 0 for kind 'apc'", latent_dim)
    if kind == "ppo" and (latent_dim or has_student or has_predictor):
        raise _field_error(path, "kind", "'ppo' has no latent: it needs latent_dim 0 and no student or predictor")
    if latent_dim and not has_student:
        raise _field_error(path, "has_student", "must be true: an APC policy needs a student encoder", has_student)
    if has_predictor and not has_student:
        raise _field_error(path, "has_predictor", "needs has_student: the predictor reads the student's latent")
    actor_cfg = _actor_cfg(_required(manifest, "actor_cfg", path), latent_dim, path)
    obs_groups = _obs_groups(_required(manifest, "obs_groups", path), path)
    return _ManifestFields(kind, latent_dim, has_student, has_predictor, actor_cfg, obs_groups)


def dummy_observations() -> TensorDict:
    """A one-env observation TensorDict of zeros: what building an actor needs (shapes only)."""
    return TensorDict({"policy": torch.zeros(1, OBS_DIM), "privileged": torch.zeros(1, PRIVILEGED_DIM)}, batch_size=[1])


def export_bundle(
    out_dir: Path,
    actor: APCActor,
    runner_cfg: dict,
    kind: str,
    latent_dim: int,
    student: StudentEncoder | None = None,
    predictor: Predictor | None = None,
    record: dict | None = None,
) -> Path:
    """Write a bundle directory; returns its path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    tensors = {f"actor.{k}": v.detach().contiguous().clone() for k, v in actor.state_dict().items()}
    if student is not None:
        tensors.update({f"student.{k}": v.detach().contiguous().clone() for k, v in student.state_dict().items()})
    if predictor is not None:
        tensors.update({f"predictor.{k}": v.detach().contiguous().clone() for k, v in predictor.state_dict().items()})
    weights = out_dir / WEIGHTS_FILE
    save_file(tensors, str(weights))
    manifest = {
        "format": BUNDLE_FORMAT,
        "kind": kind,
        "latent_dim": latent_dim,
        "has_student": student is not None,
        "has_predictor": predictor is not None,
        **({"student_cfg": student.architecture()} if student is not None else {}),
        "actor_cfg": runner_cfg["actor"],
        "obs_groups": runner_cfg["obs_groups"],
        "interface": interface_signature(),
        "weights_sha256": file_sha256(weights),
        **(record or {}),
    }
    (out_dir / MANIFEST_FILE).write_text(json.dumps(manifest, indent=1, default=str))
    return out_dir


def _student_architecture(manifest: dict, path: Path) -> dict:
    """The student's constructor arguments from the manifest, checked (absent: the paper's CNN, as in
    bundles exported before the size was recorded)."""
    try:
        return StudentEncoder.checked_architecture(manifest.get("student_cfg", {}))
    except ValueError as error:
        raise BundleError(f"policy bundle {path}: {error}") from None


class PolicyBundle:
    """A loaded bundle. :meth:`controller` gives a stateful (history-keeping) controller."""

    def __init__(self, path: Path) -> None:
        path = Path(path)
        manifest = read_verified_manifest(path)  # files, format, weights' SHA-256, interface
        weights_path = path / WEIGHTS_FILE
        fields = _checked_fields(manifest, path)
        student_architecture = _student_architecture(manifest, path) if fields.has_student else {}
        try:
            tensors = load_file(str(weights_path))
        except (SafetensorError, OSError) as error:
            raise BundleError(f"policy bundle {path}: unreadable weights ({error})") from error
        self.path, self.manifest = path, manifest
        self.kind, self.latent_dim, self.has_predictor = fields.kind, fields.latent_dim, fields.has_predictor
        try:
            self.actor = APCActor(
                dummy_observations(),
                fields.obs_groups,
                "actor",
                spec.NUM_ACTIONS,
                **{k: v for k, v in fields.actor_cfg.items() if k != "class_name"},
            )
            self.actor.load_state_dict(self._part(tensors, "actor"), strict=True)
            self.student = self.predictor = None
            if fields.has_student:
                self.student = StudentEncoder(self.latent_dim, **student_architecture)
                self.student.load_state_dict(self._part(tensors, "student"), strict=True)
            if fields.has_predictor:
                self.predictor = Predictor(self.latent_dim)
                self.predictor.load_state_dict(self._part(tensors, "predictor"), strict=True)
        except (RuntimeError, KeyError, TypeError, ValueError) as error:
            # ValueError too: rsl-rl refuses an unknown activation or distribution setting with one
            raise BundleError(
                f"policy bundle {path}: weights do not fit the declared architecture ({_one_line(error)})"
            ) from error
        for module in (self.actor, self.student, self.predictor):
            if module is not None:
                module.eval()

    @staticmethod
    def _part(tensors: dict, prefix: str) -> dict:
        return {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}

    def controller(self, num_envs: int = 1) -> "BundleController":
        """A fresh stateful controller for ``num_envs`` parallel observation streams."""
        return BundleController(self, num_envs)


class BundleController:
    """Runs student encoder -> policy -> predictor on a stream of observations (with the 50-step history)."""

    def __init__(self, bundle: PolicyBundle, num_envs: int = 1) -> None:
        self.bundle = bundle
        self.history = ObservationHistory(num_envs)
        self.fault_latch = FaultLatch(num_envs, spec.NUM_THRUSTERS)
        self._privileged_placeholder = torch.zeros(num_envs, PRIVILEGED_DIM)

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Forget the history and the latched failures (all envs, or those in ``env_mask`` at their next step)."""
        self.history.reset(env_mask)
        self.fault_latch.reset(env_mask)

    @torch.no_grad()
    def step(self, obs: np.ndarray) -> PolicyOutput:
        """One 50 Hz step on observations (N, 57) from :func:`apc_common.observation.build_observation`."""
        obs_t = torch.as_tensor(np.asarray(obs, np.float32)).reshape(-1, OBS_DIM)
        td = TensorDict(
            {"policy": obs_t, "privileged": self._privileged_placeholder[: obs_t.shape[0]]}, batch_size=[obs_t.shape[0]]
        )
        actor, latent, force, health = self.bundle.actor, None, None, None
        if self.bundle.student is not None:
            window = torch.from_numpy(self.history.push(actor.normalised_observation(td)))
            z = self.bundle.student(window)
            actor.latent_override = z
            latent = z.numpy().copy()
            if self.bundle.predictor is not None:
                force_t, health_t = split_privileged(self.bundle.predictor(z).numpy())
                force, health = force_t, self.fault_latch(np.clip(health_t, 0.0, 1.0))
        actions = actor(td).numpy().astype(np.float64)
        actor.latent_override = None
        return PolicyOutput(actions, latent, force, health)
