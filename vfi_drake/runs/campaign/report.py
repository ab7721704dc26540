"""The campaign's JSON report: episodes grouped by whether the guarantee covers them, the
violations with their replay commands, QP fallback counts, timing and the machine it ran on."""

from __future__ import annotations

import os
import platform
from collections import Counter

import numpy as np

from vfi_drake.runs.campaign.params import (
    ANGLE_KINDS,
    MOVING_KINDS,
    SCENE_D_SAFE_M,
    SCENE_INFLUENCE_M,
    TOL_M,
    TOL_RAD,
    TORQUE_TIME_STEP_S,
)
from vfi_drake.runs.campaign.stream import VERDICTS, verdict_of
from vfi_drake.runs.reports import code_state, cpu_model


def _machine() -> dict:
    """The machine and the code a campaign ran on, so its timings can be compared."""
    out = {"cpu": cpu_model(), "cpus": os.cpu_count(), "python": platform.python_version(), "system": platform.system()}
    state = code_state()  # which code ran: the commit and the files modified on top of it
    if state is None:
        out["git_commit"] = None  # not a git checkout, or git missing
    else:
        out["git_commit"], out["git_modified"] = state
    return out


def _group(rs: list[dict]) -> dict:
    """Counts and worst margins of a group of (non-crashed) episodes."""
    margin: dict[str, float] = {}
    for r in rs:
        for k, m in r["margin_by_kind"].items():
            if k not in MOVING_KINDS:  # reported under "moving_obstacles"
                margin[k] = min(margin.get(k, np.inf), m)
    scene = [r["scene_min_distance_m"] for r in rs if r.get("scene_min_distance_m") is not None]
    kinds = Counter()
    for r in rs:
        kinds.update({k for k, m in r["margin_by_kind"].items()
                      if k not in MOVING_KINDS and m < -(TOL_RAD if k in ANGLE_KINDS else TOL_M)})
    return {
        "episodes": len(rs),
        "by_mode": dict(Counter(r["mode"] for r in rs)),
        "with_violations": sum(1 for r in rs if r["violations"]),
        "with_penetrations": sum(1 for r in rs if r["penetrations"]),
        "violated_kinds": dict(kinds),
        "max_penetration_m": max((r["max_penetration_m"] for r in rs), default=0.0),
        "min_margin_by_constraint_kind": margin,
        "scene_min_distance_m": min(scene) if scene else None,
        "episodes_with_fallback": sum(1 for r in rs if r["fallback_steps"]),
        "fallback_steps": sum(r["fallback_steps"] for r in rs),
    }


def replay_command(params: dict, seed: int) -> str:
    """The command that reruns episode ``seed`` of the campaign with arguments ``params``."""
    dur = f" --duration {params['duration']}" if params.get("duration") is not None else ""
    solver = f" --solver {params['solver']}" if params.get("solver") is not None else ""
    return f"vfi-drake campaign --mode {params['mode']}{dur}{solver} --replay {seed}"


