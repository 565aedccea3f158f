"""Table II of the reproduction as markdown and CSV, from :func:`~apc_controller.evaluation.paper.table2`.

Pure functions of the results dictionary (no simulation), so the tables can be rebuilt from a stored
``results.json``.
"""

from __future__ import annotations

import csv
import io
import math

from apc_controller.evaluation.paper import ERR_A_POLICY, ERR_W_POLICY, PAPER_TABLE2

#: The long table's columns: (CSV name, markdown header, key in an evaluate_tracking result).
TRACKING_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("reward_per_step", "reward/step (eq. 10)", "total_reward_per_step"),
    ("tracking", "tracking (r_vel+r_ang)/4", "tracking"),
    ("velocity_rmse_mps", "steady vel. RMSE [m/s]", "velocity_rmse_steady_mps"),
)
FAULT_COLUMNS: tuple[str, ...] = (
    "policy",
    "failures",
    "identified_within_1s",
    "identified_ci95_low",
    "identified_ci95_high",
    "median_delay_s",
    "false_alarm_rate",
    "tracking_with_fault",
    "tracking_with_fault_ci95",
)


def _pm(pair, digits: int = 3) -> str:
    mean, half = pair
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def _levels(results: dict) -> list[str]:
    first = next(iter(results["tracking"].values()))
    return list(first)


def _paper(level: str) -> dict[str, float] | None:
    return PAPER_TABLE2.get(float(level))


def tracking_rows(results: dict) -> list[dict]:
    """One row per (policy, level): means and 95 % half-widths, the estimate MAE, and the paper's
    reward for that cell where the paper has one."""
    rows = []
    for name, levels in results["tracking"].items():
        for level, r in levels.items():
            row: dict = {"policy": name, "disturbance_n": float(level)}
            for column, _, key in TRACKING_COLUMNS:
                row[column], row[f"{column}_ci95"] = r[key]
            row["disturbance_mae_n"] = r.get("disturbance_mae_n", math.nan)
            row["terminated_episodes"] = r["terminated_episodes"]
            row["episodes"] = r["episodes"]
            paper = _paper(level)
            row["paper_reward_per_step"] = paper.get(name, math.nan) if paper else math.nan
            rows.append(row)
    return rows


def fault_rows(results: dict) -> list[dict]:
    """One row per policy of the thruster-failure run (NaN where a policy has no estimator)."""
    rows = []
    for name, r in results["faults"].items():
        low, high = r.get("identified_fraction_ci95", (math.nan, math.nan))
        tracking, half = r["tracking_with_fault"]
        rows.append(
            {
                "policy": name,
                "failures": r.get("failures", math.nan),
                "identified_within_1s": r.get("identified_fraction", math.nan),
                "identified_ci95_low": low,
                "identified_ci95_high": high,
                "median_delay_s": r.get("median_delay_s", math.nan),
                "false_alarm_rate": r.get("false_alarm_rate", math.nan),
                "tracking_with_fault": tracking,
                "tracking_with_fault_ci95": half,
            }
        )
    return rows


