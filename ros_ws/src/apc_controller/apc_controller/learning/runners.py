"""Training runners: stage 1 (rsl-rl's OnPolicyRunner + PPO) and stage 2 (student + predictor).

Both run in chunks under a wall-time budget, show a tqdm progress bar, log to TensorBoard and write a
resumable checkpoint after every chunk. Checkpoints hold only tensors and plain numbers and are read
back with ``torch.load(weights_only=True)``: no code is ever unpickled. A checkpoint also holds the
environments' state and the random streams (torch's and the env's), so a resumed run continues exactly
as the uninterrupted run would (same thread count; rsl-rl's console averages over the last episodes
restart empty).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils import resolve_class
from rsl_rl.utils.log_writer import LogWriter
from tensordict import TensorDict
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from apc_common import robot_spec as spec
from apc_common.observation import split_privileged
from apc_controller.allocation.controller import AllocationPolicy
from apc_controller.learning.bundle import PolicyBundle, dummy_observations
from apc_controller.learning.config import Stage2Config, TrainConfig, make_env_config
from apc_controller.learning.history import ObservationHistory
from apc_controller.learning.imitation import ImitationConfig, imitate_allocation
from apc_controller.learning.losses import predictor_loss, student_loss
from apc_controller.learning.models import APCActor, Predictor, StudentEncoder
from apc_controller.learning.replay import BatchRing
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.vec_env import AmphibiousVecEnv


def build_actor(runner_cfg: dict, obs: TensorDict) -> APCActor:
    """Instantiate the actor exactly as rsl-rl's PPO does, from the runner configuration."""
    actor_class, actor_cfg = resolve_class(runner_cfg["actor"])
    return actor_class(obs, runner_cfg["obs_groups"], "actor", spec.NUM_ACTIONS, **actor_cfg)


def _tensors(value):
    """numpy arrays -> tensors, recursively (torch.load(weights_only=True) reads tensors, not arrays)."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, dict):
        return {k: _tensors(v) for k, v in value.items()}
    return value


def _arrays(value):
    """Inverse of :func:`_tensors`."""
    if isinstance(value, torch.Tensor):
        return value.numpy()
    if isinstance(value, dict):
        return {k: _arrays(v) for k, v in value.items()}
    return value


def resume_state(env: AmphibiousVecEnv) -> dict:
    """What a checkpoint needs beyond the networks for an exact resume: env state and random streams."""
    return {"env_state": _tensors(env.get_state()), "torch_rng_state": torch.get_rng_state()}


def restore_resume_state(env: AmphibiousVecEnv, saved: dict) -> bool:
    """Restore :func:`resume_state`; False for an older checkpoint without it (the run then goes on
    from fresh environments, not exactly as the uninterrupted run)."""
    if "env_state" not in saved:
        return False
    env.set_state(_arrays(saved["env_state"]))
    torch.set_rng_state(saved["torch_rng_state"])
    return True


def safe_load(path: Path) -> dict:
    """Read a checkpoint written by these runners (tensors and plain data only)."""
    return torch.load(path, weights_only=True, map_location="cpu")


class APCRunner(OnPolicyRunner):
    """rsl-rl's OnPolicyRunner with checkpoints that load without unpickling code, and one TensorBoard
    writer per run.

    rsl-rl opens a new writer at every ``learn()`` call and does not close a TensorBoard one, so
    chunked training would leave one event file and one flushing thread per chunk (500 of each in a
    5000-iteration stage 1). Here the first call opens it and :meth:`close_logging` closes it."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        open_writer = self.logger.init_logging_writer

        def open_writer_once() -> None:
            # A LogWriter backend (W&B, Neptune) is stopped by learn() itself: reopened as rsl-rl does.
            if self.logger.writer is None or isinstance(self.logger.writer, LogWriter):
                open_writer()

        self.logger.init_logging_writer = open_writer_once

    def close_logging(self) -> None:
        """Flush and close the run's writer (the next ``learn()`` opens a new one)."""
        if isinstance(self.logger.writer, SummaryWriter):
            self.logger.writer.close()
        self.logger.writer = None

    def save(self, path: str, infos: dict | None = None) -> None:
        """Write networks, optimiser, iteration, env state and random streams to ``path`` (``infos`` unused)."""
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved.update(resume_state(self.env))
        torch.save(saved, path)

    def load_checkpoint(self, path: Path) -> bool:
        """Networks, optimiser, iteration, and (if saved) env state and random streams; returns whether
        the resume is exact."""
        loaded = safe_load(path)
        self.alg.load(loaded, None, strict=True)
        self.current_learning_iteration = int(loaded["iter"])
        return restore_resume_state(self.env, loaded)


