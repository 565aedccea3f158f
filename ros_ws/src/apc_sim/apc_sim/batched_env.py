"""A batch of amphibious robots in water, stepped together in C by ``mujoco.rollout``.

ROS-free and torch-free: numpy in, numpy out. :mod:`apc_sim.vec_env` wraps it for rsl-rl, the ROS
simulator node drives a batch of one through :meth:`BatchedAmphibiousEnv.step_commands`.

One policy step (50 Hz) = 4 physics steps (200 Hz). Per policy step, in this order:
  actions -> joint targets and thrust commands (robot_spec.action_to_commands)
  -> thruster rotor lag per physics step, health applied -> disturbance wrench (xfrc_applied; in the
     shore world, EnvConfig.shore, plus every body's drag and buoyancy from apc_sim.shore, held over
     the step, and collision detection off for the envs whose robot cannot reach the ground in it)
  -> mujoco.rollout over all envs and the 4 substeps (multi-threaded C)
  -> readings, reward terms (eqs. 6-10, or the land gait's with EnvConfig.locomotion), termination
  -> world processes -> auto-reset -> observation.

The plant can differ from the nominal robot (``EnvConfig.plant_variation``, fixed) and be drawn anew
for each env at every reset (``EnvConfig.plant_randomisation``): actuation latency (a FIFO of the
physical commands), a buoyancy offset and a moved centre of buoyancy, mass and drag scales (their own
MuJoCo models, one per env in the rollout) and a thrust gain per thruster. At the defaults none of it
runs: the env steps exactly as the nominal one.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np

from apc_common import observation
from apc_common import robot_spec as spec
from apc_sim import locomotion, model_builder, reward, shore
from apc_sim import world_processes as world
from apc_sim.env_config import MAX_LATENCY_STEPS, EnvConfig, PlantRandomisation
from apc_sim.thrusters import ThrusterBank
from apc_sim.water import apply_medium, buoyant_force_n, scale_fluid, weight_n

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
#: The plant draws' random stream: its own, so that switching the randomisation on leaves the world
#: processes, initial states and noise of a seed as they are.
_PLANT_STREAM = 1
#: The (mass, drag) Latin hypercube is a function of the configuration alone: its generator's seed.
_VARIANT_TABLE_SEED = 20240527
#: Depth of the command FIFO: a command k steps old with k up to MAX_LATENCY_STEPS, and the one before.
_FIFO_DEPTH = MAX_LATENCY_STEPS + 2
#: A foot touches the ground when the ground pushes on it with more than this [N].
FOOT_CONTACT_FORCE_N = 1.0


@dataclass
class Readings(observation.Proprioception):
    """What the robot's sensors report (noise applied as configured). Arrays have a leading env axis:
    the observation's inputs plus what the simulator also publishes."""

    joint_torque_nm: np.ndarray
    position_m: np.ndarray  # world, for odometry
    linear_accel_mps2: np.ndarray  # accelerometer (specific force), body frame


def _plant_generator(seed: int | None) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_PLANT_STREAM,)))


def _vary_model(model: mujoco.MjModel, mass_scale: float, drag_scale: float) -> None:
    """Scale every body's mass and inertia (MuJoCo's derived constants recomputed) and the fluid forces
    of ``model`` in place; a factor of 1 leaves it untouched. Scaling mass and inertia together keeps
    each body's equivalent inertia box, so the drag does not change with the mass."""
    if mass_scale != 1.0:
        model.body_mass[:] *= mass_scale
        model.body_inertia[:] *= mass_scale
        mujoco.mj_setConst(model, mujoco.MjData(model))
    if drag_scale != 1.0:
        scale_fluid(model, drag_scale)


def default_nthread() -> int:
    """Threads of MuJoCo's rollout when none are asked for: 2 (more gained little on 2 cores), at most
    the machine's cores. Stage 2's torch uses as many by default (scripts/train.py)."""
    return min(2, os.cpu_count() or 1)


