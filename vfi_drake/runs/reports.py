"""The one report writer: a run's summary entry, its per-step CSV logs and the summary table,
for ``simulate``, ``reproduce``, ``whole-body`` and ``hardware`` alike.

Every safety number comes from the referee's :class:`~vfi_drake.runs.referee.Verdict`. The
summary keeps the paper's figures where the scenario has the constraint they measure (``None``
otherwise) and lists each constraint's worst margin by name under ``constraint_margins``:

- ``max_cup_angle_rad``: the largest angle of any cone's line to its reference;
- ``min_plane_distance_m``: the smallest signed distance of a keep-out plane's point;
- ``min_torso_arm_distance_m``: the smallest forearm-segment–torso-line distance;
- ``min_protected_distance_m``/``min_protected_pair``: the smallest scene-collision distance;
- ``max_joint_limit_violation_rad``: how far any controlled joint left the model's range.
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path

import numpy as np

from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.robot.scenario import Scenario
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.runs.referee import Verdict, referee_log

TASK_TOLERANCE_M = 5e-3


def measures_of(scenario: Scenario, verdict: Verdict, kind: str, measure, applies=lambda cfg: True) -> dict:
    """Per constraint of ``kind`` (where ``applies``), its worst measure recomputed from its worst
    margin by ``measure(cfg, margin)`` — e.g. a cone's angle ``phi_safe − margin``."""
    return {cfg.name: float(measure(cfg, verdict.worst[cfg.name])) for cfg in scenario.controller.constraints
            if cfg.kind == kind and applies(cfg)}


def joint_limit_violation(scenario: Scenario, q: np.ndarray, plant) -> np.ndarray:
    """(N,) how far the controlled joints are outside the model's range (0 inside)."""
    lo, hi = joint_limits(plant, scenario.controlled_joints)
    idx = [POPPY_JOINTS.index(j) for j in scenario.controlled_joints]
    qj = np.asarray(q)[:, idx]
    return np.maximum(0.0, np.maximum(qj - hi, lo - qj)).max(axis=1) if len(qj) else np.zeros(0)


def summarize(scenario: Scenario, log, verdict: Verdict | None = None) -> dict:
    """The ``summary.json`` entry of one run (module docstring)."""
    verdict = verdict or referee_log(log)
    worst = verdict.worst
    cone = measures_of(scenario, verdict, "cone", lambda c, m: c.phi_safe - m)
    plane = measures_of(scenario, verdict, "plane", lambda c, m: m + c.d_safe, lambda c: c.side == "keep_out")
    torso = measures_of(scenario, verdict, "torso_arm", lambda c, m: m + c.d_safe)
    scene = measures_of(scenario, verdict, "scene_collision", lambda c, m: m + c.d_safe)
    closest_scene = min(scene, key=scene.get) if scene else None
    viol = joint_limit_violation(scenario, log.q, make_controller_plant(scenario))
    out = {
        "final_task_error_m": float(log.task_error[-1]),
        "max_cup_angle_rad": max(cone.values()) if cone else None,
        "min_plane_distance_m": min(plane.values()) if plane else None,
        "min_torso_arm_distance_m": min(torso.values()) if torso else None,
        "max_joint_limit_violation_rad": float(np.max(viol)) if len(viol) else 0.0,
        "scenegraph_collisions": verdict.penetration_steps,
        "colliding_bodies": verdict.penetrating_bodies,
        "qp_failures": int(np.count_nonzero(log.fallback)),
        "steps": int(len(log.t)),
        "control_period_s": float(scenario.time_step),
        "step_time_us_median": float(np.median(log.step_time_s) * 1e6),
        "solve_time_us_median": float(np.median(log.solve_time_s) * 1e6),
        "wall_time_s": float(log.wall_time_s),
        "realtime_factor": float(scenario.duration / log.wall_time_s) if log.wall_time_s > 0 else None,
        "final_joint_speed_rad_s": float(np.linalg.norm(log.v[-1])),
        "lemma1_holds_at_start": all(log.lemma1.values()) if log.lemma1 else None,
    }
    if closest_scene is not None:
        out["min_protected_distance_m"] = scene[closest_scene]
        out["min_protected_pair"] = verdict.closest.get(closest_scene, "")
    out["constraint_margins"] = {n: worst[n] for n in verdict.names}
    out["violated"] = verdict.violated + verdict.moving_violated
    out["constraints_respected"] = verdict.respected
    out["task_reached"] = bool(out["final_task_error_m"] <= TASK_TOLERANCE_M)
    return out


