"""Randomized safety campaign: many short closed-loop runs, each judged by independent referees.

Each *episode* is the cup-on-table scenario (:file:`diagrams/cup_on_table.yaml`, or its torque
variant) with, drawn from the episode's own seed:

- a random start inside the controlled joints' limits, perturbed from the paper's pose; half
  the torque episodes also start moving, with a random joint velocity scaled down, if need be,
  to ``PREMISE_SAFETY`` times the largest one Lemma 1's premise allows
  (:func:`lemma1_velocity_scale`);
- random VFI obstacles — world planes, spheres and cylinders (constraint kinds ``plane``,
  ``sphere``, ``cylinder``) placed near a robot point (hand, cup base or elbow) at a random gap —
  and, often, the cup cone with a random ``phi_safe``; obstacles are placed *after* the start is
  drawn, on the admissible side of it, so every episode starts outside every unsafe set;
- in a fraction (``MOVING_FRACTION``) of the episodes a *moving* sphere (kind ``moving_sphere``)
  that starts at rest near a robot point and later moves toward it, stopping up to 6 cm past
  the point's safe boundary (the point has to get out of the way);
- a random task: the paper's cup-to-table distance, or a hand/cup position target that is
  reachable, unreachable (far away) or behind a sphere obstacle;
- random but valid gains (η, η₁/η₂ with η₁² > 4η₂, kp/kd with kd² > 4kp, eq. 3's k); with a
  moving sphere, η₁/η₂ whose slow root is at least ``MOVING_SLOW_ROOT`` (:func:`_gains`).

Every episode keeps a fixed *safety envelope* too: joint limits (Sec. V), the torso–forearm
constraint (eq. 13), a "table guard" plane keeping the hand, elbow and cup above the table top,
and a ``scene_collision`` constraint (SceneGraph signed distances of every non-filtered
collision-geometry pair, robot–robot and robot–table, within ``SCENE_INFLUENCE_M``, kept at
``SCENE_D_SAFE_M``). Pairs no controlled joint moves relative to each other (the held right arm
vs the chest or head) have a constant distance and are left out of the controller's rows.

Referees, independent of what the controller computed:

1. SceneGraph penetration (the station's ``collisions`` port) at every control step;
2. each constraint's distance recomputed from the logged joint positions (and time): numpy from
   the plant's frame poses (segment–line distance for the torso–forearm pair, the plain joint
   positions for limits, the trajectory's position at the logged time for moving spheres) and,
   for ``scene_collision``, SceneGraph's signed distance of *every* candidate pair (a separate
   model). A violation is a margin below −1 mm (−1e-3 rad for angles).

Episodes whose initial state breaks Lemma 1's premise (``η₁ D̃₀ ≥ 2|Ḋ₀|`` false for some row,
or ``D̃₀ ≤ 0``) are *outside the guarantee*: they are run and reported with their outcome, but
counted separately from the violations of the episodes the theory covers.

Starts that collide (SceneGraph) or violate the envelope are rejected and redrawn. The velocity
episodes run at the scenario's 50 Hz; torque episodes use a 2 ms step (500 Hz, not the paper's
1 kHz) to keep the campaign to minutes — the controller and plant both run at that rate.

Parallel workers (``spawn``) each build their own Drake objects; every episode's seed is derived
from the master seed and its index, so ``--replay SEED`` reruns it exactly (with Meshcat, writing
an HTML recording).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import sys
import time
import traceback
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

TOL_M = 1e-3
TOL_RAD = 1e-3
VELOCITY_DURATION_S = 5.0
TORQUE_DURATION_S = 2.0
TORQUE_TIME_STEP_S = 0.002
MAX_START_ATTEMPTS = 200
#: Points on the robot that obstacles are placed around: (frame, p in frame, body radius).
ROBOT_POINTS = {
    "l_hand": ("l_hand", (0.0, 0.0, 0.0), 0.03),
    "cup_base": ("l_cup", (0.0, 0.0, -0.05), 0.025),
    "l_elbow": ("l_elbow", (0.0, 0.0, 0.0), 0.03),
}
CUP_RADIUS = 0.025
TORSO = ("abs_y", "abs_x", "abs_z", "bust_y", "bust_x")
CUP_TOP = (0.0, 0.0, 0.03)  # in l_cup: base at −0.05, 0.08 m long
#: The envelope's scene-collision constraint: every non-filtered collision-geometry pair
#: (robot–robot, robot–table) within SCENE_INFLUENCE_M gets a VFI row keeping SCENE_D_SAFE_M.
#: At the paper's pose the closest pairs (chest–right upper arm, head–right shoulder, both held
#: fixed relative to each other) are 10.5 mm apart, so d_safe must stay below that.
SCENE_INFLUENCE_M = 0.05
SCENE_D_SAFE_M = 0.005
#: Starts must clear every scene pair by d_safe plus this much.
SCENE_START_CLEARANCE_M = 0.002
#: The referee measures scene distances up to this range (beyond: reported as this range).
SCENE_REFEREE_RANGE_M = 0.2
#: Fraction of episodes that get a moving sphere (constraint kind ``moving_sphere``).
MOVING_FRACTION = 0.35
#: Constraint kinds of moving obstacles: outside Lemma 1, judged and reported on their own.
MOVING_KINDS = ("moving_sphere", "moving_plane")
#: A moving torque start is scaled to at most this fraction of the largest initial velocity
#: meeting Lemma 1's premise on every row (its bound ``η₁ D̃₀ ≥ 2|Ḋ₀|`` is then met with room).
PREMISE_SAFETY = 0.9
#: Episodes with a moving obstacle draw second-order gains whose slow root (the slowest decay
#: rate ``(η₁ − √(η₁² − 4η₂))/2`` eq. 6 allows) is at least this (1/s); see :func:`_gains`.
MOVING_SLOW_ROOT = 1.0
#: Largest ``η₂ / (η₁²/4)`` drawn (η₁² > 4η₂ with room).
ETA2_MAX_FRACTION = 0.95


# --------------------------------------------------------------------------- seeds


def episode_seed(master: int, index: int) -> int:
    """The seed of episode ``index`` of a campaign with seed ``master`` (stable across runs)."""
    return int(np.random.SeedSequence([int(master), int(index)]).generate_state(1)[0])


def episode_mode(seed: int, mode: str) -> str:
    """The mode of an episode: ``mode`` itself, or for ``both`` a coin flip from the seed."""
    if mode in ("velocity", "torque"):
        return mode
    return "velocity" if np.random.default_rng([int(seed), 1]).random() < 0.5 else "torque"


# --------------------------------------------------------------------------- worker state


class _World:
    """Per-process Drake objects: the base scenarios, a controller plant for sampling and the
    referee, and a SceneGraph diagram to reject colliding starts."""

    def __init__(self) -> None:
        from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
        from pydrake.systems.framework import DiagramBuilder

        from vfi_drake.robot.model import joint_limits
        from vfi_drake.robot.scenario import load_scenario
        from vfi_drake.robot.scene import add_scene, make_controller_plant

        self.base = {"velocity": load_scenario("cup_on_table"), "torque": load_scenario("cup_on_table_torque")}
        base = self.base["velocity"]
        self.plant = make_controller_plant(base)
        self.ctx = self.plant.CreateDefaultContext()
        self.lo, self.hi = joint_limits(self.plant, base.controlled_joints)
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        add_scene(plant, base)
        plant.Finalize()
        self._cplant, self._sg = plant, scene_graph
        self._cdiagram = builder.Build()
        self._cctx = self._cdiagram.CreateDefaultContext()
        self._scene: dict[tuple, Any] = {}

        self.rigid_pairs = self._rigid_pairs(base.controlled_joints)

    def scene(self, cfg):
        """The referee's distance oracle for a ``scene_collision`` config (cached): a built
        constraint over *every* candidate geometry pair — ``exclude`` and ``bodies`` dropped."""
        import dataclasses

        key = (cfg.influence_distance, cfg.d_safe)
        if key not in self._scene:
            full = dataclasses.replace(cfg, exclude=[], bodies=None, tunnelling_check="off")
            self._scene[key] = full.build(self.plant, scenario=self.base["velocity"])
        return self._scene[key]

    def _rigid_pairs(self, controlled_joints: list[str]) -> list[list[str]]:
        """Body pairs whose relative pose no controlled joint changes (e.g. the chest and the held
        right arm): their distance is constant, so their rows would be ``0·u ≤ η D̃`` — dropped
        from the controller's scene rows (the referee still measures them)."""
        from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig

        plant = self.plant
        parent = list(range(plant.num_bodies()))

        def find(i: int) -> int:
            while parent[i] != i:
                i = parent[i]
            return i

        for ji in plant.GetJointIndices():
            j = plant.get_joint(ji)
            if j.name() not in controlled_joints:
                parent[find(int(j.parent_body().index()))] = find(int(j.child_body().index()))
        oracle = SceneCollisionConstraintConfig(tunnelling_check="off").build(plant, scenario=self.base["velocity"])
        index = {plant.get_body(i).name(): int(i) for i in (plant.GetBodyByName(a).index() for p in oracle.body_pairs
                                                             for a in p)}
        return sorted([a, b] for a, b in set(oracle.body_pairs) if find(index[a]) == find(index[b]))

    def collides(self, q: np.ndarray) -> bool:
        pctx = self._cplant.GetMyMutableContextFromRoot(self._cctx)
        self._cplant.SetPositions(pctx, q)
        sgctx = self._sg.GetMyContextFromRoot(self._cctx)
        return bool(self._sg.get_query_output_port().Eval(sgctx).HasCollisions())

    def geometry_centre(self, body: str) -> list[float]:
        """Centre of ``body``'s (first) collision geometry, in the body frame."""
        from pydrake.geometry import Role

        inspector = self._sg.model_inspector()
        frame_id = self._cplant.GetBodyFrameIdOrThrow(self._cplant.GetBodyByName(body).index())
        gid = inspector.GetGeometries(frame_id, Role.kProximity)[0]
        return [float(x) for x in inspector.GetPoseInFrame(gid).translation()]

    def frame_point(self, q: np.ndarray, frame: str, p=(0.0, 0.0, 0.0)) -> np.ndarray:
        self.plant.SetPositions(self.ctx, q)
        X = self.plant.GetFrameByName(frame).CalcPoseInWorld(self.ctx) if frame != "world" else None
        return np.asarray(p, float) if X is None else X.multiply(np.asarray(p, float))


