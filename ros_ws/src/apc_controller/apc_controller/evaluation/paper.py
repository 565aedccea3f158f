"""The paper's experiments (Sec. V, Table II, Figs. 4-8) as seeded runs in the batched env.

Every policy runs as deployed (:class:`~apc_controller.controller_step.ControllerStep`, student in the
loop), with observation noise and thruster lag on and deterministic actions:

- :func:`table2` — Table II: per policy and disturbance level the per-step reward (eq. 10), the
  normalised tracking, the steady velocity RMSE and the disturbance-estimate MAE (the paper's Err(A)
  for APC, Err(w) for the model without reconstruction), each over ``episodes`` seeded episodes of
  :func:`~apc_controller.evaluation.evaluate.evaluate_tracking`; and per policy one thruster failure per
  episode (:func:`~apc_controller.evaluation.evaluate.evaluate_faults`): the tracking with the fault,
  the failures identified within 1 s and the false alarms.
- :func:`trace` — one scripted episode's time series (Fig. 4: commanded vs achieved velocity; Fig. 5:
  true vs predicted disturbance and thruster health, thrusts and hip / thigh positions).
- :func:`latent_samples` — the student's latents under distinct held disturbances and each failed
  thruster (Fig. 8), with how well the condition can be told from the latent (silhouette and the
  accuracy of a nearest-centroid classifier on held-out episodes, both in the latent space itself).

Figs. 6-7 (line and circle with a sudden push, APC vs PPO) are
:func:`~apc_controller.evaluation.path_following.evaluate_path_following` with ``keep_traces``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from apc_common import robot_spec as spec
from apc_controller.controller_step import ControllerStep
from apc_controller.evaluation.evaluate import (
    evaluate_faults,
    evaluate_tracking,
    policy_step,
    push_force_world_n,
)
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig
from apc_sim.world_processes import Scenario

#: Table II of the paper: mean reward per step over 50 runs per disturbance level (columns: latent
#: dimension 16 / 32 / 64, PPO, w/o Re) and the disturbance-estimate errors Err(A), Err(w) [N].
PAPER_TABLE2: dict[float, dict[str, float]] = {
    0.0: {"apc16": 9.22, "apc32": 9.51, "apc64": 9.56, "ppo": 6.50, "apc32_wo_re": 9.41, "err_a": 7.39, "err_w": 5.68},
    30.0: {"apc16": 9.25, "apc32": 9.43, "apc64": 9.48, "ppo": 6.29, "apc32_wo_re": 9.35, "err_a": 6.88, "err_w": 4.45},
    50.0: {"apc16": 8.95, "apc32": 9.24, "apc64": 9.21, "ppo": 5.85, "apc32_wo_re": 9.17, "err_a": 6.93, "err_w": 4.36},
    80.0: {
        "apc16": 7.98,
        "apc32": 8.28,
        "apc64": 8.11,
        "ppo": 3.92,
        "apc32_wo_re": 8.15,
        "err_a": 12.12,
        "err_w": 8.90,
    },
}
#: Which of our bundles the paper's Err(A) and Err(w) columns correspond to.
ERR_A_POLICY, ERR_W_POLICY = "apc32", "apc32_wo_re"


@dataclasses.dataclass(frozen=True)
class PaperProtocol:
    """Episode counts, seeds and levels of the reproduction (forces [N], times [s])."""

    levels_n: tuple[float, ...] = (0.0, 30.0, 50.0, 80.0)
    episodes: int = 50
    fault_episodes: int = 50
    fault_level_n: float = 50.0
    seed: int = 1000  # the evaluation protocol's (policies/EVALUATION.md): the 0 / 50 / 80 N cells agree
    trace_seed: int = 7000
    latent_episodes: int = 10
    latent_seed: int = 8000
    latent_push_n: float = 50.0
    latent_duration_s: float = 10.0
    latent_settle_s: float = 3.0
    latent_sample_every_s: float = 0.5


def table2(policies: dict[str, object], protocol: PaperProtocol = PaperProtocol(), nthread: int | None = None) -> dict:
    """Table II for ``policies`` (name -> a bundle or controller :class:`ControllerStep` steps):
    ``{"tracking": {name: {level: evaluate_tracking result}}, "faults": {name: evaluate_faults result}}``."""
    p = protocol
    tracking = {
        name: {f"{level:g}": evaluate_tracking(policy, level, p.episodes, p.seed, nthread) for level in p.levels_n}
        for name, policy in policies.items()
    }
    faults = {
        name: evaluate_faults(policy, p.fault_episodes, p.seed + 1, p.fault_level_n, nthread)
        for name, policy in policies.items()
    }
    return {"tracking": tracking, "faults": faults}


#: Fig. 4's command schedule (time [s], (vx, vy, vz [m/s], yaw rate [rad/s])): each axis in turn, then
#: a combination, then hold still.
VELOCITY_SCENARIO = Scenario(
    commands=[
        (0.0, (0.4, 0.0, 0.0, 0.0)),
        (5.0, (0.0, 0.3, 0.0, 0.0)),
        (10.0, (0.0, 0.0, 0.0, 0.5)),
        (15.0, (0.3, -0.2, 0.0, -0.3)),
        (20.0, (0.0, 0.0, 0.0, 0.0)),
    ],
    random_disturbances=True,
)
VELOCITY_DURATION_S = 25.0
VELOCITY_DISTURBANCE_N = 30.0  # the random disturbance process of Fig. 4 ("even amidst disturbances")

#: Fig. 5's events: a forward command, held world-frame pushes in turn along x, y, z and -x, and a
#: failed front-right thruster under the last one (a failure shows only through the force that goes
#: missing, so the thruster must be working when it fails).
ADAPTATION_SCENARIO = Scenario(
    commands=[(0.0, (0.3, 0.0, 0.0, 0.0))],
    disturbances=[
        (2.0, (40.0, 0.0, 0.0)),
        (6.0, (0.0, -40.0, 0.0)),
        (10.0, (0.0, 0.0, 30.0)),
        (14.0, (-40.0, 0.0, 0.0)),
    ],
    faults=[(16.0, spec.THRUSTER_NAMES.index("FR_thruster"), 0.0)],
)
ADAPTATION_DURATION_S = 22.0


def trace(policy, scenario: Scenario, duration_s: float, seed: int, disturbance_max_n: float = 0.0) -> dict:
    """One scripted episode's time series (arrays with a leading time axis, SI units, body frame where
    a vector is body-related): time_s, commands (4), lin_vel_mps, yaw_rate_radps, disturbance_body_n,
    force_estimate_n, health_true, health_estimate, thrust_command_n, thrust_feedback_n,
    joint_pos_rad (12, JOINT_NAMES order), latent, alive. ``disturbance_max_n``: the level of the random
    disturbance process where ``scenario`` keeps it running."""
    cfg = dataclasses.replace(
        EnvConfig(),
        disturbance_max_n=disturbance_max_n,
        fault_probability=0.0,
        episode_length_s=duration_s + 1.0,
    )
    env = BatchedAmphibiousEnv(1, cfg, seed=seed, nthread=1, scenario=scenario)
    controller = ControllerStep(policy, 1)
    steps = int(round(duration_s / spec.POLICY_DT_S))
    rec: dict[str, list] = {
        key: []
        for key in (
            "commands",
            "lin_vel_mps",
            "yaw_rate_radps",
            "disturbance_body_n",
            "force_estimate_n",
            "health_true",
            "health_estimate",
            "thrust_command_n",
            "thrust_feedback_n",
            "joint_pos_rad",
            "latent",
            "alive",
        )
    }
    alive = True
    obs = env.obs
    try:
        for _ in range(steps):
            out = policy_step(controller, obs, env)
            rec["commands"].append(env.commands[0].copy())
            rec["disturbance_body_n"].append(env.disturbance_force_body_n[0].copy())
            rec["health_true"].append(env.thrusters.health[0].copy())
            estimated = out.disturbance_force_body_n is not None
            rec["force_estimate_n"].append(out.disturbance_force_body_n[0] if estimated else np.full(3, np.nan))
            rec["health_estimate"].append(out.thruster_health[0] if estimated else np.full(4, np.nan))
            rec["latent"].append(out.latent[0] if out.latent is not None else np.zeros(0))
            rec["thrust_command_n"].append(out.thrusts_n[0].copy())
            obs, _, terminated, _, info = env.step(out.action)
            rec["lin_vel_mps"].append(info["base_lin_vel_mps"][0].copy())
            rec["yaw_rate_radps"].append(float(info["base_ang_vel_radps"][0, 2]))
            rec["thrust_feedback_n"].append(env.thrusters.feedback_n[0].copy())
            rec["joint_pos_rad"].append(env.true_readings().joint_pos_rad[0])
            rec["alive"].append(alive)
            alive = alive and not bool(terminated[0])
    finally:
        env.close()
    result = {key: np.asarray(values, float) for key, values in rec.items()}
    result["alive"] = result["alive"].astype(bool)
    result["time_s"] = np.arange(steps) * spec.POLICY_DT_S
    return result


#: Fig. 8's conditions: a push held along the robot's horizontal body x / y or world z (axis, sign),
#: or one failed thruster (index) without a push; "nominal" is neither.
LATENT_PUSHES: dict[str, tuple[int, float]] = {
    "push +x": (0, 1.0),
    "push -x": (0, -1.0),
    "push +y": (1, 1.0),
    "push -y": (1, -1.0),
    "push +z": (2, 1.0),
    "push -z": (2, -1.0),
}
LATENT_FAULTS: dict[str, int] = {f"{name.split('_')[0]} failed": i for i, name in enumerate(spec.THRUSTER_NAMES)}
LATENT_CONDITIONS: tuple[str, ...] = ("nominal", *LATENT_PUSHES, *LATENT_FAULTS)


def latent_samples(policy, protocol: PaperProtocol = PaperProtocol(), nthread: int | None = None) -> dict:
    """The student's latents under each of :data:`LATENT_CONDITIONS`, held from the reset, over
    ``latent_episodes`` seeded episodes each (random commands, no random disturbance or fault), sampled
    every ``latent_sample_every_s`` from ``latent_settle_s`` on. Returns ``latents`` (samples, dim),
    ``condition`` and ``episode`` index per sample, the condition names, and the separability of the
    conditions in the latent space: the silhouette score (scikit-learn) and the accuracy of a
    nearest-centroid classifier fitted on the even episodes and tested on the odd ones."""
    p = protocol
    if policy.latent_dim <= 0:
        raise ValueError("the policy has no latent (a PPO bundle): nothing to sample")
    episodes = int(p.latent_episodes)
    count = len(LATENT_CONDITIONS) * episodes
    condition = np.repeat(np.arange(len(LATENT_CONDITIONS)), episodes)
    cfg = dataclasses.replace(
        EnvConfig(), disturbance_max_n=0.0, fault_probability=0.0, episode_length_s=p.latent_duration_s + 1.0
    )
    env = BatchedAmphibiousEnv(count, cfg, seed=p.latent_seed, nthread=nthread)
    controller = ControllerStep(policy, count)

    def body_pushes() -> np.ndarray:
        # Re-aimed every step: the robot turns with its random commands, and the condition is the
        # force's direction in the body frame, which is what the student can sense.
        force = np.zeros((count, 3))
        for name, (axis, sign) in LATENT_PUSHES.items():
            ids = condition == LATENT_CONDITIONS.index(name)
            force[ids] = push_force_world_n(env, axis, sign, p.latent_push_n)[ids]
        return force

    for name, thruster in LATENT_FAULTS.items():
        for env_id in np.flatnonzero(condition == LATENT_CONDITIONS.index(name)):
            env.thrusters.set_health(int(env_id), thruster, 0.0)
    every = max(1, int(round(p.latent_sample_every_s / spec.POLICY_DT_S)))
    settle = int(round(p.latent_settle_s / spec.POLICY_DT_S))
    latents, alive = [], np.ones(count, dtype=bool)
    obs = env.obs
    try:
        for t in range(int(round(p.latent_duration_s / spec.POLICY_DT_S))):
            env.set_disturbance(body_pushes())
            out = policy_step(controller, obs, env)
            if t >= settle and (t - settle) % every == 0:
                latents.append(out.latent.copy())
            obs, _, terminated, _, _ = env.step(out.action)
            alive &= ~terminated
    finally:
        env.close()
    stacked = np.stack(latents)  # (samples per env, envs, dim)
    keep = alive  # a terminated episode restarts with the processes off: leave it out
    per_env = stacked[:, keep]
    labels = np.broadcast_to(condition[keep], per_env.shape[:2]).reshape(-1)
    episode = np.broadcast_to(np.arange(count)[keep] % episodes, per_env.shape[:2]).reshape(-1)
    flat = per_env.reshape(-1, per_env.shape[-1])
    return {
        "latents": flat,
        "condition": labels,
        "episode": episode,
        "conditions": list(LATENT_CONDITIONS),
        "terminated_episodes": int((~alive).sum()),
        **separability(flat, labels, episode),
    }


def separability(latents: np.ndarray, labels: np.ndarray, episode: np.ndarray) -> dict:
    """How distinct the conditions' latents are: the silhouette score over all samples, and the accuracy
    of the nearest condition centroid fitted on even episodes and scored on odd ones (chance = 1 / the
    number of conditions)."""
    from sklearn.metrics import silhouette_score

    train, test = episode % 2 == 0, episode % 2 == 1
    classes = np.unique(labels[train])
    centroids = np.stack([latents[train & (labels == c)].mean(0) for c in classes])
    nearest = classes[np.argmin(np.linalg.norm(latents[test, None] - centroids[None], axis=-1), axis=1)]
    return {
        "silhouette": float(silhouette_score(latents, labels)),
        "nearest_centroid_accuracy": float(np.mean(nearest == labels[test])) if test.any() else float("nan"),
        "chance_accuracy": 1.0 / len(classes),
    }


def tsne_embedding(latents: np.ndarray, seed: int = 0) -> np.ndarray:
    """2-D t-SNE (scikit-learn, PCA initialisation, perplexity 30 or less for few samples) of latents."""
    from sklearn.manifold import TSNE

    perplexity = float(min(30.0, max(2.0, (len(latents) - 1) / 3.0)))
    return TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(latents)
