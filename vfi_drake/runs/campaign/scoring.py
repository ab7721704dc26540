"""Running one campaign episode and scoring it with the referee."""

from __future__ import annotations

import dataclasses
import hashlib
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.runs.campaign.params import ANGLE_KINDS, MOVING_KINDS
from vfi_drake.runs.campaign.sampling import episode_mode, make_episode
from vfi_drake.runs.closed_loop import run_closed_loop
from vfi_drake.runs.referee import Referee


def run_episode(seed: int, mode: str, duration: float | None = None, html: Path | None = None,
                solver: str | None = None) -> dict:
    """Simulate episode ``seed`` (QP solver ``solver``, default the scenario's) and score it;
    never raises (a crash is reported as such)."""
    try:
        return _run_episode(seed, mode, duration, html, solver)
    except Exception:  # noqa: BLE001 - the campaign's job is to report crashes, not to stop
        return {"seed": int(seed), "mode": episode_mode(seed, mode), "crash": traceback.format_exc()}


def _run_episode(seed: int, mode: str, duration: float | None, html: Path | None, solver: str | None) -> dict:
    scenario, extra = make_episode(seed, mode, duration, solver)
    if html is not None:
        # The constraint drawer evaluates the controller's diagnostics port at Meshcat's publish
        # times, and those extra evaluations change the trajectory (seed 960329833 at 0.2 s: 15
        # fallback steps without the drawer, 26 with it). A replay must be the campaign's episode
        # bit for bit, so its recording shows the robot and the scene without the drawer.
        scenario = scenario.replace(visualization=dataclasses.replace(scenario.visualization, draw_primitives=False))
    info = extra["info"]
    loop, wall = run_closed_loop(scenario, html=html, initial_velocity=extra["v0"])
    return _score(scenario, loop, info, wall)


def trajectory_digest(t: np.ndarray, x: np.ndarray) -> str:
    """SHA-256 of the logged times and states (float64 bytes): equal digests are the same
    trajectory bit for bit, whichever process or engine ran it."""
    h = hashlib.sha256()
    for a in (t, x):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


def _difficulty(scenario, verdict, margins: np.ndarray, info: dict) -> dict:
    """What made the episode hard, for the report's margin-vs-difficulty plots: the gains, the
    start speed, the moving obstacle's mean speed, and the approach speed — the fastest rate at
    which the static constraint that came closest closed its margin (m/s, or rad/s for angles)."""
    c = scenario.controller
    e1, e2 = c.vfi.eta1, c.vfi.eta2
    speed = 0.0
    for cfg in c.constraints:
        traj = getattr(cfg, "trajectory", None)
        if cfg.kind in MOVING_KINDS and getattr(traj, "times", None) is not None:
            p, tt = np.asarray(traj.positions, float), np.asarray(traj.times, float)
            speed = max(speed, float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) / (tt[-1] - tt[0])))
    static = [i for i, mv in enumerate(verdict.moving) if not mv]
    approach, tightest = 0.0, None
    if static and len(margins) > 1:
        i = min(static, key=lambda j: float(np.min(margins[:, j])))
        tightest = verdict.names[i]
        rate = -np.diff(margins[:, i]) / np.diff(verdict.t)
        approach = float(np.max(rate[np.isfinite(rate)], initial=0.0))
    return {"eta": c.vfi.eta, "eta1": e1, "eta2": e2, "slow_root": float(0.5 * (e1 - np.sqrt(max(e1 * e1 - 4 * e2, 0.0)))),
            "kp": c.kp, "kd": c.kd, "k": c.k, "task_eta": c.eta, "initial_speed_rad_s": info["initial_speed_rad_s"],
            "obstacle_speed_m_s": speed, "approach_speed": approach, "tightest_constraint": tightest,
            "tightest_unit": ("rad" if tightest and verdict.kinds[verdict.names.index(tightest)] in ANGLE_KINDS
                              else "m")}