def build_report(results: list[dict], params: dict, wall: float | None) -> dict:
    """The JSON report of a campaign's episode results (``params``: its arguments; ``wall``:
    seconds, None when not known)."""
    results = sorted(results, key=lambda r: r["seed"])
    ok = [r for r in results if "crash" not in r]
    inside = [r for r in ok if r["within_guarantee"]]
    outside = [r for r in ok if not r["within_guarantee"]]

    def replay(r):
        return replay_command(params, r["seed"])

    def entry(r):
        return {"seed": r["seed"], "mode": r["mode"], "within_guarantee": r["within_guarantee"],
                "constraints": r["violations"], "worst_margin": {k: r["worst_margin"][k] for k in r["violations"]},
                "first_violation_s": r["first_violation_s"],
                "penetrations": r["penetrations"], "penetrating_bodies": r["penetrating_bodies"],
                "max_penetration_m": r["max_penetration_m"], "lemma1_failing_rows": r["lemma1_failing_rows"],
                "initial_speed_rad_s": r["initial_speed_rad_s"], "fallback_steps": r["fallback_steps"],
                "moving_obstacle": r["moving_obstacle"], "replay": replay(r)}

    fb = [r for r in ok if r["fallback_steps"]]
    inside_g, outside_g = _group(inside), _group(outside)
    moving = [r for r in ok if r["moving_obstacle"]]
    per_mode = {}
    for m in ("velocity", "torque"):
        rs = [r for r in ok if r["mode"] == m]
        if rs:
            per_mode[m] = {"episodes": len(rs), "median_episode_wall_s": float(np.median([r["sim_wall_s"] for r in rs])),
                           "median_step_ms": float(np.median([r["step_time_median_ms"] for r in rs])),
                           "steps_per_episode": int(np.median([r["steps"] for r in rs]))}
    report = {
        "params": params,
        "wall_time_s": wall,
        "machine": _machine(),
        "episodes": len(results),
        "episodes_by_mode": dict(Counter(r["mode"] for r in results)),
        "verdicts": verdict_table(results),
        # The headline counts are of the episodes inside the guarantee (Lemma 1's premise holds
        # and every row starts safe); the others are reported under "outside_guarantee".
        "episodes_with_violations": inside_g["with_violations"],
        "episodes_with_penetrations": inside_g["with_penetrations"],
        "crashes": sum(1 for r in results if "crash" in r),
        "tolerance": {"m": TOL_M, "rad": TOL_RAD},
        "min_margin_by_constraint_kind": inside_g["min_margin_by_constraint_kind"],
        "within_guarantee": inside_g,
        "outside_guarantee": dict(outside_g, definition="an initial state that breaks Lemma 1's premise "
                                  "(η₁ D̃₀ ≥ 2|Ḋ₀| false for some row) or starts a row unsafe (D̃₀ ≤ 0)",
                                  outcomes=[entry(r) for r in outside]),
        "violations": [entry(r) for r in inside if r["violations"] or r["penetrations"]],
        "scene_collision": {"influence_distance_m": SCENE_INFLUENCE_M, "d_safe_m": SCENE_D_SAFE_M,
                            "min_distance_m_within_guarantee": inside_g["scene_min_distance_m"],
                            "min_distance_m_outside_guarantee": outside_g["scene_min_distance_m"],
                            "closest_pairs": dict(Counter(r["scene_closest_pair"] for r in inside
                                                          if r["scene_min_distance_m"] is not None
                                                          and r["scene_min_distance_m"] < SCENE_D_SAFE_M + 0.002))},
        "moving_obstacles": {"episodes": len(moving),
                             "note": "beyond Lemma 1 (static obstacles): an obstacle that keeps approaching can "
                                     "leave the rows without a solution; judged at the same tolerance, reported here",
                             "violations": [dict(seed=r["seed"], mode=r["mode"], replay=replay(r),
                                                 worst_margin_m=r["worst_margin"][r["moving_obstacle_violations"][0]],
                                                 fallback_steps=r["fallback_steps"],
                                                 unsatisfied_kinds=r["unsatisfied_kinds"])
                                            for r in moving if r["moving_obstacle_violations"]],
                             "with_violations": sum(1 for r in moving if r["moving_obstacle_violations"]),
                             "min_margin_m": min((r["worst_margin"]["moving_sphere"] for r in moving), default=None),
                             "min_margin_m_within_guarantee": min((r["worst_margin"]["moving_sphere"] for r in moving
                                                                   if r["within_guarantee"]), default=None)},
        "qp_failures": {
            "episodes_with_fallback": len(fb),
            "eq3_relaxed_steps": sum(r["eq3_relaxed_steps"] for r in ok),
            "moving_softened_steps": sum(r.get("moving_softened_steps", 0) for r in ok),
            "episodes_with_moving_softened": sum(1 for r in ok if r.get("moving_softened_steps", 0)),
            "qp_retry_steps": sum(r.get("qp_retry_steps", 0) for r in ok),
            "episodes_with_qp_retry": sum(1 for r in ok if r.get("qp_retry_steps", 0)),
            "episodes_with_eq3_relaxed": sum(1 for r in ok if r["eq3_relaxed_steps"]),
            "episodes_with_fallback_within_guarantee": sum(1 for r in fb if r["within_guarantee"]),
            "fallback_steps": sum(r["fallback_steps"] for r in ok),
            "infeasible_steps": sum(r["infeasible_steps"] for r in ok),
            "unsatisfied_kinds": dict(sum((Counter(r["unsatisfied_kinds"]) for r in ok), Counter())),
            "fallback_episodes_safe": sum(1 for r in fb if not r["violations"] and not r["penetrations"]
                                          and not r.get("moving_obstacle_violations")),
            "velocity_fallback_max_abs_command": max((r["fallback_max_abs_command"] for r in fb if r["mode"] == "velocity"),
                                                     default=0.0),
            "what_the_fallback_does": {"velocity": "the QP with only the moving obstacles' rows softened; if that "
                                                   "fails, zero joint velocity (the robot stops where it is)",
                                       "torque": "first the QP again without eq. (3)'s box (safety rows before the "
                                                 "damping bounds); if that fails too, the QP with only the moving "
                                                 "obstacles' rows softened; if that fails too, the damping-only "
                                                 "acceleration q̈ = −k q̇ through eq. (4)"},
            "status_counts": dict(sum((Counter(r["status_counts"]) for r in ok), Counter())),
        },
        "lemma1_premise_violated_at_start": sum(1 for r in ok if not r["lemma1_premise"]),
        "timing": per_mode,
        "tasks": dict(Counter(r["task"] for r in ok)),
        "obstacles": dict(sum((Counter(r["obstacles"]) for r in ok), Counter())),
        "crash_reports": [{"seed": r["seed"], "mode": r["mode"], "traceback": r["crash"], "replay": replay(r)}
                          for r in results if "crash" in r],
        "torque_time_step_s": TORQUE_TIME_STEP_S,
        "episode_details": results,
    }
    return report