@dataclasses.dataclass
class StageResult:
    """Where a training stage's checkpoint is, its progress so far and its last logged values."""

    checkpoint: Path
    iterations: int
    env_steps: int
    wall_time_s: float
    last_log: dict


def _fresh_progress() -> dict:
    return {"iterations": 0, "env_steps": 0, "wall_time_s": 0.0}


def _read_progress(path: Path) -> dict:
    """Iterations, env steps and wall time so far (zeros if no progress was written yet)."""
    return json.loads(path.read_text()) if path.exists() else _fresh_progress()


SNAPSHOT_EVERY_ITERATIONS = 500
# Stage 2's checkpoint holds the aggregation ring (about 290 MB with 4 slots); writing it every 10
# iterations would cost about 1 min of a 1300-iteration run. Resuming is exact from any checkpoint.
STAGE2_CHECKPOINT_EVERY_ITERATIONS = 50


def prune_snapshots(stage_dir: Path, every: int = SNAPSHOT_EVERY_ITERATIONS) -> None:
    """Delete rsl-rl's own ``model_<iteration>.pt`` files except every ``every``-th iteration: its
    ``learn()`` saves one at the end of each call, so chunked training leaves 300 of 0.9 MB per stage-1
    run; ``checkpoint.pt`` (networks, optimiser, environments, random streams) is the resume point."""
    for snapshot in stage_dir.glob("model_*.pt"):
        iteration = snapshot.stem.removeprefix("model_")
        if iteration.isdigit() and int(iteration) % every:
            snapshot.unlink()


def phase_env_configs(stage1) -> list:
    """The EnvConfig of stage 1's first phase and, with a final phase, of that one; ValueError if the
    final phase is invalid or would change what the env is built from (found before training, not at
    the switch)."""
    first = make_env_config(stage1.env_overrides)
    if stage1.final_phase_from_iteration is None:
        for name in ("final_phase_env_overrides", "final_phase_ppo_overrides"):
            if getattr(stage1, name):
                raise ValueError(
                    f"stage1.{name} is set but stage1.final_phase_from_iteration is None: it would never apply"
                )
        return [first]
    try:
        final = make_env_config({**stage1.env_overrides, **stage1.final_phase_env_overrides})
        BatchedAmphibiousEnv.check_task_change(first, final)
    except (TypeError, ValueError) as error:  # TypeError: no such EnvConfig field
        raise ValueError(f"stage1.final_phase_env_overrides: {error}") from None
    return [first, final]


