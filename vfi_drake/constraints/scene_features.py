"""Feature rows of the scene-collision kind: the smooth pieces of a pair's non-smooth distance
(:mod:`vfi_drake.core.shape_features`), as row terms of :mod:`vfi_drake.constraints.scene_collision`.

SceneGraph reports one witness pair per geometry pair — the current minimum of the pair's
feature distances. Where that minimum switches feature (a box edge rocking on a face, a
cylinder's rims alternating against a wall) a row on the single witness lets the next feature
dip below ``d_safe`` in every control period. :class:`FeatureRows` evaluates the features of the
pairs close to ``d_safe`` so that the closest ones get rows of their own: Jacobian
``n̂ᵀ(J_pA − J_pB)`` of the feature points (fixed in their bodies), drift by a finite difference
of the feature rate along ``h v`` (each feature is C¹ with a Lipschitz gradient, so it is bounded).
Each pair's features come from candidates kept between steps (:mod:`vfi_drake.core.shape_cache`,
exact while a bound on the shapes' relative motion holds), evaluated at ``q`` and at the shifted
state in one batch (:mod:`vfi_drake.core.shape_batch`); the shifted state's body poses and twists
are read on a context of their own, so the scene model and its kinematics stay at ``(q, v)``.
"""

from __future__ import annotations

import math

import numpy as np
from vfi_drake.core.shape_batch import warm_up as warm_up_features
from vfi_drake.core.shape_cache import FeatureCache
from vfi_drake.core.shape_features import ConvexCore, pair_features

# SceneGraph's box/capsule distances can exceed the exact value by this much (tests/test_shape_features.py).
SCENEGRAPH_TOLERANCE = 1e-4