def _score(scenario, loop, info: dict, wall: float) -> dict:
    rows = loop.logger.rows
    n = len(POPPY_JOINTS)
    # Moving obstacles are beyond Lemma 1 (a static-obstacle result: an obstacle that keeps
    # coming can corner the arm, and the rows then have no solution): the verdict reports their
    # violations apart from those of the constraints the guarantee covers.
    verdict = Referee(scenario).score(np.array([r[0] for r in rows]), np.array([r[1][:n] for r in rows]),
                                      [r[3] for r in rows])
    margins = verdict.constraint_margins()  # (steps, constraints)
    worst = verdict.worst
    collisions = [(r[0], p) for r in rows for p in r[3]]
    diags = [r[4] for r in rows]
    status = Counter(int(d.status) for d in diags)
    fb = [d for d in diags if d.fallback]
    unsat = Counter(u.split("[")[0].split(":")[0] for d in fb for u in d.unsatisfied)
    lemma1 = diags[0].lemma1 if diags else {}
    first_margin = margins[0] if len(margins) else np.zeros(len(verdict.names))
    fb_cmd = max((float(np.max(np.abs(d.command))) for d in fb), default=0.0)
    failing = sorted(k for k, v in lemma1.items() if not v)
    start_ok = bool(np.all(first_margin > 0.0))
    scene_cfg = next((c for c in scenario.controller.constraints if c.kind == "scene_collision"), None)
    scene = ((worst[scene_cfg.name] + scene_cfg.d_safe, verdict.closest.get(scene_cfg.name, ""))
             if scene_cfg is not None else (None, ""))
    out = dict(info)
    out.update({
        "trajectory_sha256": trajectory_digest(np.array([r[0] for r in rows]), np.array([r[1] for r in rows])),
        "solver": scenario.controller.qp.solver,
        "difficulty": _difficulty(scenario, verdict, margins, info),
        "obstacles": dict(info["obstacles"]),
        "steps": len(rows),
        "sim_wall_s": wall,
        "step_time_median_ms": float(np.median([d.step_time_s for d in diags]) * 1e3) if diags else None,
        "violations": verdict.violated,
        "moving_obstacle_violations": verdict.moving_violated,
        "first_violation_s": verdict.first_violation_s(),
        "worst_margin": worst,
        "margin_by_kind": verdict.worst_by_kind(),
        "start_margin_min": float(np.min(first_margin)) if len(first_margin) else None,
        "scene_min_distance_m": scene[0],
        "scene_closest_pair": scene[1],
        "penetrations": len(collisions),
        "penetrating_bodies": sorted({f"{p.body_a}–{p.body_b}" for _, p in collisions}),
        "max_penetration_m": max((p.depth for _, p in collisions), default=0.0),
        "status_counts": {str(k): v for k, v in sorted(status.items())},
        "fallback_steps": len(fb),
        # Steps whose first QP solve failed and the retry solver (QpConfig.retry_solver) solved.
        "qp_retry_steps": sum(1 for d in diags if "(after" in d.solver_status and not d.fallback),
        # Torque: steps where the VFI rows and eq. (3)'s box were infeasible together and the
        # QP was solved again without the box (ControllerConfig.relax_eq3_on_infeasible).
        "eq3_relaxed_steps": sum(1 for d in diags if getattr(d, "eq3_relaxed", False)),
        # Fallback steps where only the moving obstacles' rows were softened (the rest held).
        "moving_softened_steps": sum(1 for d in fb if getattr(d, "moving_softened", False)),
        "first_fallback_s": float(fb[0].time) if fb else None,
        "fallback_max_abs_command": fb_cmd,
        "infeasible_steps": sum(1 for d in fb if d.unsatisfied),
        "unsatisfied_kinds": dict(unsat),
        "lemma1_premise": bool(not failing),
        "lemma1_failing_rows": failing,
        # Inside the guarantee: every row starts strictly safe (referee and controller agree) and
        # Lemma 1's premise η₁ D̃₀ ≥ 2|Ḋ₀| holds for every row (velocity episodes start at rest).
        "within_guarantee": bool(not failing and start_ok),
        "final_task_error": float(np.linalg.norm(diags[-1].task_error)) if diags else None,
    })
    return out


__all__ = ["run_episode", "trajectory_digest"]