_WORLD: _World | None = None


def _world() -> _World:
    global _WORLD
    if _WORLD is None:
        _WORLD = _World()
    return _WORLD


# --------------------------------------------------------------------------- referee


class Referee:
    """Recomputes each constraint's distance (m) or angle (rad) from joint positions (and the
    time, for moving obstacles), in numpy from the plant's frame poses — no VFI code involved.
    ``margins(q, t)`` is positive when safe.

    ``scene_collision``: SceneGraph's signed distance of every candidate geometry pair (a second
    SceneGraph model of the same scene), minimum over the pairs, minus ``d_safe``; the closest
    pair is kept in ``scene_closest``. ``moving_sphere``/``moving_plane``: the point's distance
    to the obstacle at its trajectory's position at ``t`` (``trajectory.position(t)``)."""

    def __init__(self, plant, constraints: list, controlled_joints: list[str], scene_oracle=None) -> None:
        from vfi_drake.robot.model import POPPY_JOINTS, joint_limits

        self.plant = plant
        self.ctx = plant.CreateDefaultContext()
        self.constraints = constraints
        self.kinds = [c.kind for c in constraints]
        self.names = [c.name for c in constraints]
        self.angle = [c.kind in ("cone", "joint_limits", "joint_bounds") for c in constraints]
        self._joints: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._scene: dict[str, Any] = {}
        self.scene_closest: dict[str, tuple[float, str]] = {}
        for c in constraints:
            if c.kind in ("joint_limits", "joint_bounds"):
                names = list(c.joints) if c.joints is not None else list(controlled_joints)
                lo, hi = joint_limits(plant, names)
                idx = np.array([POPPY_JOINTS.index(j) for j in names])
                self._joints[c.name] = (idx, lo + c.margin, hi - c.margin)
            if c.kind == "scene_collision":
                self._scene[c.name] = (scene_oracle or _world().scene)(c)

    def _X(self, frame: str):
        return self.plant.GetFrameByName(frame).CalcPoseInWorld(self.ctx) if frame != "world" else None

    def _point(self, cfg) -> np.ndarray:
        X = self._X(cfg.frame)
        p = np.asarray(cfg.p, float)
        return p if X is None else X.multiply(p)

    def _line(self, cfg) -> tuple[np.ndarray, np.ndarray]:
        X = self._X(cfg.frame)
        d = np.asarray(cfg.direction, float)
        d = d / np.linalg.norm(d)
        p = np.asarray(cfg.p, float)
        if X is None:
            return p, d
        return X.multiply(p), X.rotation().multiply(d)

    def margins(self, q: np.ndarray, t: float = 0.0) -> np.ndarray:
        self.plant.SetPositions(self.ctx, q)
        return np.array([self._margin(c, q, t) for c in self.constraints])

    def _margin(self, c, q: np.ndarray, t: float) -> float:
        sign = -1.0 if getattr(c, "side", "keep_out") == "keep_in" else 1.0
        if c.kind == "plane":
            o, n = self._plane(c.plane)
            return sign * (float(n @ (self._point(c.point) - o)) - c.d_safe)
        if c.kind == "sphere":
            dist = float(np.linalg.norm(self._point(c.point) - self._point(c.center)))
            return self._radial(dist, c)
        if c.kind == "cylinder":
            o, d = self._line(c.axis)
            dist = float(np.linalg.norm(np.cross(self._point(c.point) - o, d)))
            return self._radial(dist, c)
        if c.kind == "cone":
            _, a = self._line(c.line)
            _, b = self._line(c.reference)
            return c.phi_safe - float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
        if c.kind in ("joint_limits", "joint_bounds"):
            idx, lo, hi = self._joints[c.name]
            return float(np.min(np.minimum(q[idx] - lo, hi - q[idx])))
        if c.kind == "torso_arm":
            o, d = self._line(c.torso_line)
            return segment_line_distance(self._point(c.elbow), self._point(c.hand), o, d) - c.d_safe
        if c.kind == "scene_collision":
            oracle = self._scene[c.name]
            d = oracle.distances(q, SCENE_REFEREE_RANGE_M)
            i = int(np.argmin(d))
            dmin = float(min(d[i], SCENE_REFEREE_RANGE_M))
            pair = "|".join(oracle.body_pairs[i]) if np.isfinite(d[i]) else ""
            if c.name not in self.scene_closest or dmin < self.scene_closest[c.name][0]:
                self.scene_closest[c.name] = (dmin, pair)
            return dmin - c.d_safe
        if c.kind == "moving_sphere":
            dist = float(np.linalg.norm(self._point(c.point) - c.trajectory.position(t)))
            return dist - (c.radius + c.point_radius + c.d_safe)
        if c.kind == "moving_plane":
            n = np.asarray(c.normal, float) / np.linalg.norm(c.normal)
            return float(n @ (self._point(c.point) - c.trajectory.position(t))) - c.d_safe
        raise ValueError(f"referee: constraint kind {c.kind!r} is not supported")

    def _plane(self, cfg) -> tuple[np.ndarray, np.ndarray]:
        X = self._X(cfg.frame)
        n = np.asarray(cfg.normal, float)
        n = n / np.linalg.norm(n)
        p = np.asarray(cfg.p, float)
        return (p, n) if X is None else (X.multiply(p), X.rotation().multiply(n))

    @staticmethod
    def _radial(dist: float, c) -> float:
        if c.side == "keep_out":
            return dist - (c.radius + c.point_radius + c.d_safe)
        return (c.radius - c.point_radius - c.d_safe) - dist

    def tolerance(self) -> np.ndarray:
        return np.array([TOL_RAD if a else TOL_M for a in self.angle])


