"""Episode seeds, modes and sampling: the randomized scenario of each campaign episode (see the
:mod:`vfi_drake.runs.campaign` docstring for what is drawn)."""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from vfi_drake.constraints.registry import ConstraintConfig
from vfi_drake.core.config import convert, to_dict
from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.robot.scenario import scenario_from_dict
from vfi_drake.robot.scene import make_controller, make_controller_plant
from vfi_drake.runs.campaign.params import (
    CUP_RADIUS,
    CUP_TOP,
    ETA2_MAX_FRACTION,
    MAX_START_ATTEMPTS,
    MOVING_FRACTION,
    MOVING_SLOW_ROOT,
    MOVING_START_FRACTION,
    PREMISE_SAFETY,
    ROBOT_POINTS,
    SCENE_D_SAFE_M,
    SCENE_INFLUENCE_M,
    SCENE_START_CLEARANCE_M,
    TORQUE_DURATION_S,
    TORQUE_TIME_STEP_S,
    TORSO,
    VELOCITY_DURATION_S,
)
from vfi_drake.runs.campaign.world import World, get_world
from vfi_drake.runs.referee import Referee


def episode_seed(master: int, index: int) -> int:
    """The seed of episode ``index`` of a campaign with seed ``master`` (stable across runs)."""
    return int(np.random.SeedSequence([int(master), int(index)]).generate_state(1)[0])


def episode_mode(seed: int, mode: str) -> str:
    """The mode of an episode: ``mode`` itself, or for ``both`` a coin flip from the seed."""
    if mode in ("velocity", "torque"):
        return mode
    return "velocity" if np.random.default_rng([int(seed), 1]).random() < 0.5 else "torque"


def sample_gains(rng: np.random.Generator, mode: str, moving: bool = False) -> dict[str, Any]:
    """Random valid gains. η₁ ∈ [0.5, 5], η₂ = η₁²/4 · [0.1, 0.95].

    With a moving obstacle (``moving``) the same draws are mapped onto the gains whose slow root
    is at least ``MOVING_SLOW_ROOT``: η₁ ∈ [η₁_min, 5] and η₂/(η₁²/4) ∈ [f_min(η₁), 0.95], where
    slow root ≥ r ⟺ η₂ ≥ r(η₁ − r). The slow root is how fast eq. (6) lets a distance close: at
    0.1/s (η₁ = 0.5) a sphere coming at 0.2 m/s from 20 cm makes the robot flee at nearly the
    sphere's speed from the start, into its other rows, until the rows have no solution and the
    sphere closes in (docs/reliability.md). Such gains suit static obstacles (Lemma 1), not an
    obstacle that keeps coming; choosing gains fast enough for the obstacles is the user's part.
    """
    frac_lo, frac_hi = 0.1, ETA2_MAX_FRACTION
    eta1 = float(rng.uniform(0.5, 5.0))
    frac = float(rng.uniform(frac_lo, frac_hi))
    if moving:
        r = MOVING_SLOW_ROOT
        eta1_lo = r / (0.5 * (1.0 - np.sqrt(1.0 - frac_hi)))  # slow root r at η₂ = frac_hi·η₁²/4
        eta1 = eta1_lo + (eta1 - 0.5) / 4.5 * (5.0 - eta1_lo)
        f_lo = 4.0 * r * (eta1 - r) / eta1**2
        frac = f_lo + (frac - frac_lo) / (frac_hi - frac_lo) * (frac_hi - f_lo)
    eta2 = float(eta1**2 / 4.0 * frac)
    kp = float(rng.uniform(0.1, 2.0))
    kd = float(np.sqrt(4.0 * kp) * rng.uniform(1.05, 2.0))
    return dict(eta=float(rng.uniform(0.1, 1.5)), damping=float(rng.uniform(0.005, 0.1)),
                kp=kp, kd=kd, k=float(rng.uniform(5.0, 20.0)),
                vfi=dict(eta=float(rng.uniform(0.1, 2.0)), eta1=eta1, eta2=eta2))


def _unit(rng: np.random.Generator) -> np.ndarray:
    u = rng.normal(size=3)
    return u / np.linalg.norm(u)


def _point_cfg(key: str) -> dict:
    frame, p, _ = ROBOT_POINTS[key]
    return {"frame": frame, "p": list(p)}


def _scene_cfg() -> dict:
    return {"kind": "scene_collision", "name": "scene_collision", "influence_distance": SCENE_INFLUENCE_M,
            "d_safe": SCENE_D_SAFE_M, "exclude": [list(p) for p in get_world().rigid_pairs]}


