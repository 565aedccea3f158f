"""Training configurations as plain data: the paper's APC (latent 16/32/64), PPO, and APC w/o Re.

``runner_cfg`` is the dict rsl-rl's OnPolicyRunner takes (PPO from rsl-rl-lib; the actor is our
:class:`~apc_controller.learning.models.APCActor` resolved by class name).
"""

from __future__ import annotations

import copy
import dataclasses
import json
from dataclasses import asdict, dataclass, field

from apc_sim.env_config import EnvConfig


@dataclass
class Stage1Config:
    """Teacher encoder + policy by PPO."""

    num_envs: int = 256
    # A cap above the ~34 min that 5000 iterations take alone on 2 cores (docs/findings.md).
    wall_time_min: float = 55.0  # training stops at this budget or at max_iterations
    max_iterations: int = 5000
    chunk_iterations: int = 10  # progress/checkpoint granularity
    env_overrides: dict = field(default_factory=dict)  # EnvConfig fields
    # A last phase under other EnvConfig fields (a curriculum's end): from this iteration on, training
    # runs with env_overrides updated by final_phase_env_overrides, the running episodes carried over
    # (BatchedAmphibiousEnv.set_task_config). None = one phase. The default: 3000 iterations on Table
    # I's commands, then 2000 with a fifth of the resampled commands "hold station" (all zero), so that
    # the policy holds still when told to without overshooting forward commands (docs/findings.md).
    final_phase_from_iteration: int | None = 3000
    final_phase_env_overrides: dict = field(default_factory=lambda: {"zero_command_probability": 0.2})
    # rsl-rl PPO settings changed from the final phase on (attributes of its PPO object, e.g.
    # {"entropy_coef": 0.0}: stop paying for action noise so that the noise shrinks).
    final_phase_ppo_overrides: dict = field(default_factory=dict)
    runner: dict = field(default_factory=dict)
    # The prior (learning/imitation.py): this many DAgger iterations on the oracle allocation controller
    # before PPO (0 = PPO from scratch, the shipped recipe), then this many PPO iterations that train the
    # critic alone (the imitated actor frozen), so that the first policy updates use a fitted value
    # function. docs/findings.md has what it gave.
    imitation_iterations: int = 0
    critic_warmup_iterations: int = 0
    # Fine-tuning: a policy bundle directory (relative to the working directory, i.e. the repository
    # root for scripts/train.py) whose actor, with its observation normaliser and action noise, starts
    # the run instead of a random one; its actor configuration must equal ``runner["actor"]``. Pair it
    # with critic_warmup_iterations, so that the fresh critic fits before the policy moves.
    init_from: str | None = None


@dataclass
class Stage2Config:
    """Student encoder + predictor, eqs. (4)-(5), policy and teacher frozen.

    The measurements behind these defaults are in docs/findings.md (stage 2)."""

    num_envs: int = 256
    wall_time_min: float = 75.0  # a cap: the run is max_iterations long (the learning-rate schedule's length)
    # 1300 x 256 envs x 24 steps = 8.0 M samples, about 25 min alone on 2 cores with two torch threads.
    max_iterations: int = 1300
    steps_per_iteration: int = 24
    epochs: int = 2
    # 12 mini-batches of 512: three times the optimiser steps of 4 x 1536 at the same cost per sample.
    mini_batches: int = 12
    learning_rate: float = 1e-3
    # Cosine decay of both optimisers' learning rate from learning_rate to this at max_iterations (by
    # iteration: reproducible; set max_iterations to what the budget allows; None = constant).
    learning_rate_final: float | None = 1e-5
    alpha: float = 0.2
    beta: float = 0.2
    gamma: float = 0.2
    reconstruction: bool = True  # False: "w/o Re" (student on the latent loss alone)
    seed: int | None = None  # stage 2's own seed (student init, env); None = the configuration's seed + 1
    # DAgger-style aggregation: mini-batches are drawn from the samples of the last this-many
    # iterations (1 = only the batch just collected). Same number of gradient steps either way.
    replay_iterations: int = 4
    # The student's size. The paper's: Conv1d channels (32, 32) and a single Linear from the flattened
    # features to z' (student_channels=[32, 32], student_head_hidden_dims=[]). The default is wider
    # (64, 64) with one hidden ELU layer of 128 in the head: it estimates the force and finds failures
    # markedly better for about 20 % more stage-2 time.
    # Who acts while the student learns: "policy" (the stage-1 policy on the student's latent, the
    # paper's) or "allocation" (the allocation controller on the predictor's estimates from the student's
    # latent): a student only estimates well on histories of the controller it was trained under, so the
    # allocation controller gets its own (policies/apc32_allocation).
    acting_controller: str = "policy"
    student_channels: list = field(default_factory=lambda: [64, 64])
    student_head_hidden_dims: list = field(default_factory=lambda: [128])
    # More faults while the student learns to see them (evaluation keeps the paper's 1 %), with onsets
    # at any step rather than only together with a new disturbance at the 4 s period boundary (in the
    # evaluation and on the ROS stack a thruster fails at an arbitrary time), and faults that recover
    # (mean 4 s): about 2.7x the onsets of permanent faults at 0.12 for less failed thruster-time.
    # Disturbances up to 65 N per axis (stage 1 and the evaluation: 50 N): an L1 estimate shrinks
    # towards the inside of the training box, so with the box at 50 N a held 50 N push on one axis
    # sits at its edge and is underestimated.
    env_overrides: dict = field(
        default_factory=lambda: {
            "fault_probability": 0.3,
            "fault_onset": "any_step",
            "fault_recovery_probability": 1.0,
            "disturbance_max_n": 65.0,
        }
    )


