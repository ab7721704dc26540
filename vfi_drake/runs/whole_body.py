"""``vfi-drake whole-body``: the 15-DOF two-hand scenario with SceneGraph-driven collision VFIs.

Runs ``diagrams/whole_body.yaml`` (velocity, 50 Hz) and/or ``whole_body_torque.yaml`` (torque,
1 kHz), each constrained (CQP) and unconstrained (the paper's QP baseline), and writes

- ``summary.json``: per run, the minimum signed distance over all protected pairs (recomputed
  by SceneGraph from the logged positions, whatever the controller enforced), SceneGraph's
  penetration count and the colliding bodies, the cup angle, joint-limit violation, task
  error, QP failures and timings;
- ``<run>.csv``: per-step time, task error, minimum protected distance and its pair,
  penetrations, command norm, status and joint positions;
- ``whole_body.png``: minimum protected distance and task error over time, QP vs CQP.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vfi_drake.runs.closed_loop import TOLERANCE_M, TOLERANCE_RAD, RunLog, simulate
from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.robot.scenario import Scenario, load_scenario
from vfi_drake.constraints.scene_collision import SceneCollisionConstraint, SceneCollisionConstraintConfig
from vfi_drake.robot.scene import make_controller_plant

SCENARIOS = {"velocity": "whole_body", "torque": "whole_body_torque"}


@dataclass
class CollisionTrace:
    """Per step: the minimum signed distance over the protected pairs and which pair it is."""

    min_distance: np.ndarray
    min_pair: list[str]
    penetrations: np.ndarray
    cup_angle: np.ndarray
    joint_violation: np.ndarray


def protected_pairs(scenario: Scenario) -> SceneCollisionConstraint:
    """A scene-collision evaluator with the scenario's ``scene_collision`` filters (or none)."""
    cfg = next((c for c in scenario.controller.constraints if isinstance(c, SceneCollisionConstraintConfig)),
               SceneCollisionConstraintConfig(tunnelling_check="off"))
    cfg = SceneCollisionConstraintConfig(name=cfg.name, influence_distance=cfg.influence_distance, d_safe=cfg.d_safe,
                                         exclude=list(cfg.exclude), bodies=cfg.bodies, tunnelling_check="off")
    return cfg.build(make_controller_plant(scenario), scenario=scenario)


def collision_trace(scenario: Scenario, log: RunLog, *, stride: int = 1, max_distance: float = 0.5) -> CollisionTrace:
    """Recompute the protected distances with SceneGraph from the logged positions."""
    evaluator = protected_pairs(scenario)
    plant = evaluator.plant
    ctx = plant.CreateDefaultContext()
    cup = plant.GetFrameByName("l_cup") if scenario.cup is not None else None
    idx = list(range(0, len(log.t), stride))
    dmin = np.zeros(len(idx))
    names = []
    angle = np.zeros(len(idx))
    for k, i in enumerate(idx):
        d = evaluator.distances(log.q[i], max_distance)
        j = int(np.argmin(d))
        dmin[k] = d[j]
        names.append(evaluator.row_names[j])
        if cup is not None:
            plant.SetPositions(ctx, log.q[i])
            z = cup.CalcPoseInWorld(ctx).rotation().matrix()[:, 2]
            angle[k] = float(np.arccos(np.clip(z[2], -1.0, 1.0)))
    lo, hi = joint_limits(plant, scenario.controlled_joints)
    cols = [POPPY_JOINTS.index(j) for j in scenario.controlled_joints]
    qj = log.q[idx][:, cols]
    viol = np.maximum(0.0, np.maximum(qj - hi, lo - qj)).max(axis=1)
    pen = np.array([len(log.collisions[i]) for i in idx])
    return CollisionTrace(dmin, names, pen, angle, viol)