def to_csv(rows: list[dict]) -> str:
    """CSV text of rows (the first row's keys as the header)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def _ordering(values: dict[str, float]) -> str:
    return " > ".join(sorted(values, key=values.get, reverse=True))


def comparison(results: dict) -> list[str]:
    """Computed statements on what agrees with the paper: the order of the paper's five columns at each
    level, APC 32 minus PPO, the drop from 0 to 80 N, and Err(A) against Err(w)."""
    tracking = results["tracking"]
    columns = [name for name in PAPER_TABLE2[0.0] if name in tracking]
    lines = []
    for level in _levels(results):
        paper = _paper(level)
        if paper is None or len(columns) < 2:
            continue
        ours = {name: tracking[name][level]["total_reward_per_step"][0] for name in columns}
        theirs = {name: paper[name] for name in columns}
        lines.append(
            f"- {float(level):g} N, reward order: ours {_ordering(ours)}; paper {_ordering(theirs)}"
            + (" (same)" if _ordering(ours) == _ordering(theirs) else "")
        )
    if "apc32" in tracking and "ppo" in tracking:
        for level in _levels(results):
            paper = _paper(level)
            apc, ppo = (tracking[n][level]["total_reward_per_step"] for n in ("apc32", "ppo"))
            gap = apc[0] - ppo[0]
            within = abs(gap) <= apc[1] + ppo[1]
            text = f"- {float(level):g} N, APC 32 minus PPO reward/step: ours {gap:+.3f}"
            text += " (the 95 % intervals overlap)" if within else ""
            if paper:
                text += f"; paper {paper['apc32'] - paper['ppo']:+.2f}"
            lines.append(text)
    levels = _levels(results)
    if levels[0] in ("0", "0.0") and _paper(levels[-1]):
        for name in columns:
            first = tracking[name][levels[0]]["total_reward_per_step"][0]
            last = tracking[name][levels[-1]]["total_reward_per_step"][0]
            paper = PAPER_TABLE2[0.0][name], _paper(levels[-1])[name]
            lines.append(
                f"- {name}: reward/step at {float(levels[-1]):g} N is {last / first:.0%} of 0 N's (paper "
                f"{paper[1] / paper[0]:.0%})"
            )
    if ERR_A_POLICY in tracking and ERR_W_POLICY in tracking:
        for level in levels:
            err_a = tracking[ERR_A_POLICY][level].get("disturbance_mae_n", math.nan)
            err_w = tracking[ERR_W_POLICY][level].get("disturbance_mae_n", math.nan)
            paper = _paper(level)
            text = f"- {float(level):g} N, Err(A) {err_a:.2f} N vs Err(w) {err_w:.2f} N"
            if paper:
                text += f" (paper {paper['err_a']:.2f} vs {paper['err_w']:.2f})"
            lines.append(text)
    return lines


def table2_markdown(results: dict, command: str) -> list[str]:
    """results/table2.md's lines."""
    tracking = results["tracking"]
    names = list(tracking)
    levels = _levels(results)
    protocol = results["protocol"]
    lines = [
        "# Table II, reproduced",
        "",
        f"Generated by `{command}` in {results['wall_time_s'] / 60:.1f} min. Every policy as deployed "
        "(student encoder in the loop), observation noise and thruster lag on, deterministic actions; "
        f"{protocol['episodes']} seeded episodes of 20 s per cell (seed {protocol['seed']}), random commands, "
        "random disturbances of level F (each world axis uniform in [-F, F], new every 4 s, at a random "
        "trunk point). Mean ± 95 % CI half-width (Student t over episodes). How each number is computed: "
        "results/README.md.",
        "",
        "Reward per step (eq. 10), ours / the paper's (its Table II; its reward weights and episode "
        "lengths are not published in full, so compare orders and ratios, not values). Err(A) and Err(w): "
        f"disturbance-estimate MAE [N] over all steps of {ERR_A_POLICY} and {ERR_W_POLICY}.",
        "",
        "| F [N] | " + " | ".join(names) + " | Err(A) [N] | Err(w) [N] |",
        "|---|" + "---|" * (len(names) + 2),
    ]
    for level in levels:
        paper = _paper(level) or {}
        cells = []
        for name in names:
            ours = tracking[name][level]["total_reward_per_step"][0]
            cells.append(f"{ours:.2f} / {paper[name]:.2f}" if name in paper else f"{ours:.2f}")
        for policy, key in ((ERR_A_POLICY, "err_a"), (ERR_W_POLICY, "err_w")):
            mae = tracking.get(policy, {}).get(level, {}).get("disturbance_mae_n")
            ours = "-" if mae is None else f"{mae:.2f}"
            cells.append(f"{ours} / {paper[key]:.2f}" if key in paper else ours)
        lines.append(f"| {float(level):g} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Every cell with its interval:",
        "",
        "| policy | F [N] | "
        + " | ".join(header for _, header, _ in TRACKING_COLUMNS)
        + " | dist. MAE [N] | terminated |",
        "|---|---|" + "---|" * (len(TRACKING_COLUMNS) + 2),
    ]
    for name in names:
        for level in levels:
            r = tracking[name][level]
            mae = r.get("disturbance_mae_n")
            lines.append(
                f"| {name} | {float(level):g} | "
                + " | ".join(_pm(r[key]) for _, _, key in TRACKING_COLUMNS)
                + f" | {'-' if mae is None else f'{mae:.2f}'} | {r['terminated_episodes']} |"
            )
    lines += [
        "",
        f"One thruster fails per episode at a random time in 5-15 s, F = {protocol['fault_level_n']:g} N, "
        f"{protocol['fault_episodes']} seeded episodes per policy: identified = the failed thruster's "
        "estimate < 0.5 and every other > 0.5 within 1 s (Wilson 95 % interval); false-alarm rate = the "
        "fraction of healthy-thruster steps estimated failed.",
        "",
        "| policy | failures | identified within 1 s (95 % CI) | median delay [s] | false-alarm rate | "
        "tracking with a failed thruster |",
        "|---|---|---|---|---|---|",
    ]
    for row in fault_rows(results):
        if math.isnan(row["identified_within_1s"]):
            detection = "- | - | - | -"
        else:
            detection = (
                f"{row['failures']} | {row['identified_within_1s']:.2f} ({row['identified_ci95_low']:.2f}-"
                f"{row['identified_ci95_high']:.2f}) | {row['median_delay_s']:.2f} | {row['false_alarm_rate']:.3f}"
            )
        lines.append(
            f"| {row['policy']} | {detection} | {_pm((row['tracking_with_fault'], row['tracking_with_fault_ci95']))} |"
        )
    lines += ["", "Computed against the paper:", "", *comparison(results)]
    return lines
