"""A bundle's ONNX controller on onnxruntime, with numpy and no torch.

The export (``scripts/export_onnx.py``, :mod:`apc_controller.deploy.onnx_export`) writes two files into
the bundle directory:

- ``controller.onnx``: one graph, observation window in, everything the torch controller computes out.
  Input ``observation_history`` (batch, 50, 57) float32: the last 50 observations of
  :func:`apc_common.observation.build_observation`, oldest first, not normalised (the graph applies the
  bundle's normaliser); the last row is the current observation, the one the policy reads beside the
  latent. Outputs ``actions`` (batch, 16) in policy units, and for APC bundles ``latent``
  (batch, latent_dim), ``disturbance_force_body_n`` (batch, 3) [N, body frame] and ``thruster_health``
  (batch, 4) clipped to [0, 1] (before the fault latch, which keeps state and so runs here in numpy).
  Its metadata_props record the bundle's weights SHA-256 and its networks SHA-256
  (:func:`~apc_controller.learning.manifest.network_sha256`: the manifest fields the networks are built
  from, so results added to the manifest later do not make the export stale).
- ``controller.onnx.json``: the record: the ONNX file's SHA-256, the same bundle hashes, the inputs
  and outputs, the opset and the exporting versions.

:class:`OnnxPolicy` refuses (:class:`~apc_controller.learning.manifest.BundleError`) a bundle that fails
the torch loader's file checks, a missing export, an ONNX file whose bytes do not match the record
(tampered), and an export of another bundle or of an older version of this one (stale). Its
:meth:`OnnxPolicy.controller` keeps the history in :class:`~apc_controller.learning.history.
ObservationHistory` (the window training and the torch controller use) and the
:class:`~apc_controller.fault_latch.FaultLatch`, so it steps exactly like
:class:`~apc_controller.learning.bundle.BundleController`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnxruntime

from apc_common import robot_spec as spec
from apc_common.observation import HISTORY_LENGTH, OBS_DIM
from apc_controller.controller_step import PolicyOutput
from apc_controller.fault_latch import FaultLatch
from apc_controller.learning.history import ObservationHistory
from apc_controller.learning.manifest import BundleError, network_sha256, read_verified_manifest, sha256_hex

ONNX_FILE = "controller.onnx"
ONNX_RECORD_FILE = "controller.onnx.json"
ONNX_FORMAT = "apc-onnx-controller/1"
INPUT_NAME = "observation_history"
ACTIONS, LATENT, FORCE, HEALTH = "actions", "latent", "disturbance_force_body_n", "thruster_health"
#: The metadata_props keys of the export (and the record's keys for the same values).
META_FORMAT, META_NETWORKS_SHA256, META_WEIGHTS_SHA256 = "format", "bundle_networks_sha256", "bundle_weights_sha256"


def output_names(latent_dim: int, has_predictor: bool) -> list[str]:
    """The graph's outputs, in order, for a bundle with this latent size and predictor."""
    return [ACTIONS] + ([LATENT] if latent_dim else []) + ([FORCE, HEALTH] if has_predictor else [])


def output_widths(latent_dim: int) -> dict[str, int]:
    """Each output's width (its second dimension; the first is the batch)."""
    return {ACTIONS: spec.NUM_ACTIONS, LATENT: latent_dim, FORCE: 3, HEALTH: spec.NUM_THRUSTERS}


def _export_command(path: Path) -> str:
    return f"python scripts/export_onnx.py {path}"


