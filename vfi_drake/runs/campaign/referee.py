"""The campaign's referee: each constraint's distance recomputed from joint positions, with no
VFI code involved (the controller's own numbers are not trusted to judge it)."""

from __future__ import annotations

from typing import Any

import numpy as np

from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.runs.campaign.params import SCENE_REFEREE_RANGE_M, TOL_M, TOL_RAD
from vfi_drake.runs.campaign.world import get_world


class Referee:
    """Recomputes each constraint's distance (m) or angle (rad) from joint positions (and the
    time, for moving obstacles), in numpy from the plant's frame poses — no VFI code involved.
    ``margins(q, t)`` is positive when safe.

    ``scene_collision``: SceneGraph's signed distance of every candidate geometry pair (a second
    SceneGraph model of the same scene), minimum over the pairs, minus ``d_safe``; the closest
    pair is kept in ``scene_closest``. ``moving_sphere``/``moving_plane``: the point's distance
    to the obstacle at its trajectory's position at ``t`` (``trajectory.position(t)``)."""

    def __init__(self, plant, constraints: list, controlled_joints: list[str], scene_oracle=None) -> None:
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
                self._scene[c.name] = (scene_oracle or get_world().scene)(c)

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


__all__ = ["Referee", "segment_line_distance"]
