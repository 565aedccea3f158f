"""The ONNX export of the bundles: same outputs as the torch controller, bound to its bundle.

- Parity: ControllerStep over the torch bundle and over its controller.onnx (the shipped one, or for
  the other student architectures one exported here), fed the same observations of a batched-env
  rollout (disturbances, sensor noise, a thruster failure, a reset of one robot's controller half-way),
  agree at every step within 1e-5 in actions, latent and health, and in the force in the predictor's
  units (force / 50 N).
- The shipped exports (apc32, the default, and ppo) match their bundles' hashes.
- Refusals: a tampered ONNX file, another bundle's export, an export of older weights, metadata that
  names other weights, and a missing export are each a BundleError saying so.
- scripts/export_onnx.py writes a loadable export, and exits 1 with one line for a bad bundle.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from apc_common.observation import DISTURBANCE_SCALE_N
from apc_controller.controller_step import ControllerStep
from apc_controller.deploy.onnx_policy import ONNX_FILE, ONNX_RECORD_FILE, OnnxPolicy, verified_onnx
from apc_controller.learning.manifest import (
    MANIFEST_FILE,
    WEIGHTS_FILE,
    BundleError,
    file_sha256,
    network_sha256,
)

REPO = Path(__file__).resolve().parents[2]
POLICIES = REPO / "policies"
SHIPPED = sorted(p.name for p in POLICIES.iterdir() if (p / MANIFEST_FILE).is_file() and (p / ONNX_FILE).is_file())
#: Student architectures with no shipped export (policies/ stays under 5 MiB): exported by the test.
EXPORTED_HERE = ("apc16", "apc64", "apc32_paper_student")
TOLERANCE = 1e-5
STEPS, RESET_STEP, FAULT_STEP = 240, 120, 60


def _copy(name: str, tmp_path: Path) -> Path:
    return Path(shutil.copytree(POLICIES / name, tmp_path / name))


def _flip_a_bit(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01  # in the middle: tensor data
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def exported_here(tmp_path_factory) -> dict[str, Path]:
    """Copies of the EXPORTED_HERE bundles with a fresh export each."""
    from apc_controller.deploy.onnx_export import export_onnx

    root = tmp_path_factory.mktemp("exported")
    for name in EXPORTED_HERE:
        export_onnx(Path(shutil.copytree(POLICIES / name, root / name)))
    return {name: root / name for name in EXPORTED_HERE}


def _rollout_parity(bundle: Path) -> dict:
    """Both backends on the same observations; returns the largest difference per output and what the
    rollout exercised."""
    import torch

    from apc_controller.learning.bundle import PolicyBundle
    from apc_sim.batched_env import BatchedAmphibiousEnv

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = BatchedAmphibiousEnv(2, seed=7, nthread=1)
        with_torch = ControllerStep(PolicyBundle(bundle), 2)
        with_onnx = ControllerStep(OnnxPolicy(bundle), 2)
        never_reset = ControllerStep(OnnxPolicy(bundle), 2)
        largest = {"action": 0.0, "latent": 0.0, "force": 0.0, "health": 0.0}
        reset_effect, actions = 0.0, []
        obs = env.obs
        for t in range(STEPS):
            if t == FAULT_STEP:
                env.thrusters.set_health(1, 2, 0.0)  # robot 1's RL thruster fails
            if t == RESET_STEP:  # robot 0's controllers forget their history
                with_torch.reset(np.array([True, False]))
                with_onnx.reset(np.array([True, False]))
            a, b, c = with_torch.act(obs), with_onnx.act(obs), never_reset.act(obs)
            largest["action"] = max(largest["action"], float(np.max(np.abs(a.action - b.action))))
            if a.latent is not None:
                largest["latent"] = max(largest["latent"], float(np.max(np.abs(a.latent - b.latent))))
                force = np.abs(a.disturbance_force_body_n - b.disturbance_force_body_n) / DISTURBANCE_SCALE_N
                largest["force"] = max(largest["force"], float(np.max(force)))
                health = np.abs(a.thruster_health - b.thruster_health)
                largest["health"] = max(largest["health"], float(np.max(health)))
                if t == RESET_STEP:
                    reset_effect = float(np.max(np.abs(b.latent[0] - c.latent[0])))
            actions.append(a.action)
            obs = env.step(a.action)[0]
        env.close()
        return {"largest": largest, "reset_effect": reset_effect, "actions": np.array(actions), "last": a}
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize("name", SHIPPED + list(EXPORTED_HERE))
def test_onnx_controller_steps_like_the_torch_controller(name, exported_here):
    result = _rollout_parity(exported_here.get(name, POLICIES / name))
    largest = result["largest"]
    assert all(value <= TOLERANCE for value in largest.values()), f"{name}: largest differences {largest}"
    # The rollout must exercise what it compares: moving actions, and for APC a reset that changed the
    # latent (the history really restarted) and the failed thruster reported.
    assert np.ptp(result["actions"], axis=0).max() > 0.1
    if result["last"].latent is not None:
        assert result["reset_effect"] > 1e-3, "the reset did not change the latent: nothing was compared"
        assert np.all(np.isfinite(result["last"].thruster_health))


def test_every_shipped_policy_has_an_export_matching_its_bundle():
    assert "apc32" in SHIPPED and "ppo" in SHIPPED
    for name in SHIPPED:
        manifest, record, onnx_bytes = verified_onnx(POLICIES / name)
        assert record["onnx_sha256"] == file_sha256(POLICIES / name / ONNX_FILE)
        assert record["bundle_weights_sha256"] == file_sha256(POLICIES / name / WEIGHTS_FILE)
        assert record["bundle_networks_sha256"] == network_sha256(manifest)
        assert record["kind"] == manifest["kind"] and record["latent_dim"] == manifest["latent_dim"]
        policy = OnnxPolicy(POLICIES / name)
        assert (policy.kind, policy.latent_dim) == (manifest["kind"], manifest["latent_dim"])
        metadata = policy.inference.get_modelmeta().custom_metadata_map
        assert metadata["bundle_weights_sha256"] == manifest["weights_sha256"]


def test_a_tampered_onnx_file_is_refused(tmp_path):
    bundle = _copy("apc32", tmp_path)
    _flip_a_bit(bundle / ONNX_FILE)
    with pytest.raises(BundleError, match=f"{ONNX_FILE} does not match the SHA-256 .*tampered"):
        OnnxPolicy(bundle)


def test_another_bundles_export_is_refused(tmp_path):
    bundle = _copy("apc32", tmp_path)
    for file in (ONNX_FILE, ONNX_RECORD_FILE):
        shutil.copy(POLICIES / "ppo" / file, bundle / file)
    with pytest.raises(BundleError, match="belongs to another bundle or an older version .*stale"):
        OnnxPolicy(bundle)


def test_an_export_of_older_weights_is_refused(tmp_path):
    """A retrained bundle (new weights, manifest updated to them) with the export left from before."""
    bundle = _copy("apc32", tmp_path)
    _flip_a_bit(bundle / WEIGHTS_FILE)
    manifest = json.loads((bundle / MANIFEST_FILE).read_text())
    manifest["weights_sha256"] = file_sha256(bundle / WEIGHTS_FILE)
    (bundle / MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="older version .*re-export with 'python scripts/export_onnx.py"):
        OnnxPolicy(bundle)


def test_results_added_to_the_manifest_keep_the_export_valid(tmp_path):
    bundle = _copy("apc32", tmp_path)
    manifest = json.loads((bundle / MANIFEST_FILE).read_text())
    manifest["final_metrics"] = {"note": "re-evaluated"}
    (bundle / MANIFEST_FILE).write_text(json.dumps(manifest))
    assert OnnxPolicy(bundle).latent_dim == 32


def test_metadata_naming_other_weights_is_refused(tmp_path):
    """The graph's own metadata is checked too (a record and file rewritten to match each other)."""
    import onnx

    bundle = _copy("apc32", tmp_path)
    model = onnx.load(str(bundle / ONNX_FILE))
    for prop in model.metadata_props:
        if prop.key == "bundle_weights_sha256":
            prop.value = "0" * 64
    (bundle / ONNX_FILE).write_bytes(model.SerializeToString())
    record = json.loads((bundle / ONNX_RECORD_FILE).read_text())
    record["onnx_sha256"] = file_sha256(bundle / ONNX_FILE)
    (bundle / ONNX_RECORD_FILE).write_text(json.dumps(record))
    with pytest.raises(BundleError, match=f"in {ONNX_FILE}'s metadata"):
        OnnxPolicy(bundle)


