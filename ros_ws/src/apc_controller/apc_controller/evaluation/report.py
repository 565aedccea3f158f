"""Report of a recorded ROS run: reads the MCAP bag, computes the shared metrics, writes markdown + a plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from apc_common import names
from apc_common import robot_spec as spec
from apc_common.observation import roll_pitch
from apc_controller.bags import header_stamp_s, read_bag
from apc_controller.evaluation import metrics
from apc_sim.reward import tracking_terms


def load_run(bag: Path, start_time_s: float | None = None, namespace: str = "/") -> dict[str, np.ndarray]:
    """Time series of a run, sampled at the odometry ticks (sim time [s]); with ``start_time_s`` only
    the ticks from then on (e.g. from the reset a mission counts from). ``namespace``: the stack's, whose
    topics the bag holds (``/robot1/odom``, ...)."""
    odom_topic, cmd_topic, truth_topic = (
        names.qualify(n, namespace) for n in (names.ODOM, names.CMD_VEL, names.GROUND_TRUTH)
    )
    cross_topic = names.qualify(names.PATH_FOLLOWER_CROSS_TRACK, namespace)
    medium_topic = names.qualify(names.MEDIUM_ESTIMATE, namespace)
    topics = [odom_topic, cmd_topic, truth_topic, names.qualify(names.DISTURBANCE_ESTIMATE, namespace), cross_topic]
    odom, cmd, truth, estimate, cross, medium, where = [], [], [], [], [], [], []
    for topic, log_ns, msg in read_bag(bag, [*topics, medium_topic]):
        if topic == odom_topic:
            t = msg.twist.twist
            q = msg.pose.pose.orientation
            odom.append(
                (
                    header_stamp_s(msg),
                    t.linear.x,
                    t.linear.y,
                    t.linear.z,
                    t.angular.x,
                    t.angular.y,
                    t.angular.z,
                    q.w,
                    q.x,
                    q.y,
                    q.z,
                )
            )
        elif topic == cmd_topic:
            cmd.append((log_ns * 1e-9, msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.z))
        elif topic == cross_topic:  # std_msgs/Float64 has no header: the (sim) time it was recorded
            cross.append((log_ns * 1e-9, msg.data))
        elif topic == medium_topic:  # the amphibious controller's
            medium.append((header_stamp_s(msg), msg.submerged_fraction, msg.mode))
        elif topic == truth_topic:
            f, p = msg.disturbance_force_n, msg.base_position_m
            truth.append((header_stamp_s(msg), f.x, f.y, f.z, *list(msg.thruster_health)))
            where.append((header_stamp_s(msg), p.x, p.y, p.z, msg.submerged_fraction))
        else:
            f = msg.force_n
            estimate.append((header_stamp_s(msg), f.x, f.y, f.z, *list(msg.thruster_health)))
    if not odom:
        raise ValueError(f"bag {bag} has no {odom_topic} messages")
    odom = np.array(sorted(odom))
    if start_time_s is not None:
        odom = odom[odom[:, 0] >= start_time_s - 1e-9]
        if not odom.size:
            raise ValueError(f"bag {bag} has no {odom_topic} messages after sim time {start_time_s:.2f} s")
    t = odom[:, 0]

    def hold(samples: list, width: int) -> np.ndarray:
        """Zero-order hold of (time, values...) samples onto the odom ticks (zeros before the first)."""
        out = np.zeros((t.size, width))
        if samples:
            arr = np.array(sorted(samples))
            index = np.searchsorted(arr[:, 0], t + 1e-9, side="right") - 1
            valid = index >= 0
            out[valid] = arr[index[valid], 1:]
        return out

    truth_held = hold(truth, 7)
    cross_track = np.array(sorted(cross)).reshape(-1, 2)
    return {
        "cross_track_m": cross_track[cross_track[:, 0] >= t[0] - 1e-9],  # (time [s], e [m]) of path_follower
        "time_s": t,
        "lin_vel": odom[:, 1:4],
        "ang_vel": odom[:, 4:7],
        "quat": odom[:, 7:11],
        "commands": hold(cmd, 4),
        "force_true_world": truth_held[:, :3],
        "health_true": truth_held[:, 3:],
        "has_estimate": bool(estimate),
        "force_estimate_world": hold(estimate, 7)[:, :3],
        "health_estimate": hold(estimate, 7)[:, 3:] if estimate else np.ones((t.size, 4)),
        "position_true_m": hold(where, 4)[:, :3],
        "fraction_true": hold(where, 4)[:, 3],
        "has_medium": bool(medium),
        "fraction_estimate": hold(medium, 2)[:, 0],
        "swimming": hold(medium, 2)[:, 1] == 1,  # apc_msgs/MediumEstimate.MODE_SWIM
    }


PATH_SETTLE_S = 5.0  # a path phase's cross-track error counts from this long after it starts [s]


#: The medium estimate's error counts from this long after the run's start [s] (its window fills).
MEDIUM_SETTLE_S = 0.5


def medium_metrics(run: dict) -> dict:
    """The amphibious controller's modes and medium estimate over a run: switches, time in each mode,
    the estimate's error against the truth while wading (walking, true fraction 0.05-0.95; swimming at
    the surface is partly dry too), the furthest x."""
    swimming, t = run["swimming"], run["time_s"] - run["time_s"][0]
    changes = np.flatnonzero(np.diff(swimming.astype(int)))
    error = np.abs(run["fraction_estimate"] - run["fraction_true"])
    wading = (t >= MEDIUM_SETTLE_S) & (run["fraction_true"] > 0.05) & (run["fraction_true"] < 0.95) & ~swimming
    roll, pitch = roll_pitch(run["quat"])
    return {
        "switches": [{"time_s": float(t[i + 1]), "to": "swim" if swimming[i + 1] else "walk"} for i in changes],
        "swimming_fraction_of_time": float(swimming.mean()),
        "wading_error_mean": float(error[wading].mean()) if wading.any() else float("nan"),
        "wading_error_max": float(error[wading].max()) if wading.any() else float("nan"),
        "wading_within_0_15": float((error[wading] <= 0.15).mean()) if wading.any() else float("nan"),
        "max_tilt_rad": float(np.maximum(np.abs(roll), np.abs(pitch)).max()),
        "furthest_x_m": float(run["position_true_m"][:, 0].max()),
        "final_x_m": float(run["position_true_m"][-1, 0]),
    }


def compute_metrics(run: dict) -> dict:
    """The same metrics as the batched-env evaluation, on a ROS run."""
    r_vel, r_ang = tracking_terms(run["lin_vel"], run["ang_vel"], run["commands"])
    commands, force = run["commands"][:, None], run["force_true_world"][:, None]
    steady = metrics.steady_state_mask(commands, force, spec.POLICY_DT_S)[:, 0]
    result = {
        "duration_s": float(run["time_s"][-1] - run["time_s"][0]),
        "samples": int(run["time_s"].size),
        "tracking": float(metrics.normalised_tracking(r_vel, r_ang).mean()),
        "velocity_rmse_steady_mps": metrics.velocity_rmse(run["lin_vel"], run["commands"][:, :3], steady),
    }
    # While a push is held (from 2 s after it starts or changes): does the robot hold its course?
    pushed = (np.linalg.norm(run["force_true_world"], axis=1) > 0) & metrics.steady_state_mask(
        np.zeros_like(commands), force, spec.POLICY_DT_S, settle_s=2.0
    )[:, 0]
    if pushed.any():
        error = np.abs(run["lin_vel"][pushed] - run["commands"][pushed, :3]).mean(axis=0)
        result["pushed_velocity_error_mps"] = dict(zip(("vx", "vy", "vz"), error.tolist()))
    cross_track = run.get("cross_track_m", np.zeros((0, 2)))
    if cross_track.size:
        # A path phase (path_follower): its cross-track error from 5 s after it starts (the robot first
        # turns onto the path from wherever it was heading).
        settled_cross = cross_track[cross_track[:, 0] >= cross_track[0, 0] + PATH_SETTLE_S, 1]
        if settled_cross.size:
            result["path_cross_track_rms_m"] = float(np.sqrt(np.mean(settled_cross**2)))
            result["path_cross_track_max_m"] = float(np.abs(settled_cross).max())
    if run["has_medium"]:
        result["medium"] = medium_metrics(run)
    if run["has_estimate"]:
        settled = metrics.steady_state_mask(np.zeros_like(commands), force, spec.POLICY_DT_S)[:, 0]
        result["disturbance_mae_settled_n"] = metrics.disturbance_mae(
            run["force_estimate_world"], run["force_true_world"], settled
        )
        faults = metrics.fault_detection(run["health_estimate"], run["health_true"], spec.POLICY_DT_S)
        result["fault_detection"] = faults
    return result


def write_report(
    bag: Path, out_dir: Path, title: str = "APC mission", start_time_s: float | None = None, namespace: str = "/"
) -> dict:
    """Write report.md, metrics.json and plot.png for the run in ``bag`` (from sim time ``start_time_s``
    on, if given; the stack's topics in ``namespace``); returns the metrics."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = load_run(bag, start_time_s, namespace)
    result = compute_metrics(run)
    if start_time_s is not None:
        result["start_time_s"] = start_time_s
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(result, indent=1))
    t = run["time_s"] - (start_time_s or 0.0)
    panels = 4 if run["has_medium"] else 3
    fig, axes = plt.subplots(panels, 1, figsize=(10, 3 * panels), sharex=True)
    for i, axis_name in enumerate("xyz"):
        axes[0].plot(t, run["lin_vel"][:, i], label=f"v{axis_name}")
        axes[0].plot(t, run["commands"][:, i], "--", label=f"v{axis_name} cmd")
    axes[0].plot(t, run["ang_vel"][:, 2], label="yaw rate")
    axes[0].plot(t, run["commands"][:, 3], "--", label="yaw rate cmd")
    axes[0].set_ylabel("body velocity [m/s, rad/s]")
    axes[0].legend(ncol=4, fontsize=7)
    for i, axis_name in enumerate("xyz"):
        axes[1].plot(t, run["force_true_world"][:, i], label=f"F{axis_name} true")
        if run["has_estimate"]:
            axes[1].plot(t, run["force_estimate_world"][:, i], "--", label=f"F{axis_name} estimate")
    axes[1].set_ylabel("disturbance (odom frame) [N]")
    axes[1].legend(ncol=3, fontsize=7)
    for i, name in enumerate(spec.THRUSTER_NAMES):
        axes[2].plot(t, run["health_true"][:, i], label=f"{name} true")
        if run["has_estimate"]:
            axes[2].plot(t, run["health_estimate"][:, i], "--", label=f"{name} estimate")
    axes[2].set_ylabel("thruster health")
    axes[2].legend(ncol=4, fontsize=7)
    if run["has_medium"]:
        axes[3].plot(t, run["fraction_true"], label="submerged fraction, true")
        axes[3].plot(t, run["fraction_estimate"], "--", label="estimate")
        axes[3].fill_between(t, 0, run["swimming"].astype(float), alpha=0.15, label="swimming mode")
        axes[3].set_ylabel("medium")
        axes[3].legend(ncol=3, fontsize=7)
    axes[-1].set_xlabel("mission time [s]" if start_time_s is not None else "sim time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out_dir / "plot.png", dpi=90)
    plt.close(fig)
    lines = [
        f"# {title}",
        "",
        f"Bag: `{bag}`",
        "",
        "| metric | value |",
        "|---|---|",
        f"| duration [s] | {result['duration_s']:.1f} |",
    ]
    if start_time_s is not None:
        lines.append(f"| mission start (sim time of the reset) [s] | {start_time_s:.2f} |")
    lines += [
        f"| normalised tracking (r_vel + r_ang) / 4 | {result['tracking']:.3f} |",
        f"| steady-state velocity RMSE [m/s] | {result['velocity_rmse_steady_mps']:.3f} |",
    ]
    if "pushed_velocity_error_mps" in result:
        error = result["pushed_velocity_error_mps"]
        lines.append(
            "| mean body-velocity error while a push is held (2 s after it starts) [m/s] | "
            + ", ".join(f"{axis} {value:.3f}" for axis, value in error.items())
            + " |"
        )
    if "path_cross_track_rms_m" in result:
        lines.append(
            f"| path phase (path_follower), cross-track error from {PATH_SETTLE_S:g} s after it starts: RMS / "
            f"largest [m] | {result['path_cross_track_rms_m']:.3f} / {result['path_cross_track_max_m']:.3f} |"
        )
    if "disturbance_mae_settled_n" in result:
        faults = result["fault_detection"]
        lines += [
            f"| disturbance estimate MAE, settled [N] | {result['disturbance_mae_settled_n']:.2f} |",
            f"| thruster failures identified within 1 s | {faults['identified']} / {faults['failures']} "
            f"(delays {', '.join(f'{d:.2f} s' for d in faults['delays_s']) or '-'}) |",
            f"| false-alarm fraction of healthy thruster-time | {faults['false_alarm_rate']:.3f} |",
        ]
    if "medium" in result:
        medium = result["medium"]
        switches = ", ".join(f"{s['to']} at {s['time_s']:.1f} s" for s in medium["switches"]) or "none"
        lines += [
            f"| amphibious controller: mode switches | {switches} |",
            f"| time swimming | {100 * medium['swimming_fraction_of_time']:.0f} % |",
            f"| medium estimate error while wading (walking, true fraction 0.05-0.95): mean / largest | "
            f"{medium['wading_error_mean']:.3f} / {medium['wading_error_max']:.3f} "
            f"({100 * medium['wading_within_0_15']:.0f} % within 0.15) |",
            f"| largest roll or pitch [rad] | {medium['max_tilt_rad']:.2f} |",
            f"| furthest / final x [m] | {medium['furthest_x_m']:.2f} / {medium['final_x_m']:.2f} |",
        ]
    lines += ["", "![run](plot.png)", ""]
    (out_dir / "report.md").write_text("\n".join(lines))
    return result
