"""stage1.init_from: a run starts from a shipped bundle's actor (walk_slope fine-tunes policies/walk)."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest
import torch

from apc_controller.learning.bundle import BundleError, PolicyBundle
from apc_controller.learning.config import make_config
from apc_controller.learning.runners import safe_load, train_stage1

WALK = Path(__file__).resolve().parents[2] / "policies" / "walk"


def _smoke(init_from: Path = WALK, **stage1):
    cfg = make_config("walk_slope_smoke")
    cfg.stage1 = dataclasses.replace(cfg.stage1, init_from=str(init_from), **stage1)
    return cfg


def test_the_run_starts_from_the_bundle_actor(tmp_path):
    """With the actor frozen for the whole (critic warm-up) run, the checkpoint's policy layers are the
    bundle's; a run without init_from starts elsewhere."""
    cfg = _smoke(max_iterations=2, critic_warmup_iterations=2)
    actor = safe_load(train_stage1(cfg, tmp_path / "from", resume=False, nthread=1, quiet=True).checkpoint)
    shipped = PolicyBundle(WALK).actor.state_dict()
    layers = [k for k in shipped if k.startswith("mlp.")]  # the normaliser keeps counting
    assert layers, sorted(shipped)
    assert all(torch.equal(actor["actor_state_dict"][k], shipped[k]) for k in layers)
    fresh = dataclasses.replace(cfg, stage1=dataclasses.replace(cfg.stage1, init_from=None))
    other = safe_load(train_stage1(fresh, tmp_path / "fresh", resume=False, nthread=1, quiet=True).checkpoint)
    assert not all(torch.equal(other["actor_state_dict"][k], shipped[k]) for k in layers)


def test_a_bundle_of_another_actor_or_a_tampered_one_is_refused(tmp_path):
    cfg = _smoke(max_iterations=1)
    cfg.stage1.runner["actor"]["hidden_dims"] = [64, 64]
    with pytest.raises(ValueError, match="init_from"):
        train_stage1(cfg, tmp_path / "other", resume=False, nthread=1, quiet=True)
    tampered = tmp_path / "walk"
    shutil.copytree(WALK, tampered)
    manifest = json.loads((tampered / "manifest.json").read_text())
    manifest["weights_sha256"] = "0" * 64
    (tampered / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError):
        train_stage1(_smoke(tampered, max_iterations=1), tmp_path / "t", resume=False, nthread=1, quiet=True)