def verdict_table(results: list[dict]) -> dict[str, dict[str, int]]:
    """Episodes per mode (and ``all``) and verdict (:data:`~vfi_drake.runs.campaign.stream.VERDICTS`)."""
    table = {}
    for m in ("velocity", "torque", "all"):
        rs = [r for r in results if m in ("all", r["mode"])]
        counts = Counter(verdict_of(r) for r in rs)
        table[m] = {v: counts.get(v, 0) for v in VERDICTS}
    return table


#: Report keys (and episode keys) that measure time or the machine, not the episodes: two runs
#: of the same campaign differ only in these.
TIMING_KEYS = ("wall_time_s", "machine", "timing", "stream", "params")
EPISODE_TIMING_KEYS = ("sim_wall_s", "step_time_median_ms", "wall_s")


def _fmt_margins(m: dict) -> str:
    return ", ".join(f"{k} {v * 1e3:.2f}" + (" mrad" if k in ANGLE_KINDS else " mm") for k, v in sorted(m.items()))


def summary_lines(report: dict) -> list[str]:
    """The report's headline numbers, as printed at the end of a campaign."""
    q = report["qp_failures"]
    w, o = report["within_guarantee"], report["outside_guarantee"]
    mv = report["moving_obstacles"]
    return [
        f"episodes {report['episodes']} {report['episodes_by_mode']} in "
        + (f"{report['wall_time_s']:.1f} s" if report.get("wall_time_s") is not None else "(wall time not recorded)")
        + f", crashes {report['crashes']}",
        "verdicts: " + ", ".join(f"{v} {n}" for v, n in report["verdicts"]["all"].items()),
        f"within the guarantee: {w['episodes']} {w['by_mode']}: violations {w['with_violations']} {w['violated_kinds']}, "
        f"SceneGraph penetrations {w['with_penetrations']}",
        "  min margin by kind: " + _fmt_margins(w["min_margin_by_constraint_kind"]),
        f"outside the guarantee (Lemma 1's premise broken at start): {o['episodes']} {o['by_mode']}: "
        f"violations {o['with_violations']} {o['violated_kinds']}, penetrations {o['with_penetrations']}",
        "  min margin by kind: " + _fmt_margins(o["min_margin_by_constraint_kind"]),
        f"moving spheres (beyond Lemma 1, not counted above): {mv['episodes']} episodes, {mv['with_violations']} "
        f"violated" + (f" (seeds {', '.join(str(v['seed']) for v in mv['violations'])})" if mv["violations"] else ""),
        f"QP fallback: {q['fallback_steps']} steps in {q['episodes_with_fallback']} episodes "
        f"({q['episodes_with_fallback_within_guarantee']} within the guarantee; {q['infeasible_steps']} steps infeasible), "
        f"{q['fallback_episodes_safe']} of those episodes stayed safe; eq. (3) box relaxed in {q['eq3_relaxed_steps']} "
        f"steps of {q['episodes_with_eq3_relaxed']} episodes; first solve failed and the retry solver succeeded in "
        f"{q['qp_retry_steps']} steps of {q['episodes_with_qp_retry']} episodes; only the moving obstacles' rows "
        f"softened in {q['moving_softened_steps']} fallback steps of {q['episodes_with_moving_softened']} episodes",
    ]


__all__ = ["EPISODE_TIMING_KEYS", "TIMING_KEYS", "build_report", "replay_command", "summary_lines",
           "verdict_table"]