def _read_record(path: Path) -> dict:
    record_path = path / ONNX_RECORD_FILE
    if not (path / ONNX_FILE).is_file() or not record_path.is_file():
        raise BundleError(
            f"policy bundle {path} has no ONNX export ({ONNX_FILE} and {ONNX_RECORD_FILE}): "
            f"run '{_export_command(path)}'"
        )
    try:
        record = json.loads(record_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as error:
        raise BundleError(f"policy bundle {path}: {ONNX_RECORD_FILE} is not readable JSON ({error})") from error
    if not isinstance(record, dict) or record.get(META_FORMAT) != ONNX_FORMAT:
        raise BundleError(f"policy bundle {path}: {ONNX_RECORD_FILE} is not an {ONNX_FORMAT} record (foreign file?)")
    return record


def _stale(path: Path, where: str) -> BundleError:
    return BundleError(
        f"policy bundle {path}: {ONNX_FILE} belongs to another bundle or an older version of this one "
        f"(the bundle SHA-256 {where} differs from this bundle's weights and networks: stale?); "
        f"re-export with '{_export_command(path)}'"
    )


def verified_onnx(path: Path) -> tuple[dict, dict, bytes]:
    """The manifest, the export record and the ONNX bytes of the bundle directory ``path``, after the
    checks of :func:`~apc_controller.learning.manifest.read_verified_manifest`, that the ONNX bytes
    match the record and that the record names this bundle's weights and networks. BundleError naming
    the problem otherwise."""
    path = Path(path)
    manifest = read_verified_manifest(path)
    record = _read_record(path)
    try:
        onnx_bytes = (path / ONNX_FILE).read_bytes()
    except OSError as error:
        raise BundleError(f"policy bundle {path}: cannot read {ONNX_FILE} ({error})") from error
    if sha256_hex(onnx_bytes) != record.get("onnx_sha256"):
        raise BundleError(
            f"policy bundle {path}: {ONNX_FILE} does not match the SHA-256 in {ONNX_RECORD_FILE} (tampered?); "
            f"re-export with '{_export_command(path)}'"
        )
    if (record.get(META_NETWORKS_SHA256), record.get(META_WEIGHTS_SHA256)) != (
        network_sha256(manifest),
        manifest["weights_sha256"],
    ):
        raise _stale(path, f"in {ONNX_RECORD_FILE}")
    return manifest, record, onnx_bytes


class OnnxPolicy:
    """A bundle's ONNX export loaded into onnxruntime (CPU). :meth:`controller` gives a stateful
    controller with :class:`~apc_controller.learning.bundle.BundleController`'s interface.

    ``intra_op_threads``: onnxruntime's threads per operator (1 is fastest for a batch of one).
    """

    def __init__(self, path: Path, intra_op_threads: int = 1) -> None:
        path = Path(path)
        manifest, record, onnx_bytes = verified_onnx(path)
        self.path, self.manifest, self.record = path, manifest, record
        self.kind = str(manifest["kind"])
        self.latent_dim = int(manifest["latent_dim"])
        self.has_predictor = bool(manifest["has_predictor"])
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = max(1, int(intra_op_threads))
        options.inter_op_num_threads = 1
        options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
        try:
            # From the bytes that were hashed, not the path again: what runs is what was checked.
            self.inference = onnxruntime.InferenceSession(
                onnx_bytes, sess_options=options, providers=["CPUExecutionProvider"]
            )
        except Exception as error:  # noqa: BLE001 - onnxruntime raises its own exception types
            message = " ".join(str(error).split())
            raise BundleError(f"policy bundle {path}: onnxruntime cannot load {ONNX_FILE} ({message})") from error
        metadata = self.inference.get_modelmeta().custom_metadata_map
        if (metadata.get(META_NETWORKS_SHA256), metadata.get(META_WEIGHTS_SHA256)) != (
            record[META_NETWORKS_SHA256],
            record[META_WEIGHTS_SHA256],
        ):
            raise _stale(path, f"in {ONNX_FILE}'s metadata")
        self.output_names = output_names(self.latent_dim, self.has_predictor)
        self._check_signature()

    def _check_signature(self) -> None:
        inputs = [(node.name, node.shape[1:]) for node in self.inference.get_inputs()]
        if inputs != [(INPUT_NAME, [HISTORY_LENGTH, OBS_DIM])]:
            raise BundleError(
                f"policy bundle {self.path}: {ONNX_FILE} takes {inputs}, not {INPUT_NAME} (batch, "
                f"{HISTORY_LENGTH}, {OBS_DIM})"
            )
        widths = output_widths(self.latent_dim)
        outputs = [(node.name, node.shape[1:]) for node in self.inference.get_outputs()]
        expected = [(name, [widths[name]]) for name in self.output_names]
        if outputs != expected:
            raise BundleError(f"policy bundle {self.path}: {ONNX_FILE} gives {outputs}, expected {expected}")

    def controller(self, num_envs: int = 1) -> "OnnxController":
        """A fresh stateful controller for ``num_envs`` parallel observation streams."""
        return OnnxController(self, num_envs)


class OnnxController:
    """Runs the ONNX graph on a stream of observations, keeping the 50-step history and the fault latch."""

    def __init__(self, policy: OnnxPolicy, num_envs: int = 1) -> None:
        self.policy = policy
        self.history = ObservationHistory(num_envs)
        self.fault_latch = FaultLatch(num_envs, spec.NUM_THRUSTERS)

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Forget the history and the latched failures (all envs, or those in ``env_mask`` at their next step)."""
        self.history.reset(env_mask)
        self.fault_latch.reset(env_mask)

    def step(self, obs: np.ndarray) -> PolicyOutput:
        """One 50 Hz step on observations (N, 57) from :func:`apc_common.observation.build_observation`."""
        window = self.history.push(np.asarray(obs, np.float32).reshape(-1, OBS_DIM))
        values = dict(
            zip(self.policy.output_names, self.policy.inference.run(self.policy.output_names, {INPUT_NAME: window}))
        )
        health = values.get(HEALTH)
        return PolicyOutput(
            values[ACTIONS].astype(np.float64),
            values.get(LATENT),
            values.get(FORCE),
            None if health is None else self.fault_latch(health),
        )