@dataclass
class TrainConfig:
    """One named training recipe: the kind of policy, its latent size, seed and both stages."""

    name: str
    kind: str  # "apc" (teacher/student/predictor) or "ppo" (domain randomisation only)
    latent_dim: int
    seed: int = 1
    stage1: Stage1Config = field(default_factory=Stage1Config)
    stage2: Stage2Config | None = field(default_factory=Stage2Config)
    teacher_from: str | None = None  # reuse another config's stage-1 result (w/o Re)

    def to_dict(self) -> dict:
        """Plain data for the manifest."""
        return asdict(self)


def _runner_cfg(latent_dim: int, policy_hidden: tuple[int, ...] = (32, 32)) -> dict:
    return {
        "num_steps_per_env": 24,
        "save_interval": 50,
        "check_for_nan": True,
        "obs_groups": {
            "actor": ["policy", "privileged"] if latent_dim else ["policy"],
            "critic": ["policy", "privileged"],
        },
        "actor": {
            "class_name": "apc_controller.learning.models:APCActor",
            "hidden_dims": list(policy_hidden),
            "activation": "elu",
            "obs_normalization": True,
            "latent_dim": latent_dim,
            "encoder_hidden_dims": [32, 32],
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 1.0, "std_range": [0.05, 2.0]},
        },
        "critic": {"class_name": "MLPModel", "hidden_dims": [128, 128], "activation": "elu", "obs_normalization": True},
        "algorithm": {
            "class_name": "PPO",
            "learning_rate": 5e-4,
            "num_learning_epochs": 5,
            "num_mini_batches": 4,
            "clip_param": 0.2,
            "gamma": 0.99,
            "lam": 0.95,
            "value_loss_coef": 1.0,
            "entropy_coef": 0.001,
            "max_grad_norm": 1.0,
            "schedule": "adaptive",
            "desired_kl": 0.01,
        },
    }


#: The land gait's world and task (EnvConfig fields): flat dry ground (land mode: no water, the pool
#: floor); no disturbances or faults; planar commands (vz = 0; yaw rate within +-1.5 rad/s, a legged
#: robot's range rather than a swimmer's); legged_gym's observation noise (Table I's 0.1 rad on the
#: joint angles is a swimming figure, ten times an encoder's); a tenth of the commands "stand still";
#: the legged rewards (apc_sim.locomotion).
WALK_ENV_OVERRIDES: dict = {
    "water": {"enabled": False},
    "floor_contact": True,
    "spawn_height_m": 0.56,  # the feet just above the floor at the nominal pose
    "commands": {"vx_mps": (-1.0, 1.0), "vy_mps": (-0.5, 0.5), "vz_mps": (0.0, 0.0), "yaw_rate_radps": (-1.5, 1.5)},
    "noise": {"joint_pos_rad": 0.01, "joint_vel_radps": 1.5, "lin_vel_mps": 0.1, "ang_vel_radps": 0.2},
    "disturbance_max_n": 0.0,
    "fault_probability": 0.0,
    "zero_command_probability": 0.1,
    "locomotion": {},
}


#: The slope world of walk_slope: the shore world with the water far below (the slope dry for 16 m).
WALK_SLOPE_ENV_OVERRIDES: dict = {
    "water": {"enabled": True},  # the shore world's forces, none above its surface
    "shore": {"surface_height_m": -5.0, "spawn_x_m": 12.0},
    "spawn_height_m": -2.6,  # 0.76 m above the ground under the trunk, clear of it within 0.5 m
}