def _envelope(phi_cone: float | None) -> list[dict]:
    """Joint limits and torso–forearm (the paper's), the table guard (hand, elbow, cup base and
    cup top above the table-top plane by their body radius — the cup's rim drops by r·sin φ when
    tilted; it covers the face-on-face case the scene rows miss, docs/collisions.md) and the
    ``scene_collision`` rows for every collision-geometry pair of the scene."""
    cup_drop = CUP_RADIUS * (np.sin(phi_cone) if phi_cone is not None else 1.0) + 0.003
    up = {"frame": "world", "normal": [0.0, 0.0, 1.0], "p": [0.0, 0.0, 0.0]}
    return [
        {"kind": "joint_limits", "name": "joint_limits"},
        {"kind": "torso_arm", "name": "torso_arm", "d_safe": 0.07},
        {"kind": "plane", "name": "table_guard_hand", "point": _point_cfg("l_hand"), "plane": up, "d_safe": 0.035},
        {"kind": "plane", "name": "table_guard_elbow", "point": _point_cfg("l_elbow"), "plane": up, "d_safe": 0.035},
        {"kind": "plane", "name": "table_guard_cup", "point": _point_cfg("cup_base"), "plane": up, "d_safe": float(cup_drop)},
        {"kind": "plane", "name": "table_guard_cup_top", "point": {"frame": "l_cup", "p": list(CUP_TOP)}, "plane": up,
         "d_safe": float(cup_drop)},
        _scene_cfg(),
    ]


def _sample_start(rng: np.random.Generator, world: World, base, phi_cone: float | None):
    """Controlled-joint start near the paper's pose, in limits, collision-free, inside the
    envelope; returns (q, attempts)."""
    idx = np.array([POPPY_JOINTS.index(j) for j in base.controlled_joints])
    q_nom = base.initial_q()
    # The torso moves the whole upper body (and the held right arm): perturb it less.
    scale = rng.uniform(0.05, 0.6) * np.where(np.isin(np.array(base.controlled_joints), TORSO), 0.3, 1.0)
    env = [convert(ConstraintConfig, c, "envelope") for c in _envelope(phi_cone)]
    referee = Referee(base.with_controller(constraints=env))
    scene = np.array([k == "scene_collision" for k in referee.kinds])
    margin = 0.02
    for attempt in range(1, MAX_START_ATTEMPTS + 1):
        q = q_nom.copy()
        q[idx] = np.clip(q_nom[idx] + rng.uniform(-1.0, 1.0, len(idx)) * scale, world.lo + margin, world.hi - margin)
        m = referee.constraint_margins(q)
        if np.any(m <= np.where(scene, SCENE_START_CLEARANCE_M, 0.0)) or world.collides(q):
            continue
        return q, attempt
    raise RuntimeError(f"no admissible start in {MAX_START_ATTEMPTS} attempts")


def sample_obstacles(rng: np.random.Generator, world: World, q0: np.ndarray) -> list[dict]:
    """1–4 planes/spheres/cylinders next to robot points (``ROBOT_POINTS``), each on the admissible
    side of q0: ``gap`` (the clearance beyond its safe distance at q0) 2 mm–15 cm, ``d_safe`` 0–3 cm,
    a sphere's or cylinder's radius 1–12 cm."""
    out: list[dict] = []
    for i in range(int(rng.integers(1, 5))):
        key = str(rng.choice(list(ROBOT_POINTS)))
        frame, p, body_r = ROBOT_POINTS[key]
        x0 = world.frame_point(q0, frame, p)
        kind = str(rng.choice(["plane", "sphere", "cylinder"]))
        gap = float(rng.uniform(0.002, 0.15))  # clearance beyond the safe distance at the start
        d_safe = float(rng.uniform(0.0, 0.03))
        u = _unit(rng)
        name = f"{kind}_{i}"
        if kind == "plane":
            # Normal u points toward the robot point: the plane lies d_safe + gap behind it.
            o = x0 - u * (d_safe + gap)
            out.append({"kind": "plane", "name": name, "point": _point_cfg(key),
                        "plane": {"frame": "world", "normal": u.tolist(), "p": o.tolist()}, "d_safe": d_safe})
            continue
        radius = float(rng.uniform(0.01, 0.12))
        point_radius = float(rng.uniform(0.0, body_r))
        reach = radius + point_radius + d_safe + gap
        if kind == "sphere":
            c = x0 + u * reach
            out.append({"kind": "sphere", "name": name, "point": _point_cfg(key),
                        "center": {"frame": "world", "p": c.tolist()}, "radius": radius,
                        "point_radius": point_radius, "d_safe": d_safe})
        else:
            axis = _unit(rng)
            perp = np.cross(axis, u)
            if np.linalg.norm(perp) < 1e-3:
                perp = np.cross(axis, _unit(rng))
            perp = np.cross(perp, axis)
            perp /= np.linalg.norm(perp)
            o = x0 + perp * reach
            out.append({"kind": "cylinder", "name": name, "point": _point_cfg(key),
                        "axis": {"frame": "world", "direction": axis.tolist(), "p": o.tolist()},
                        "radius": radius, "point_radius": point_radius, "d_safe": d_safe})
    return out


