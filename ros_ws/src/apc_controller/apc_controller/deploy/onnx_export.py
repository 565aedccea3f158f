"""Export a policy bundle's deployed chain (normaliser -> student -> policy -> predictor) as ONNX.

:func:`export_onnx` writes ``controller.onnx`` and ``controller.onnx.json`` into the bundle directory
(the contract is in :mod:`apc_controller.deploy.onnx_policy`), then loads them back with
:class:`~apc_controller.deploy.onnx_policy.OnnxPolicy` and checks the graph against the torch modules on
random observation windows. The graph is traced with torch's TorchScript-based exporter
(``dynamo=False``): the chain is a few fixed-shape layers, and that exporter gives one self-contained
file with a dynamic batch axis.
"""

from __future__ import annotations

import copy
import io
import json
import os
from pathlib import Path

import numpy as np
import onnx
import torch
import torch.nn as nn

from apc_common.observation import DISTURBANCE_SCALE_N, HISTORY_LENGTH, OBS_DIM
from apc_controller.deploy.onnx_policy import (
    FORCE,
    INPUT_NAME,
    META_FORMAT,
    META_NETWORKS_SHA256,
    META_WEIGHTS_SHA256,
    ONNX_FILE,
    ONNX_FORMAT,
    ONNX_RECORD_FILE,
    OnnxPolicy,
    output_names,
    output_widths,
)
from apc_controller.learning.bundle import PolicyBundle
from apc_controller.learning.manifest import BundleError, network_sha256, sha256_hex

#: The ONNX operator set of the export (onnxruntime 1.17 and later run it).
OPSET = 17
#: Largest difference between the exported graph and the torch modules that :func:`export_onnx` accepts,
#: in the networks' units (the force divided by DISTURBANCE_SCALE_N, as the predictor gives it), and
#: relative to the value where that is above 1 (float32 keeps about 7 significant digits).
EXPORT_TOLERANCE = 1e-5