def make_config(name: str) -> TrainConfig:
    """The named configuration: apc32 (default), apc16, apc64, ppo, apc32_wo_re, apc32_paper_student,
    apc32_robust, ppo_robust (domain-randomised plant), walk (the land gait), walk_slope (it fine-tuned
    on the slope); suffix _smoke for tests."""
    smoke = name.endswith("_smoke")
    base = name[: -len("_smoke")] if smoke else name
    if base in ("apc16", "apc32", "apc64"):
        latent = int(base[3:])
        cfg = TrainConfig(name=name, kind="apc", latent_dim=latent)
        cfg.stage1.runner = _runner_cfg(latent)
        if latent != 32:  # the latent-size ablations get a fraction of apc32's budget (train_all.sh)
            cfg.stage2.max_iterations, cfg.stage2.wall_time_min = 300, 20.0
            # the paper's student: the ablations vary the latent size, not the encoder
            cfg.stage2.student_channels, cfg.stage2.student_head_hidden_dims = [32, 32], []
    elif base == "ppo":
        cfg = TrainConfig(name=name, kind="ppo", latent_dim=0, stage2=None)
        cfg.stage1.runner = _runner_cfg(0)
    elif base == "walk":
        # PPO on the legged rewards (apc_sim.locomotion): a wider actor than the swimmers' (a gait is a
        # harder function than a swimming pose), a smaller initial exploration noise (0.25 rad on the
        # joints: 0.5 rad tips the robot over before it learns anything), 512 envs for steadier updates.
        cfg = TrainConfig(name=name, kind="ppo", latent_dim=0, stage2=None)
        cfg.stage1.runner = _runner_cfg(0, policy_hidden=(128, 128))
        cfg.stage1.runner["actor"]["distribution_cfg"]["init_std"] = 0.5
        # legged_gym's exploration settings: with the swimmers' entropy 0.001 the action noise fell to
        # 0.34 within 260 iterations and the policy stood still when told to walk (docs/land_gait.md).
        cfg.stage1.runner["algorithm"].update(entropy_coef=0.01, learning_rate=1e-3)
        cfg.stage1.num_envs, cfg.stage1.max_iterations, cfg.stage1.wall_time_min = 512, 1200, 100.0
        # A second phase without the entropy bonus: at 0.01 the action noise grows (0.60 by iteration
        # 500) and the policy comes to rely on it (its mean action falls over where its noisy one
        # walks); without it the noise shrinks and the mean action has to walk.
        cfg.stage1.final_phase_from_iteration = 520
        cfg.stage1.final_phase_env_overrides = {}
        cfg.stage1.final_phase_ppo_overrides = {"entropy_coef": 0.0}
        cfg.stage1.env_overrides = copy.deepcopy(WALK_ENV_OVERRIDES)
    elif base == "walk_slope":
        # The land gait fine-tuned on the shore world's 17 deg slope, dry (the surface 5 m below the
        # crest): uphill, downhill and across, from policies/walk. Spawned mid-slope at x = 12 m (the
        # ground 3.4 m below the crest), so 20 s episodes at up to 1 m/s stay on it; entropy 0 from the
        # start (the gait's final phase), 30 critic-only iterations first.
        cfg = make_config("walk")
        cfg.name = name
        cfg.stage1.init_from = "policies/walk"
        cfg.stage1.critic_warmup_iterations = 30
        cfg.stage1.runner["algorithm"]["entropy_coef"] = 0.0
        cfg.stage1.final_phase_from_iteration, cfg.stage1.final_phase_ppo_overrides = None, {}
        cfg.stage1.max_iterations, cfg.stage1.wall_time_min = 400, 45.0
        cfg.stage1.env_overrides = {**cfg.stage1.env_overrides, **copy.deepcopy(WALK_SLOPE_ENV_OVERRIDES)}
    elif base == "apc32_paper_student":  # apc32's teacher and policy, the paper's own (smaller) student
        cfg = TrainConfig(name=name, kind="apc", latent_dim=32, teacher_from="apc32")
        cfg.stage1.runner = _runner_cfg(32)
        cfg.stage2.student_channels, cfg.stage2.student_head_hidden_dims = [32, 32], []
    elif base == "apc32_wo_re":
        cfg = TrainConfig(name=name, kind="apc", latent_dim=32, teacher_from="apc32")
        cfg.stage1.runner = _runner_cfg(32)
        cfg.stage2.reconstruction = False
        cfg.stage2.gamma = 0.0
    elif base in ("apc32_robust", "ppo_robust"):
        # The same recipes, at the same length, on a randomised plant (PlantRandomisation's ranges:
        # latency 0-40 ms, buoyancy +-10 % of the weight, mass +-10 %, thrust gain 0.7-1.1 per thruster,
        # drag +-20 %), in both stages. APC's privileged vector carries what its framework estimates:
        # the buoyancy imbalance in the force (a steady push) and each thruster's gain in its health
        # (a weak thruster is a partial fault), so its latent encodes both and the predictor reports them.
        cfg = make_config(base.removesuffix("_robust"))
        cfg.name = name
        robust = {"plant_randomisation": {"enabled": True}}
        if cfg.kind == "apc":
            robust.update(privileged_buoyancy_imbalance=True, privileged_thrust_gain=True)
        cfg.stage1.env_overrides = {**cfg.stage1.env_overrides, **robust}
        # Above apc32's 55 min: the shipped pair trained side by side on 2 cores (APC 46 min, PPO 85).
        cfg.stage1.wall_time_min = 90.0
        if cfg.stage2 is not None:
            cfg.stage2.env_overrides = {**cfg.stage2.env_overrides, **robust}
    else:
        raise ValueError(
            f"unknown training configuration {name!r}; known: {', '.join(KNOWN_CONFIGS)} (each also with _smoke)"
        )
    if smoke:
        cfg.stage1 = copy.deepcopy(cfg.stage1)
        cfg.stage1.num_envs, cfg.stage1.max_iterations, cfg.stage1.chunk_iterations = 16, 3, 1
        cfg.stage1.runner["num_steps_per_env"] = 8
        cfg.stage1.env_overrides = {**cfg.stage1.env_overrides, "episode_length_s": 2.0}
        if cfg.stage2 is not None:
            cfg.stage2.num_envs, cfg.stage2.max_iterations, cfg.stage2.steps_per_iteration = 16, 3, 8
            cfg.stage2.env_overrides = {**cfg.stage2.env_overrides, "episode_length_s": 2.0}
        if cfg.teacher_from:
            cfg.teacher_from += "_smoke"
    return cfg