class FeatureRows:
    """The features of the ``featured`` slots (slot → geometry ids ``(g_A, g_B)``) of a scene
    model: ``bodies`` maps each geometry to its body, ``cores`` to its
    :class:`~vfi_drake.core.shape_features.ConvexCore` and ``X_BG`` to its 4×4 pose in the body.

    ``kinematics`` is the scene constraint's
    :class:`~vfi_drake.constraints.scene_geometry.SceneKinematics` (body poses, point Jacobians
    and velocities); ``set_state(q, v)`` sets the scene model."""

    def __init__(self, kinematics, featured: dict, bodies: dict, cores: dict, X_BG: dict, set_state) -> None:
        self.kinematics = kinematics
        self.featured = featured
        self.bodies, self.cores, self.X_BG = bodies, cores, X_BG
        self.set_state = set_state
        self._slot_of = kinematics.slot
        #: Candidate features per slot (:mod:`vfi_drake.core.shape_cache`), kept between calls.
        self.cache = FeatureCache()
        self.last_shifted: dict = {}
        self._labels: dict = {}
        #: Per featured slot, its bodies' plant indices (A, B): read once, not per feature and step.
        self._body_index = {i: (int(bodies[ga].index()), int(bodies[gb].index())) for i, (ga, gb) in featured.items()}
        #: Per featured slot, its bodies' kinematics slots (A, B), likewise.
        self._kin_slots = {i: (kinematics.slot(bodies[ga]), kinematics.slot(bodies[gb])) for i, (ga, gb) in featured.items()}
        if featured:
            warm_up_features()  # the feature kernel compiled (or loaded from numba's cache) here, not in a step

    def _unique_bodies(self, pairs) -> dict:
        """The bodies of ``(slot, side)`` entries, each once, in first-seen order, by body index."""
        out = {}
        for i, side in pairs:
            b = self._body_index[i][side]
            if b not in out:
                out[b] = self.bodies[self.featured[i][side]]
        return out

    def features(self, slots, max_distance: float, count: int | None = None,
                 pair_distance: dict | None = None, ids: dict | None = None, poses: dict | None = None,
                 shifted_poses: dict | None = None) -> list[tuple]:
        """Feature distances of the featured ``slots`` at the current state, closest first:
        ``(d, n, p_A, p_B, body_A, body_B, key, features, j, slot_A, slot_B)`` in world
        coordinates, ``key = (slot, id)``, ``j`` the feature's index in ``features`` and
        ``slot_A``, ``slot_B`` the bodies' kinematics slots.

        With ``count`` and ``pair_distance`` (SceneGraph's distance per slot, a lower bound of
        its features up to SceneGraph's tolerance), pairs are visited closest first and the
        search stops once ``count`` features are closer than every pair not yet visited. With
        ``ids`` (per slot), only those features are evaluated. ``poses`` (body index → 4×4, from
        ``kinematics.body_motion``) replace the kinematics cache's. A finite ``max_distance``
        without ``ids`` searches from the candidates of :attr:`cache`
        (:mod:`vfi_drake.core.shape_cache`); ``shifted_poses`` (body index → 4×4, a second
        state) then also fill :attr:`last_shifted`: per visited slot, its candidates' features at
        the second state (any distance), from the same evaluation."""
        out = []
        for d_j, i, j, f in self._closest(slots, max_distance, count, pair_distance, ids, poses, shifted_poses):
            ga, gb = self.featured[i]
            sA, sB = self._kin_slots[i]
            out.append((d_j, f.n[j], f.p_A[j], f.p_B[j], self.bodies[ga], self.bodies[gb], (i, int(f.ids[j])), f, j,
                        sA, sB))
        return out

    def _closest(self, slots, max_distance: float, count: int | None, pair_distance: dict | None, ids: dict | None,
                 poses: dict | None, shifted_poses: dict | None) -> list[tuple]:
        """:meth:`features` as ``(d, slot, j, features)`` entries (the same features in the same
        order; the rest of each tuple is read only for the ones kept)."""
        kin = self.kinematics
        order = sorted(slots, key=lambda i: pair_distance[i]) if pair_distance is not None else list(slots)
        cached = ids is None and math.isfinite(max_distance)
        self.last_shifted = {}
        out: list[tuple] = []
        for i in order:
            ga, gb = self.featured[i]
            if count is not None and pair_distance is not None and len(out) >= count:
                out.sort(key=lambda e: e[0])
                # A cylinder's prism may lie its excess closer than SceneGraph's cylinder.
                slack = SCENEGRAPH_TOLERANCE + self.cores[ga].excess + self.cores[gb].excess
                if out[count - 1][0] < pair_distance[i] - slack:
                    break
            if poses is None:
                sA, sB = self._kin_slots[i]
                X_WA = kin.slot_pose(sA) @ self.X_BG[ga]
                X_WB = kin.slot_pose(sB) @ self.X_BG[gb]
            else:
                X_WA = poses[self._body_index[i][0]] @ self.X_BG[ga]
                X_WB = poses[self._body_index[i][1]] @ self.X_BG[gb]
            if not cached:
                f = pair_features(self.cores[ga], X_WA, self.cores[gb], X_WB, max_distance,
                                  None if ids is None else ids[i])
            elif shifted_poses is None:
                f = self.cache.pair_features(i, self.cores[ga], X_WA, self.cores[gb], X_WB, max_distance)
            else:
                f, self.last_shifted[i] = self.cache.pair_features(
                    i, self.cores[ga], X_WA, self.cores[gb], X_WB, max_distance,
                    (shifted_poses[self._body_index[i][0]] @ self.X_BG[ga],
                     shifted_poses[self._body_index[i][1]] @ self.X_BG[gb]))
            out.extend((d_j, i, j, f) for j, d_j in enumerate(f.d.tolist()))
        out.sort(key=lambda e: e[0])
        return out if count is None else out[:count]

    def _batch(self, feats: list[tuple]):
        """Per feature: body slots of A and B, the points p_A, p_B and the normal, as arrays."""
        sA = np.array([f[9] for f in feats], dtype=np.intp)
        sB = np.array([f[10] for f in feats], dtype=np.intp)
        n = np.array([f[1] for f in feats]).reshape(-1, 3)
        pA = np.array([f[2] for f in feats]).reshape(-1, 3)
        pB = np.array([f[3] for f in feats]).reshape(-1, 3)
        return sA, sB, pA, pB, n

    def rates(self, feats: list[tuple]) -> np.ndarray:
        """``n̂ᵀ(v_pA − v_pB)`` of each feature from the bodies' spatial velocities."""
        sA, sB, pA, pB, n = self._batch(feats)
        return self.kinematics.point_rates(sA, pA, sB, pB, n)

    def terms(self, q, v, slots, count: int, with_drift: bool, zone: float, fd_step: float,
              pair_distance: dict | None = None, state_is_set: bool = False):
        """``(d, J_d, drift, labels, slots)`` of the ``count`` closest features within ``zone``
        of the featured ``slots`` at ``(q, v)``; the drift ``J̇_d v`` is the finite difference of
        the feature rate along ``h v``, ``h = fd_step/‖v‖``. ``state_is_set``: the scene model
        already holds ``(q, v)`` (its kinematics, if computed there, are reused)."""
        kin = self.kinematics
        if not state_is_set:
            self.set_state(q, v)
        speed = math.sqrt(float(np.dot(v, v)))  # np.linalg.norm's arithmetic (sqrt of the dot), without its wrapper
        shift = with_drift and speed > 0.0
        pose1 = None
        if shift:
            # The bodies' poses and twists at q + h v, on a context of their own (the scene
            # model and its kinematics cache stay at (q, v)).
            h = fd_step / speed
            bodies = self._unique_bodies((i, side) for i in slots for side in (0, 1))
            pose1, O1, V1 = kin.body_states_at(bodies, q + h * v, v)
        feats = self._closest(slots, zone, count, pair_distance, None, None, pose1)
        k = len(feats)
        d = np.array([e[0] for e in feats])
        fslots = [e[1] for e in feats]
        ids = {}  # each evaluation's ids as Python ints, once
        for e in feats:
            if id(e[3]) not in ids:
                ids[id(e[3])] = e[3].ids.tolist()
        keys = [(e[1], ids[id(e[3])][e[2]]) for e in feats]
        sA = np.array([self._kin_slots[i][0] for i in fslots], dtype=np.intp)
        sB = np.array([self._kin_slots[i][1] for i in fslots], dtype=np.intp)
        n, pA, pB = _gather([(e[3], e[2]) for e in feats], ("n", "p_A", "p_B"))
        J = kin.feature_rows(sA, sB, pA, pB, n)  # to_body and normal_rows of both points, one call
        drift = np.zeros(k)
        if shift and k:
            # Each feature at q + h v, from the same evaluation as at q. One that ends over h
            # (an edge crossing reaching an edge's end, where the vertex features take over)
            # keeps drift 0.
            moved, g1 = [], []
            where = {i: dict(zip(f1.ids.tolist(), range(len(f1)))) for i, f1 in self.last_shifted.items()}
            for j, (i, fid) in enumerate(keys):
                m = where[i].get(fid)
                if m is not None:
                    moved.append(j)
                    g1.append((self.last_shifted[i], m))
            if moved:
                # Both rates from the plant's own body twists of the few bodies involved (the
                # same arithmetic on both sides of the difference) and the difference, in one
                # compiled call.
                row = {b: r for r, b in enumerate(bodies)}
                bi = self._body_index
                jA = np.array([row[bi[i][0]] for i in fslots], dtype=np.intp)
                jB = np.array([row[bi[i][1]] for i in fslots], dtype=np.intp)
                p1A, p1B, n1 = _gather(g1, ("p_A", "p_B", "n"))
                drift = kin.feature_drift(bodies, O1, V1, jA, jB, pA, pB, n, np.array(moved, dtype=np.intp),
                                          p1A, p1B, n1, h)
        known = self._labels.get  # a label is never empty: `or` computes only the missing ones
        labels = [known(key) or self._label_of(key, e[3], e[2]) for key, e in zip(keys, feats)]
        return d, J, drift, labels, fslots

    def _label_of(self, key: tuple, f, j: int) -> str:
        """``body_A|body_B: feature`` of the feature ``key = (slot, id)``, index ``j`` of ``f``
        (cached per key: the same every step)."""
        label = self._labels.get(key)
        if label is None:
            ga, gb = self.featured[key[0]]
            label = self._labels[key] = f"{self.bodies[ga].name()}|{self.bodies[gb].name()}: {f.label(j)}"
        return label