def segment_line_distance(a: np.ndarray, b: np.ndarray, o: np.ndarray, d: np.ndarray) -> float:
    """Distance from segment [a, b] to the infinite line through ``o`` along unit ``d``."""
    P = np.eye(3) - np.outer(d, d)
    wa, wab = P @ (a - o), P @ (b - a)
    den = float(wab @ wab)
    s = 0.0 if den < 1e-15 else float(np.clip(-(wa @ wab) / den, 0.0, 1.0))
    return float(np.linalg.norm(wa + s * wab))


# --------------------------------------------------------------------------- episode sampling


def _gains(rng: np.random.Generator, mode: str, moving: bool = False) -> dict[str, Any]:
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
            "d_safe": SCENE_D_SAFE_M, "exclude": [list(p) for p in _world().rigid_pairs]}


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


def _sample_start(rng: np.random.Generator, world: _World, base, phi_cone: float | None):
    """Controlled-joint start near the paper's pose, in limits, collision-free, inside the
    envelope; returns (q, attempts)."""
    from vfi_drake.core.config import convert
    from vfi_drake.constraints.base import ConstraintConfig
    from vfi_drake.robot.model import POPPY_JOINTS

    idx = np.array([POPPY_JOINTS.index(j) for j in base.controlled_joints])
    q_nom = base.initial_q()
    # The torso moves the whole upper body (and the held right arm): perturb it less.
    scale = rng.uniform(0.05, 0.6) * np.where(np.isin(np.array(base.controlled_joints), TORSO), 0.3, 1.0)
    env = [convert(ConstraintConfig, c, "envelope") for c in _envelope(phi_cone)]
    referee = Referee(world.plant, env, base.controlled_joints)
    scene = np.array([k == "scene_collision" for k in referee.kinds])
    margin = 0.02
    for attempt in range(1, MAX_START_ATTEMPTS + 1):
        q = q_nom.copy()
        q[idx] = np.clip(q_nom[idx] + rng.uniform(-1.0, 1.0, len(idx)) * scale, world.lo + margin, world.hi - margin)
        m = referee.margins(q)
        if np.any(m <= np.where(scene, SCENE_START_CLEARANCE_M, 0.0)) or world.collides(q):
            continue
        return q, attempt
    raise RuntimeError(f"no admissible start in {MAX_START_ATTEMPTS} attempts")