class DeployedChain(nn.Module):
    """A loaded bundle's controller as one module: the raw observation window (batch, 50, 57) in;
    actions, and for APC the latent, the force [N, body frame] and the health in [0, 1], out."""

    def __init__(self, bundle: PolicyBundle) -> None:
        super().__init__()
        actor = bundle.actor
        if actor.obs_dim != OBS_DIM:
            raise BundleError(f"policy bundle {bundle.path}: the policy reads {actor.obs_dim} values, not {OBS_DIM}")
        # Copies, so that tracing cannot change the loaded bundle.
        self.normaliser = copy.deepcopy(actor.obs_normalizer)
        self.policy_mlp = copy.deepcopy(actor.mlp)
        self.deterministic_output = (
            actor.distribution.as_deterministic_output_module() if actor.distribution is not None else nn.Identity()
        )
        self.student = copy.deepcopy(bundle.student)
        self.predictor = copy.deepcopy(bundle.predictor)

    def forward(self, observation_history: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The outputs of :func:`~apc_controller.deploy.onnx_policy.output_names`, in that order."""
        # The normaliser is elementwise, so normalising the window equals the torch controller's window
        # of normalised observations; its last row is the current observation.
        normalised = self.normaliser(observation_history)
        current = normalised[:, -1]
        if self.student is None:
            return (self.deterministic_output(self.policy_mlp(current)),)
        latent = self.student(normalised)
        actions = self.deterministic_output(self.policy_mlp(torch.cat([current, latent], dim=-1)))
        if self.predictor is None:
            return actions, latent
        privileged = self.predictor(latent)  # build_privileged's units: force / DISTURBANCE_SCALE_N, health
        return actions, latent, privileged[:, :3] * DISTURBANCE_SCALE_N, privileged[:, 3:].clamp(0.0, 1.0)


def _write_atomically(path: Path, data: bytes) -> None:
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_bytes(data)
    os.replace(temporary, path)


def onnx_model_bytes(bundle: PolicyBundle) -> bytes:
    """The serialised ONNX model of ``bundle``'s chain, with the bundle's hashes in its metadata_props."""
    chain = DeployedChain(bundle).eval()
    names = output_names(bundle.latent_dim, bundle.predictor is not None)
    traced = io.BytesIO()
    with torch.no_grad():
        torch.onnx.export(
            chain,
            (torch.zeros(1, HISTORY_LENGTH, OBS_DIM),),
            traced,
            dynamo=False,
            opset_version=OPSET,
            input_names=[INPUT_NAME],
            output_names=names,
            dynamic_axes={name: {0: "batch"} for name in (INPUT_NAME, *names)},
        )
    model = onnx.load_from_string(traced.getvalue())
    onnx.helper.set_model_props(
        model,
        {
            META_FORMAT: ONNX_FORMAT,
            META_NETWORKS_SHA256: network_sha256(bundle.manifest),
            META_WEIGHTS_SHA256: bundle.manifest["weights_sha256"],
        },
    )
    model.doc_string = (
        f"APC controller of bundle {bundle.path.name}: {INPUT_NAME} (batch, {HISTORY_LENGTH}, {OBS_DIM}) "
        f"float32, the last observations oldest first, not normalised -> {', '.join(names)}"
    )
    onnx.checker.check_model(model)
    return model.SerializeToString()


def _largest_difference(bundle: PolicyBundle, policy: OnnxPolicy, windows: np.ndarray) -> float:
    chain = DeployedChain(bundle).eval()
    with torch.no_grad():
        expected = [out.numpy() for out in chain(torch.from_numpy(windows))]
    got = policy.inference.run(policy.output_names, {INPUT_NAME: windows})
    largest = 0.0
    for name, e, g in zip(policy.output_names, expected, got):
        unit = DISTURBANCE_SCALE_N if name == FORCE else 1.0
        largest = max(largest, float(np.max(np.abs(e - g) / unit / np.maximum(1.0, np.abs(e) / unit))))
    return largest


def export_onnx(bundle_dir: Path, seed: int = 0) -> Path:
    """Write ``controller.onnx`` and ``controller.onnx.json`` into ``bundle_dir`` (a bundle that
    :class:`~apc_controller.learning.bundle.PolicyBundle` loads), check them as described in the module
    docstring, and return the ONNX file's path. BundleError for a bundle that does not load or an
    export that differs from the torch modules by more than :data:`EXPORT_TOLERANCE`."""
    bundle = PolicyBundle(Path(bundle_dir))
    data = onnx_model_bytes(bundle)
    names = output_names(bundle.latent_dim, bundle.predictor is not None)
    widths = output_widths(bundle.latent_dim)
    record = {
        META_FORMAT: ONNX_FORMAT,
        "onnx_file": ONNX_FILE,
        "onnx_sha256": sha256_hex(data),
        META_NETWORKS_SHA256: network_sha256(bundle.manifest),
        META_WEIGHTS_SHA256: bundle.manifest["weights_sha256"],
        "kind": bundle.kind,
        "latent_dim": bundle.latent_dim,
        "input": {
            "name": INPUT_NAME,
            "shape": ["batch", HISTORY_LENGTH, OBS_DIM],
            "dtype": "float32",
            "meaning": "the last observations (apc_common.observation.build_observation), oldest first, "
            "not normalised; the last row is the current observation",
        },
        "outputs": {name: ["batch", widths[name]] for name in names},
        "opset": OPSET,
        "exported_with": {"torch": torch.__version__.split("+")[0], "onnx": onnx.__version__},
    }
    onnx_path, record_path = bundle.path / ONNX_FILE, bundle.path / ONNX_RECORD_FILE
    _write_atomically(onnx_path, data)
    _write_atomically(record_path, (json.dumps(record, indent=1) + "\n").encode())
    difference = _largest_difference(bundle, OnnxPolicy(bundle.path), _test_windows(bundle, seed))
    if not difference <= EXPORT_TOLERANCE:
        onnx_path.unlink()
        record_path.unlink()
        raise BundleError(
            f"policy bundle {bundle.path}: the exported {ONNX_FILE} differs from the torch modules by "
            f"{difference:.3g} (relative, more than {EXPORT_TOLERANCE}); nothing written"
        )
    return onnx_path


def _test_windows(bundle: PolicyBundle, seed: int, count: int = 8) -> np.ndarray:
    """Random observation windows around the normaliser's mean, three standard deviations wide: inputs of
    the scale the graph will see."""
    normaliser = bundle.actor.obs_normalizer
    mean = normaliser.mean.numpy() if hasattr(normaliser, "mean") else np.zeros(OBS_DIM)
    std = normaliser.std.numpy() if hasattr(normaliser, "std") else np.ones(OBS_DIM)
    noise = np.random.default_rng(seed).standard_normal((count, HISTORY_LENGTH, OBS_DIM))
    return (mean + 3.0 * std * noise).astype(np.float32)