def sample_moving_sphere(rng: np.random.Generator, world: World, q0: np.ndarray, duration: float) -> list[dict]:
    """A moving sphere (kind ``moving_sphere``, as a one-element list) that starts at rest ``gap``
    (2–12 cm) beyond a robot point's safe distance, then — from ``t0`` (5–40 % of ``duration``)
    — moves straight toward where the point was at 0.03–0.2 m/s mean speed (its path takes at
    least 50 ms) and stops ``push`` (0–6 cm) past the point's safe boundary: the point must get
    out of the way by up to ``push``. Radius 2–8 cm, d_safe 0–2 cm. The path is a cubic with zero end velocities (PiecewisePolynomial), so the
    obstacle's velocity is continuous and it starts at rest (Lemma 1's premise holds at t = 0)."""
    key = str(rng.choice(list(ROBOT_POINTS)))
    frame, p, body_r = ROBOT_POINTS[key]
    x0 = world.frame_point(q0, frame, p)
    u = _unit(rng)
    radius = float(rng.uniform(0.02, 0.08))
    point_radius = float(rng.uniform(0.0, body_r))
    d_safe = float(rng.uniform(0.0, 0.02))
    gap = float(rng.uniform(0.02, 0.12))
    push = float(rng.uniform(0.0, 0.06))
    speed = float(rng.uniform(0.03, 0.2))  # mean speed; the cubic peaks at 1.5×
    safe = radius + point_radius + d_safe
    c0 = x0 + u * (safe + gap)
    c1 = x0 + u * (safe - push)
    t0 = float(rng.uniform(0.05, 0.4)) * duration
    t1 = t0 + max((gap + push) / speed, 0.05)
    return [{"kind": "moving_sphere", "name": "moving_sphere", "point": _point_cfg(key), "radius": radius,
             "point_radius": point_radius, "d_safe": d_safe,
             "trajectory": {"kind": "piecewise", "times": [t0, t1], "positions": [c0.tolist(), c1.tolist()],
                            "interpolation": "cubic"}}]


def _task(rng: np.random.Generator, world: World, base, q0: np.ndarray, obstacles: list[dict]) -> tuple[dict, str]:
    """A task and its label: table (the paper's), reachable, unreachable or behind_obstacle."""
    spheres = [o for o in obstacles if o["kind"] == "sphere"]
    r = rng.random()
    if r < 0.25:
        return ({"kind": "point_to_plane", "point": _point_cfg("cup_base"),
                 "plane": {"frame": "world", "normal": [0, 0, 1], "p": [0, 0, 0]},
                 "target_distance": float(rng.uniform(0.0, 0.2))}, "table")
    key = str(rng.choice(["l_hand", "cup_base"]))
    frame, p, _ = ROBOT_POINTS[key]
    if r < 0.45 and spheres:
        s = spheres[int(rng.integers(len(spheres)))]
        x0 = world.frame_point(q0, frame, p)
        c = np.asarray(s["center"]["p"])
        beyond = c + (c - x0) / np.linalg.norm(c - x0) * (s["radius"] + rng.uniform(0.02, 0.15))
        return ({"kind": "point_position", "point": _point_cfg(key), "target": beyond.tolist()}, "behind_obstacle")
    if r < 0.7:
        target = world.frame_point(q0, "l_shoulder", (0, 0, 0)) + _unit(rng) * rng.uniform(0.6, 2.0)
        return ({"kind": "point_position", "point": _point_cfg(key), "target": target.tolist()}, "unreachable")
    idx = np.array([POPPY_JOINTS.index(j) for j in base.controlled_joints])
    q = q0.copy()
    q[idx] = rng.uniform(world.lo, world.hi)
    return ({"kind": "point_position", "point": _point_cfg(key), "target": world.frame_point(q, frame, p).tolist()},
            "reachable")


