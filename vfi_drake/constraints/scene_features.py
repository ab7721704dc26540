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
from vfi_drake.core.feature_select_kernel import body_stack_kernel, select_kernel
from vfi_drake.core.feature_select_kernel import warm_up as warm_up_select
from vfi_drake.core.shape_batch import kernel_features
from vfi_drake.core.shape_batch import warm_up as warm_up_features
from vfi_drake.core.shape_cache import FeatureCache
from vfi_drake.core.shape_features import ConvexCore, Features, pair_features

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
        self._labels: dict = {}  # slot -> feature id -> label
        self._md: tuple = (None, None)
        #: Per featured slot, its bodies' plant indices (A, B): read once, not per feature and step.
        self._body_index = {i: (int(bodies[ga].index()), int(bodies[gb].index())) for i, (ga, gb) in featured.items()}
        #: Per featured slot, its bodies' kinematics slots (A, B), likewise.
        self._kin_slots = {i: (kinematics.slot(bodies[ga]), kinematics.slot(bodies[gb])) for i, (ga, gb) in featured.items()}
        #: Per featured slot, its geometries' poses in their bodies stacked (side, state, 4, 4) for
        #: the stacked product of :meth:`_geometry_poses` (two states: at q and shifted).
        self._G = {i: np.array([[X_BG[ga]] * 2, [X_BG[gb]] * 2], dtype=float) for i, (ga, gb) in featured.items()}
        #: The same as one slot's stack for the matmul: (1, 2, P, 4, 4), P = 1 and 2.
        self._G1 = {i: (G[None, :, :1], G[None]) for i, G in self._G.items()}
        #: Per featured slot, its bodies by index (A first), as :meth:`_unique_bodies` gives them.
        self._slot_bodies = {i: self._unique_bodies(((i, 0), (i, 1))) for i in featured}
        #: Per featured slot, :func:`~vfi_drake.core.feature_select_kernel.select_kernel`'s
        #: per-pair arrays when it is the one pair visited (kinematics slots of A and B, rows of
        #: its bodies in ``_slot_bodies``) and the kinematics slots (A, B) for :meth:`_geometry_poses`.
        self._slot_rows = {}
        for i in featured:
            rows = {b: r for r, b in enumerate(self._slot_bodies[i])}
            self._slot_rows[i] = tuple(np.array([x], dtype=np.int64) for x in (
                *self._kin_slots[i], rows[self._body_index[i][0]], rows[self._body_index[i][1]])) + (
                np.array(self._kin_slots[i], dtype=np.int64),)
        if featured:
            warm_up_features()
            warm_up_select()  # the feature kernel compiled (or loaded from numba's cache) here, not in a step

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
        (finite) of the featured ``slots`` at ``(q, v)``; the drift ``J̇_d v`` is the finite
        difference of the feature rate along ``h v``, ``h = fd_step/‖v‖``. ``state_is_set``: the
        scene model already holds ``(q, v)`` (its kinematics, if computed there, are reused).

        The features of :meth:`features` (the same search, bit for bit) kept as the kernel's
        arrays: the visited pairs' geometry poses at both states in one stacked product, per pair
        the cache's candidates (:meth:`FeatureCache.candidates`) and one kernel call
        (:func:`~vfi_drake.core.shape_batch.kernel_features`), then one stable sort and index per
        quantity (``tests/test_feature_rows_fused.py`` holds them against the per-pair path).
        It makes no :class:`~vfi_drake.core.shape_features.Features` and leaves
        :attr:`last_shifted` (:meth:`features`') as it was."""
        kin = self.kinematics
        if not math.isfinite(zone):
            raise ValueError("FeatureRows.terms: zone must be finite (its features come from the candidate cache)")
        if not state_is_set:
            self.set_state(q, v)
        speed = math.sqrt(float(np.dot(v, v)))  # np.linalg.norm's arithmetic (sqrt of the dot), without its wrapper
        shift = with_drift and speed > 0.0
        pose1 = None
        if shift:
            # The bodies' poses and twists at q + h v, on a context of their own (the scene
            # model and its kinematics cache stay at (q, v)).
            h = fd_step / speed
            bodies = self._slot_bodies[next(iter(slots))] if len(slots) == 1 else self._unique_bodies(
                (i, side) for i in slots for side in (0, 1))
            pose1, O1, V1 = kin.body_states_at(bodies, q + h * v, v)
        order = sorted(slots, key=lambda i: pair_distance[i]) if pair_distance is not None and len(slots) > 1 \
            else list(slots)
        W = self._geometry_poses(order, pose1) if order else None
        if self._md[0] != (zone, shift):  # the kernel's distance per state (it only reads them)
            self._md = ((zone, shift), np.array((zone, np.inf)) if shift else np.array((zone,)))
        md = self._md[1]
        visited, d_parts, total = [], [], 0
        for r, i in enumerate(order):
            ga, gb = self.featured[i]
            if pair_distance is not None and total >= count:
                # A cylinder's prism may lie its excess closer than SceneGraph's cylinder.
                slack = SCENEGRAPH_TOLERANCE + self.cores[ga].excess + self.cores[gb].excess
                D = d_parts[0] if len(d_parts) == 1 else np.concatenate(d_parts)
                if np.partition(D, count - 1)[count - 1] < pair_distance[i] - slack:
                    break
            core_A, core_B, XA, XB = self.cores[ga], self.cores[gb], W[r, 0], W[r, 1]
            ids = self.cache.candidates(i, core_A, XA[0], core_B, XB[0], zone)
            res = kernel_features(core_A, XA, core_B, XB, ids, md)
            m0 = int(res[5][0])
            visited.append((i, res))
            if pair_distance is not None:
                d_parts.append(res[0][0, :m0])
            total += m0
        if len(visited) == 1:
            i0, (d, n, pA, pB, fid, cnt) = visited[0]
            cnt, start = cnt.reshape(1, -1), _ZERO
        else:  # the pairs' kernel outputs side by side (the kernel reads each pair's columns)
            P = len(md)
            d, n, pA, pB, fid = (np.concatenate([res[c] for _, res in visited], axis=1) for c in range(5)) if visited \
                else (np.zeros((P, 0)), np.zeros((P, 0, 3)), np.zeros((P, 0, 3)), np.zeros((P, 0, 3)),
                      np.zeros((P, 0), dtype=np.int64))
            cnt = np.array([res[5] for _, res in visited], dtype=np.int64).reshape(-1, P)
            start = np.cumsum([0] + [res[0].shape[1] for _, res in visited][:-1], dtype=np.int64)
        if len(slots) == 1 and visited:
            slot_A, slot_B, row_A, row_B = self._slot_rows[visited[0][0]][:4]
        else:
            row = {b: r for r, b in enumerate(bodies)} if shift else {}
            bi, ks = self._body_index, self._kin_slots
            slot_A, slot_B, row_A, row_B = (np.array(x, dtype=np.int64).reshape(-1) for x in (
                [ks[i][0] for i, _ in visited], [ks[i][1] for i, _ in visited],
                [row.get(bi[i][0], 0) for i, _ in visited], [row.get(bi[i][1], 0) for i, _ in visited]))
        # The selection, its rows' data and (shifted) the same features at q + h v, in one call.
        d, (n, pA, pB), (fid, rank), (sA, sB, jA, jB), moved, (p1A, p1B, n1) = select_kernel(
            d, n, pA, pB, fid, cnt, start, count, slot_A, slot_B, row_A, row_B, shift)
        k = len(d)
        fids = fid.tolist()
        if len(visited) == 1:
            fslots = [visited[0][0]] * k
            labels = list(map(self._labels.setdefault(fslots[0], {}).get, fids))
            if None in labels:  # the first time a feature has a row: its label, kept
                labels = [x or self._new_label((fslots[0], f), visited) for x, f in zip(labels, fids)]
        else:
            fslots = [visited[r][0] for r in rank.tolist()]
            labels = [self._labels.get(i, {}).get(f) or self._new_label((i, f), visited) for i, f in zip(fslots, fids)]
        J = kin.feature_rows(sA, sB, pA, pB, n)  # to_body and normal_rows of both points, one call
        drift = np.zeros(k)
        if shift and len(moved):
            # Both rates from the plant's own body twists of the few bodies involved (the same
            # arithmetic on both sides of the difference) and the difference, in one compiled
            # call. A feature that ends over h (an edge crossing reaching an edge's end, where
            # the vertex features take over) is not among ``moved``: it keeps drift 0.
            drift = kin.feature_drift(bodies, O1, V1, jA, jB, pA, pB, n, moved, p1A, p1B, n1, h)
        return d, J, drift, labels, fslots

    def _geometry_poses(self, order: list, pose1: dict | None) -> np.ndarray:
        """The world poses of the slots ``order``'s geometries (n, 2, P, 4, 4): per slot, side
        (A, B) and state (the kinematics cache's; :meth:`body_states_at`'s ``pose1`` as the
        second, if given), the body pose times the geometry's pose in it, all in one stacked
        matmul (numpy's, the same products as one at a time)."""
        R, p = self.kinematics.poses()
        if len(order) == 1:
            i = order[0]
            ks = self._slot_rows[i][4]
            S = _NO_S if pose1 is None else np.array([pose1[b] for b in self._body_index[i]])
            G = self._G1[i][pose1 is not None]
        else:
            ks = np.array([s for i in order for s in self._kin_slots[i]], dtype=np.int64)
            S = _NO_S if pose1 is None else np.array([pose1[b] for i in order for b in self._body_index[i]])
            G = np.stack([self._G[i] if pose1 is not None else self._G[i][:, :1] for i in order])
        return np.matmul(body_stack_kernel(R, p, ks, S, 1 if pose1 is None else 2), G)

    def _new_label(self, key: tuple, visited: list) -> str:
        """:meth:`_label_of` of a feature ``terms`` found in ``visited`` (its slot's features at
        the first state as a :class:`~vfi_drake.core.shape_features.Features`)."""
        d, n, pA, pB, ids, count = next(res for i, res in visited if i == key[0])
        m = int(count[0])
        ga, gb = self.featured[key[0]]
        f = Features(d[0, :m], n[0, :m], pA[0, :m], pB[0, :m], ids[0, :m], self.cores[ga], self.cores[gb])
        return self._label_of(key, f, f.ids.tolist().index(key[1]))

    def _label_of(self, key: tuple, f, j: int) -> str:
        """``body_A|body_B: feature`` of the feature ``key = (slot, id)``, index ``j`` of ``f``
        (cached per key: the same every step)."""
        known = self._labels.setdefault(key[0], {})  # per slot, per feature id
        label = known.get(key[1])
        if label is None:
            ga, gb = self.featured[key[0]]
            label = known[key[1]] = f"{self.bodies[ga].name()}|{self.bodies[gb].name()}: {f.label(j)}"
        return label


_ZERO = np.zeros(1, dtype=np.int64)  # one pair's column offset
_NO_S = np.zeros((0, 4, 4))  # no second state's body poses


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