def check_ppo_overrides(runner: OnPolicyRunner, overrides: dict) -> None:
    """ValueError unless every key of ``overrides`` is a number-valued setting of the runner's PPO."""
    for name, value in overrides.items():
        current = getattr(runner.alg, name, None)
        if isinstance(current, bool) or not isinstance(current, (int, float)):
            raise ValueError(f"stage1.final_phase_ppo_overrides: rsl-rl's PPO has no numeric setting {name!r}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"stage1.final_phase_ppo_overrides: {name} must be a finite number, got {value!r}")


def train_stage1(
    cfg: TrainConfig, out_dir: Path, resume: bool = True, nthread: int | None = None, quiet: bool = False
) -> StageResult:
    """Teacher encoder + policy with rsl-rl's PPO. Returns where the checkpoint is."""
    stage_dir = out_dir / "stage1"
    stage_dir.mkdir(parents=True, exist_ok=True)
    checkpoint, progress_file = stage_dir / "checkpoint.pt", stage_dir / "progress.json"
    phase_configs = phase_env_configs(cfg.stage1)  # checked before any training
    torch.manual_seed(cfg.seed)
    env = AmphibiousVecEnv(cfg.stage1.num_envs, phase_configs[0], seed=cfg.seed, nthread=nthread)
    runner_cfg = copy.deepcopy(cfg.stage1.runner)  # the runner mutates its cfg
    log_file = open(stage_dir / "rsl_rl_console.log", "a")
    with contextlib.redirect_stdout(log_file):  # rsl-rl prints every iteration; keep the console for tqdm
        runner = APCRunner(env, runner_cfg, log_dir=str(stage_dir), device="cpu")
    progress = _fresh_progress()
    if resume and checkpoint.exists():
        if not runner.load_checkpoint(checkpoint):
            print(f"[train] {checkpoint} has no env state (older format): resuming from fresh environments")
        progress = _read_progress(progress_file)
    if cfg.stage1.init_from and progress["iterations"] == 0:
        _init_actor_from(runner, cfg, Path(cfg.stage1.init_from))
    check_ppo_overrides(runner, cfg.stage1.final_phase_ppo_overrides)
    steps_per_iteration = runner_cfg["num_steps_per_env"] * cfg.stage1.num_envs
    budget_s = cfg.stage1.wall_time_min * 60.0
    if cfg.stage1.imitation_iterations and progress["iterations"] == 0 and "imitation" not in progress:
        progress["imitation"] = _imitation_prior(cfg, runner, phase_configs[0], stage_dir, nthread, quiet)
        progress_file.write_text(json.dumps(progress, indent=1))
    bar = tqdm(
        total=cfg.stage1.max_iterations,
        initial=progress["iterations"],
        desc=f"{cfg.name} stage 1",
        disable=quiet,
        unit="it",
    )
    try:
        final_from = cfg.stage1.final_phase_from_iteration
        while progress["iterations"] < cfg.stage1.max_iterations and progress["wall_time_s"] < budget_s:
            chunk = min(cfg.stage1.chunk_iterations, cfg.stage1.max_iterations - progress["iterations"])
            if final_from is not None and progress["iterations"] >= final_from:
                if env.cfg is not phase_configs[1]:  # once, here or on resuming past the boundary
                    env.set_task_config(phase_configs[1])
                    for name, value in cfg.stage1.final_phase_ppo_overrides.items():
                        setattr(runner.alg, name, value)
            elif final_from is not None:  # a chunk ends at the phase boundary
                chunk = min(chunk, final_from - progress["iterations"])
            warmup = progress["iterations"] < cfg.stage1.critic_warmup_iterations
            if warmup:
                chunk = min(chunk, cfg.stage1.critic_warmup_iterations - progress["iterations"])
            start = time.monotonic()
            with contextlib.redirect_stdout(log_file), _actor_frozen(runner, warmup):
                runner.learn(chunk)
            runner.current_learning_iteration += 1
            progress["iterations"] += chunk
            progress["env_steps"] += chunk * steps_per_iteration
            progress["last_log"] = {k: float(v) for k, v in env.last_log.items()}
            prune_snapshots(stage_dir)
            runner.save(str(checkpoint))
            progress["wall_time_s"] += time.monotonic() - start  # the checkpoint write is part of the cost
            progress_file.write_text(json.dumps(progress, indent=1))
            bar.update(chunk)
            bar.set_postfix(
                tracking=f"{progress['last_log'].get('/metrics/tracking_step', 0):.3f}",
                steps=f"{progress['env_steps'] / 1e6:.1f}M",
            )
    finally:
        bar.close()
        runner.close_logging()
        log_file.close()
        env.close()
    return StageResult(
        checkpoint, progress["iterations"], progress["env_steps"], progress["wall_time_s"], progress.get("last_log", {})
    )


@contextlib.contextmanager
def _actor_frozen(runner: APCRunner, frozen: bool):
    """PPO updates the critic alone while ``frozen``; afterwards the learning rate is reset to its
    configured start (the adaptive schedule raises it while the policy does not move)."""
    actor = runner.alg.actor
    if frozen:
        for parameter in actor.parameters():
            parameter.requires_grad_(False)
    try:
        yield
    finally:
        if frozen:
            for parameter in actor.parameters():
                parameter.requires_grad_(True)
            runner.alg.learning_rate = runner.cfg["algorithm"]["learning_rate"]
            for group in runner.alg.optimizer.param_groups:
                group["lr"] = runner.alg.learning_rate


def _imitation_prior(cfg: TrainConfig, runner: APCRunner, env_cfg, stage_dir: Path, nthread, quiet: bool) -> dict:
    """DAgger on the allocation controller into the runner's actor; writes ``imitation.pt`` (the imitated
    actor, loadable as a teacher checkpoint) and returns the iterations, wall time and last figures."""
    imitation = ImitationConfig(iterations=cfg.stage1.imitation_iterations, num_envs=cfg.stage1.num_envs)
    bar = tqdm(total=imitation.iterations, desc=f"{cfg.name} prior", disable=quiet, unit="it")
    writer = SummaryWriter(str(stage_dir / "imitation"))

    def log(iteration: int, figures: dict) -> None:
        for key, value in figures.items():
            writer.add_scalar(key, value, iteration)
        bar.update(1)
        bar.set_postfix(loss=f"{figures['imitation/loss']:.4f}")

    start = time.monotonic()
    try:
        figures = imitate_allocation(runner.alg.actor, env_cfg, imitation, cfg.seed + 100, nthread, log)
    finally:
        bar.close()
        writer.close()
    torch.save({"actor_state_dict": runner.alg.actor.state_dict()}, stage_dir / "imitation.pt")
    return {"iterations": imitation.iterations, "wall_time_s": time.monotonic() - start, "last": figures}


def _init_actor_from(runner: APCRunner, cfg: TrainConfig, bundle_dir: Path) -> None:
    """Start stage 1 from a shipped bundle's actor (stage1.init_from); ValueError when it does not fit."""
    bundle = PolicyBundle(bundle_dir)  # BundleError for a missing or tampered bundle
    if bundle.manifest["actor_cfg"] != cfg.stage1.runner["actor"]:
        raise ValueError(
            f"stage1.init_from {bundle_dir}: its actor {bundle.manifest['actor_cfg']} is not this "
            f"configuration's {cfg.stage1.runner['actor']}"
        )
    runner.alg.actor.load_state_dict(bundle.actor.state_dict(), strict=True)


def load_frozen_actor(cfg: TrainConfig, source: Path) -> APCActor:
    """The stage-1 actor (policy + teacher encoder + normaliser), frozen, in eval mode.

    ``source`` is a stage-1 checkpoint file, or a policy bundle directory (its weights verified by
    :class:`PolicyBundle`): a shipped policy's actor is exactly its stage-1 actor, so a student can be
    retrained for it without the stage-1 run. ValueError when the bundle does not fit ``cfg``.
    """
    source = Path(source)
    if source.is_dir():
        bundle = PolicyBundle(source)
        if bundle.latent_dim != cfg.latent_dim or bundle.manifest["actor_cfg"] != cfg.stage1.runner["actor"]:
            raise ValueError(
                f"policy bundle {source} (latent {bundle.latent_dim}, actor "
                f"{bundle.manifest['actor_cfg']}) does not fit configuration {cfg.name} (latent "
                f"{cfg.latent_dim}, actor {cfg.stage1.runner['actor']})"
            )
        actor = bundle.actor
    else:
        actor = build_actor(cfg.stage1.runner, dummy_observations())
        actor.load_state_dict(safe_load(source)["actor_state_dict"], strict=True)
    actor.eval()
    for parameter in actor.parameters():
        parameter.requires_grad_(False)
    return actor


def stage2_learning_rate(cfg: Stage2Config, iteration: int) -> float:
    """Stage 2's learning rate at ``iteration``: constant, or a cosine from ``learning_rate`` to
    ``learning_rate_final`` at ``max_iterations``. By iteration, not wall time, so a run (and its
    resume) is reproducible; the wall-time budget only caps it."""
    start, final = cfg.learning_rate, cfg.learning_rate_final
    if final is None:
        return start
    progress = min(max(iteration / max(cfg.max_iterations, 1), 0.0), 1.0)
    return final + 0.5 * (start - final) * (1.0 + math.cos(math.pi * progress))


def build_student(latent_dim: int, cfg: Stage2Config) -> StudentEncoder:
    """The student encoder of stage 2's configuration (the paper's CNN unless ``cfg`` widens it)."""
    try:
        architecture = StudentEncoder.checked_architecture(
            {"channels": cfg.student_channels, "head_hidden_dims": cfg.student_head_hidden_dims}
        )
    except ValueError as error:
        raise ValueError(
            f"stage2.student_channels must be two positive ints and student_head_hidden_dims a "
            f"list of positive ints ({error})"
        ) from None
    return StudentEncoder(latent_dim, **architecture)


class StudentTrainer:
    """Stage 2: the policy acts on the student's latent while (history, p, z) is collected (DAgger-like)."""

    def __init__(self, actor: APCActor, latent_dim: int, cfg, num_envs: int) -> None:
        self.actor, self.cfg = actor, cfg
        self.student = build_student(latent_dim, cfg)
        self.predictor = Predictor(latent_dim)
        self.student_optimizer = torch.optim.Adam(self.student.parameters(), lr=cfg.learning_rate)
        self.predictor_optimizer = torch.optim.Adam(self.predictor.parameters(), lr=cfg.learning_rate)
        self.history = ObservationHistory(num_envs)
        self.replay = BatchRing(cfg.replay_iterations)  # DAgger-style aggregation (1 = fresh batch only)
        if cfg.acting_controller not in ("policy", "allocation"):
            raise ValueError(
                f"stage2.acting_controller must be 'policy' or 'allocation', got {cfg.acting_controller!r}"
            )
        self.allocation = AllocationPolicy().controller(num_envs) if cfg.acting_controller == "allocation" else None

    def set_iteration(self, iteration: int) -> float:
        """Set both optimisers to :func:`stage2_learning_rate`; returns it."""
        lr = stage2_learning_rate(self.cfg, iteration)
        for optimizer in (self.student_optimizer, self.predictor_optimizer):
            for group in optimizer.param_groups:
                group["lr"] = lr
        return lr

    @torch.no_grad()
    def collect(self, env: AmphibiousVecEnv, steps: int, obs: TensorDict, dones: torch.Tensor):
        """Roll out ``steps`` steps with the student in the loop; returns the batch and the last obs/dones."""
        histories, privileged, latents = [], [], []
        for _ in range(steps):
            window = torch.from_numpy(self.history.push(self.actor.normalised_observation(obs), dones))
            self.actor.latent_override = self.student(window)
            if self.allocation is None:
                actions = self.actor(obs)  # deterministic mean
            else:  # the allocation controller acts on the estimates decoded from the student's latent
                if dones.any():
                    self.allocation.reset(dones.numpy())
                force, health = split_privileged(self.predictor(self.actor.latent_override).numpy())
                actions = torch.as_tensor(
                    self.allocation.act(obs["policy"].numpy(), force, np.clip(health, 0.0, 1.0)), dtype=torch.float32
                )
            histories.append(window.clone())
            privileged.append(obs["privileged"].clone())
            latents.append(self.actor.latent(obs))
            obs, _, dones, _ = env.step(actions)
        self.actor.latent_override = None
        return torch.cat(histories), torch.cat(privileged), torch.cat(latents), obs, dones

    def update(
        self, histories: torch.Tensor, privileged: torch.Tensor, latents: torch.Tensor, batch_size: int | None = None
    ) -> dict:
        """``epochs`` x ``mini_batches`` steps on eqs. (4) and (5), each on ``batch_size`` / ``mini_batches``
        random samples (default: all samples given, once per epoch). Returns mean losses."""
        totals = {"loss_pre": 0.0, "loss_stu": 0.0, "latent_l1": 0.0, "force_mae_n": 0.0}
        count = 0
        n = histories.shape[0]
        batch_size = min(n, batch_size or n)
        for _ in range(self.cfg.epochs):
            for index in torch.randperm(n)[:batch_size].chunk(self.cfg.mini_batches):
                z, p = latents[index], privileged[index]
                z_student = self.student(histories[index])
                # Student step, eq. (5): the predictor is used but not stepped here.
                p_hat_teacher = self.predictor(z)
                p_hat_student = self.predictor(z_student)
                loss_stu = student_loss(z, z_student, p_hat_teacher.detach(), p_hat_student, self.cfg.gamma)
                self.student_optimizer.zero_grad()
                loss_stu.backward()
                self.student_optimizer.step()
                # Predictor step, eq. (4): on detached latents.
                p_hat_teacher = self.predictor(z)
                p_hat_student = self.predictor(z_student.detach())
                loss_pre = predictor_loss(p, p_hat_teacher, p_hat_student, self.cfg.alpha, self.cfg.beta)
                self.predictor_optimizer.zero_grad()
                loss_pre.backward()
                self.predictor_optimizer.step()
                totals["loss_pre"] += loss_pre.item()
                totals["loss_stu"] += loss_stu.item()
                totals["latent_l1"] += (z_student - z).abs().mean().item()
                totals["force_mae_n"] += (p_hat_student[:, :3] - p[:, :3]).abs().mean().item() * 50.0
                count += 1
        return {k: v / count for k, v in totals.items()}

    def state_dict(self) -> dict:
        """Student, predictor and both optimisers' state (for the stage-2 checkpoint)."""
        return {
            "student": self.student.state_dict(),
            "predictor": self.predictor.state_dict(),
            "student_optimizer": self.student_optimizer.state_dict(),
            "predictor_optimizer": self.predictor_optimizer.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a :meth:`state_dict` into the student, predictor and their optimisers."""
        self.student.load_state_dict(state["student"])
        self.predictor.load_state_dict(state["predictor"])
        self.student_optimizer.load_state_dict(state["student_optimizer"])
        self.predictor_optimizer.load_state_dict(state["predictor_optimizer"])


def train_stage2(
    cfg: TrainConfig,
    teacher_source: Path,
    out_dir: Path,
    resume: bool = True,
    nthread: int | None = None,
    quiet: bool = False,
) -> tuple[StageResult, StudentTrainer]:
    """Student encoder + predictor with the stage-1 policy and teacher frozen.

    ``teacher_source``: the stage-1 checkpoint or a policy bundle (see :func:`load_frozen_actor`).
    """
    s2 = cfg.stage2
    stage_dir = out_dir / "stage2"
    stage_dir.mkdir(parents=True, exist_ok=True)
    checkpoint, progress_file = stage_dir / "checkpoint.pt", stage_dir / "progress.json"
    seed = cfg.seed + 1 if s2.seed is None else s2.seed
    torch.manual_seed(seed)
    env = AmphibiousVecEnv(s2.num_envs, make_env_config(s2.env_overrides), seed=seed, nthread=nthread)
    obs = env.get_observations()
    actor = load_frozen_actor(cfg, teacher_source)
    trainer = StudentTrainer(actor, cfg.latent_dim, s2, s2.num_envs)
    progress = _fresh_progress()
    dones = torch.ones(s2.num_envs, dtype=torch.bool)
    if resume and checkpoint.exists():
        loaded = safe_load(checkpoint)
        trainer.load_state_dict(loaded)
        if restore_resume_state(env, loaded):
            trainer.history.load_state_dict(loaded["history"])
            trainer.replay.load_state_dict(loaded.get("replay", {}))
            dones, obs = loaded["dones"], env.get_observations()
        else:
            print(f"[train] {checkpoint} has no env state (older format): resuming from fresh environments")
        progress = _read_progress(progress_file)

    def save(since: float) -> None:
        """Write the checkpoint, count the time from ``since`` (the write included), write the progress."""
        # The aggregation ring is saved too (about 70 MB of histories per slot), so a resume is exact.
        torch.save(
            {
                **trainer.state_dict(),
                **resume_state(env),
                "history": {k: torch.from_numpy(v) for k, v in trainer.history.state_dict().items()},
                "replay": trainer.replay.state_dict(),
                "dones": dones,
            },
            checkpoint,
        )
        progress["wall_time_s"] += time.monotonic() - since
        progress_file.write_text(json.dumps(progress, indent=1))

    saved = False
    writer = SummaryWriter(log_dir=str(stage_dir), flush_secs=10)
    bar = tqdm(
        total=s2.max_iterations, initial=progress["iterations"], desc=f"{cfg.name} stage 2", disable=quiet, unit="it"
    )
    try:
        while progress["iterations"] < s2.max_iterations and progress["wall_time_s"] < s2.wall_time_min * 60:
            start = time.monotonic()
            learning_rate = trainer.set_iteration(progress["iterations"])
            histories, privileged, latents, obs, dones = trainer.collect(env, s2.steps_per_iteration, obs, dones)
            losses = trainer.update(*trainer.replay.add(histories, privileged, latents), batch_size=histories.shape[0])
            losses["learning_rate"] = learning_rate
            progress["iterations"] += 1
            progress["env_steps"] += s2.steps_per_iteration * s2.num_envs
            progress["last_log"] = {**losses, **{k: float(v) for k, v in env.last_log.items()}}
            for name, value in losses.items():
                writer.add_scalar(f"stage2/{name}", value, progress["iterations"])
            writer.add_scalar(
                "stage2/tracking_step", env.last_log.get("/metrics/tracking_step", 0.0), progress["iterations"]
            )
            saved = progress["iterations"] % STAGE2_CHECKPOINT_EVERY_ITERATIONS == 0
            if saved:
                save(since=start)
            else:
                progress["wall_time_s"] += time.monotonic() - start
            bar.update(1)
            bar.set_postfix(force_mae=f"{losses['force_mae_n']:.1f}N", z_l1=f"{losses['latent_l1']:.3f}")
        if not saved:  # stopped by the budget between checkpoints, or nothing left to do
            save(since=time.monotonic())
    finally:
        bar.close()
        writer.close()
        env.close()
    return StageResult(
        checkpoint, progress["iterations"], progress["env_steps"], progress["wall_time_s"], progress.get("last_log", {})
    ), trainer
