"""A policy bundle's files and manifest, checked without torch.

A bundle directory holds ``manifest.json`` and ``weights.safetensors`` (and, once exported, the ONNX
controller of :mod:`apc_controller.deploy`). The manifest records the weights' SHA-256 and the
observation/action interface the policy was trained for. :func:`read_verified_manifest` is the check
both loaders run first: the torch one (:class:`~apc_controller.learning.bundle.PolicyBundle`) and the
torch-free ONNX one (:class:`~apc_controller.deploy.onnx_policy.OnnxPolicy`).
"""

from __future__ import annotations

import hashlib
import json
import reprlib
from pathlib import Path

from apc_common import robot_spec as spec
from apc_common.observation import HISTORY_LENGTH, OBS_BLOCKS, OBS_DIM, PRIVILEGED_DIM

BUNDLE_FORMAT = "apc-policy-bundle/1"
WEIGHTS_FILE = "weights.safetensors"
MANIFEST_FILE = "manifest.json"


#: The manifest fields the networks are built from, with the weights' hash: what an export of the bundle
#: (apc_controller.deploy) depends on. The other fields are the training and evaluation record, which
#: may grow after training (scripts/evaluate.py writes final_metrics into the manifest).
NETWORK_FIELDS = (
    "format",
    "kind",
    "latent_dim",
    "has_student",
    "has_predictor",
    "student_cfg",
    "actor_cfg",
    "obs_groups",
    "interface",
    "weights_sha256",
)

# Values quoted in error messages stay short and on one line.
_short = reprlib.Repr()
_short.maxstring, _short.maxother, _short.maxlist, _short.maxdict, _short.maxlevel = 40, 40, 6, 6, 3


class BundleError(ValueError):
    """A policy bundle is missing, foreign, tampered with, or incompatible with this code."""


def field_error(path: Path, field: str, problem: str, *value: object) -> BundleError:
    """A BundleError naming the bundle, the manifest field and the problem (and the bad value, if given)."""
    got = f", got {_short.repr(value[0])} ({type(value[0]).__name__})" if value else ""
    return BundleError(f"policy bundle {path}: manifest field {field!r} {problem}{got}")


def required_field(manifest: dict, field: str, path: Path) -> object:
    """``manifest[field]``; BundleError naming the bundle and the field when it is missing."""
    if field not in manifest:
        raise field_error(path, field, "is missing")
    return manifest[field]


def sha256_hex(data: bytes) -> str:
    """The SHA-256 of ``data``, as a hex string."""
    return hashlib.sha256(data).hexdigest()


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, as a hex string."""
    return sha256_hex(Path(path).read_bytes())


def network_sha256(manifest: dict) -> str:
    """The SHA-256 of the manifest's :data:`NETWORK_FIELDS` (canonical JSON): it changes when the weights
    or the architecture do, not when results are added to the record."""
    networks = {field: manifest.get(field) for field in NETWORK_FIELDS}
    return sha256_hex(json.dumps(networks, sort_keys=True, separators=(",", ":")).encode())


def is_estimator_only(bundle_dir: Path) -> bool:
    """Whether the bundle in ``bundle_dir`` had its student trained under the allocation controller: it
    is that controller's estimator (``apc_node controller:=allocation``), not a policy of its own."""
    manifest = json.loads((Path(bundle_dir) / MANIFEST_FILE).read_text())
    stage2 = (manifest.get("config") or {}).get("stage2") or {}
    return stage2.get("acting_controller") == "allocation"


def is_land_gait(manifest: dict) -> bool:
    """Whether a bundle's manifest records the land gait's task (EnvConfig.locomotion in stage 1)."""
    overrides = ((manifest.get("config") or {}).get("stage1") or {}).get("env_overrides") or {}
    return isinstance(overrides, dict) and overrides.get("locomotion") is not None


def swimming_policies(root: Path) -> list[str]:
    """The names of the bundles under ``root`` that are swimming policies of their own: what the
    swimming evaluations run (not the allocation controller's estimator, not a land gait)."""
    names = []
    for path in sorted(Path(root).iterdir()):
        if (path / MANIFEST_FILE).is_file() and not is_estimator_only(path):
            if not is_land_gait(json.loads((path / MANIFEST_FILE).read_text())):
                names.append(path.name)
    return names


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


def read_verified_manifest(path: Path) -> dict:
    """The manifest of the bundle directory ``path``, after checking that both files are there, the
    manifest is an apc-policy-bundle/1 JSON, the weights match its SHA-256, and its interface is this
    code's. BundleError naming the bundle and the problem otherwise."""
    path = Path(path)
    manifest_path, weights_path = path / MANIFEST_FILE, path / WEIGHTS_FILE
    if not manifest_path.is_file() or not weights_path.is_file():
        raise BundleError(f"policy bundle {path} is missing {MANIFEST_FILE} or {WEIGHTS_FILE}")
    try:
        manifest = json.loads(manifest_path.read_text())
        weights_sha256 = file_sha256(weights_path)
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise BundleError(f"policy bundle {path}: {MANIFEST_FILE} is not valid JSON ({error})") from error
    except OSError as error:
        raise BundleError(f"policy bundle {path}: cannot read it ({error})") from error
    if not isinstance(manifest, dict) or manifest.get("format") != BUNDLE_FORMAT:
        raise BundleError(f"policy bundle {path}: not an {BUNDLE_FORMAT} bundle (foreign file?)")
    recorded_sha256 = required_field(manifest, "weights_sha256", path)
    if not isinstance(recorded_sha256, str):
        raise field_error(path, "weights_sha256", "must be the weights' SHA-256 as a hex string", recorded_sha256)
    if weights_sha256 != recorded_sha256:
        raise BundleError(f"policy bundle {path}: weights do not match the manifest's SHA-256 (tampered?)")
    differences = interface_differences(manifest.get("interface"))
    if differences:
        raise BundleError(
            f"policy bundle {path} was trained for a different observation/action "
            f"interface or robot than this code's (differs in: {', '.join(differences)}); "
            f"retrain or use a matching version"
        )
    return manifest