def test_a_missing_export_is_refused(tmp_path):
    bundle = _copy("apc32", tmp_path)
    (bundle / ONNX_FILE).unlink()
    with pytest.raises(BundleError, match="has no ONNX export .*scripts/export_onnx.py"):
        OnnxPolicy(bundle)


def test_a_tampered_bundle_is_refused_before_its_export(tmp_path):
    bundle = _copy("apc32", tmp_path)
    _flip_a_bit(bundle / WEIGHTS_FILE)
    with pytest.raises(BundleError, match="weights do not match the manifest's SHA-256"):
        OnnxPolicy(bundle)


def test_export_script_writes_a_loadable_export(tmp_path):
    bundle = _copy("apc16", tmp_path)
    for file in (ONNX_FILE, ONNX_RECORD_FILE):
        (bundle / file).unlink(missing_ok=True)
    script = [sys.executable, str(REPO / "scripts" / "export_onnx.py")]
    result = subprocess.run([*script, str(bundle)], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"{bundle / ONNX_FILE}" in result.stdout
    policy = OnnxPolicy(bundle)
    assert policy.output_names == ["actions", "latent", "disturbance_force_body_n", "thruster_health"]
    assert policy.record["onnx_sha256"] == file_sha256(bundle / ONNX_FILE)
    refused = subprocess.run([*script, str(tmp_path / "no_bundle")], capture_output=True, text=True, timeout=600)
    assert refused.returncode == 1
    assert refused.stderr.strip().count("\n") == 0 and "missing manifest.json" in refused.stderr, refused.stderr
