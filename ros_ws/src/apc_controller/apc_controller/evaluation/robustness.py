"""The robustness table: tracking on plants that differ from the nominal robot, paired against nominal.

Each perturbation is a fixed :class:`~apc_sim.env_config.PlantVariation` (one quantity at a time, and
all together), run with the tracking protocol of :func:`evaluate_tracking` on the same seed as the
nominal plant: the same commands and disturbances, so the per-episode differences pair and their
interval is a paired t interval.
"""

from __future__ import annotations

import numpy as np

from apc_controller.evaluation import metrics
from apc_controller.evaluation.evaluate import evaluate_tracking
from apc_sim import model_builder
from apc_sim.env_config import PlantVariation
from apc_sim.water import weight_n


def nominal_weight_n() -> float:
    """The nominal robot's weight [N] (the unit of the buoyancy perturbations)."""
    return weight_n(model_builder.build_model())


def perturbations(weight_n_: float | None = None) -> dict[str, dict]:
    """name -> PlantVariation fields of the table's rows ("nominal" first).

    A mass change of a sealed hull keeps its volume, so the buoyant force stays the nominal robot's
    weight: mass x0.9 is then 10 % of the weight buoyant (a buoyancy offset of +0.1 W on top of
    PlantVariation's mass scale, whose buoyancy keeps its ratio to the new weight)."""
    weight = nominal_weight_n() if weight_n_ is None else weight_n_
    lighter = {"mass_scale": 0.9, "buoyancy_offset_n": 0.1 * weight}
    return {
        "nominal": {},
        "latency 20 ms": {"actuation_latency_steps": 1},
        "latency 40 ms": {"actuation_latency_steps": 2},
        "mass x0.9 (+10 % W buoyant)": lighter,
        "mass x1.1 (-10 % W)": {"mass_scale": 1.1, "buoyancy_offset_n": -0.1 * weight},
        "thrust gain x0.8": {"thrust_gain": (0.8, 0.8, 0.8, 0.8)},
        "drag x0.8": {"drag_scale": 0.8},
        "drag x1.2": {"drag_scale": 1.2},
        "all: 40 ms, mass x0.9, gain x0.8, drag x1.2": {
            "actuation_latency_steps": 2,
            **lighter,
            "thrust_gain": (0.8, 0.8, 0.8, 0.8),
            "drag_scale": 1.2,
        },
    }


def paired_difference_ci95(values: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """Mean of ``values - reference`` per episode and its 95 % half-width (paired t)."""
    return metrics.mean_ci95(np.asarray(values, float) - np.asarray(reference, float))


def evaluate_robustness(
    policy,
    levels_n: tuple[float, ...] = (0.0, 50.0),
    episodes: int = 30,
    seed: int = 4000,
    rows: dict[str, dict] | None = None,
    nthread: int | None = None,
) -> dict:
    """``{"levels_n", "episodes", "seed", "rows": {name: {"plant": fields, "<level>": cell}}}`` with each
    cell's tracking (mean, CI), its paired difference from nominal at the same level, the overturned
    (terminated) episodes, the steady velocity RMSE and the per-episode tracking. ``rows`` defaults to
    :func:`perturbations`; it must contain "nominal"."""
    rows = perturbations() if rows is None else rows
    if "nominal" not in rows:
        raise ValueError("the robustness rows must contain 'nominal' (the pairing reference)")
    result: dict = {"levels_n": list(levels_n), "episodes": episodes, "seed": seed, "rows": {}}
    nominal: dict[float, np.ndarray] = {}
    for name in ["nominal", *[n for n in rows if n != "nominal"]]:
        fields = rows[name]
        variation = PlantVariation(**fields) if fields else None
        row: dict = {"plant": {k: list(v) if isinstance(v, tuple) else v for k, v in fields.items()}}
        for level in levels_n:
            run = evaluate_tracking(policy, level, episodes, seed, nthread, plant_variation=variation)
            tracking = np.asarray(run["per_episode_tracking"])
            if name == "nominal":
                nominal[level] = tracking
            row[f"{level:g}"] = {
                "tracking": run["tracking"],
                "difference_from_nominal": paired_difference_ci95(tracking, nominal[level]),
                "terminated_episodes": run["terminated_episodes"],
                "velocity_rmse_steady_mps": run["velocity_rmse_steady_mps"],
                "per_episode_tracking": tracking.tolist(),
            }
        result["rows"][name] = row
    return result