def _gather(picks: list, names: tuple) -> list:
    """Per attribute name, the rows ``getattr(f, name)[j]`` of the ``(features, j)`` picks stacked
    (k, 3): one fancy index per attribute when the picks share one evaluation."""
    if not picks:
        return [np.zeros((0, 3)) for _ in names]
    first = picks[0][0]
    if all(f is first for f, _ in picks):
        idx = np.array([j for _, j in picks], dtype=np.intp)
        return [getattr(first, name)[idx] for name in names]
    offset: dict = {}
    stack = []
    total = 0
    for f, _ in picks:
        if id(f) not in offset:
            offset[id(f)] = total
            total += len(f)
            stack.append(f)
    idx = np.array([offset[id(f)] + j for f, j in picks], dtype=np.intp)
    return [np.concatenate([getattr(f, name) for f in stack])[idx] for name in names]


def is_featured(cores: tuple[ConvexCore | None, ConvexCore | None]) -> bool:
    """Whether a pair's distance needs feature rows: both shapes have a feature description and
    neither is a sphere — a sphere's distance to a convex shape is its centre's, C¹ already, and
    SceneGraph computes it in closed form — unless the other is a polytope (a convex mesh, a
    cylinder's prism), whose distance SceneGraph iterates to (GJK): its witness jitters, the
    sphere centre's feature is exact."""
    if any(c is None for c in cores):
        return False
    points = sum(c.kind == "point" for c in cores)
    return points == 0 or (points == 1 and any(c.kind == "polytope" for c in cores))


__all__ = ["FeatureRows", "SCENEGRAPH_TOLERANCE", "is_featured"]
