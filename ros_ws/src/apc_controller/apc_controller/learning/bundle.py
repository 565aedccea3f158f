"""Policy bundles: ``weights.safetensors`` + ``manifest.json``, loaded without unpickling anything.

A bundle holds the actor (observation normaliser, policy MLP, and the teacher encoder it was trained
with), and for APC the student encoder and the predictor. The manifest carries the architecture, the
observation layout and action scaling it was trained for, the SHA-256 of the weights, and the training
record. Loading refuses a bundle whose weights do not match the hash, whose tensors do not match the
architecture, or whose observation layout differs from this code's.
"""

from __future__ import annotations

import hashlib
import json
import reprlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from tensordict import TensorDict

from apc_common import robot_spec as spec
from apc_common.observation import HISTORY_LENGTH, OBS_BLOCKS, OBS_DIM, PRIVILEGED_DIM, split_privileged
from apc_controller.fault_latch import FaultLatch
from apc_controller.learning.history import ObservationHistory
from apc_controller.learning.models import APCActor, Predictor, StudentEncoder

BUNDLE_FORMAT = "apc-policy-bundle/1"
WEIGHTS_FILE = "weights.safetensors"
MANIFEST_FILE = "manifest.json"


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

# Values quoted in error messages stay short and on one line.
_short = reprlib.Repr()
_short.maxstring, _short.maxother, _short.maxlist, _short.maxdict, _short.maxlevel = 40, 40, 6, 6, 3


class BundleError(ValueError):
    """A policy bundle is missing, foreign, tampered with, or incompatible with this code."""


def is_estimator_only(bundle_dir: Path) -> bool:
    """Whether the bundle in ``bundle_dir`` had its student trained under the allocation controller: it
    is that controller's estimator (``apc_node controller:=allocation``), not a policy of its own."""
    manifest = json.loads((Path(bundle_dir) / MANIFEST_FILE).read_text())
    stage2 = (manifest.get("config") or {}).get("stage2") or {}
    return stage2.get("acting_controller") == "allocation"


def interface_signature() -> dict:
    """What a policy depends on in this code: observation layout, action scaling, history length, and
    the robot it acts on (nominal pose, thrust limits, where the thrusters point)."""
    return {
        "obs_blocks": [list(block) for block in OBS_BLOCKS],
        "obs_dim": OBS_DIM,
        "privileged_dim": PRIVILEGED_DIM,
        "history_length": HISTORY_LENGTH,
        "joint_names": list(spec.JOINT_NAMES),
        "thruster_names": list(spec.THRUSTER_NAMES),
        "thrust_action_scale_n": spec.THRUST_ACTION_SCALE_N,
        "joint_action_scale_rad": spec.JOINT_ACTION_SCALE_RAD,
        "nominal_joint_pos_rad": spec.NOMINAL_JOINT_POS_RAD.tolist(),
        "policy_dt_s": spec.POLICY_DT_S,
        "thrust_limits_n": [spec.THRUST_MIN_N, spec.THRUST_MAX_N],
        "thruster_geometry": {
            "cant_outward_rad": spec.THRUSTER_CANT_OUTWARD_RAD,
            "pitch_down_rad": spec.THRUSTER_PITCH_DOWN_RAD,
            "pitch_signs": list(spec.THRUSTER_PITCH_SIGNS),
            "mount_along_thigh_m": spec.THRUSTER_MOUNT_ALONG_THIGH_M,
            "mount_outboard_m": spec.THRUSTER_MOUNT_OUTBOARD_M,
        },
    }


def interface_differences(recorded: object) -> list[str]:
    """The keys of :func:`interface_signature` in which ``recorded`` (a manifest's "interface") differs."""
    current = interface_signature()
    if not isinstance(recorded, dict):
        return ["(no interface record)"]
    return sorted(key for key in current.keys() | recorded.keys() if recorded.get(key) != current.get(key))


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


def _field_error(path: Path, field: str, problem: str, *value: object) -> BundleError:
    """A BundleError naming the bundle, the manifest field and the problem (and the bad value, if given)."""
    got = f", got {_short.repr(value[0])} ({type(value[0]).__name__})" if value else ""
    return BundleError(f"policy bundle {path}: manifest field {field!r} {problem}{got}")


def _required(manifest: dict, field: str, path: Path) -> object:
    if field not in manifest:
        raise _field_error(path, field, "is missing")
    return manifest[field]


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
        "weights_sha256": _sha256(weights),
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


@dataclass
class PolicyOutput:
    """One controller step's output: actions plus, when the bundle has them, latent and predictions."""

    actions: np.ndarray  # (N, 16) policy units (see robot_spec.action_to_commands)
    latent: np.ndarray | None  # (N, latent_dim) the student's z'
    disturbance_force_body_n: np.ndarray | None  # (N, 3) predicted, body frame
    thruster_health: np.ndarray | None  # (N, 4) predicted, clipped to [0, 1]


class PolicyBundle:
    """A loaded bundle. :meth:`controller` gives a stateful (history-keeping) controller."""

    def __init__(self, path: Path) -> None:
        path = Path(path)
        manifest_path, weights_path = path / MANIFEST_FILE, path / WEIGHTS_FILE
        if not manifest_path.is_file() or not weights_path.is_file():
            raise BundleError(f"policy bundle {path} is missing {MANIFEST_FILE} or {WEIGHTS_FILE}")
        try:
            manifest = json.loads(manifest_path.read_text())
            weights_sha256 = _sha256(weights_path)
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise BundleError(f"policy bundle {path}: {MANIFEST_FILE} is not valid JSON ({error})") from error
        except OSError as error:
            raise BundleError(f"policy bundle {path}: cannot read it ({error})") from error
        if not isinstance(manifest, dict) or manifest.get("format") != BUNDLE_FORMAT:
            raise BundleError(f"policy bundle {path}: not an {BUNDLE_FORMAT} bundle (foreign file?)")
        recorded_sha256 = _required(manifest, "weights_sha256", path)
        if not isinstance(recorded_sha256, str):
            raise _field_error(path, "weights_sha256", "must be the weights' SHA-256 as a hex string", recorded_sha256)
        if weights_sha256 != recorded_sha256:
            raise BundleError(f"policy bundle {path}: weights do not match the manifest's SHA-256 (tampered?)")
        differences = interface_differences(manifest.get("interface"))
        if differences:
            raise BundleError(
                f"policy bundle {path} was trained for a different observation/action "
                f"interface or robot than this code's (differs in: {', '.join(differences)}); "
                f"retrain or use a matching version"
            )
        fields = _checked_fields(manifest, path)
        student_architecture = _student_architecture(manifest, path) if fields.has_student else {}
        try:
            tensors = load_file(str(weights_path))
        except (SafetensorError, OSError) as error:
            raise BundleError(f"policy bundle {path}: unreadable weights ({error})") from error
        self.path, self.manifest = path, manifest
        self.kind, self.latent_dim = fields.kind, fields.latent_dim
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
        self.history.reset(None if env_mask is None else torch.from_numpy(np.asarray(env_mask, bool)))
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
            window = self.history.push(actor.normalised_observation(td))
            z = self.bundle.student(window)
            actor.latent_override = z
            latent = z.numpy().copy()
            if self.bundle.predictor is not None:
                force_t, health_t = split_privileged(self.bundle.predictor(z).numpy())
                force, health = force_t, self.fault_latch(np.clip(health_t, 0.0, 1.0))
        actions = actor(td).numpy().astype(np.float64)
        actor.latent_override = None
        return PolicyOutput(actions, latent, force, health)