def summarize_run(scenario: Scenario, log: RunLog, trace: CollisionTrace) -> dict:
    cfg = next((c for c in scenario.controller.constraints if isinstance(c, SceneCollisionConstraintConfig)), None)
    d_safe = cfg.d_safe if cfg is not None else 0.0
    i = int(np.argmin(trace.min_distance))
    out = {
        "min_protected_distance_m": float(trace.min_distance[i]),
        "min_protected_pair": trace.min_pair[i],
        "d_safe_m": d_safe,
        "scenegraph_penetration_steps": int(np.count_nonzero(trace.penetrations)),
        "colliding_bodies": sorted({f"{p.body_a}–{p.body_b}" for c in log.collisions for p in c}),
        "max_cup_angle_rad": float(np.max(trace.cup_angle)),
        "max_joint_limit_violation_rad": float(np.max(trace.joint_violation)),
        "final_task_error_m": float(log.task_error[-1]),
        "qp_failures": int(np.count_nonzero(log.fallback)),
        "steps": int(len(log.t)),
        "control_period_s": float(scenario.time_step),
        "step_time_us_median": float(np.median(log.step_time_s) * 1e6),
        "wall_time_s": float(log.wall_time_s),
    }
    out["constraints_respected"] = bool(out["min_protected_distance_m"] >= d_safe - TOLERANCE_M
                                        and out["scenegraph_penetration_steps"] == 0
                                        and out["max_joint_limit_violation_rad"] <= TOLERANCE_RAD)
    return out


def write_csv(path: Path, log: RunLog, trace: CollisionTrace) -> None:
    joints = log.scenario.controlled_joints
    idx = [POPPY_JOINTS.index(j) for j in joints]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "task_error_m", "min_protected_distance_m", "min_pair", "penetrations", "cup_angle_rad",
                    "command_norm", "status", "step_time_us"] + [f"q_{j}" for j in joints])
        for i in range(len(log.t)):
            w.writerow([f"{log.t[i]:.4f}", f"{log.task_error[i]:.6e}", f"{trace.min_distance[i]:.6e}", trace.min_pair[i],
                        int(trace.penetrations[i]), f"{trace.cup_angle[i]:.6e}", f"{np.linalg.norm(log.command[i]):.6e}",
                        int(log.status[i]), f"{log.step_time_s[i] * 1e6:.1f}"] + [f"{log.q[i, k]:.6e}" for k in idx])


def plot(path: Path, runs: dict[str, tuple[Scenario, RunLog, CollisionTrace]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=False)
    for key, (scenario, log, trace) in runs.items():
        style = "--" if key.endswith("qp") and not key.endswith("cqp") else "-"
        ax1.plot(log.t, 1e3 * trace.min_distance, style, label=key)
        ax2.plot(log.t, log.task_error, style, label=key)
    d_safe = next((c.d_safe for s, _, _ in runs.values() for c in s.controller.constraints
                   if isinstance(c, SceneCollisionConstraintConfig)), 0.0)
    ax1.axhline(1e3 * d_safe, color="r", ls=":", label="d_safe")
    ax1.axhline(0.0, color="k", lw=0.5)
    ax1.set_ylabel("min protected distance [mm]")
    ax2.set_ylabel("task error ‖x̃‖ [m]")
    ax2.set_xlabel("t [s]")
    ax1.legend(fontsize=7)
    ax1.set_title("Whole upper body, 15 DOF: SceneGraph-driven collision VFIs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(out: Path, modes: list[str], duration: float | None = None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {}
    runs: dict = {}
    for mode in modes:
        base = load_scenario(SCENARIOS[mode])
        if duration is not None:
            base = base.replace(duration=duration)
        for label, constrained in (("qp", False), ("cqp", True)):
            scenario = base.with_controller(constrained=constrained)
            key = f"{mode}_{label}"
            log = simulate(scenario)
            trace = collision_trace(scenario, log)
            summary[key] = summarize_run(scenario, log, trace)
            write_csv(out / f"{key}.csv", log, trace)
            runs[key] = (scenario, log, trace)
    plot(out / "whole_body.png", runs)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False))
    return summary


def main(args) -> int:
    """``vfi-drake whole-body [--mode velocity|torque|both] [--out DIR]``; 0 iff every CQP run
    respected its constraints."""
    mode = getattr(args, "mode", "both") or "both"
    modes = ["velocity", "torque"] if mode == "both" else [mode]
    out = Path(getattr(args, "out", None) or "vfi-results/whole_body")
    summary = run(out, modes, getattr(args, "duration", None))
    for key, s in summary.items():
        print(f"{key:16s} min d = {1e3 * s['min_protected_distance_m']:7.2f} mm ({s['min_protected_pair']}), "
              f"penetrating steps {s['scenegraph_penetration_steps']}, task error {s['final_task_error_m']:.4f} m")
    print(f"wrote {out}/summary.json, *.csv, whole_body.png")
    return 0 if all(s["constraints_respected"] for k, s in summary.items() if k.endswith("cqp")) else 1


__all__ = ["main", "run", "collision_trace", "summarize_run", "protected_pairs", "CollisionTrace", "SCENARIOS"]