def write_csv(path: Path, log, verdict: Verdict) -> None:
    """Per-step log: time, task error, every constraint's referee margin (by name, in its unit),
    penetrations, command/velocity/acceleration norms, status, step time and joint positions."""
    joints = log.scenario.controlled_joints
    idx = [POPPY_JOINTS.index(j) for j in joints]
    margins = verdict.constraint_margins()
    scored = {float(t): k for k, t in enumerate(verdict.t)}
    header = (["t", "task_error_m"] + [f"margin_{n}_{u}" for n, u in zip(verdict.names, verdict.units)]
              + ["collisions", "u_norm", "qdot_norm", "qddot_norm", "status", "step_time_us"]
              + [f"q_{j}" for j in joints])
    qdd = log.qdd
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for i in range(len(log.t)):
            k = scored.get(float(log.t[i]))
            m = [f"{x:.6e}" for x in margins[k]] if k is not None else ["" for _ in verdict.names]
            w.writerow([f"{log.t[i]:.4f}", f"{log.task_error[i]:.6e}"] + m
                       + [len(log.collisions[i]), f"{np.linalg.norm(log.command[i]):.6e}",
                          f"{np.linalg.norm(log.v[i, idx]):.6e}", f"{np.linalg.norm(qdd[i, idx]):.6e}",
                          int(log.status[i]), f"{log.step_time_s[i] * 1e6:.1f}"]
                       + [f"{log.q[i, c]:.6e}" for c in idx])


def write_rows_csv(path: Path, log) -> None:
    """The controller's rows in long format, one line per step and row: time, row name, its
    measure (m or rad), its limit and its slack ``b − A u`` — row sets that change every step
    (scene-collision pairs, the torso–arm switch) keep every row."""
    rows = log.rows
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "row", "measure", "limit", "slack"])
        for s, name, m, lim, sl in zip(rows.step, rows.name, rows.measure, rows.limit, rows.slack):
            w.writerow([f"{log.t[s]:.4f}", name, f"{m:.6e}", f"{lim:.6e}", f"{sl:.6e}"])


SUMMARY_COLUMNS = [
    ("final_task_error_m", "task err m", "{:.2e}"), ("max_cup_angle_rad", "max cup rad", "{:.4f}"),
    ("min_plane_distance_m", "min plane m", "{:.4f}"), ("min_torso_arm_distance_m", "torso-arm m", "{:.4f}"),
    ("max_joint_limit_violation_rad", "joint viol rad", "{:.4f}"), ("scenegraph_collisions", "SG coll", "{}"),
    ("qp_failures", "QP fail", "{}"), ("step_time_us_median", "step µs", "{:.0f}"),
    ("constraints_respected", "respected", "{}"),
]


def summary_table(summary: dict, columns=SUMMARY_COLUMNS) -> str:
    """A one-screen table of a summary (``{run: summarize(...)}``)."""
    lines = [f"{'run':13s} " + " ".join(f"{h:>14s}" for _, h, _ in columns)]
    for run, s in summary.items():
        lines.append(f"{run:13s} " + " ".join(
            f"{(fmt.format(s[k]) if s.get(k) is not None else '-'):>14s}" for k, _, fmt in columns))
    return "\n".join(lines)


def margins_table(verdict: Verdict) -> str:
    """Each constraint's worst margin in its unit, one line each (the verdict behind
    ``respected``), and what was closest where the constraint knows."""
    lines = [f"{'constraint':28s} {'kind':16s} {'worst margin':>14s}"]
    bad = set(verdict.violated + verdict.moving_violated)
    for (name, m), kind, unit in zip(verdict.worst.items(), verdict.kinds, verdict.units):
        note = ("  VIOLATED" if name in bad else "") + (f"  ({verdict.closest[name]})" if verdict.closest.get(name) else "")
        lines.append(f"{name:28s} {kind:16s} {m:11.4g} {unit:3s}{note}")
    return "\n".join(lines)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` where there is none)."""
    cpu = platform.processor()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return cpu


def code_state() -> tuple[str | None, list[str]] | None:
    """The commit of the code that runs and the tracked files modified on top of it (read-only
    git queries in this package's directory); ``None`` outside a checkout or without git."""
    try:
        here = Path(__file__).resolve().parent
        git = lambda *a: subprocess.run(["git", *a], cwd=here, capture_output=True, text=True, timeout=10).stdout  # noqa: E731
        commit = git("rev-parse", "--short", "HEAD").strip() or None
        return commit, [ln[3:] for ln in git("status", "--porcelain", "--untracked-files=no").splitlines() if ln]
    except (OSError, ValueError, subprocess.SubprocessError):
        return None


def provenance(command: str) -> dict:
    """Where a run's artefact comes from, for its JSON: the ``command``, the commit of the code that
    ran and the files modified on top of it (:func:`code_state`; ``None`` outside a checkout),
    the machine (CPU model, cores, Python, Drake) and its 1-min load average at the start."""
    out: dict = {"command": command, "commit": None, "git_modified": [],
                 "started_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}
    state = code_state()
    if state is not None:
        out["commit"], out["git_modified"] = state
    drake = None
    with contextlib.suppress(importlib.metadata.PackageNotFoundError):
        drake = importlib.metadata.version("drake")
    out["machine"] = {"cpu": cpu_model(), "cpus": os.cpu_count(), "python": platform.python_version(), "drake": drake,
                      "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}
    return out


__all__ = ["provenance", "cpu_model", "code_state", "summarize", "write_csv", "write_rows_csv", "summary_table", "margins_table", "joint_limit_violation",
           "measures_of",
           "SUMMARY_COLUMNS", "TASK_TOLERANCE_M"]