def lemma1_velocity_scale(scenario, q0: np.ndarray, v0: np.ndarray) -> float:
    """The largest ``s`` for which the start ``(q0, s·v0)`` meets Lemma 1's premise
    ``η₁ D̃₀ ≥ 2|Ḋ₀|`` on every row (``inf`` if ``v0`` moves no row). ``Ḋ₀`` is linear in the
    velocity (obstacles start at rest), so ``s = min η₁ D̃₀ / (2|Ḋ₀(v0)|)``."""
    ctrl = make_controller("torque", make_controller_plant(scenario), scenario.controller,
                           scenario.controlled_joints, scenario)
    eta1 = scenario.controller.vfi.eta1
    scale = np.inf
    for blk in ctrl.rows_at(q0, v0):
        D_tilde = np.where(blk.keep_in, blk.D_safe - blk.D, blk.D - blk.D_safe)
        moving = np.abs(blk.rate) > 0.0
        if np.any(moving):
            scale = min(scale, float(np.min(eta1 * D_tilde[moving] / (2.0 * np.abs(blk.rate[moving])))))
    return scale


def make_episode(seed: int, mode: str, duration: float | None = None, solver: str | None = None) -> tuple[Any, dict]:
    """The randomized scenario of episode ``seed`` and its description (JSON-able); ``solver``
    replaces the base scenario's QP solver (``controller.qp.solver``), the draws unchanged."""
    world = get_world()
    mode = episode_mode(seed, mode)
    rng = np.random.default_rng([int(seed), 2])
    base = world.base[mode]
    phi = float(rng.uniform(0.1, 1.0)) if rng.random() < 0.6 else None
    q0, attempts = _sample_start(rng, world, base, phi)
    if phi is not None:
        # The cone starts satisfied: at least the start's tilt plus a random gap.
        world.plant.SetPositions(world.ctx, q0)  # the shared context must hold this start, not the last one
        tilt = float(np.arccos(np.clip(world.plant.GetFrameByName("l_cup").CalcPoseInWorld(world.ctx).rotation()
                                       .matrix()[2, 2], -1, 1)))
        phi = float(min(np.pi, max(phi, tilt + rng.uniform(0.002, 0.2))))
    cons = _envelope(phi)
    if phi is not None:
        cons.insert(0, {"kind": "cone", "name": "cup_cone", "line": {"frame": "l_cup", "direction": [0, 0, 1]},
                        "reference": {"frame": "world", "direction": [0, 0, 1]}, "phi_safe": phi})
    obstacles = sample_obstacles(rng, world, q0)
    task, task_label = _task(rng, world, base, q0, obstacles)
    dur = float(duration if duration is not None else (VELOCITY_DURATION_S if mode == "velocity" else TORQUE_DURATION_S))
    # Its own random stream: the rest of the episode does not depend on whether it gets one.
    mrng = np.random.default_rng([int(seed), 3])
    moving = sample_moving_sphere(mrng, world, q0, dur) if mrng.random() < MOVING_FRACTION else []
    data = to_dict(base)
    data.pop("hardware", None)
    data["name"] = f"campaign_{seed}"
    data["initial_positions"] = {j: float(q0[i]) for i, j in enumerate(POPPY_JOINTS)}
    data["duration"] = dur
    if mode == "torque":
        data["time_step"] = TORQUE_TIME_STEP_S
    ctrl = data["controller"]
    ctrl.update(sample_gains(rng, mode, moving=bool(moving)))
    ctrl["task"] = task
    ctrl["constraints"] = cons + obstacles + moving
    if solver is not None:
        ctrl["qp"] = dict(ctrl.get("qp") or {}, solver=solver)
    scenario = scenario_from_dict(data, f"campaign[{seed}]")
    v0 = np.zeros(len(POPPY_JOINTS))
    premise_scale = 1.0
    if mode == "torque" and rng.random() < MOVING_START_FRACTION:
        idx = [POPPY_JOINTS.index(j) for j in base.controlled_joints]
        v0[idx] = rng.uniform(-0.5, 0.5, len(idx))
        premise_scale = lemma1_velocity_scale(scenario, q0, v0)
        v0 *= min(1.0, PREMISE_SAFETY * premise_scale)
    info = {"seed": int(seed), "mode": mode, "task": task_label, "start_attempts": attempts,
            "obstacles": Counter(o["kind"] for o in obstacles + moving), "cone": phi is not None,
            "moving_obstacle": bool(moving),
            "initial_speed_rad_s": float(np.linalg.norm(v0)),
            # The drawn initial velocity over the largest one Lemma 1's premise allows (< 1:
            # it was scaled down to PREMISE_SAFETY times that).
            "initial_velocity_premise_scale": float(premise_scale)}
    return scenario, {"info": info, "v0": v0}


__all__ = ["episode_mode", "episode_seed", "lemma1_velocity_scale", "make_episode", "sample_gains", "sample_moving_sphere",
           "sample_obstacles"]
