"""``vfi-drake reproduce``: the paper's cup-on-table experiment, QP vs CQP (Sec. VI-B, VI-C).

Runs velocity/qp, velocity/cqp, torque/qp and torque/cqp from the scenario files in
``diagrams/`` and writes ``summary.json``, the per-step CSV logs, the figures (Figs. 3–4
redrawn: QP dashed, CQP solid) and standalone Meshcat recordings.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.robot.scenario import Scenario, load_scenario
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.runs.closed_loop import RunLog, progress_printer, simulate, variant
from vfi_drake.runs.referee import Verdict, referee_log
from vfi_drake.runs.reports import summarize, summary_table, write_csv, write_rows_csv

SCENARIOS = {"velocity": "cup_on_table", "torque": "cup_on_table_torque"}


def cup_angle(scenario: Scenario, verdict: Verdict) -> np.ndarray:
    """(N,) the largest cone angle per step (rad), from the referee's cone margins."""
    cones = [c for c in scenario.controller.constraints if c.kind == "cone"]
    if not cones:
        return np.zeros(len(verdict.t))
    return np.max([c.phi_safe - verdict.margins_of(c.name) for c in cones], axis=0)


def plot_mode(out: Path, mode: str, runs: dict[str, tuple[RunLog, Verdict]], scenario: Scenario) -> list[Path]:
    """Figs. 3–4 redrawn from the logs: QP dashed black, CQP solid blue, limits red dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cone = next((c for c in scenario.controller.constraints if c.kind == "cone"), None)
    style = {"qp": dict(color="k", ls="--", lw=1.2, label="QP"), "cqp": dict(color="tab:blue", ls="-", lw=1.6, label="CQP")}
    panels = ["u", "err", "cup"] + (["qdd", "qd"] if mode == "torque" else [])
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.2))
    for key, (log, verdict) in runs.items():
        idx = [POPPY_JOINTS.index(j) for j in scenario.controlled_joints]
        series = {
            "u": np.linalg.norm(log.command, axis=1),
            "err": log.task_error,
            "cup": cup_angle(scenario, verdict),
            "qdd": np.linalg.norm(log.qdd[:, idx], axis=1),
            "qd": np.linalg.norm(log.v[:, idx], axis=1),
        }
        for ax, p in zip(axes, panels):
            ax.plot(log.t, series[p], **style[key])
    titles = {"u": "‖u‖ (" + ("rad/s" if mode == "velocity" else "N·m") + ")", "err": "task error ‖x̃‖ (m)",
              "cup": "cup angle φ (rad)", "qdd": "‖q̈‖ (rad/s²)", "qd": "‖q̇‖ (rad/s)"}
    for ax, p in zip(axes, panels):
        ax.set_title(titles[p], fontsize=10)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
    if cone is not None:
        axes[panels.index("cup")].axhline(cone.phi_safe, color="r", ls="--", lw=1, label="φ_safe")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Cup on table, {mode} inputs: QP (dashed) vs CQP (solid)")
    fig.tight_layout()
    paths = [out / f"{mode}_signals.png"]
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)

    plant = make_controller_plant(scenario)
    lo, hi = joint_limits(plant, scenario.controlled_joints)
    n = len(scenario.controlled_joints)
    cols = 5
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False)
    for k, joint in enumerate(scenario.controlled_joints):
        ax = axes[k // cols][k % cols]
        i = POPPY_JOINTS.index(joint)
        for key, (log, _) in runs.items():
            ax.plot(log.t, log.q[:, i], **style[key])
        ax.axhline(lo[k], color="r", ls="--", lw=1)
        ax.axhline(hi[k], color="r", ls="--", lw=1)
        span = hi[k] - lo[k]
        qs = np.concatenate([log.q[:, i] for log, _ in runs.values()])
        pad = 0.1 * max(np.ptp(qs), 0.05)
        ax.set_ylim(max(lo[k] - 0.05 * span, qs.min() - pad), min(hi[k] + 0.05 * span, qs.max() + pad))
        ax.set_title(f"{joint} (rad)", fontsize=9)
        ax.grid(alpha=0.3)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].axis("off")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"Joint positions vs limits (red), {mode} inputs")
    fig.tight_layout()
    paths.append(out / f"{mode}_joints.png")
    fig.savefig(paths[1], dpi=110)
    plt.close(fig)
    return paths


def reproduce(out: Path, modes: list[str], meshcat_html: bool = True, duration_scale: float = 1.0,
              stream=sys.stderr) -> tuple[dict, bool]:
    """Run the experiment; return the summary and whether the paper's claims held."""
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {}
    for mode in modes:
        scenario = load_scenario(SCENARIOS[mode])
        if duration_scale != 1.0:
            scenario = scenario.replace(duration=scenario.duration * duration_scale)
        runs = {}
        for key in ("qp", "cqp"):
            run = variant(scenario, key == "cqp")
            html = out / f"{mode}_{key}.html" if meshcat_html else None
            log = simulate(run, html=html, progress=progress_printer(f"{mode}/{key}", stream))
            verdict = referee_log(log)
            summary[f"{mode}/{key}"] = summarize(run, log, verdict)
            write_csv(out / f"{mode}_{key}.csv", log, verdict)
            write_rows_csv(out / f"{mode}_{key}_rows.csv", log)
            runs[key] = (log, verdict)
        plot_mode(out, mode, runs, scenario)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False))
    ok = all(summary[f"{m}/cqp"]["constraints_respected"] and summary[f"{m}/cqp"]["task_reached"] for m in modes)
    return summary, ok


def main(args) -> int:
    modes = ["velocity", "torque"] if args.mode == "both" else [args.mode]
    out = Path(args.out)
    summary, ok = reproduce(out, modes, meshcat_html=not args.no_html, duration_scale=args.duration_scale)
    print(summary_table(summary))
    print(f"\nwrote {out}/summary.json, *.csv, *.png" + ("" if args.no_html else ", *.html (Meshcat recordings)"))
    print("CQP runs respect every constraint and reach the task: " + ("yes" if ok else "NO"))
    return 0 if ok else 1


__all__ = ["reproduce", "main", "plot_mode", "cup_angle", "SCENARIOS"]