def _obstacles(rng: np.random.Generator, world: _World, q0: np.ndarray) -> list[dict]:
    """1–4 planes/spheres/cylinders next to robot points, each on the admissible side of q0."""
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


def _moving_obstacles(rng: np.random.Generator, world: _World, q0: np.ndarray, duration: float) -> list[dict]:
    """A moving sphere (kind ``moving_sphere``) that starts at rest ``gap`` beyond a robot
    point's safe distance, then — from ``t0`` — moves straight toward where the point was and
    stops ``push`` past the point's safe boundary: the point must get out of the way by up to
    ``push``. The path is a cubic with zero end velocities (PiecewisePolynomial), so the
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


def _task(rng: np.random.Generator, world: _World, base, q0: np.ndarray, obstacles: list[dict]) -> tuple[dict, str]:
    """A task and its label: table (the paper's), reachable, unreachable or behind_obstacle."""
    from vfi_drake.robot.model import POPPY_JOINTS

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
    from vfi_drake.control.controllers import make_controller
    from vfi_drake.robot.scene import make_controller_plant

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


def make_episode(seed: int, mode: str, duration: float | None = None) -> tuple[Any, dict]:
    """The randomized scenario of episode ``seed`` and its description (JSON-able)."""
    from vfi_drake.core.config import to_dict
    from vfi_drake.robot.model import POPPY_JOINTS
    from vfi_drake.robot.scenario import scenario_from_dict

    world = _world()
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
    obstacles = _obstacles(rng, world, q0)
    task, task_label = _task(rng, world, base, q0, obstacles)
    dur = float(duration if duration is not None else (VELOCITY_DURATION_S if mode == "velocity" else TORQUE_DURATION_S))
    # Its own random stream: the rest of the episode does not depend on whether it gets one.
    mrng = np.random.default_rng([int(seed), 3])
    moving = _moving_obstacles(mrng, world, q0, dur) if mrng.random() < MOVING_FRACTION else []
    data = to_dict(base)
    data.pop("hardware", None)
    data["name"] = f"campaign_{seed}"
    data["initial_positions"] = {j: float(q0[i]) for i, j in enumerate(POPPY_JOINTS)}
    data["duration"] = dur
    if mode == "torque":
        data["time_step"] = TORQUE_TIME_STEP_S
    ctrl = data["controller"]
    ctrl.update(_gains(rng, mode, moving=bool(moving)))
    ctrl["task"] = task
    ctrl["constraints"] = cons + obstacles + moving
    scenario = scenario_from_dict(data, f"campaign[{seed}]")
    v0 = np.zeros(len(POPPY_JOINTS))
    premise_scale = 1.0
    if mode == "torque" and rng.random() < 0.5:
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


# --------------------------------------------------------------------------- running one episode


def run_episode(seed: int, mode: str, duration: float | None = None, html: Path | None = None) -> dict:
    """Simulate episode ``seed`` and score it; never raises (a crash is reported as such)."""
    try:
        return _run_episode(seed, mode, duration, html)
    except Exception:  # noqa: BLE001 - the campaign's job is to report crashes, not to stop
        return {"seed": int(seed), "mode": episode_mode(seed, mode), "crash": traceback.format_exc()}


def _run_episode(seed: int, mode: str, duration: float | None, html: Path | None) -> dict:
    from vfi_drake.runs.closed_loop import run_closed_loop

    scenario, extra = make_episode(seed, mode, duration)
    info = extra["info"]
    loop, wall = run_closed_loop(scenario, html=html, initial_velocity=extra["v0"])
    return _score(scenario, loop, info, wall)


def _score(scenario, loop, info: dict, wall: float) -> dict:
    from vfi_drake.robot.model import POPPY_JOINTS

    rows = loop.logger.rows
    n = len(POPPY_JOINTS)
    referee = Referee(_world().plant, scenario.controller.constraints, scenario.controlled_joints)
    margins = np.array([referee.margins(r[1][:n], r[0]) for r in rows])  # (steps, constraints)
    tol = referee.tolerance()
    worst = margins.min(axis=0)
    # Moving obstacles are beyond Lemma 1 (a static-obstacle result: an obstacle that keeps
    # coming can corner the arm, and the rows then have no solution); their violations are
    # reported apart from those of the constraints the guarantee covers.
    violated_all = [j for j in np.flatnonzero(worst < -tol)]
    violated = [referee.names[j] for j in violated_all if referee.kinds[j] not in MOVING_KINDS]
    moving_violated = [referee.names[j] for j in violated_all if referee.kinds[j] in MOVING_KINDS]
    first_bad = {referee.names[j]: float(rows[int(np.argmax(margins[:, j] < -tol[j]))][0])
                 for j in np.flatnonzero(worst < -tol)}
    collisions = [(r[0], p) for r in rows for p in r[3]]
    diags = [r[4] for r in rows]
    status = Counter(int(d.status) for d in diags)
    fb = [d for d in diags if d.fallback]
    unsat = Counter(u.split("[")[0].split(":")[0] for d in fb for u in d.unsatisfied)
    lemma1 = diags[0].lemma1 if diags else {}
    first_margin = margins[0] if len(margins) else np.zeros(len(referee.names))
    fb_cmd = max((float(np.max(np.abs(d.command))) for d in fb), default=0.0)
    failing = sorted(k for k, v in lemma1.items() if not v)
    start_ok = bool(np.all(first_margin > 0.0))
    scene = referee.scene_closest.get("scene_collision", (None, ""))
    out = dict(info)
    out.update({
        "obstacles": dict(info["obstacles"]),
        "steps": len(rows),
        "sim_wall_s": wall,
        "step_time_median_ms": float(np.median([d.step_time_s for d in diags]) * 1e3) if diags else None,
        "violations": violated,
        "moving_obstacle_violations": moving_violated,
        "first_violation_s": first_bad,
        "worst_margin": {nm: float(m) for nm, m in zip(referee.names, worst)},
        "margin_by_kind": _by_kind(referee.kinds, worst),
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


def _by_kind(kinds: list[str], worst: np.ndarray) -> dict[str, float]:
    out: dict[str, float] = {}
    for k, m in zip(kinds, worst):
        out[k] = min(out.get(k, np.inf), float(m))
    return out


def _run_spec(spec: tuple[int, str, float | None]) -> dict:
    return run_episode(*spec)


def _quiet_drake() -> None:
    """Drake's INFO lines (e.g. a Clarabel retry reporting a numerical error before the
    controller falls back) would break the progress line; the report counts those steps."""
    import logging

    logging.getLogger("drake").setLevel(logging.WARNING)


# --------------------------------------------------------------------------- campaign


def run_campaign(episodes: int, mode: str, seed: int, workers: int, out_dir: str | Path,
                 progress: bool = True, duration: float | None = None) -> dict:
    """Run ``episodes`` randomized episodes (``mode`` velocity | torque | both — both draws each
    episode's mode from its seed) on ``workers`` processes; write and return the JSON report."""
    if mode not in ("velocity", "torque", "both"):
        raise ValueError(f"mode = {mode!r}: must be 'velocity', 'torque' or 'both'")
    if episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: must be >= 1")
    if workers < 1:
        raise ValueError(f"workers = {workers!r}: must be >= 1")
    if duration is not None and not duration > 0:
        raise ValueError(f"duration = {duration!r}: must be > 0")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    specs = [(episode_seed(seed, i), mode, duration) for i in range(episodes)]
    start = time.perf_counter()
    results: list[dict] = []
    if workers == 1:
        _quiet_drake()
        iterator = map(_run_spec, specs)
        pool = None
    else:
        # spawn: every worker imports Drake afresh and builds its own plants and diagrams.
        pool = mp.get_context("spawn").Pool(workers, initializer=_quiet_drake)
        iterator = pool.imap_unordered(_run_spec, specs)
    try:
        for r in iterator:
            results.append(r)
            if progress:
                _show(results, episodes, time.perf_counter() - start)
    except BaseException:
        if pool is not None:  # Ctrl-C: stop the workers now rather than finish the queue
            pool.terminate()
            pool.join()
        raise
    if pool is not None:
        pool.close()
        pool.join()
    if progress:
        sys.stderr.write("\n")
    report = _report(results, dict(episodes=episodes, mode=mode, seed=seed, workers=workers, duration=duration),
                     time.perf_counter() - start)
    (out / "campaign.json").write_text(json.dumps(report, indent=2, ensure_ascii=False))
    return report


def _show(results: list[dict], total: int, elapsed: float) -> None:
    crashes = sum(1 for r in results if "crash" in r)
    viol = sum(1 for r in results if r.get("violations") and r.get("within_guarantee"))
    pen = sum(1 for r in results if r.get("penetrations") and r.get("within_guarantee"))
    out = sum(1 for r in results if "crash" not in r and not r.get("within_guarantee"))
    moving = sum(1 for r in results if r.get("moving_obstacle_violations"))
    bar = "#" * int(30 * len(results) / total)
    sys.stderr.write(f"\rcampaign [{bar:30s}] {len(results)}/{total}  violations {viol}  penetrations {pen}  "
                     f"outside guarantee {out}  moving-obstacle violations {moving}  crashes {crashes}  "
                     f"{elapsed:6.1f} s")
    sys.stderr.flush()


def _machine() -> dict:
    import os
    import platform

    cpu = platform.processor()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    out = {"cpu": cpu, "cpus": os.cpu_count(), "python": platform.python_version(), "system": platform.system()}
    try:  # which code ran: the commit and the files modified on top of it (read-only git queries)
        import subprocess

        here = Path(__file__).resolve().parent
        run = lambda *a: subprocess.run(["git", *a], cwd=here, capture_output=True, text=True, timeout=10).stdout  # noqa: E731
        out["git_commit"] = run("rev-parse", "--short", "HEAD").strip() or None
        out["git_modified"] = [ln[3:] for ln in run("status", "--porcelain", "--untracked-files=no").splitlines() if ln]
    except (OSError, ValueError, subprocess.SubprocessError):
        out["git_commit"] = None  # not a git checkout, or git missing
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
                      if k not in MOVING_KINDS and m < -(TOL_RAD if k in _ANGLE_KINDS else TOL_M)})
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


_ANGLE_KINDS = ("cone", "joint_limits", "joint_bounds")


def _report(results: list[dict], params: dict, wall: float) -> dict:
    results = sorted(results, key=lambda r: r["seed"])
    ok = [r for r in results if "crash" not in r]
    inside = [r for r in ok if r["within_guarantee"]]
    outside = [r for r in ok if not r["within_guarantee"]]
    dur = f" --duration {params['duration']}" if params["duration"] is not None else ""

    def replay(r):
        return f"vfi-drake campaign --mode {params['mode']}{dur} --replay {r['seed']}"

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


def _fmt_margins(m: dict) -> str:
    return ", ".join(f"{k} {v * 1e3:.2f}" + (" mrad" if k in _ANGLE_KINDS else " mm") for k, v in sorted(m.items()))


def _summary_lines(report: dict) -> list[str]:
    q = report["qp_failures"]
    w, o = report["within_guarantee"], report["outside_guarantee"]
    mv = report["moving_obstacles"]
    return [
        f"episodes {report['episodes']} {report['episodes_by_mode']} in {report['wall_time_s']:.1f} s, "
        f"crashes {report['crashes']}",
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


def main(args: argparse.Namespace) -> int:
    """CLI entry (``vfi-drake campaign``): returns 0 when nothing was violated and nothing crashed."""
    out = Path(getattr(args, "out", "vfi-results/campaign"))
    mode = getattr(args, "mode", "both")
    duration = getattr(args, "duration", None)
    replay = getattr(args, "replay", None)
    if replay is not None:
        out.mkdir(parents=True, exist_ok=True)
        html = out / f"episode_{replay}.html"
        result = run_episode(int(replay), mode, duration, html=html)
        (out / f"episode_{replay}.json").write_text(json.dumps(result, indent=2, ensure_ascii=False))
        if "crash" in result:
            print(result["crash"], file=sys.stderr)
            return 1
        print(f"episode {replay} ({result['mode']}, {'within' if result['within_guarantee'] else 'outside'} the "
              f"guarantee): violations {result['violations'] or 'none'}, penetrations {result['penetrations']}, "
              f"fallback steps {result['fallback_steps']}; wrote {html}")
        return 0 if not result["violations"] and not result["penetrations"] else 1
    report = run_campaign(int(args.episodes), mode, int(args.seed), int(args.workers), out,
                          progress=True, duration=duration)
    for line in _summary_lines(report):
        print(line)
    print(f"report: {out / 'campaign.json'}")
    bad = report["episodes_with_violations"] or report["episodes_with_penetrations"] or report["crashes"]
    return 1 if bad else 0


__all__ = ["run_campaign", "run_episode", "make_episode", "episode_seed", "episode_mode", "Referee",
           "segment_line_distance", "main"]