class BatchedAmphibiousEnv:
    """``num_envs`` robots with auto-reset. Deterministic for a fixed seed and thread count."""

    def __init__(
        self,
        num_envs: int,
        cfg: EnvConfig | None = None,
        seed: int = 0,
        nthread: int | None = None,
        scenario: world.Scenario | None = None,
    ) -> None:
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs}")
        self.cfg = cfg if cfg is not None else EnvConfig()
        self.cfg.validate()
        if scenario is not None:
            scenario.validate()
        self.scenario = scenario
        self.num_envs = int(num_envs)
        self.rng = np.random.default_rng(seed)

        self.model = model_builder.build_model(self.cfg.spawn_height_m, self.cfg.shore)
        self._nominal_qpos = model_builder.nominal_qpos(self.model)
        self.buoyancy_n = apply_medium(self.model, self.cfg.water, self._nominal_qpos)
        m = self.model
        self._shore = self.cfg.shore
        if self._shore is not None:
            # The shore world computes drag and buoyancy itself (apc_sim.shore, through xfrc_applied).
            m.opt.density = m.opt.viscosity = 0.0
            m.opt.wind[:] = 0.0
        variation = self.cfg.plant_variation_in_force
        # The fixed plant's mass, drag and centre of buoyancy are in the model itself (the same for
        # every env: exact, and nothing to do per step); the random draws get copies of it.
        _vary_model(m, variation.mass_scale, variation.drag_scale)
        if any(variation.cob_offset_m):
            m.site_pos[m.site("cob").id] += np.asarray(variation.cob_offset_m, float)
        if variation.mass_scale != 1.0:
            self.buoyancy_n = buoyant_force_n(m, self.cfg.water)
        if not (self.cfg.floor_contact or self._shore is not None):
            m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        self._trunk_id = m.body(spec.TRUNK_BODY).id
        self.nthread = int(nthread) if nthread else default_nthread()
        self._datas = [mujoco.MjData(m) for _ in range(self.nthread)]
        self._models = [m] * self.num_envs
        self._rollout = mujoco.rollout.Rollout(nthread=self.nthread)

        # State vector layout (mjSTATE_FULLPHYSICS): time, qpos, qvel, ...
        self.nstate = mujoco.mj_stateSize(m, _STATE_SPEC)
        self._qpos = slice(1, 1 + m.nq)
        self._qvel = slice(1 + m.nq, 1 + m.nq + m.nv)
        template = mujoco.MjData(m)
        template.qpos[:] = self._nominal_qpos
        mujoco.mj_forward(m, template)
        self._state_template = np.empty(self.nstate)
        mujoco.mj_getState(m, template, self._state_template, _STATE_SPEC)

        n, sub = self.num_envs, spec.POLICY_SUBSTEPS
        ncontrol = mujoco.mj_stateSize(m, _CONTROL_SPEC)
        self.state = np.tile(self._state_template, (n, 1))
        self._control = np.zeros((n, sub, ncontrol))
        # The fully submerged buoyant force per env [N]: the buoyancy actuator's control in open water.
        self._buoyancy_total_n = np.full(n, self.buoyancy_n)
        if self._shore is None:
            self._control[:, :, model_builder.BUOYANCY_ACTUATOR_INDEX] = self.buoyancy_n
        else:
            self._shore_bodies = shore.body_water_model(m)
            # Rows of the thrusters' thighs in the per-body arrays (bodies without the world).
            self._thigh_rows = np.array([m.body(f"{leg}_thigh").id - 1 for leg in spec.LEG_NAMES])
            self._shore_kinematics = shore.BodyStateReader(m, m.site("cob").id)
            self._shore_geoms = shore.geom_bounds(m)
            # Envs whose robot cannot reach the ground within a step run a twin model with collision
            # detection off (the same physics: no contact could arise), as in open water.
            self._contact_free_twins: dict[int, mujoco.MjModel] = {}
            self.contact_gating = True
            self._xfrc_all = slice(m.nu + 6, m.nu + 6 * m.nbody)  # every body but the world
        xfrc_start = m.nu + 6 * self._trunk_id
        self._xfrc_force = slice(xfrc_start, xfrc_start + 3)
        self._xfrc_torque = slice(xfrc_start + 3, xfrc_start + 6)
        self._thrust_ctrl = np.zeros((n, sub, spec.NUM_THRUSTERS))
        self._state_out = np.zeros((n, sub, self.nstate))
        self._sensor_out = np.zeros((n, sub, m.nsensordata))

        self.thrusters = ThrusterBank(n, self.cfg.thruster_time_constant_s)
        self.episode_step = np.zeros(n, dtype=np.int64)
        self.commands = np.zeros((n, 4))
        self.disturbance_force_world_n = np.zeros((n, 3))
        self.disturbance_point_body_m = np.zeros((n, 3))
        self.disturbance_override = np.zeros(n, dtype=bool)  # set_disturbance() holds a force
        self.prev_actions = np.zeros((n, spec.NUM_ACTIONS))
        self.joint_targets_rad = np.tile(spec.NOMINAL_JOINT_POS_RAD, (n, 1))
        self.thrust_cmd_n = np.zeros((n, spec.NUM_THRUSTERS))
        self.nonfinite_action_count = 0
        self.instability_count = 0  # steps MuJoCo could not integrate (those envs were reset)
        # The land gait's foot clocks: seconds each foot has been off the ground (EnvConfig.locomotion).
        self.feet_air_time_s = np.zeros((n, len(spec.LEG_NAMES)))
        self.obs = np.zeros((n, observation.OBS_DIM), dtype=np.float32)
        self.privileged = np.zeros((n, observation.PRIVILEGED_DIM), dtype=np.float32)
        self.last_reward_terms: dict[str, np.ndarray] = {}
        self._prev_lin_vel_world = np.zeros((n, 3))
        self._lin_accel_world = np.zeros((n, 3))
        self._init_plant(seed)
        self.reset()

    # ------------------------------------------------------------------------------------------
    # The plant: what each env's robot is (latency, buoyancy, mass, drag, thrust gains)
    def _init_plant(self, seed: int | None) -> None:
        n, variation = self.num_envs, self.cfg.plant_variation_in_force
        # Per env, for the running episode: latency [physics substeps], buoyancy offset [N] (on top of
        # buoyancy_ratio x the env model's weight), and the drawn (mass, drag) factors of its model on
        # top of the fixed plant's (1, 1 = self.model). The thrust gains live in the thruster bank.
        self.plant_latency_substeps = np.full(n, variation.latency_substeps, dtype=np.int64)
        self.plant_buoyancy_offset_n = np.full(n, float(variation.buoyancy_offset_n))
        self.plant_model_scales = np.ones((n, 2))
        # Net vertical force of buoyancy and weight against the nominal robot's, + = up [N] (world frame).
        self.plant_buoyancy_imbalance_n = np.zeros(n)
        nominal_weight = weight_n(self.model) / variation.mass_scale
        self._nominal_net_buoyancy_n = (self.cfg.water.buoyancy_ratio - 1.0) * nominal_weight
        if not self.cfg.water.enabled:
            self._nominal_net_buoyancy_n = -nominal_weight
        if any(g != 1.0 for g in variation.thrust_gain):
            self.thrusters.set_gain(slice(None), np.asarray(variation.thrust_gain, float))
        # The physical commands sent, newest first: [:, d] is the one sent d policy steps ago.
        self._cmd_fifo_joint = np.tile(spec.NOMINAL_JOINT_POS_RAD, (n, _FIFO_DEPTH, 1))
        self._cmd_fifo_thrust = np.zeros((n, _FIFO_DEPTH, spec.NUM_THRUSTERS))
        self._fifo_delay = np.zeros((n, spec.POLICY_SUBSTEPS), dtype=np.int64)  # FIFO index per substep
        self._env_rows = np.arange(n)[:, None]
        self.plant_rng = _plant_generator(seed)
        weight = weight_n(self.model)
        self._variant_models = {(1.0, 1.0): (self.model, self.buoyancy_n, weight)}
        self._variant_table_key: tuple | None = None
        self._variant_table = np.ones((1, 2))
        self._plant_used = False  # set once anything but the nominal plant has run
        self._update_plant_flags()

    def _update_plant_flags(self) -> None:
        cfg = self.cfg
        varied = not cfg.plant_variation_in_force.is_nominal() or cfg.plant_randomisation_in_force.enabled
        self._plant_used = self._plant_used or varied
        self._latency_on = bool(self.plant_latency_substeps.any())

    def reseed(self, seed: int) -> None:
        """New random streams from ``seed``: the world processes' and noise's, and the plant draws'."""
        self.rng = np.random.default_rng(seed)
        self.plant_rng = _plant_generator(seed)

    def _variant(self, scales: tuple[float, float]) -> tuple[mujoco.MjModel, float, float]:
        """(model, buoyancy control [N], weight [N]) of the fixed plant with mass and drag scaled by ``scales``."""
        found = self._variant_models.get(scales)
        if found is None:
            model = copy.deepcopy(self.model)
            _vary_model(model, *scales)
            found = (model, buoyant_force_n(model, self.cfg.water), weight_n(model))
            self._variant_models[scales] = found
        return found

    def variant_table(self, randomisation: PlantRandomisation) -> np.ndarray:
        """The (mass, drag) factor pairs an episode draws from (model_variants, 2): a Latin hypercube
        over the two ranges, fixed for a configuration (each range cut into model_variants strata, every
        stratum of each used once, a uniform point in it)."""
        r = randomisation
        key = (tuple(r.mass_scale), tuple(r.drag_scale), r.model_variants)
        if key != self._variant_table_key:
            count, g = r.model_variants, np.random.default_rng(_VARIANT_TABLE_SEED)
            strata = np.stack([g.permutation(count), g.permutation(count)], axis=1)
            unit = (strata + g.uniform(size=(count, 2))) / count
            low = np.array([r.mass_scale[0], r.drag_scale[0]], float)
            high = np.array([r.mass_scale[1], r.drag_scale[1]], float)
            self._variant_table, self._variant_table_key = low + (high - low) * unit, key
        return self._variant_table

    def _reset_plant(self, ids: np.ndarray) -> None:
        """The plant of a new episode in envs ``ids``: the fixed variation, with fresh draws if randomised."""
        variation, randomisation = self.cfg.plant_variation_in_force, self.cfg.plant_randomisation_in_force
        k = ids.size
        gain = np.broadcast_to(np.asarray(variation.thrust_gain, float), (k, spec.NUM_THRUSTERS))
        if randomisation.enabled:
            rng = self.plant_rng
            scales = self.variant_table(randomisation)[rng.integers(randomisation.model_variants, size=k)]
            low, high = randomisation.latency_substep_range()
            latency = variation.latency_substeps + rng.integers(low, high + 1, size=k)
            fraction = rng.uniform(*randomisation.buoyancy_offset_weight_fraction, size=k)
            gain = gain * rng.uniform(*randomisation.thrust_gain, size=(k, spec.NUM_THRUSTERS))
            weights = np.array([self._variant((float(a), float(b)))[2] for a, b in scales])
            offset = variation.buoyancy_offset_n + fraction * weights
        else:
            scales, latency, offset = 1.0, variation.latency_substeps, variation.buoyancy_offset_n
        if not self.cfg.water.enabled:
            offset = 0.0  # no buoyancy on land, offset or not
        self.plant_model_scales[ids] = scales
        self.plant_latency_substeps[ids] = latency
        self.plant_buoyancy_offset_n[ids] = offset
        self.thrusters.set_gain(ids, gain)
        self._cmd_fifo_joint[ids] = spec.NOMINAL_JOINT_POS_RAD  # what was "sent" before the episode
        self._cmd_fifo_thrust[ids] = 0.0
        self._apply_plant(ids)

    def _apply_plant(self, ids: np.ndarray) -> None:
        """Point envs ``ids`` at their model, buoyancy and FIFO taps (from the per-env plant arrays)."""
        for i in ids:
            model, buoyancy, weight = self._variant(
                (float(self.plant_model_scales[i, 0]), float(self.plant_model_scales[i, 1]))
            )
            self._models[i] = model
            self._buoyancy_total_n[i] = buoyancy + self.plant_buoyancy_offset_n[i]
            if self._shore is None:
                self._control[i, :, model_builder.BUOYANCY_ACTUATOR_INDEX] = self._buoyancy_total_n[i]
            net = buoyancy + self.plant_buoyancy_offset_n[i] - weight
            self.plant_buoyancy_imbalance_n[i] = net - self._nominal_net_buoyancy_n
        # Latency L = 4 k + m substeps: substep s runs the command sent k steps ago, or k + 1 for s < m.
        steps, substeps = np.divmod(self.plant_latency_substeps[ids], spec.POLICY_SUBSTEPS)
        self._fifo_delay[ids] = steps[:, None] + (np.arange(spec.POLICY_SUBSTEPS) < substeps[:, None])
        self._latency_on = bool(self.plant_latency_substeps.any())

    def set_current(self, current_mps) -> None:
        """A uniform water current [m/s] (world frame) from the next step on, in every env's model."""
        current = tuple(float(c) for c in current_mps)
        self.cfg.water.current_mps = current
        if self.cfg.water.enabled and self._shore is None:
            for model, _, _ in self._variant_models.values():
                model.opt.wind[:] = current

    # ------------------------------------------------------------------------------------------
    # Everything that evolves from step to step (the model is rebuilt from the config). Physics state
    # is MuJoCo's full-physics vector; the random stream is the one numpy Generator all draws use.
    _STATE_ARRAYS: tuple[str, ...] = (
        "state",
        "episode_step",
        "commands",
        "disturbance_force_world_n",
        "disturbance_point_body_m",
        "disturbance_override",
        "prev_actions",
        "joint_targets_rad",
        "thrust_cmd_n",
        "obs",
        "privileged",
        "_prev_lin_vel_world",
        "_lin_accel_world",
        "_sensor_out",
        "feet_air_time_s",
    )

    def get_state(self) -> dict:
        """A copy of everything that evolves between steps (numpy arrays, plain numbers and the random
        generator's state). :meth:`set_state` on an env built with the same config, ``num_envs`` and
        thread count makes it continue exactly as this one would (resumable training)."""
        state = {name: getattr(self, name).copy() for name in self._STATE_ARRAYS}
        state["rotor_thrust_n"] = self.thrusters.rotor_thrust_n.copy()
        state["thruster_health"] = self.thrusters.health.copy()
        state["readings"] = {k: v.copy() for k, v in dataclasses.asdict(self.readings).items()}
        state["rng"] = copy.deepcopy(self.rng.bit_generator.state)
        state["nonfinite_action_count"] = self.nonfinite_action_count
        state["plant"] = {name: getattr(self, attr).copy() for name, attr in self._PLANT_ARRAYS.items()}
        state["plant"]["thrust_gain"] = self.thrusters.gain.copy()
        state["plant"]["rng"] = copy.deepcopy(self.plant_rng.bit_generator.state)
        return state

    # The plant's per-env arrays in get_state()["plant"] (state key -> attribute).
    _PLANT_ARRAYS: dict[str, str] = {
        "latency_substeps": "plant_latency_substeps",
        "buoyancy_offset_n": "plant_buoyancy_offset_n",
        "buoyancy_imbalance_n": "plant_buoyancy_imbalance_n",
        "model_scales": "plant_model_scales",
        "cmd_fifo_joint": "_cmd_fifo_joint",
        "cmd_fifo_thrust": "_cmd_fifo_thrust",
    }

    # EnvConfig fields the env is built from (the model, the thrusters' lag, the episode clock):
    # set_task_config may not change them.
    # (plant_variation: the fixed plant is in the model; None and explicit defaults are the same plant.
    # plant_randomisation may change: the episodes that start from then on draw under it.)
    BUILD_FIELDS: tuple[str, ...] = (
        "water",
        "spawn_height_m",
        "floor_contact",
        "thruster_time_constant_s",
        "episode_length_s",
        "plant_variation",
        "shore",
    )

    @classmethod
    def check_task_change(cls, current: EnvConfig, new: EnvConfig) -> None:
        """ValueError if ``new`` is invalid or differs from ``current`` in a field of :attr:`BUILD_FIELDS`
        (what :meth:`set_task_config` accepts; a training run checks its phases with it before starting)."""
        new.validate()

        def value(cfg: EnvConfig, name: str):
            return cfg.plant_variation_in_force if name == "plant_variation" else getattr(cfg, name)

        changed = [name for name in cls.BUILD_FIELDS if value(new, name) != value(current, name)]
        if changed:
            raise ValueError(f"cannot change {', '.join(changed)} without a new env (it is built from them)")

    def set_task_config(self, cfg: EnvConfig) -> None:
        """Go on under ``cfg`` from the next step (a training curriculum's next phase): the commands,
        forces and faults drawn from then on, the reward weights, the noise and the plant randomisation
        of the episodes that start from then on follow it; the running episodes keep their state.
        ValueError (nothing changed) as :meth:`check_task_change`."""
        self.check_task_change(self.cfg, cfg)
        self.cfg = cfg
        self._update_plant_flags()

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`'s result; ValueError (and nothing changed) if it does not fit."""
        try:
            arrays = {name: np.asarray(state[name]) for name in self._STATE_ARRAYS}
            arrays["rotor_thrust_n"] = np.asarray(state["rotor_thrust_n"])
            arrays["thruster_health"] = np.asarray(state["thruster_health"])
            readings = Readings(**{k: np.asarray(v, float) for k, v in state["readings"].items()})
            rng_state, nonfinite = state["rng"], int(state["nonfinite_action_count"])
            plant = state.get("plant")
            if plant is not None:
                for name in (*self._PLANT_ARRAYS, "thrust_gain"):
                    arrays[f"plant.{name}"] = np.asarray(plant[name])
                plant_rng_state = plant["rng"]
        except (KeyError, TypeError, AttributeError) as error:
            raise ValueError(f"env state is incomplete or malformed ({error!r})") from None
        if plant is None and self._plant_used:
            raise ValueError("env state has no plant state (saved by an env of the nominal plant), this env varies it")
        current = {
            **{name: getattr(self, name) for name in self._STATE_ARRAYS},
            "rotor_thrust_n": self.thrusters.rotor_thrust_n,
            "thruster_health": self.thrusters.health,
            **{f"plant.{name}": getattr(self, attr) for name, attr in self._PLANT_ARRAYS.items()},
            "plant.thrust_gain": self.thrusters.gain,
        }
        for name, value in arrays.items():
            if value.shape != current[name].shape:
                raise ValueError(
                    f"env state {name!r} has shape {value.shape}, this env needs "
                    f"{current[name].shape} (another num_envs or model?)"
                )
        rng, plant_rng = np.random.default_rng(), np.random.default_rng()
        try:
            rng.bit_generator.state = rng_state
            if plant is not None:
                plant_rng.bit_generator.state = plant_rng_state
        except (TypeError, ValueError, KeyError) as error:
            raise ValueError(f"env state has an unusable random-generator state ({error})") from None
        if plant is not None:
            gain, latency = arrays["plant.thrust_gain"], arrays["plant.latency_substeps"]
            most = (MAX_LATENCY_STEPS + 1) * spec.POLICY_SUBSTEPS - 1
            if not (np.all(np.isfinite(gain)) and np.all(gain >= 0) and np.all((latency >= 0) & (latency <= most))):
                raise ValueError("env state has thrust gains or latencies out of range")
        for name in self._STATE_ARRAYS:
            setattr(self, name, arrays[name].astype(current[name].dtype, copy=True))
        self.thrusters.rotor_thrust_n = arrays["rotor_thrust_n"].astype(float, copy=True)
        self.thrusters.health = arrays["thruster_health"].astype(float, copy=True)
        self.readings, self.rng, self.nonfinite_action_count = readings, rng, nonfinite
        if plant is not None:
            for name, attr in self._PLANT_ARRAYS.items():
                setattr(self, attr, arrays[f"plant.{name}"].astype(current[f"plant.{name}"].dtype, copy=True))
            self.thrusters.set_gain(slice(None), arrays["plant.thrust_gain"])
            self.plant_rng = plant_rng
            nominal = (
                not self.plant_latency_substeps.any()
                and not self.plant_buoyancy_offset_n.any()
                and np.all(self.plant_model_scales == 1.0)
                and np.all(self.thrusters.gain == 1.0)
            )
            if self._plant_used or not nominal:
                self._plant_used = True
                self._apply_plant(np.arange(self.num_envs))

    def close(self) -> None:
        """Stop the rollout thread pool."""
        self._rollout.close()

    def reset(self, env_ids: np.ndarray | None = None) -> np.ndarray:
        """Reset the given envs (all by default) and return the observation of all envs."""
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids)
        if ids.size:
            self._reset_envs(ids)
            self._update_observation()
        return self.obs

    def _reset_envs(self, ids: np.ndarray) -> None:
        k = ids.size
        state = np.tile(self._state_template, (k, 1))
        qpos = state[:, self._qpos]
        qpos[:, 7:] += world.uniform_noise(self.rng, self.cfg.initial_joint_noise_rad, (k, spec.NUM_JOINTS))
        yaw = self.rng.uniform(-np.pi, np.pi, k)  # drawn either way: a set heading changes no other draw
        if self.cfg.spawn_yaw_rad is not None:
            yaw[:] = self.cfg.spawn_yaw_rad
        qpos[:, 3:7] = np.stack([np.cos(yaw / 2), np.zeros(k), np.zeros(k), np.sin(yaw / 2)], -1)
        state[:, self._qpos] = qpos
        state[:, self._qvel][:, :3] = 0.0
        qvel = state[:, self._qvel]
        qvel[:, :3] = world.uniform_noise(self.rng, self.cfg.initial_velocity_noise_mps, (k, 3))
        state[:, self._qvel] = qvel
        self.state[ids] = state
        self._lin_accel_world[ids] = 0.0
        self.thrusters.reset(ids)
        self.episode_step[ids] = 0
        self.prev_actions[ids] = 0.0
        self.feet_air_time_s[ids] = 0.0
        self.joint_targets_rad[ids] = spec.NOMINAL_JOINT_POS_RAD
        self.thrust_cmd_n[ids] = 0.0
        self.disturbance_force_world_n[ids] = 0.0
        self.disturbance_point_body_m[ids] = 0.0
        self.disturbance_override[ids] = False
        if self._plant_used:
            self._reset_plant(ids)
        self._advance_world(ids)

    # ------------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Apply policy actions (num_envs, 16).

        Returns (obs, reward_total, terminated, truncated, info); obs and privileged are those after
        auto-reset of the envs that ended. Non-finite actions are replaced by 0 and counted.
        """
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, spec.NUM_ACTIONS):
            raise ValueError(f"actions must have shape ({self.num_envs}, {spec.NUM_ACTIONS}), got {actions.shape}")
        bad = ~np.isfinite(actions)
        if bad.any():
            self.nonfinite_action_count += int(bad.sum())
            actions = np.where(bad, 0.0, actions)
        actions = spec.clip_action(actions)  # what is applied and what the policy sees next
        joint_targets, thrusts = spec.action_to_commands(actions)
        return self._step_physical(joint_targets, thrusts, actions)

    def step_commands(
        self, joint_targets_rad: np.ndarray, thrusts_n: np.ndarray, prev_actions: np.ndarray | None = None
    ):
        """Apply physical actuator commands (clamped to limits), as the ROS simulator receives them."""
        joint_targets_rad = np.broadcast_to(np.asarray(joint_targets_rad, float), (self.num_envs, spec.NUM_JOINTS))
        thrusts_n = np.broadcast_to(np.asarray(thrusts_n, float), (self.num_envs, spec.NUM_THRUSTERS))
        if not (np.all(np.isfinite(joint_targets_rad)) and np.all(np.isfinite(thrusts_n))):
            raise ValueError("actuator commands must be finite")
        joint_targets_rad, thrusts_n = spec.clamp_commands(joint_targets_rad, thrusts_n)
        if prev_actions is None:
            prev_actions = spec.commands_to_action(joint_targets_rad, thrusts_n)
        return self._step_physical(joint_targets_rad, thrusts_n, prev_actions)

    def _step_physical(self, joint_targets: np.ndarray, thrusts: np.ndarray, actions: np.ndarray):
        ctrl = self._control
        target_change = joint_targets - self.joint_targets_rad
        previous_actions = self.prev_actions
        self.joint_targets_rad = np.array(joint_targets, dtype=float)
        self.thrust_cmd_n = np.array(thrusts, dtype=float)
        self.prev_actions = np.array(actions, dtype=float)

        if self._latency_on:
            # Actuation latency: the commands enter the FIFO, each substep runs the one its env's
            # latency reaches (k or k + 1 steps old).
            fifo_joint, fifo_thrust = self._cmd_fifo_joint, self._cmd_fifo_thrust
            fifo_joint[:, 1:] = fifo_joint[:, :-1]
            fifo_joint[:, 0] = joint_targets
            fifo_thrust[:, 1:] = fifo_thrust[:, :-1]
            fifo_thrust[:, 0] = self.thrust_cmd_n
            ctrl[:, :, model_builder.JOINT_ACTUATOR_SLICE] = fifo_joint[self._env_rows, self._fifo_delay]
            self.thrusters.advance(
                fifo_thrust[self._env_rows, self._fifo_delay], spec.POLICY_SUBSTEPS, self._thrust_ctrl
            )
        else:
            ctrl[:, :, model_builder.JOINT_ACTUATOR_SLICE] = joint_targets[:, None, :]
            self.thrusters.advance(self.thrust_cmd_n, spec.POLICY_SUBSTEPS, self._thrust_ctrl)
        # A propeller in air pushes nothing: on land the rotors spin (and report it) to no effect.
        ctrl[:, :, model_builder.THRUSTER_ACTUATOR_SLICE] = self._thrust_ctrl if self.cfg.water.enabled else 0.0
        # Disturbance: a world-frame force at a trunk point -> force + moment about the trunk's COM.
        rot = observation.quat_wxyz_to_rotmat(self.state[:, self._qpos][:, 3:7])
        lever_world = np.einsum("nij,nj->ni", rot, self.disturbance_point_body_m)
        if self._shore is None:
            ctrl[:, :, self._xfrc_force] = self.disturbance_force_world_n[:, None, :]
            ctrl[:, :, self._xfrc_torque] = np.cross(lever_world, self.disturbance_force_world_n)[:, None, :]
        models = self._models
        if self._shore is not None:
            states = self._shore_kinematics(self.state[:, self._qpos], self.state[:, self._qvel])
            force, torque, fraction = self._shore_wrenches(states)
            # A thruster pushes in proportion to how far its thigh is under water (none in air).
            ctrl[:, :, model_builder.THRUSTER_ACTUATOR_SLICE] *= fraction[:, None, self._thigh_rows]
            force[:, self._trunk_id - 1] += self.disturbance_force_world_n
            torque[:, self._trunk_id - 1] += np.cross(lever_world, self.disturbance_force_world_n)
            ctrl[:, :, self._xfrc_all] = np.concatenate([force, torque], axis=-1).reshape(self.num_envs, 1, -1)
            if self.contact_gating:
                near = shore.may_touch_ground(self._shore_geoms, states, self._shore, spec.POLICY_DT_S)
                models = [m if t else self._contact_free_twin(m) for m, t in zip(models, near)]

        self._rollout.rollout(
            models,
            self._datas,
            self.state,
            ctrl,
            control_spec=_CONTROL_SPEC,
            skip_checks=True,
            nstep=spec.POLICY_SUBSTEPS,
            state=self._state_out,
            sensordata=self._sensor_out,
        )
        self._prev_lin_vel_world[:] = self.state[:, self._qvel][:, :3]
        start_time_s = self.state[:, 0].copy()
        self.state[:] = self._state_out[:, -1]
        self._lin_accel_world = (self.state[:, self._qvel][:, :3] - self._prev_lin_vel_world) / spec.POLICY_DT_S
        self.episode_step += 1

        true = self.true_readings()
        gait = self.cfg.locomotion
        if gait is None:
            terms = reward.reward_terms(
                true.base_lin_vel_mps,
                true.base_ang_vel_radps,
                self.commands,
                true.joint_torque_nm,
                self._thrust_ctrl[:, -1],
                target_change,
                thrust_penalty=self.cfg.thrust_penalty,
                precision_weight=self.cfg.precision_weight,
                precision_sigma_mps=self.cfg.precision_sigma_mps,
                precision_sigma_radps=self.cfg.precision_sigma_radps,
            )
            reward_total, r_vel, r_ang = terms["r_total"], terms["r_vel"], terms["r_ang"]
        else:
            touchdown, landed_after_s, self.feet_air_time_s = locomotion.update_air_time(
                self.foot_contact, self.feet_air_time_s, spec.POLICY_DT_S
            )
            terms = locomotion.reward_terms(
                gait,
                true.base_lin_vel_mps,
                true.base_ang_vel_radps,
                observation.projected_gravity(true.quat_wxyz),
                self.commands,
                true.joint_torque_nm,
                self._thrust_ctrl[:, -1],
                actions - previous_actions,
                touchdown,
                landed_after_s,
                self.trunk_height_m,
                self.legs_touching,
            )
            reward_total = terms["total"]
            r_vel, r_ang = reward.tracking_terms(true.base_lin_vel_mps, true.base_ang_vel_radps, self.commands)
        self.last_reward_terms = terms
        roll, pitch = observation.roll_pitch(true.quat_wxyz)
        # MuJoCo resets a diverging simulation to the model's initial state (time 0) and carries on: the
        # clock not having advanced by the tick shows it, as non-finite velocities show the rest.
        reset_by_mujoco = self.state[:, 0] < start_time_s + 0.5 * spec.POLICY_DT_S
        unstable = ~np.all(np.isfinite(self.state[:, self._qvel]), axis=1) | reset_by_mujoco
        self.instability_count += int(unstable.sum())
        terminated = (
            (np.abs(roll) > self.cfg.termination_angle_rad)
            | (np.abs(pitch) > self.cfg.termination_angle_rad)
            | unstable
        )
        if gait is not None:
            terminated |= locomotion.fell(gait, self.trunk_height_m)
        truncated = (self.episode_step >= self.cfg.episode_length_steps) & ~terminated
        done = terminated | truncated
        info = {
            "reward_terms": terms,
            "tracking": reward.normalised_tracking(r_vel, r_ang),
            "episode_step": self.episode_step.copy(),
            "base_lin_vel_mps": true.base_lin_vel_mps,  # before any auto-reset
            "base_ang_vel_radps": true.base_ang_vel_radps,
            "unstable": unstable,
        }

        alive = np.flatnonzero(~done)
        if alive.size:
            self._advance_world(alive)
        ended = np.flatnonzero(done)
        if ended.size:
            self._reset_envs(ended)
        self._update_observation()
        return self.obs, reward_total, terminated, truncated, info

    # ------------------------------------------------------------------------------------------
    def _advance_world(self, ids: np.ndarray) -> None:
        """Apply the world processes due at the current episode step of envs ``ids``."""
        cfg, step = self.cfg, self.episode_step[ids]
        scripted = self.scenario
        period = ids[step % cfg.world_period_steps == 0]
        new_force = ids[world.disturbances_due(self.rng, cfg, step)]
        if new_force.size:
            if scripted is None or scripted.random_disturbances:
                free = new_force[~self.disturbance_override[new_force]]
                force, point = world.sample_disturbances(self.rng, cfg, free.size)
                self.disturbance_force_world_n[free] = force
                self.disturbance_point_body_m[free] = point
        if scripted is None or scripted.random_faults:
            due = ids if cfg.fault_onset == "any_step" else period
            if due.size:
                health = self.thrusters.health[due]
                # recover first, so a thruster that comes back cannot fail again on the same draw
                recovering = world.sample_recoveries(self.rng, cfg, due.size) & (health < 1.0)
                failing = world.sample_faults(self.rng, cfg, due.size) & ~recovering
                self.thrusters.health[due] = np.where(failing, cfg.failed_health, np.where(recovering, 1.0, health))
        if scripted is None or scripted.random_commands:
            resample = ids[step % cfg.command_resample_steps == 0]
            if resample.size:
                self.commands[resample] = world.sample_commands(self.rng, cfg, resample.size)
        elif scripted is not None:
            self.commands[ids[step == 0]] = 0.0
        if scripted is not None:
            for env_id, env_step in zip(ids, step):
                for _, force in world.events_due(scripted.disturbances, int(env_step), spec.POLICY_DT_S):
                    self.disturbance_force_world_n[env_id] = force
                    self.disturbance_point_body_m[env_id] = 0.0
                for _, index, health in world.events_due(scripted.faults, int(env_step), spec.POLICY_DT_S):
                    self.thrusters.set_health(env_id, index, health)
                for _, command in world.events_due(scripted.commands, int(env_step), spec.POLICY_DT_S):
                    self.commands[env_id] = command

    # ------------------------------------------------------------------------------------------
    def set_disturbance(self, force_world_n: np.ndarray | None, env_ids: np.ndarray | slice = slice(None)) -> None:
        """Hold a world-frame force [N] at the trunk centre, or ``None`` to return to the random process."""
        if force_world_n is None:
            self.disturbance_override[env_ids] = False
            return
        force = np.asarray(force_world_n, float)
        if force.shape[-1] != 3 or not np.all(np.isfinite(force)):
            raise ValueError(f"disturbance force must be 3 finite numbers [N], got {force_world_n}")
        self.disturbance_force_world_n[env_ids] = force
        self.disturbance_point_body_m[env_ids] = 0.0
        self.disturbance_override[env_ids] = True

    def set_commands(self, commands: np.ndarray, env_ids: np.ndarray | slice = slice(None)) -> None:
        """Set the velocity commands (vx, vy, vz, yaw rate) of envs (used by evaluation and ROS)."""
        commands = np.asarray(commands, float)
        if commands.shape[-1] != 4 or not np.all(np.isfinite(commands)):
            raise ValueError(f"commands must be 4 finite numbers, got {commands}")
        self.commands[env_ids] = commands
        self._update_observation()

    def _contact_free_twin(self, model: mujoco.MjModel) -> mujoco.MjModel:
        """``model`` with collision detection off (made once per model)."""
        twin = self._contact_free_twins.get(id(model))
        if twin is None:
            twin = copy.deepcopy(model)
            twin.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
            self._contact_free_twins[id(model)] = twin
        return twin

    def _shore_wrenches(self, states: shore.BodyStates | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The shore world's water wrenches on every body (N, nbody - 1, 3) and their submerged fractions
        (N, nbody - 1) at the current state (its bodies' ``states`` if given). Called once per policy
        step, the wrenches are held over its substeps (a 50 Hz update of drag and buoyancy)."""
        if states is None:
            states = self._shore_kinematics(self.state[:, self._qpos], self.state[:, self._qvel])
        water, variation = self.cfg.water, self.cfg.plant_variation_in_force
        drag_scale = variation.drag_scale * self.plant_model_scales[:, 1]
        return shore.water_wrenches(
            self._shore_bodies,
            states,
            self._buoyancy_total_n,
            water.density_kg_m3 * drag_scale,
            water.viscosity_pa_s * drag_scale,
            water.current_mps,
            self._shore.surface_height_m,
        )

    @property
    def submerged_fraction(self) -> np.ndarray:
        """(num_envs,) the true submerged fraction of each whole robot (volume-weighted over its bodies):
        1 in open water, from the bodies' depths in the shore world."""
        if self._shore is None:
            return np.ones(self.num_envs) if self.cfg.water.enabled else np.zeros(self.num_envs)
        _, _, fraction = self._shore_wrenches()
        return shore.robot_submerged_fraction(self._shore_bodies, fraction)

    @property
    def foot_contact(self) -> np.ndarray:
        """(num_envs, 4) whether each foot (LEG_NAMES order) touches the ground at the end of the last step."""
        return self._sensor_out[:, -1, model_builder.SENSOR_FOOT_TOUCH_SLICE] > FOOT_CONTACT_FORCE_N

    @property
    def legs_touching(self) -> np.ndarray:
        """(num_envs, 4) whether each leg touches the ground with its thigh or calf (a knee or a shin,
        not the foot) at the end of the last step."""
        force = self._sensor_out[:, -1, model_builder.SENSOR_LEG_TOUCH_SLICE].reshape(self.num_envs, -1, 2)
        return (force > FOOT_CONTACT_FORCE_N).any(-1)

    @property
    def trunk_height_m(self) -> np.ndarray:
        """(num_envs,) the trunk origin's height above the ground beneath it [m] (the pool floor, or
        the shore world's land, slope or deep floor)."""
        position = self.state[:, self._qpos][:, :3]
        ground = 0.0 if self._shore is None else shore.ground_height_m(self._shore, position[:, 0])
        return position[:, 2] - ground

    @property
    def qpos(self) -> np.ndarray:
        """The configuration of every env (num_envs, nq): trunk position and quaternion, joint angles (a view)."""
        return self.state[:, self._qpos]

    def true_readings(self) -> Readings:
        """Noise-free sensor values of all envs."""
        qpos, qvel = self.state[:, self._qpos], self.state[:, self._qvel]
        quat = qpos[:, 3:7]
        rot = observation.quat_wxyz_to_rotmat(quat)
        sensors = self._sensor_out[:, -1]
        return Readings(
            base_lin_vel_mps=np.einsum("nji,nj->ni", rot, qvel[:, :3]),
            base_ang_vel_radps=qvel[:, 3:6].copy(),
            quat_wxyz=quat.copy(),
            joint_pos_rad=qpos[:, 7:].copy(),
            joint_vel_radps=qvel[:, 6:].copy(),
            joint_torque_nm=sensors[:, model_builder.SENSOR_JOINT_TORQUE_SLICE].copy(),
            thrust_feedback_n=self.thrusters.feedback_n.copy(),
            position_m=qpos[:, :3].copy(),
            # accelerometer: specific force (acceleration minus gravity) in the body frame
            linear_accel_mps2=np.einsum("nji,nj->ni", rot, self._lin_accel_world - self.model.opt.gravity),
        )

    def noisy_readings(self) -> Readings:
        """Sensor values with Table I's noise (when enabled): what the controller gets."""
        readings = self.true_readings()
        noise, n = self.cfg.noise, self.num_envs
        if noise.enabled:
            readings.base_lin_vel_mps += world.uniform_noise(self.rng, noise.lin_vel_mps, (n, 3))
            readings.base_ang_vel_radps += world.uniform_noise(self.rng, noise.ang_vel_radps, (n, 3))
            readings.joint_pos_rad += world.uniform_noise(self.rng, noise.joint_pos_rad, (n, spec.NUM_JOINTS))
            readings.joint_vel_radps += world.uniform_noise(self.rng, noise.joint_vel_radps, (n, spec.NUM_JOINTS))
        return readings

    @property
    def disturbance_force_body_n(self) -> np.ndarray:
        """The disturbance force in each trunk's frame [N] (the privileged force)."""
        rot = observation.quat_wxyz_to_rotmat(self.state[:, self._qpos][:, 3:7])
        return np.einsum("nji,nj->ni", rot, self.disturbance_force_world_n)

    @property
    def privileged_force_body_n(self) -> np.ndarray:
        """The privileged force in each trunk's frame [N]: the disturbance, plus the plant's buoyancy
        imbalance when ``EnvConfig.privileged_buoyancy_imbalance`` is on."""
        if not self.cfg.privileged_buoyancy_imbalance:
            return self.disturbance_force_body_n
        world = self.disturbance_force_world_n.copy()
        world[:, 2] += self.plant_buoyancy_imbalance_n
        rot = observation.quat_wxyz_to_rotmat(self.state[:, self._qpos][:, 3:7])
        return np.einsum("nji,nj->ni", rot, world)

    @property
    def privileged_health(self) -> np.ndarray:
        """The privileged thruster health (num_envs, 4): the fault's health, times the plant's thrust gain
        when ``EnvConfig.privileged_thrust_gain`` is on."""
        if not self.cfg.privileged_thrust_gain:
            return self.thrusters.health
        return self.thrusters.health * self.thrusters.gain

    def _update_observation(self) -> None:
        self.readings = self.noisy_readings()
        r = self.readings
        observation.build_observation(
            r.base_lin_vel_mps,
            r.base_ang_vel_radps,
            r.quat_wxyz,
            self.commands,
            self.prev_actions,
            r.joint_pos_rad,
            r.joint_vel_radps,
            r.thrust_feedback_n,
            out=self.obs,
        )
        self.privileged[:] = observation.build_privileged(self.privileged_force_body_n, self.privileged_health)