def make_env_config(overrides: dict) -> EnvConfig:
    """EnvConfig with top-level fields replaced (TypeError on unknown names)."""
    return dataclasses.replace(EnvConfig(), **overrides)


def apply_override(cfg: TrainConfig, assignment: str) -> None:
    """Apply one ``STAGE.FIELD=VALUE``, ``STAGE.env.FIELD=VALUE`` or ``stage1.runner.KEY[.KEY...]=VALUE``
    (an existing key of rsl-rl's runner dict, e.g. ``stage1.runner.actor.hidden_dims=[128,128]``;
    train.py's ``--set``) to ``cfg`` in place. VALUE is read as JSON, else taken as a string. Raises
    ValueError on an unknown or invalid name."""
    key, sep, raw = assignment.partition("=")
    parts = key.strip().split(".")
    runner_path = parts[:2] == ["stage1", "runner"] and len(parts) >= 3
    if (
        not sep
        or parts[0] not in ("stage1", "stage2")
        or not (len(parts) == 2 or (len(parts) == 3 and parts[1] == "env") or runner_path)
    ):
        raise ValueError(
            f"override must be stage1.FIELD=VALUE, stage2.FIELD=VALUE, stageN.env.FIELD=VALUE or "
            f"stage1.runner.KEY...=VALUE, got {assignment!r}"
        )
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    stage = getattr(cfg, parts[0])
    if stage is None:
        raise ValueError(f"override {assignment!r}: configuration {cfg.name} has no {parts[0]}")
    if runner_path:
        node = stage.runner
        for name in parts[2:-1]:
            node = node.get(name) if isinstance(node, dict) else None
        if not isinstance(node, dict) or parts[-1] not in node:
            raise ValueError(f"override {assignment!r}: the runner configuration has no key {'.'.join(parts[2:])!r}")
        node[parts[-1]] = value
        return
    if len(parts) == 3:
        if dataclasses.is_dataclass(getattr(EnvConfig(), parts[2], None)):
            raise ValueError(
                f"override {assignment!r}: {parts[2]} is a nested group of EnvConfig, "
                f"not settable from the command line"
            )
        overrides = {**stage.env_overrides, parts[2]: value}
        try:
            make_env_config(overrides).validate()
        except (TypeError, ValueError) as error:  # TypeError: no such EnvConfig field
            raise ValueError(f"override {assignment!r}: {error}") from None
        stage.env_overrides = overrides
    elif parts[1] not in {f.name for f in dataclasses.fields(stage)}:
        raise ValueError(f"override {assignment!r}: {parts[0]} has no field {parts[1]!r}")
    else:
        setattr(stage, parts[1], value)


KNOWN_CONFIGS = (
    "apc32",
    "apc16",
    "apc64",
    "ppo",
    "apc32_wo_re",
    "apc32_paper_student",
    "apc32_robust",
    "ppo_robust",
    "walk",
    "walk_slope",
)
