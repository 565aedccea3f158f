"""Malformed input files are refused with one clear line, never a traceback or a silent acceptance.

Scenario files (sim_node's ``scenario_file``) are checked against the schema of
``apc_sim.world_processes.Scenario.from_file``; policy bundle manifests by ``PolicyBundle``. Both are
tested in-process and through ``ros2 run``, where a bad file must end the node with exit code 1 and a
single ``[node] ERROR: cannot start: ...`` line.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import REPO_ROOT, node_env, require_sourced_env

from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.simulator import load_scenario
from apc_sim.world_processes import Scenario

MISSION = REPO_ROOT / "scripts" / "missions" / "default.json"
APC32 = REPO_ROOT / "policies" / "apc32"


def _refusal(path: Path) -> str:
    """The message of the ValueError that loading scenario file ``path`` raises (one line)."""
    with pytest.raises(ValueError) as info:
        Scenario.from_file(path)
    message = str(info.value)
    assert "\n" not in message, message
    assert message.startswith(f"scenario file {path}: "), message
    return message


def _write(tmp_path: Path, text: str, name: str = "scenario.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------------
# Scenario schema


# (file text, what the message must contain): each names the key/entry and what is wrong
MALFORMED_SCENARIOS = {
    "yaml_syntax": ("faults: [[1.0, 0, 0.0]\n", "invalid YAML at line 2"),
    "yaml_mapping_in_value": ("disturbances: a: b\n", "invalid YAML at line 1, column 16"),
    "faults_not_a_list": ("faults: 5\n", "faults must be a list of [time_s, thruster_index, health]"),
    "null_time": ("faults: [[null, 0, 0.0]]\n", "faults[0]: time must be a number, got None"),
    "string_time": ("commands: [[0.0, [0, 0, 0, 0]], ['2s', [0.5, 0, 0, 0]]]\n", "commands[1]: time must be a number"),
    "negative_time": ("faults: [[-1.0, 0, 0.0]]\n", "faults[0]: time must be >= 0"),
    "nan_time": ("disturbances: [[.nan, [0, 0, 0]]]\n", "disturbances[0]: time must be finite"),
    "infinite_time": ("disturbances: [[.inf, [0, 0, 0]]]\n", "disturbances[0]: time must be finite"),
    "misspelt_key": ("disturbance: [[1.0, [0, 50, 0]]]\n", "unknown key 'disturbance' (did you mean 'disturbances'?"),
    "misspelt_flag": ("random_fault: true\n", "did you mean 'random_faults'?"),
    "thruster_index_7": ("faults: [[1.0, 7, 0.0]]\n", "faults[0]: thruster index must be an integer 0..3, got 7"),
    "thruster_index_negative": ("faults: [[1.0, -1, 0.0]]\n", "thruster index must be an integer 0..3"),
    "thruster_index_fraction": ("faults: [[1.0, 1.5, 0.0]]\n", "thruster index must be an integer 0..3, got 1.5"),
    "thruster_index_bool": ("faults: [[1.0, true, 0.0]]\n", "thruster index must be an integer 0..3, got True"),
    "health_2": ("faults: [[1.0, 0, 2]]\n", "faults[0]: health must be in [0, 1]"),
    "health_negative": ("faults: [[1.0, 0, -0.5]]\n", "faults[0]: health must be in [0, 1]"),
    "health_string": ("faults: [[1.0, 0, 'dead']]\n", "faults[0]: health must be a number"),
    "fault_too_short": (
        "faults: [[1.0, 0]]\n",
        "faults[0]: an entry of faults must be [time_s, thruster_index, health]",
    ),
    "force_2_values": ("disturbances: [[1.0, [10, 0]]]\n", "disturbances[0]: force must be a list of 3 numbers"),
    "force_nan": ("disturbances: [[1.0, [10, .nan, 0]]]\n", "disturbances[0]: force fy must be finite"),
    "force_string": ("disturbances: [[1.0, [10, 'x', 0]]]\n", "disturbances[0]: force fy must be a number"),
    "force_scalar": ("disturbances: [[1.0, 50]]\n", "force must be a list of 3 numbers"),
    "command_3_values": ("commands: [[0.0, [0.5, 0, 0]]]\n", "commands[0]: command must be a list of 4 numbers"),
    "command_inf": ("commands: [[0.0, [0.5, 0, 0, .inf]]]\n", "commands[0]: command yaw_rate must be finite"),
    "flag_not_bool": ("random_faults: 1\n", "random_faults must be true or false, got 1"),
    "flag_string": ("random_disturbances: 'no'\n", "random_disturbances must be true or false"),
    "top_level_list": ("- [1.0, 0, 0.0]\n", "must be a mapping of scenario keys"),
    "empty_file": ("", "is empty"),
    "description_not_string": ("description: [1]\n", "description must be a string"),
    "duration_negative": ("duration_s: -5\n", "duration_s must be > 0"),
}


@pytest.mark.parametrize("text, expected", MALFORMED_SCENARIOS.values(), ids=MALFORMED_SCENARIOS.keys())
def test_malformed_yaml_scenario_is_a_one_line_value_error(tmp_path, text, expected):
    message = _refusal(_write(tmp_path, text))
    assert expected in message, message


@pytest.mark.parametrize(
    "text, expected",
    [
        ('{"faults": [[1.0, 0, 0.0]],\n "commands": }\n', "invalid JSON at line 2, column 14"),
        ('{"faults": [[1.0, 0, 0.0]]', "invalid JSON at line 1"),
        ('{"faults": [[NaN, 0, 0.0]]}', "faults[0]: time must be finite"),
        ('{"faults": [[1.0, 4, 0.0]]}', "thruster index must be an integer 0..3, got 4"),
        ('{"fautls": []}', "unknown key 'fautls' (did you mean 'faults'?"),
        ('{"faults": [[1e999, 0, 0.0]]}', "time must be finite"),
        ('{"faults": [[1.0, 1' + "0" * 400 + ', 0.0]]}', "thruster index must be an integer 0..3"),
        ("[]", "must be a mapping of scenario keys"),
    ],
)
def test_malformed_json_scenario_is_a_one_line_value_error(tmp_path, text, expected):
    message = _refusal(_write(tmp_path, text, "scenario.json"))
    assert expected in message, message


def test_unknown_key_lists_the_known_keys(tmp_path):
    message = _refusal(_write(tmp_path, "wind: 3\n"))
    assert "unknown key 'wind'" in message and "did you mean" not in message
    for key in ("disturbances", "faults", "commands", "random_disturbances", "random_faults", "random_commands"):
        assert key in message


def test_unreadable_scenario_file_is_a_value_error(tmp_path):
    assert "cannot read it" in _refusal(tmp_path / "no_such_scenario.yaml")
    assert "cannot read it" in _refusal(tmp_path)  # a directory
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00faults")
    assert "cannot read it" in _refusal(binary)


def test_load_scenario_is_the_checked_file_reader(tmp_path):
    bad = _write(tmp_path, "faults: [[-2.0, 0, 0.0]]\n")
    with pytest.raises(ValueError, match=re.escape(f"scenario file {bad}: faults[0]: time must be >= 0")):
        load_scenario(bad)


def test_valid_yaml_and_json_scenarios_load(tmp_path):
    yaml_path = _write(
        tmp_path,
        "# every key\n"
        "disturbances:\n  - [0, [1, 2, 3]]\n  - [2.5, [0.0, -50.0, 0.0]]\n"
        "faults:\n  - [1, 3, 0]\n  - [4.0, 0, 0.5]\n  - [6.0, 2.0, 1]\n"
        "commands: [[0, [0.5, 0, 0, 0]]]\n"
        "random_disturbances: true\nrandom_faults: false\nrandom_commands: false\n",
    )
    scenario = Scenario.from_file(yaml_path)
    assert scenario.disturbances == [(0.0, (1.0, 2.0, 3.0)), (2.5, (0.0, -50.0, 0.0))]
    assert scenario.faults == [(1.0, 3, 0.0), (4.0, 0, 0.5), (6.0, 2, 1.0)]
    assert all(type(index) is int for _, index, _ in scenario.faults)
    assert scenario.commands == [(0.0, (0.5, 0.0, 0.0, 0.0))]
    assert (scenario.random_disturbances, scenario.random_faults, scenario.random_commands) == (True, False, False)
    json_path = _write(tmp_path, json.dumps({"faults": [[2.0, 1, 0.0]], "random_faults": True}), "s.json")
    assert Scenario.from_file(json_path) == Scenario(faults=[(2.0, 1, 0.0)], random_faults=True)
    assert Scenario.from_file(_write(tmp_path, "{}\n")) == Scenario()
    assert Scenario.from_file(_write(tmp_path, "faults: []\n")) == Scenario()


def test_the_shipped_mission_file_is_a_valid_scenario():
    """scripts/missions/ files carry a description and duration for run_mission.py; as a scenario
    file they load with their events."""
    mission = json.loads(MISSION.read_text())
    scenario = load_scenario(MISSION)
    assert scenario.faults == [(float(t), int(i), float(h)) for t, i, h in mission["faults"]]
    assert len(scenario.disturbances) == len(mission["disturbances"])
    assert len(scenario.commands) == len(mission["commands"])


@pytest.mark.parametrize(
    "data, expected",
    [
        ({"faults": [[2.0, 9, 0.0]]}, "scenario: faults[0]: thruster index"),
        ({"faults": [(1.0, 0, None)]}, "scenario: faults[0]: health must be a number"),
        ({"commands": None}, "scenario: commands must be a list"),
        ({"disturbances": "[[0, [1, 2, 3]]]"}, "scenario: disturbances must be a list"),
        ({1: []}, "scenario: unknown key 1"),
        ("faults", "scenario: must be a mapping"),
        ({"path": [[0, 0], [1, 0]]}, "scenario: path: must be a mapping"),
        ({"path": {"start_s": 1.0}}, "scenario: path: needs start_s and waypoints_m"),
        ({"path": {"start_s": -1.0, "waypoints_m": [[0, 0], [1, 0]]}}, "start_s must be >= 0"),
        ({"path": {"start_s": 1.0, "waypoints_m": [[0, 0]]}}, "waypoints_m must be a list of at least two"),
        ({"path": {"start_s": 1.0, "waypoints_m": [[0, 0], [0, 0]]}}, "waypoints_m repeats a point"),
        ({"path": {"start_s": 1.0, "waypoints_m": [[0, 0], [1, float("nan")]]}}, "waypoints_m[1] must be finite"),
        ({"path": {"start_s": 1.0, "waypoints_m": [[0, 0], [1, 0]], "speed_mps": 3.0}}, "speed_mps must be in"),
        ({"path": {"start_s": 1.0, "waypoints_m": [[0, 0], [1, 0]], "speed": 0.3}}, "path: unknown key 'speed'"),
    ],
)
def test_from_dict_is_strict(data, expected):
    with pytest.raises(ValueError) as info:
        Scenario.from_dict(data)
    assert expected in str(info.value)


@pytest.mark.parametrize(
    "scenario, expected",
    [
        (Scenario(faults=[(-0.5, 0, 0.0)]), "faults[0]: time must be >= 0"),
        (Scenario(disturbances=[(-1.0, (0.0, 0.0, 0.0))]), "disturbances[0]: time must be >= 0"),
        (Scenario(commands=[(0.0, (0.0,) * 4), (-3.0, (0.5, 0.0, 0.0, 0.0))]), "commands[1]: time must be >= 0"),
        (Scenario(faults=[(None, 0, 0.0)]), "faults[0]: time must be a number"),
        (Scenario(faults=[(1.0, "0", 0.0)]), "faults[0]: thruster index"),
    ],
)
def test_scenarios_built_in_code_are_checked_too(scenario, expected):
    """Negative times never fire (the episode clock starts at 0) and wrong types are no TypeError."""
    with pytest.raises(ValueError) as info:
        BatchedAmphibiousEnv(1, scenario=scenario)
    assert expected in str(info.value)


# ---------------------------------------------------------------------------------------------
# Policy bundle manifests


def _damaged_bundle(tmp_path: Path, damage) -> Path:
    """A copy of policies/apc32 whose manifest ``damage(manifest)`` changed (the weights' hash still holds:
    it covers the weights only)."""
    if not (APC32 / "manifest.json").is_file():
        pytest.skip(f"{APC32} not shipped")
    bundle = tmp_path / "damaged_bundle"
    shutil.copytree(APC32, bundle)
    manifest = json.loads((bundle / "manifest.json").read_text())
    damage(manifest)
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    return bundle


def _set(*keys_and_value):
    *keys, value = keys_and_value

    def damage(manifest: dict) -> None:
        target = manifest
        for key in keys[:-1]:
            target = target[key]
        target[keys[-1]] = value

    return damage


def _delete(*keys):
    def damage(manifest: dict) -> None:
        target = manifest
        for key in keys[:-1]:
            target = target[key]
        del target[keys[-1]]

    return damage


# (damage, the field the error must name)
MANIFEST_DAMAGE = {
    "kind_missing": (_delete("kind"), "kind"),
    "kind_unknown": (_set("kind", "sac"), "kind"),
    "kind_not_a_string": (_set("kind", ["apc"]), "kind"),
    "kind_ppo_with_a_latent": (_set("kind", "ppo"), "kind"),
    "latent_dim_missing": (_delete("latent_dim"), "latent_dim"),
    "latent_dim_not_numeric": (_set("latent_dim", "thirty-two"), "latent_dim"),
    "latent_dim_numeric_string": (_set("latent_dim", "32"), "latent_dim"),
    "latent_dim_float": (_set("latent_dim", 32.5), "latent_dim"),
    "latent_dim_negative": (_set("latent_dim", -32), "latent_dim"),
    "latent_dim_bool": (_set("latent_dim", True), "latent_dim"),
    "latent_dim_huge": (_set("latent_dim", 10**12), "latent_dim"),
    "latent_dim_zero_for_apc": (_set("latent_dim", 0), "latent_dim"),
    "has_student_missing": (_delete("has_student"), "has_student"),
    "has_student_string": (_set("has_student", "yes"), "has_student"),
    "has_student_false_with_a_latent": (_set("has_student", False), "has_student"),
    "has_predictor_missing": (_delete("has_predictor"), "has_predictor"),
    "has_predictor_int": (_set("has_predictor", 1), "has_predictor"),
    "actor_cfg_missing": (_delete("actor_cfg"), "actor_cfg"),
    "actor_cfg_list": (_set("actor_cfg", [32, 32]), "actor_cfg"),
    "actor_cfg_unknown_key": (_set("actor_cfg", "hiden_dims", [32, 32]), "actor_cfg"),
    "actor_cfg_hidden_dims_string": (_set("actor_cfg", "hidden_dims", "32,32"), "actor_cfg.hidden_dims"),
    "actor_cfg_hidden_dims_zero": (_set("actor_cfg", "hidden_dims", [32, 0]), "actor_cfg.hidden_dims[1]"),
    "actor_cfg_latent_dim_differs": (_set("actor_cfg", "latent_dim", 16), "actor_cfg.latent_dim"),
    "actor_cfg_activation_not_string": (_set("actor_cfg", "activation", 3), "actor_cfg.activation"),
    "actor_cfg_distribution_import": (
        _set("actor_cfg", "distribution_cfg", "class_name", "subprocess:Popen"),
        "actor_cfg.distribution_cfg",
    ),
    "obs_groups_missing": (_delete("obs_groups"), "obs_groups"),
    "obs_groups_string": (_set("obs_groups", "policy"), "obs_groups"),
    "obs_groups_actor_missing": (_delete("obs_groups", "actor"), "obs_groups.actor"),
    "obs_groups_actor_unknown_group": (_set("obs_groups", "actor", ["policy", "secret"]), "obs_groups.actor"),
    "weights_sha256_missing": (_delete("weights_sha256"), "weights_sha256"),
    "weights_sha256_number": (_set("weights_sha256", 0), "weights_sha256"),
}


@pytest.mark.parametrize("damage, field", MANIFEST_DAMAGE.values(), ids=MANIFEST_DAMAGE.keys())
def test_damaged_manifest_field_is_a_bundle_error_naming_bundle_and_field(tmp_path, damage, field):
    from apc_controller.learning.bundle import BundleError, PolicyBundle

    bundle = _damaged_bundle(tmp_path, damage)
    with pytest.raises(BundleError) as info:
        PolicyBundle(bundle)
    message = str(info.value)
    assert f"policy bundle {bundle}:" in message and f"manifest field {field!r}" in message, message
    assert "\n" not in message, message


def test_an_unknown_activation_is_a_bundle_error(tmp_path):
    from apc_controller.learning.bundle import BundleError, PolicyBundle

    bundle = _damaged_bundle(tmp_path, _set("actor_cfg", "activation", "sparkle"))
    with pytest.raises(BundleError, match=re.escape(f"policy bundle {bundle}: ") + ".*architecture"):
        PolicyBundle(bundle)


def test_the_undamaged_copy_loads(tmp_path):
    from apc_controller.learning.bundle import PolicyBundle

    bundle = PolicyBundle(_damaged_bundle(tmp_path, lambda manifest: None))
    assert bundle.kind == "apc" and bundle.latent_dim == 32 and bundle.student is not None


# ---------------------------------------------------------------------------------------------
# Through `ros2 run`: one line, exit code 1


def _ros2_run(package: str, executable: str, parameter: str, value: Path, timeout: float) -> tuple[int, list[str]]:
    require_sourced_env()
    result = subprocess.run(
        ["ros2", "run", package, executable, "--ros-args", "-p", f"{parameter}:={value}"],
        env=node_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    return result.returncode, lines


SIM_NODE_REFUSALS = {
    name: MALFORMED_SCENARIOS[name]
    for name in (
        "yaml_syntax",
        "faults_not_a_list",
        "null_time",
        "negative_time",
        "misspelt_key",
        "thruster_index_7",
        "health_2",
    )
}


@pytest.mark.parametrize("text, expected", SIM_NODE_REFUSALS.values(), ids=SIM_NODE_REFUSALS.keys())
def test_sim_node_refuses_a_malformed_scenario_file_in_one_line(tmp_path, text, expected):
    path = _write(tmp_path, text)
    rc, lines = _ros2_run("apc_sim", "sim_node", "scenario_file", path, timeout=120)
    output = "\n".join(lines)
    assert rc == 1, output
    assert len(lines) == 1 and "Traceback" not in output, output
    assert lines[0].startswith(f"[sim_node] ERROR: cannot start: scenario file {path}: "), output
    assert expected in lines[0], output


def test_sim_node_refuses_a_missing_scenario_file_in_one_line(tmp_path):
    rc, lines = _ros2_run("apc_sim", "sim_node", "scenario_file", tmp_path / "missing.yaml", timeout=120)
    assert rc == 1 and len(lines) == 1, lines
    assert lines[0].startswith("[sim_node] ERROR: cannot start: scenario file") and "cannot read it" in lines[0]


@pytest.mark.parametrize(
    "damage, field",
    [MANIFEST_DAMAGE["kind_missing"], MANIFEST_DAMAGE["latent_dim_not_numeric"]],
    ids=["kind_missing", "latent_dim_not_numeric"],
)
def test_apc_node_refuses_a_damaged_manifest_in_one_line(tmp_path, damage, field):
    bundle = _damaged_bundle(tmp_path, damage)
    # generous: importing torch takes ~30 s on a loaded machine
    rc, lines = _ros2_run("apc_controller", "apc_node", "policy_path", bundle, timeout=240)
    output = "\n".join(lines)
    assert rc == 1, output
    assert len(lines) == 1 and "Traceback" not in output, output
    assert lines[0].startswith(f"[apc_node] ERROR: cannot start: policy bundle {bundle}: "), output
    assert f"manifest field {field!r}" in lines[0], output
