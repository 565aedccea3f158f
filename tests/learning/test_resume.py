"""Resuming from a checkpoint continues exactly as the uninterrupted run (real PPO, real stage 2)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from apc_controller.learning.config import make_config
from apc_controller.learning.runners import safe_load, train_stage1, train_stage2


def _smoke(interrupted: bool = False, replay_iterations: int | None = None):
    """4 iterations per stage; ``interrupted``: a wall-time budget that stops each stage after its first
    iteration (the budget is checked before each one), the rest of the configuration unchanged, as
    when a run is killed and started again. ``replay_iterations``: stage 2's aggregation ring."""
    cfg = make_config("apc32_smoke")
    budget = {"wall_time_min": 1e-9} if interrupted else {}
    replay = {} if replay_iterations is None else {"replay_iterations": replay_iterations}
    cfg.stage1 = dataclasses.replace(cfg.stage1, max_iterations=4, **budget)
    cfg.stage2 = dataclasses.replace(cfg.stage2, max_iterations=4, **budget, **replay)
    return cfg


def _assert_same_tensors(a: dict, b: dict, keys: tuple[str, ...]) -> None:
    for key in keys:
        for name, tensor in a[key].items():
            assert torch.equal(tensor, b[key][name]), f"{key}.{name} differs"


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    """4 iterations of each stage in one go."""
    out = tmp_path_factory.mktemp("straight")
    stage1 = train_stage1(_smoke(), out, resume=False, nthread=1, quiet=True)
    stage2, _ = train_stage2(_smoke(), stage1.checkpoint, out, resume=False, nthread=1, quiet=True)
    return out, stage1, stage2


def test_stage1_resumed_after_an_interruption_equals_the_straight_run(straight_run, tmp_path):
    _, straight, _ = straight_run
    first = train_stage1(_smoke(interrupted=True), tmp_path, resume=False, nthread=1, quiet=True)
    assert first.iterations == 1
    resumed = train_stage1(_smoke(), tmp_path, resume=True, nthread=1, quiet=True)  # as a new process would
    assert resumed.iterations == straight.iterations == 4
    a, b = safe_load(straight.checkpoint), safe_load(resumed.checkpoint)
    _assert_same_tensors(a, b, ("actor_state_dict", "critic_state_dict"))
    assert torch.equal(a["env_state"]["env"]["state"], b["env_state"]["env"]["state"])


def test_stage1_resume_without_env_state_diverges(straight_run, tmp_path):
    """The check above can fail: a checkpoint stripped of the env state (the older format) resumes
    from fresh environments and ends elsewhere."""
    _, straight, _ = straight_run
    first = train_stage1(_smoke(interrupted=True), tmp_path, resume=False, nthread=1, quiet=True)
    saved = safe_load(first.checkpoint)
    del saved["env_state"], saved["torch_rng_state"]
    torch.save(saved, first.checkpoint)
    resumed = train_stage1(_smoke(), tmp_path, resume=True, nthread=1, quiet=True)
    a, b = safe_load(straight.checkpoint), safe_load(resumed.checkpoint)
    assert any(not torch.equal(t, b["actor_state_dict"][name]) for name, t in a["actor_state_dict"].items())


@pytest.mark.parametrize("replay_iterations", [None, 1, 3])
def test_stage2_resumed_after_an_interruption_equals_the_straight_run(straight_run, tmp_path, replay_iterations):
    """Also with the aggregation ring (3 slots: the resumed run's mini-batches draw on the batch
    collected before the interruption, so the ring must come back with the checkpoint)."""
    _, stage1, straight = straight_run
    if replay_iterations is not None:
        straight, _ = train_stage2(
            _smoke(replay_iterations=replay_iterations),
            stage1.checkpoint,
            tmp_path / "straight",
            resume=False,
            nthread=1,
            quiet=True,
        )
    first, _ = train_stage2(
        _smoke(True, replay_iterations), stage1.checkpoint, tmp_path, resume=False, nthread=1, quiet=True
    )
    assert first.iterations == 1
    resumed, _ = train_stage2(
        _smoke(replay_iterations=replay_iterations), stage1.checkpoint, tmp_path, resume=True, nthread=1, quiet=True
    )
    assert resumed.iterations == straight.iterations == 4
    _assert_same_tensors(safe_load(straight.checkpoint), safe_load(resumed.checkpoint), ("student", "predictor"))


def _with_final_phase(cfg, from_iteration: int = 2):
    """A final phase with a much heavier thrust weight (every step's reward changes, so the weights must)."""
    cfg.stage1 = dataclasses.replace(
        cfg.stage1, final_phase_from_iteration=from_iteration, final_phase_env_overrides={"thrust_penalty": 0.05}
    )
    return cfg


def test_a_final_phase_equals_resuming_the_first_phase_under_its_config(straight_run, tmp_path):
    """Stage 1 with a final phase from iteration 2 = two iterations of the plain run resumed under the
    final phase's EnvConfig (the running episodes carried over), and differs from the plain run."""
    _, plain, _ = straight_run
    phased = train_stage1(_with_final_phase(_smoke()), tmp_path / "phased", resume=False, nthread=1, quiet=True)
    two = _smoke()
    two.stage1 = dataclasses.replace(two.stage1, max_iterations=2)
    train_stage1(two, tmp_path / "split", resume=False, nthread=1, quiet=True)
    then = _smoke()
    then.stage1 = dataclasses.replace(then.stage1, env_overrides={**then.stage1.env_overrides, "thrust_penalty": 0.05})
    resumed = train_stage1(then, tmp_path / "split", resume=True, nthread=1, quiet=True)
    assert phased.iterations == resumed.iterations == 4
    a, b = safe_load(phased.checkpoint), safe_load(resumed.checkpoint)
    _assert_same_tensors(a, b, ("actor_state_dict", "critic_state_dict"))
    c = safe_load(plain.checkpoint)
    assert any(not torch.equal(t, c["actor_state_dict"][name]) for name, t in a["actor_state_dict"].items())


def test_a_final_phase_that_would_rebuild_the_env_is_refused_before_training(tmp_path):
    from apc_controller.learning.runners import phase_env_configs

    cfg = _smoke()
    cfg.stage1 = dataclasses.replace(
        cfg.stage1, final_phase_from_iteration=1, final_phase_env_overrides={"episode_length_s": 5.0}
    )
    with pytest.raises(ValueError, match="cannot change episode_length_s"):
        train_stage1(cfg, tmp_path, resume=False, nthread=1, quiet=True)
    assert not (tmp_path / "stage1" / "checkpoint.pt").exists()
    cfg.stage1.final_phase_env_overrides = {"zero_command_probability": 1.5}
    with pytest.raises(ValueError, match="zero_command_probability must be in"):
        phase_env_configs(cfg.stage1)
    cfg.stage1.final_phase_env_overrides = {"zero_command_probability": 0.2}
    first, final = phase_env_configs(cfg.stage1)
    assert first.zero_command_probability == 0.0 and final.zero_command_probability == 0.2
