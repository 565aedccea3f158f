"""The reproduction's figures (PNG, matplotlib Agg) in the paper's roles, from the runs of
:mod:`apc_controller.evaluation.paper` and :mod:`apc_controller.evaluation.path_following`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from apc_common import robot_spec as spec

#: Hip and thigh joints: the two joints that aim each thruster (Fig. 5).
AIMING_JOINTS: tuple[str, ...] = tuple(n for n in spec.JOINT_NAMES if "_hip_" in n or "_thigh_" in n)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade_terminated(ax, trace: dict) -> None:
    dead = ~trace["alive"]
    if dead.any():
        ax.axvspan(trace["time_s"][np.argmax(dead)], trace["time_s"][-1], color="0.85", label="terminated")


def velocity_tracking(traces: dict[str, dict], path: Path) -> None:
    """Fig. 4: commanded vs achieved vx, vy and yaw rate over one scripted episode per policy."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    panels = (("vx [m/s]", "lin_vel_mps", 0, 0), ("vy [m/s]", "lin_vel_mps", 1, 1), ("yaw rate [rad/s]", None, 3, None))
    for ax, (label, key, command_index, axis) in zip(axes, panels):
        first = next(iter(traces.values()))
        ax.plot(first["time_s"], first["commands"][:, command_index], "k--", lw=1.5, label="commanded")
        for name, trace in traces.items():
            achieved = trace["yaw_rate_radps"] if key is None else trace[key][:, axis]
            ax.plot(trace["time_s"], achieved, lw=1.0, label=name)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", ncol=len(traces) + 1, fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Velocity tracking with random disturbances (Fig. 4's role)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def adaptation(trace: dict, name: str, path: Path) -> None:
    """Fig. 5: true vs predicted disturbance (body frame) and thruster health, with the thrusts and the
    hip / thigh joint positions, on one time axis."""
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    t = trace["time_s"]
    colours = ("tab:red", "tab:green", "tab:blue", "tab:purple")
    for i, axis in enumerate("xyz"):
        axes[0].plot(t, trace["disturbance_body_n"][:, i], color=colours[i], lw=1.5, label=f"true F{axis}")
        axes[0].plot(t, trace["force_estimate_n"][:, i], color=colours[i], lw=1.0, ls="--", label=f"predicted F{axis}")
    axes[0].set_ylabel("disturbance [N]\n(body frame)")
    for i, thruster in enumerate(spec.THRUSTER_NAMES):
        label = thruster.split("_")[0]
        axes[1].plot(t, trace["health_true"][:, i], color=colours[i], lw=1.5, label=f"true {label}")
        axes[1].plot(t, trace["health_estimate"][:, i], color=colours[i], lw=1.0, ls="--", label=f"predicted {label}")
        axes[2].plot(t, trace["thrust_feedback_n"][:, i], color=colours[i], lw=1.0, label=f"{label}")
    axes[1].set_ylabel("thruster health")
    axes[1].set_ylim(-0.1, 1.1)
    axes[2].set_ylabel("thrust feedback [N]\n(ESC: a failed rotor\nstill reports it)")
    for j, joint in enumerate(AIMING_JOINTS):
        index = spec.JOINT_NAMES.index(joint)
        style = "-" if "_hip_" in joint else ":"
        axes[3].plot(t, trace["joint_pos_rad"][:, index], color=colours[j // 2], ls=style, lw=1.0, label=joint)
    axes[3].set_ylabel("joint position [rad]")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", ncol=4, fontsize=7)
        _shade_terminated(ax, trace)
    fig.suptitle(f"{name}: predicted disturbance and faults, with the actions (Fig. 5's role)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def path_following(results: dict[str, dict], run: str, path: Path, episode: int = 0) -> None:
    """Figs. 6-7: the path of each policy (one episode of ``run``) against the reference, in the path's
    frame (start at the origin, initial heading along +x), and |cross-track error| over time for every
    episode, with the push interval shaded."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 9), gridspec_kw={"height_ratios": (3, 2)})
    protocol = next(iter(results.values()))["protocol"]
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    for colour, (name, result) in zip(colours, results.items()):
        traces = result["runs"][run]["traces"]
        position = traces["position_m"][:, episode, :2]
        start = position[0]
        heading = float(traces["initial_yaw_rad"][episode])  # every path starts along it
        rotation = np.array([[np.cos(-heading), -np.sin(-heading)], [np.sin(-heading), np.cos(-heading)]])
        local = (position - start) @ rotation.T
        top.plot(local[:, 0], local[:, 1], color=colour, lw=1.2, label=name)
        time = traces["time_s"]
        push = (time >= protocol["push_start_s"]) & (time < protocol["push_start_s"] + protocol["push_s"])
        top.plot(local[push, 0], local[push, 1], color=colour, lw=3.0, alpha=0.5)
        error = np.abs(traces["cross_track_m"])
        for k in range(error.shape[1]):
            bottom.plot(
                time, error[:, k], color=colour, lw=1.0 if k == episode else 0.5, alpha=1.0 if k == episode else 0.4
            )
        bottom.plot([], [], color=colour, label=name)
    if run.startswith("line"):
        length = top.get_xlim()[1]
        top.plot([0.0, length], [0.0, 0.0], "k--", lw=1.0, label="reference")
    else:
        radius = protocol["radius_m"]
        angle = np.linspace(0.0, 2.0 * np.pi, 200)
        top.plot(radius * np.sin(angle), radius * (1.0 - np.cos(angle)), "k--", lw=1.0, label="reference")
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("along the initial heading [m]")
    top.set_ylabel("to its left [m]")
    top.legend(loc="best", fontsize=8)
    top.set_title(f"{run}: {protocol['push_n']:g} N push for {protocol['push_s']:g} s (thick: while pushed)")
    bottom.axvspan(protocol["push_start_s"], protocol["push_start_s"] + protocol["push_s"], color="0.9", label="push")
    bottom.axhline(protocol["recovery_bar_m"], color="k", lw=0.8, ls=":", label="recovery bar")
    bottom.set_xlabel("time [s]")
    bottom.set_ylabel("|cross-track error| [m]")
    bottom.legend(loc="upper right", fontsize=8)
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def latent_tsne(samples: dict, embedding: np.ndarray, name: str, path: Path) -> None:
    """Fig. 8: the t-SNE embedding of the student latents, coloured by condition."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 7))
    cmap = plt.get_cmap("tab20")
    for i, condition in enumerate(samples["conditions"]):
        chosen = samples["condition"] == i
        marker = "o" if condition.startswith("push") or condition == "nominal" else "^"
        ax.scatter(embedding[chosen, 0], embedding[chosen, 1], s=10, color=cmap(i), marker=marker, label=condition)
    ax.legend(loc="best", fontsize=8, markerscale=2)
    ax.set_title(
        f"{name}: t-SNE of the student latents (silhouette {samples['silhouette']:.2f}, nearest-centroid "
        f"accuracy {samples['nearest_centroid_accuracy']:.2f}, chance {samples['chance_accuracy']:.2f})",
        fontsize=9,
    )
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def circle_snapshots(
    result: dict, name: str, path: Path, run: str = "circle", episode: int = 0, frames: int = 6
) -> None:
    """Fig. 6's snapshots: the robot rendered from above (apc_sim.rendering, offscreen) at ``frames``
    evenly spaced times of one episode of ``run`` (a circle), the camera fixed over the circle's
    centre. Raises :class:`apc_sim.offscreen_gl.RenderingUnavailable` where no offscreen GL works."""
    from apc_sim.rendering import TrackingCamera, snapshot_strip
    from apc_sim.robot_states import RobotStates

    plt = _pyplot()
    protocol, traces = result["protocol"], result["runs"][run]["traces"]
    time = traces["time_s"]
    states = RobotStates.from_qpos(time, traces["qpos"][:, episode])
    yaw = float(traces["initial_yaw_rad"][episode])
    start = traces["qpos"][0, episode, :3]
    centre = start + protocol["radius_m"] * np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    camera = TrackingCamera(fixed_lookat_m=tuple(centre), distance_m=9.0, azimuth_deg=90.0, elevation_deg=-89.0)
    times = np.linspace(0.0, time[-1], frames)
    strip = snapshot_strip(states, times, width_px=320, height_px=320, camera=camera)
    fig, ax = plt.subplots(figsize=(2.2 * frames, 2.6))
    ax.imshow(strip)
    ax.set_xticks([(i + 0.5) * strip.shape[1] / frames for i in range(frames)], [f"{t:.0f} s" for t in times])
    ax.set_yticks([])
    ax.set_title(
        f"{name} following the {protocol['radius_m']:g} m circle at {protocol['speed_mps']:g} m/s, seen from above "
        "(world +x right, +y up; Fig. 6's role)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
