"""Policies by name, as the evaluation scripts take them: a bundle directory under a root, or one of the
model-based controllers."""

from __future__ import annotations

from pathlib import Path

from apc_controller.allocation.controller import ESTIMATOR_BUNDLE, AllocationPolicy
from apc_controller.learning.bundle import PolicyBundle

#: The model-based controllers: "allocation" fed by ESTIMATOR_BUNDLE's student and predictor (as
#: apc_node's ``controller:=allocation``), "allocation_oracle" fed by the true privileged vector
#: (evaluation only: no robot knows it).
CONTROLLERS: tuple[str, ...] = ("allocation", "allocation_oracle")


def load_policy(root: Path, name: str):
    """The bundle ``root / name``, or the controller ``name`` of :data:`CONTROLLERS` (its estimator from
    ``root``). Raises what :class:`PolicyBundle` raises for a missing or damaged bundle."""
    if name == "allocation":
        return AllocationPolicy(PolicyBundle(Path(root) / ESTIMATOR_BUNDLE))
    if name == "allocation_oracle":
        return AllocationPolicy(None)
    return PolicyBundle(Path(root) / name)
