"""Stage 1's final phase may change rsl-rl PPO settings (the land gait drops its entropy bonus there)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from apc_controller.learning.config import make_config
from apc_controller.learning.runners import safe_load, train_stage1


def _run(tmp_path, name: str, overrides: dict):
    cfg = make_config("ppo_smoke")
    cfg.stage1 = dataclasses.replace(
        cfg.stage1,
        max_iterations=4,
        final_phase_from_iteration=2,
        final_phase_env_overrides={},
        final_phase_ppo_overrides=overrides,
    )
    result = train_stage1(cfg, tmp_path / name, resume=False, nthread=1, quiet=True)
    return safe_load(result.checkpoint)["actor_state_dict"]


def test_the_final_phase_sets_ppo_attributes(tmp_path):
    default = make_config("ppo_smoke").stage1.runner["algorithm"]["entropy_coef"]
    plain = _run(tmp_path, "plain", {})
    same = _run(tmp_path, "same", {"entropy_coef": default})
    changed = _run(tmp_path, "changed", {"entropy_coef": 1.0})
    assert all(torch.equal(plain[k], same[k]) for k in plain)  # setting the value in force changes nothing
    assert not all(torch.equal(plain[k], changed[k]) for k in plain)  # a new one changes the updates


@pytest.mark.parametrize(
    "overrides", [{"no_such_setting": 0.0}, {"entropy_coef": "high"}, {"entropy_coef": float("nan")}]
)
def test_an_unknown_or_bad_ppo_setting_is_refused_before_training(tmp_path, overrides):
    cfg = make_config("ppo_smoke")
    cfg.stage1 = dataclasses.replace(cfg.stage1, final_phase_ppo_overrides=overrides)
    with pytest.raises(ValueError, match="final_phase_ppo_overrides"):
        train_stage1(cfg, tmp_path / "bad", resume=False, nthread=1, quiet=True)
    assert not (tmp_path / "bad" / "stage1" / "checkpoint.pt").exists()


@pytest.mark.parametrize("field", ["final_phase_env_overrides", "final_phase_ppo_overrides"])
def test_final_phase_settings_without_a_final_phase_are_refused(tmp_path, field):
    """A final phase's settings with no final phase would be silently unused: refused before training."""
    cfg = make_config("ppo_smoke")
    value = {"zero_command_probability": 0.2} if field == "final_phase_env_overrides" else {"entropy_coef": 0.0}
    unset = {"final_phase_env_overrides": {}, "final_phase_ppo_overrides": {}}
    cfg.stage1 = dataclasses.replace(cfg.stage1, final_phase_from_iteration=None, **{**unset, field: value})
    with pytest.raises(ValueError, match=f"{field} is set but"):
        train_stage1(cfg, tmp_path / "unused", resume=False, nthread=1, quiet=True)
    assert not (tmp_path / "unused" / "stage1" / "checkpoint.pt").exists()
