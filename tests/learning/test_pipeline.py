"""The smoke pipeline end to end, network shapes, and the shipped-bundle contract."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from apc_common.observation import HISTORY_LENGTH, OBS_DIM, PRIVILEGED_DIM
from apc_controller.learning.bundle import BundleError, PolicyBundle, is_land_gait
from apc_controller.learning.models import Predictor, StudentEncoder, TeacherEncoder

REPO = Path(__file__).resolve().parents[2]


def test_smoke_pipeline_writes_checkpoints_logs_and_bundles(smoke_bundles):
    runs = smoke_bundles["runs"]
    for stage in ("stage1", "stage2"):
        progress = json.loads((runs / "apc32_smoke" / stage / "progress.json").read_text())
        assert progress["iterations"] == 3 and progress["env_steps"] > 0
        # one event file per stage although stage 1 ran in 3 chunks (rsl-rl alone opens one per learn())
        event_files = list((runs / "apc32_smoke" / stage).glob("events.out.tfevents.*"))
        assert len(event_files) == 1, event_files
        logged = EventAccumulator(str(event_files[0])).Reload()
        tag = "Loss/learning_rate" if stage == "stage1" else "stage2/loss_stu"
        assert [event.step for event in logged.Scalars(tag)] == ([0, 1, 2] if stage == "stage1" else [1, 2, 3])
    # rsl-rl saves model_<it>.pt after every chunk (iterations 0, 1, 2 here); only every 500th is kept
    assert sorted(p.name for p in (runs / "apc32_smoke" / "stage1").glob("model_*.pt")) == ["model_0.pt"]
    manifest = json.loads((smoke_bundles["apc32"] / "manifest.json").read_text())
    for key in ("config", "seed", "stage1", "stage2", "machine", "git_commit", "weights_sha256", "command_wall_time_s"):
        assert key in manifest
    assert manifest["kind"] == "apc" and manifest["has_student"] and manifest["has_predictor"]
    ppo = json.loads((smoke_bundles["ppo"] / "manifest.json").read_text())
    assert ppo["kind"] == "ppo" and not ppo["has_student"] and ppo["latent_dim"] == 0


def test_network_shapes_match_the_paper(smoke_bundles):
    bundle = PolicyBundle(smoke_bundles["apc32"])
    policy_layers = [m for m in bundle.actor.mlp if isinstance(m, torch.nn.Linear)]
    assert [(layer.in_features, layer.out_features) for layer in policy_layers] == [
        (OBS_DIM + 32, 32),
        (32, 32),
        (32, 16),
    ]
    teacher = [m for m in bundle.actor.teacher_encoder.mlp if isinstance(m, torch.nn.Linear)]
    assert [(layer.in_features, layer.out_features) for layer in teacher] == [(PRIVILEGED_DIM, 32), (32, 32), (32, 32)]
    # The default student is larger than the paper's (64 channels, a hidden head layer of 128); the paper's
    # own CNN is a configuration, checked layer by layer in the next test.
    conv1, conv2 = [m for m in bundle.student.conv if isinstance(m, torch.nn.Conv1d)]
    assert (conv1.in_channels, conv1.out_channels, conv1.kernel_size, conv1.stride) == (OBS_DIM, 64, (3,), (2,))
    assert (conv2.in_channels, conv2.out_channels, conv2.kernel_size, conv2.stride) == (64, 64, (5,), (1,))
    head = [m for m in bundle.student.head.modules() if isinstance(m, torch.nn.Linear)]
    assert [(layer.in_features, layer.out_features) for layer in head] == [(20 * 64, 128), (128, 32)]
    predictor = [m for m in bundle.predictor.mlp if isinstance(m, torch.nn.Linear)]
    assert [(layer.in_features, layer.out_features) for layer in predictor] == [
        (32, 32),
        (32, 32),
        (32, PRIVILEGED_DIM),
    ]
    assert bundle.student.architecture() == {
        "channels": [64, 64],
        "kernels": [3, 5],
        "strides": [2, 1],
        "head_hidden_dims": [128],
    }
    for latent in (16, 64):
        assert StudentEncoder(latent)(torch.zeros(2, HISTORY_LENGTH, OBS_DIM)).shape == (2, latent)
        assert TeacherEncoder(latent)(torch.zeros(2, PRIVILEGED_DIM)).shape == (2, latent)
        assert Predictor(latent)(torch.zeros(2, latent)).shape == (2, PRIVILEGED_DIM)


def test_bundle_yields_finite_actions_and_estimates_over_a_50_step_history(smoke_bundles):
    controller = PolicyBundle(smoke_bundles["apc32"]).controller(1)
    rng = np.random.default_rng(0)
    for _ in range(HISTORY_LENGTH + 5):
        out = controller.step(rng.normal(size=(1, OBS_DIM)))
    assert out.actions.shape == (1, 16) and np.all(np.isfinite(out.actions))
    assert out.latent.shape == (1, 32) and np.all(np.isfinite(out.latent))
    assert out.disturbance_force_body_n.shape == (1, 3) and np.all(np.isfinite(out.disturbance_force_body_n))
    assert out.thruster_health.shape == (1, 4) and np.all((out.thruster_health >= 0) & (out.thruster_health <= 1))
    ppo_out = PolicyBundle(smoke_bundles["ppo"]).controller(1).step(np.zeros((1, OBS_DIM)))
    assert np.all(np.isfinite(ppo_out.actions)) and ppo_out.disturbance_force_body_n is None


def test_history_changes_the_student_latent(smoke_bundles):
    """The student really reads the history: a different past gives a different latent."""
    bundle = PolicyBundle(smoke_bundles["apc32"])
    a, b = bundle.controller(1), bundle.controller(1)
    rng = np.random.default_rng(1)
    last = rng.normal(size=(1, OBS_DIM))
    for _ in range(10):
        a.step(rng.normal(size=(1, OBS_DIM)))
        b.step(np.zeros((1, OBS_DIM)))
    assert not np.allclose(a.step(last).latent, b.step(last).latent)


def _copy(bundle: Path, tmp_path: Path) -> Path:
    target = tmp_path / "bundle"
    shutil.copytree(bundle, target)
    return target


def test_tampered_weights_are_refused(smoke_bundles, tmp_path):
    bundle = _copy(smoke_bundles["apc32"], tmp_path)
    weights = bytearray((bundle / "weights.safetensors").read_bytes())
    weights[-10] ^= 0xFF
    (bundle / "weights.safetensors").write_bytes(bytes(weights))
    with pytest.raises(BundleError, match="SHA-256"):
        PolicyBundle(bundle)


def test_foreign_or_missing_files_are_refused(smoke_bundles, tmp_path):
    with pytest.raises(BundleError, match="missing"):
        PolicyBundle(tmp_path / "nothing_here")
    bundle = _copy(smoke_bundles["apc32"], tmp_path)
    (bundle / "manifest.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(BundleError, match="foreign"):
        PolicyBundle(bundle)
    (bundle / "manifest.json").write_text("\x80not json")
    with pytest.raises(BundleError):
        PolicyBundle(bundle)


def test_a_pickle_in_place_of_the_weights_is_refused_without_running_it(smoke_bundles, tmp_path):
    import pickle

    bundle = _copy(smoke_bundles["apc32"], tmp_path)
    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self):
            return (Path.touch, (marker,))

    (bundle / "weights.safetensors").write_bytes(pickle.dumps(Exploit()))
    manifest = json.loads((bundle / "manifest.json").read_text())
    import hashlib

    manifest["weights_sha256"] = hashlib.sha256((bundle / "weights.safetensors").read_bytes()).hexdigest()
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError):
        PolicyBundle(bundle)
    assert not marker.exists()


def test_architecture_mismatch_is_refused(smoke_bundles, tmp_path):
    bundle = _copy(smoke_bundles["apc32"], tmp_path)
    manifest = json.loads((bundle / "manifest.json").read_text())
    manifest["actor_cfg"]["hidden_dims"] = [64, 64]
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="architecture"):
        PolicyBundle(bundle)


def test_a_malformed_or_mismatched_student_architecture_is_refused(smoke_bundles, tmp_path):
    """The manifest's student_cfg builds the student: a non-list or code-like value is refused with a clear
    message, and a size that does not fit the weights is an architecture mismatch."""
    bundle = _copy(smoke_bundles["apc32"], tmp_path)
    manifest = json.loads((bundle / "manifest.json").read_text())
    assert manifest["student_cfg"] == {
        "channels": [64, 64],
        "kernels": [3, 5],
        "strides": [2, 1],
        "head_hidden_dims": [128],
    }
    for bad, message in (
        (["channels", "__import__('os')"], "student_cfg.channels must be a list"),
        (["channels", [32, -1]], "student_cfg.channels must be a list"),
        (["kernels", [3]], "student_cfg.kernels must be a list"),
        (["strides", 2], "student_cfg.strides must be a list"),
        (["activation", ["relu"]], "student_cfg must be a dict with keys"),
        (["channels", [32, 32]], "architecture"),
    ):
        broken = {**manifest, "student_cfg": {**manifest["student_cfg"], bad[0]: bad[1]}}
        (bundle / "manifest.json").write_text(json.dumps(broken))
        with pytest.raises(BundleError, match=message):
            PolicyBundle(bundle)


def test_the_papers_student_is_a_configuration_recorded_in_its_bundle(smoke_bundles, tmp_path):
    """stage2.student_channels / student_head_hidden_dims size the student; [32, 32] and [] give the paper's
    CNN layer for layer; the bundle records the size, loads it back and runs it; bad sizes are refused."""
    import subprocess
    import sys

    from apc_controller.learning.config import make_config
    from apc_controller.learning.runners import build_student

    out = tmp_path / "paper"
    command = [
        sys.executable,
        str(REPO / "scripts" / "train.py"),
        "--config",
        "apc32",
        "--smoke",
        "--quiet",
        "--threads",
        "1",
        "--runs",
        str(tmp_path / "runs"),
        "--teacher-bundle",
        str(smoke_bundles["apc32"]),
    ]
    result = subprocess.run(
        command
        + [
            "--export",
            str(out),
            "--set",
            "stage2.student_channels=[32,32]",
            "--set",
            "stage2.student_head_hidden_dims=[]",
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads((out / "manifest.json").read_text())["student_cfg"]["head_hidden_dims"] == []
    bundle = PolicyBundle(out)
    conv1, conv2 = [m for m in bundle.student.conv if isinstance(m, torch.nn.Conv1d)]
    assert (conv1.in_channels, conv1.out_channels, conv1.kernel_size, conv1.stride) == (OBS_DIM, 32, (3,), (2,))
    assert (conv2.in_channels, conv2.out_channels, conv2.kernel_size, conv2.stride) == (32, 32, (5,), (1,))
    # 50 -> (50 - 3) // 2 + 1 = 24 -> 24 - 5 + 1 = 20 time steps x 32 channels, flatten, Linear -> z'
    assert isinstance(bundle.student.head, torch.nn.Linear)
    assert (bundle.student.head.in_features, bundle.student.head.out_features) == (20 * 32, 32)
    out_step = bundle.controller(1).step(np.zeros((1, OBS_DIM)))
    assert np.all(np.isfinite(out_step.latent)) and np.all(np.isfinite(out_step.disturbance_force_body_n))
    cfg = make_config("apc32")
    for channels, head_dims in (([32], []), ([32, 0], []), ([32, 32], [1.5])):
        cfg.stage2.student_channels, cfg.stage2.student_head_hidden_dims = channels, head_dims
        with pytest.raises(ValueError, match="student_channels must be two positive ints"):
            build_student(32, cfg.stage2)


@pytest.mark.parametrize(
    "key, value",
    [
        ("joint_action_scale_rad", 0.25),
        ("thrust_limits_n", [-40.0, 60.0]),
        ("thruster_geometry", {"cant_outward_rad": 0.5}),
    ],
)
def test_interface_or_robot_mismatch_is_refused_naming_the_difference(smoke_bundles, tmp_path, key, value):
    """A bundle trained for another action scaling, thrust limit or thruster layout must not load (it
    would act on a robot it was not trained for); the error names what differs."""
    bundle = _copy(smoke_bundles["apc32"], tmp_path)
    manifest = json.loads((bundle / "manifest.json").read_text())
    manifest["interface"][key] = value
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match=f"interface or robot .*differs in: {key}\\)"):
        PolicyBundle(bundle)


@pytest.mark.parametrize("name", ["apc32", "apc32_paper_student", "ppo", "walk"])
def test_shipped_policies_load_and_act(name):
    path = REPO / "policies" / name
    if not (path / "manifest.json").exists():
        pytest.skip(f"{path} not shipped yet")
    controller = PolicyBundle(path).controller(1)
    out = controller.step(np.zeros((1, OBS_DIM)))
    assert np.all(np.isfinite(out.actions))


def test_shipped_policies_are_small():
    total = (
        sum(f.stat().st_size for f in (REPO / "policies").rglob("*") if f.is_file())
        if (REPO / "policies").exists()
        else 0
    )
    assert total < 6 * 1024 * 1024  # eight swimming bundles, the land gait, their tables and ONNX exports


def test_fault_evaluation_splits_failures_by_how_hard_the_thruster_worked(smoke_bundles):
    """evaluate_faults: one failure per episode, and its thrust bands partition those failures."""
    from apc_controller.evaluation.evaluate import THRUST_BANDS_N, evaluate_faults

    summary = evaluate_faults(PolicyBundle(smoke_bundles["apc32"]), episodes=6, seed=3, nthread=1)
    bands = summary["by_failed_thruster_thrust"]
    assert [tuple(b["thrust_n"]) for b in bands] == list(THRUST_BANDS_N)
    assert 1 <= summary["failures"] <= 6  # a smoke policy may tip over before its failure
    assert sum(b["failures"] for b in bands) == summary["failures"]
    assert sum(b["identified"] for b in bands) == summary["identified"]
    assert all(0 <= b["identified"] <= b["failures"] for b in bands)


def test_teacher_evaluation_runs_a_stage1_checkpoint_on_the_true_privileged_vector(smoke_bundles):
    """evaluate.py --teacher's core: the APC teacher's actions depend on p, PPO's do not; the tracking
    record has its deficit split."""
    from apc_controller.evaluation.evaluate import TeacherPolicy, evaluate_tracking
    from apc_controller.learning.config import make_config

    obs = np.zeros((2, OBS_DIM))
    privileged = np.zeros((2, PRIVILEGED_DIM))
    privileged[1, :3] = 1.0  # a 50 N push in env 1 only
    apc = TeacherPolicy(make_config("apc32_smoke"), smoke_bundles["runs"] / "apc32_smoke" / "stage1" / "checkpoint.pt")
    actions = apc.controller(2).step(obs, privileged).actions
    assert actions.shape == (2, 16) and np.isfinite(actions).all()
    # float32 rows of one batch may take different BLAS kernels: compare with float32 tolerances
    assert np.abs(actions[0] - actions[1]).max() > 1e-3
    ppo = TeacherPolicy(make_config("ppo_smoke"), smoke_bundles["runs"] / "ppo_smoke" / "stage1" / "checkpoint.pt")
    ppo_actions = ppo.controller(2).step(obs, privileged).actions
    np.testing.assert_allclose(ppo_actions[0], ppo_actions[1], rtol=1e-5, atol=1e-6)
    result = evaluate_tracking(apc, 50.0, episodes=2, seed=5, nthread=1)
    assert 0.0 <= result["tracking"][0] <= 1.0 and "disturbance_mae_n" not in result
    assert sum(result["tracking_deficit"].values()) == pytest.approx(1.0 - result["tracking"][0], abs=1e-9)


def test_evaluate_script_prints_a_teacher_table_and_refuses_an_unknown_config(smoke_bundles, tmp_path):
    import subprocess
    import sys

    checkpoint = smoke_bundles["runs"] / "apc32_smoke" / "stage1" / "checkpoint.pt"
    command = [
        sys.executable,
        str(REPO / "scripts" / "evaluate.py"),
        "--teacher",
        str(checkpoint),
        "--episodes",
        "2",
        "--levels",
        "0",
        "--threads",
        "1",
    ]
    out = tmp_path / "teacher.json"
    result = subprocess.run(
        command + ["--config", "apc32_smoke", "--json", str(out)], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "| 0 | " in result.stdout and "| teacher | 0 |" in result.stdout and "yaw_rate" in result.stdout
    written = json.loads(out.read_text())
    assert written["seed"] == 1000 and len(written["tracking"]["0"]["per_episode_tracking"]) == 2
    assert f"| 0 | {written['tracking']['0']['tracking'][0]:.3f} ± " in result.stdout
    bad = subprocess.run(command + ["--config", "apc33"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "unknown training configuration 'apc33'" in bad.stderr
    no_teacher = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "evaluate.py"), "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert no_teacher.returncode == 2 and "--json goes with --teacher" in no_teacher.stderr


def test_compare_results_pairs_two_evaluations_of_the_same_episodes(tmp_path):
    """compare_results.py prints evaluate.compare's A - B per common level: paired for the shipped
    bundles (same seeded episodes), Welch once the seeds differ; unreadable input exits 2."""
    import subprocess
    import sys

    from apc_controller.evaluation.evaluate import compare

    script = [sys.executable, str(REPO / "scripts" / "analysis" / "compare_results.py")]
    apc, ppo = REPO / "policies" / "apc32", REPO / "policies" / "ppo"
    result = subprocess.run(script + [str(apc), str(ppo)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    stored = {p.name: json.loads((p / "evaluation.json").read_text())["tracking"] for p in (apc, ppo)}
    for level in ("0", "50", "80"):
        diff = compare(stored["apc32"][level], stored["ppo"][level])
        (d_track, h_track), (d_rmse, h_rmse) = diff["tracking_diff"], diff["rmse_diff"]
        assert f"| {d_track:+.3f} ± {h_track:.3f} | {d_rmse:+.3f} ± {h_rmse:.3f} |" in result.stdout
    assert result.stdout.count("| paired |") == 3
    other = json.loads((ppo / "evaluation.json").read_text())
    other["tracking"] = {"50": {**other["tracking"]["50"], "seed": 7}}  # another episode set, one level
    (tmp_path / "other.json").write_text(json.dumps(other))
    welch = subprocess.run(
        script + [str(apc), str(tmp_path / "other.json")], capture_output=True, text=True, timeout=120
    )
    assert welch.returncode == 0 and "| welch |" in welch.stdout and "| 0 |" not in welch.stdout
    (tmp_path / "broken.json").write_text('{"tracking": {"0": {"tracking": [0.9, 0.01]}}}')
    for bad in (tmp_path / "broken.json", tmp_path / "missing.json", REPO / "README.md"):
        refused = subprocess.run(script + [str(bad), str(ppo)], capture_output=True, text=True, timeout=120)
        assert refused.returncode == 2 and "[compare_results]" in refused.stderr, refused.stderr


def test_evaluate_script_writes_results_manifest_metrics_and_the_hold_still_table(smoke_bundles, tmp_path):
    """evaluate.py on a (smoke) bundle: evaluation.json, the manifest's final_metrics and EVALUATION.md
    agree, including the hold-still run (every command zero)."""
    import subprocess
    import sys

    shutil.copytree(smoke_bundles["apc32"], tmp_path / "apc32")
    command = [
        sys.executable,
        str(REPO / "scripts" / "evaluate.py"),
        "--root",
        str(tmp_path),
        "--episodes",
        "2",
        "--levels",
        "0",
        "--fault-episodes",
        "2",
        "--scenario-episodes",
        "2",
        "--threads",
        "1",
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    stored = json.loads((tmp_path / "apc32" / "evaluation.json").read_text())
    held = stored["hold_still"]
    assert held["command"] == [0.0, 0.0, 0.0, 0.0] and held["episodes"] == 2
    # the mean drift speed over episodes is at least the speed of the mean drift (a mean of norms)
    assert held["linear_error_mps"] >= float(np.linalg.norm(held["response"][:3])) - 1e-9
    manifest = json.loads((tmp_path / "apc32" / "manifest.json").read_text())
    assert manifest["final_metrics"]["hold_still"] == held
    report = (tmp_path / "EVALUATION.md").read_text()
    row = "| apc32 | " + " | ".join(f"{v:+.3f}" for v in held["response"])
    assert "Told to hold still" in report and row in report
    assert f"{held['linear_error_mps']:.3f} ± {held['linear_error_ci95_mps']:.3f} |" in report
    # the model-based controllers are rows too: the oracle always, the estimated one only with its
    # estimator bundle in the root (skipped here, said so)
    assert "| allocation_oracle | 0 |" in report and "| allocation |" not in report
    assert "allocation: skipped" in result.stdout
    assert "held 50 N push from the reset" in report and set(stored["push_rejection"]) == {
        "push",
        "push_-y",
        "push_+x",
        "push_-x",
        "push_+z",
        "push_-z",
    }


def test_evaluate_report_only_rebuilds_the_tables_from_stored_results(tmp_path):
    """--report-only evaluates nothing: EVALUATION.md from the shipped evaluation.json files, with the
    APC - PPO difference paired (the same seeded episodes); results of different settings are refused."""
    import subprocess
    import sys

    from apc_controller.evaluation.evaluate import compare

    for name in ("apc32", "ppo"):
        (tmp_path / name).mkdir()
        shutil.copy(REPO / "policies" / name / "manifest.json", tmp_path / name)
        shutil.copy(REPO / "policies" / name / "evaluation.json", tmp_path / name)
    command = [sys.executable, str(REPO / "scripts" / "evaluate.py"), "--root", str(tmp_path), "--report-only"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    report = (tmp_path / "EVALUATION.md").read_text()
    assert "paired over the same seeded episodes" in report and "--report-only" in report
    stored = {n: json.loads((tmp_path / n / "evaluation.json").read_text()) for n in ("apc32", "ppo")}
    expected = compare(stored["apc32"]["tracking"]["50"], stored["ppo"]["tracking"]["50"])
    mean, half = expected["tracking_diff"]
    assert f"| 50 | {mean:.3f} ± {half:.3f} |" in report
    for name in ("apc32", "ppo"):  # nothing but the report written
        assert (tmp_path / name / "manifest.json").read_bytes() == (
            REPO / "policies" / name / "manifest.json"
        ).read_bytes()
    stored["ppo"]["seed"] += 1
    (tmp_path / "ppo" / "evaluation.json").write_text(json.dumps(stored["ppo"]))
    bad = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "different settings" in bad.stderr


def test_scenario_evaluation_replays_the_ros_behaviour_tests(smoke_bundles):
    from apc_controller.evaluation.evaluate import PUSH_DIRECTIONS, evaluate_scenarios

    apc = evaluate_scenarios(PolicyBundle(smoke_bundles["apc32"]), episodes=3, seed=4, nthread=1)
    assert set(apc) == {"forward", "restart", *PUSH_DIRECTIONS}
    for r in apc.values():
        assert r["episodes"] == 3 and 0.0 <= r["within_bar"] <= 1.0 and np.isfinite(r["mean"][0])
    assert apc["push"]["mean"][0] > 0.0 and apc["push"]["worst"] >= apc["push"]["mean"][0]
    assert len({round(apc[d]["mean"][0], 6) for d in PUSH_DIRECTIONS}) == len(PUSH_DIRECTIONS)  # six pushes
    ppo = evaluate_scenarios(PolicyBundle(smoke_bundles["ppo"]), episodes=3, seed=4, nthread=1)
    assert set(ppo) == {"forward", "restart"}  # no estimates, no push scenario


def test_push_directions_are_horizontal_body_axes_or_world_z():
    from apc_controller.evaluation.evaluate import SCENARIO_PUSH_N, push_force_world_n
    from apc_sim.batched_env import BatchedAmphibiousEnv

    env = BatchedAmphibiousEnv(3, seed=3, nthread=1)
    try:
        for _ in range(30):  # let the robots yaw and tilt a little
            env.step(np.random.default_rng(0).uniform(-1, 1, (3, 16)))
        along_x, along_y = push_force_world_n(env, 0, 1.0), push_force_world_n(env, 1, -1.0)
        np.testing.assert_allclose(np.linalg.norm(along_y, axis=1), SCENARIO_PUSH_N)
        assert np.all(along_x[:, 2] == 0.0) and np.all(along_y[:, 2] == 0.0)
        # horizontal projections of body x and y: orthogonal up to the (small) tilt
        assert np.all(np.abs(np.sum(along_x * along_y, axis=1)) / SCENARIO_PUSH_N**2 < 0.2)
        np.testing.assert_allclose(push_force_world_n(env, 2, -1.0), [[0.0, 0.0, -SCENARIO_PUSH_N]] * 3)
    finally:
        env.close()


def test_a_new_student_trains_for_a_shipped_bundle_and_keeps_its_actor(smoke_bundles, tmp_path):
    """train.py --teacher-bundle: stage 2 on a bundle's frozen actor; the export carries that actor
    unchanged and a new student; a bundle of another latent size or with tampered weights is refused
    before any training (exit 2, nothing written)."""
    import subprocess
    import sys

    from safetensors.torch import load_file

    source = smoke_bundles["apc32"]
    out = tmp_path / "new_student"
    command = [
        sys.executable,
        str(REPO / "scripts" / "train.py"),
        "--config",
        "apc32",
        "--smoke",
        "--quiet",
        "--threads",
        "1",
        "--runs",
        str(tmp_path / "runs"),
        "--seed",
        "11",
    ]
    result = subprocess.run(
        command + ["--teacher-bundle", str(source), "--export", str(out)], capture_output=True, text=True, timeout=240
    )
    assert result.returncode == 0, result.stderr[-2000:]
    old, new = load_file(str(source / "weights.safetensors")), load_file(str(out / "weights.safetensors"))
    actor_keys = [k for k in old if k.startswith("actor.")]
    assert actor_keys and all(torch.equal(old[k], new[k]) for k in actor_keys)
    assert not torch.equal(old["student.conv.0.weight"], new["student.conv.0.weight"])  # seed 11: a new student
    manifest = json.loads((out / "manifest.json").read_text())
    assert (
        manifest["teacher_bundle"]["weights_sha256"]
        == json.loads((source / "manifest.json").read_text())["weights_sha256"]
    )
    assert manifest["stage1"]["iterations"] == 3 and manifest["stage2"]["iterations"] == 3

    wrong_size = subprocess.run(
        [*command[:3], "apc16", *command[4:], "--teacher-bundle", str(source), "--runs", str(tmp_path / "runs16")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert wrong_size.returncode == 2 and "does not fit configuration apc16_smoke" in wrong_size.stderr
    assert not (tmp_path / "runs16").exists()
    tampered = tmp_path / "tampered"
    shutil.copytree(source, tampered)
    weights = bytearray((tampered / "weights.safetensors").read_bytes())
    weights[-1] ^= 0xFF
    (tampered / "weights.safetensors").write_bytes(bytes(weights))
    refused = subprocess.run(
        command + ["--teacher-bundle", str(tampered), "--runs", str(tmp_path / "runs_t")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert refused.returncode == 2 and "tampered" in refused.stderr and not (tmp_path / "runs_t").exists()


def test_command_response_holds_each_command_and_reports_the_steady_velocity(smoke_bundles):
    """evaluate_command_response: the shipped apc32 swims forward / backward on a held +-1 m/s command
    (its response has the command's sign and most of its size), errors are response - command, and a
    teacher checkpoint (privileged path) runs too."""
    from apc_controller.evaluation.evaluate import TeacherPolicy, evaluate_command_response
    from apc_controller.learning.config import make_config

    commands = np.array([[1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]])
    shipped = REPO / "policies" / "apc32"
    if (shipped / "manifest.json").exists():
        rows = evaluate_command_response(
            PolicyBundle(shipped), commands, episodes=2, seed=1, duration_s=4.0, settle_s=3.0, nthread=1
        )
        assert [r["command"] for r in rows] == commands.tolist()
        assert rows[0]["response"][0] > 0.7 and rows[1]["response"][0] < -0.7
        for r in rows:
            np.testing.assert_allclose(np.subtract(r["response"], r["command"]), r["error"])
            assert r["terminated"] == 0 and r["linear_error_mps"] >= abs(r["error"][0]) - 1e-9
    teacher = TeacherPolicy(
        make_config("apc32_smoke"), smoke_bundles["runs"] / "apc32_smoke" / "stage1" / "checkpoint.pt"
    )
    rows = evaluate_command_response(teacher, commands[:1], episodes=2, seed=1, duration_s=1.0, settle_s=0.5, nthread=1)
    assert len(rows) == 1 and rows[0]["episodes"] == 2
    assert np.isfinite(rows[0]["linear_error_mps"]) or rows[0]["terminated"] == 2  # nan only if none survived
    pushed = evaluate_command_response(
        teacher,
        commands[:1],
        episodes=2,
        seed=1,
        duration_s=1.0,
        settle_s=0.5,
        push_world_n=(80.0, 0.0, 0.0),
        nthread=1,
    )
    assert not np.allclose(pushed[0]["response"], rows[0]["response"])  # the held force acts
    with pytest.raises(ValueError, match="commands must be"):
        evaluate_command_response(teacher, np.zeros((2, 3)))


def test_command_response_script_prints_a_table_and_needs_a_policy(smoke_bundles):
    import subprocess
    import sys

    script = [sys.executable, str(REPO / "scripts" / "analysis" / "command_response.py")]
    ok = subprocess.run(
        script + [str(smoke_bundles["apc32"]), "--episodes", "1"], capture_output=True, text=True, timeout=300
    )
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert "| (+0.00, +0.00, +0.00, +0.00) |" in ok.stdout and "| (+0.00, -0.50, +0.00, +0.00) |" in ok.stdout
    none = subprocess.run(script, capture_output=True, text=True, timeout=120)
    assert none.returncode == 2 and "at least one bundle" in none.stderr
    bad = subprocess.run(script + ["/nonexistent/bundle"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "[command_response]" in bad.stderr


def test_whole_pipeline_gives_stage2_its_own_torch_threads(tmp_path):
    """Stage 1 runs torch on one thread; stage 2 of the same command must not inherit it (on one thread
    the student trains about 1.5x slower): without --threads it gets the default (2 on this machine),
    with --torch-threads N both stages get N."""
    import subprocess
    import sys

    from apc_sim.batched_env import default_nthread

    base = [sys.executable, str(REPO / "scripts" / "train.py"), "--config", "apc32", "--smoke", "--quiet"]
    for extra, expected in (([], (1, default_nthread())), (["--torch-threads", "1"], (1, 1))):
        out = tmp_path / f"bundle{len(extra)}"
        result = subprocess.run(
            base + ["--runs", str(tmp_path / f"runs{len(extra)}"), "--export", str(out)] + extra,
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert result.returncode == 0, result.stderr[-2000:]
        recorded = json.loads((out / "manifest.json").read_text())["machine"]
        assert (recorded["torch_threads_stage1"], recorded["torch_threads_stage2"]) == expected


def test_the_land_gait_trains_and_exports_a_walking_bundle(tmp_path):
    """``train.py --config walk --smoke``: PPO on dry land, one stage, a bundle that records
    its task (so the swimming evaluations leave it out) and acts."""
    out = tmp_path / "walk"
    result = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "train.py"), "--config", "walk", "--smoke", "--quiet"]
        + ["--runs", str(tmp_path / "runs"), "--export", str(out), "--threads", "1"],
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert result.returncode == 0, result.stderr[-2000:]
    bundle = PolicyBundle(out)
    assert is_land_gait(bundle.manifest) and bundle.student is None
    assert bundle.manifest["config"]["stage1"]["env_overrides"]["water"] == {"enabled": False}
    assert np.all(np.isfinite(bundle.controller(2).step(np.zeros((2, OBS_DIM))).actions))
