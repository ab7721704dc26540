"""SceneGraph's witness pairs as row terms of the scene-collision kind
(:mod:`vfi_drake.constraints.scene_collision`): per row slot the closest reported pair, its
distance, ``J_d = n̂ᵀ(J_A − J_B)`` and the fixed-normal drift ``n̂ᵀ(a_A − a_B)`` of its witness
points, all points in one compiled batch
(:meth:`~vfi_drake.constraints.scene_geometry.SceneKinematics.witness_rows`).

This runs every control step on a few dozen pairs, so the query's answer is read once: each
reported pair costs a handful of pybind attribute reads (its ids, distance, witness points and
normal), one dictionary look-up gives its slot and both geometries' indices in the stacked
per-geometry arrays, and the terms stay arrays (:class:`WitnessTerms`) until a caller asks for
the per-slot dictionary.

:meth:`WitnessQuery.query` asks SceneGraph pair by pair instead of for every pair within
range: a pair's distance is 1-Lipschitz in its geometries' relative motion, so a pair that was
at ``d₀`` and has since moved by at most δ (the bound of
:func:`~vfi_drake.core.candidate_kernel.pair_cull_kernel`, from the bodies' poses) is still
farther than the range when ``d₀ − δ`` exceeds it (plus ``CULL_SLACK`` for SceneGraph's
tolerance), and is not asked. SceneGraph's GJK answer can overstate a distance by far more than
that tolerance at a single pose (6.6 mm once in the 1 kHz whole-body torque run), so a pair is
left out only when its last *two* answers both rule it out. Drake's per-pair query is its all-pairs query's narrow phase on
that pair (the same numbers bit for bit, ``tests/test_scene_witness.py``), and it reports the
pair as ``id_A < id_B``, so neither id needs reading back.
"""

from __future__ import annotations

from operator import attrgetter
from typing import NamedTuple

import numpy as np
from pydrake.geometry import GeometryId

from vfi_drake.core.candidate_kernel import pair_cull_kernel

_ID_A, _ID_B, _DISTANCE = attrgetter("id_A"), attrgetter("id_B"), attrgetter("distance")
_P_ACA, _P_BCB, _NHAT = attrgetter("p_ACa"), attrgetter("p_BCb"), attrgetter("nhat_BA_W")
_value = GeometryId.get_value

#: How much farther than the range (m) a pair's motion bound must keep it before it is not asked:
#: covers SceneGraph's own tolerance on a distance (the bound holds for exact distances).
CULL_SLACK = 1e-3
_NO_SLOTS, _NO_D = np.zeros(0, dtype=np.intp), np.zeros(0)
_NO_SLOTS.flags.writeable = _NO_D.flags.writeable = False


class WitnessTerms(NamedTuple):
    """The terms of the slots SceneGraph reported, in the order of its answer: ``slots`` (row
    slot per pair), ``d`` (signed distance, m), ``J`` (``(len(slots), nv)``), ``drift`` (the
    fixed-normal drift, 0 without bias) and ``witness`` (per slot ``(id_A, p_ACa, p_BCb,
    nhat_BA_W)``, or None if not asked for)."""

    slots: list
    d: list
    J: np.ndarray
    drift: list
    witness: dict | None
    #: ``slots``, ``d`` and ``drift`` as arrays (intp, float, float), when the answer has them (:meth:`WitnessQuery.query`).
    at: np.ndarray | None = None
    d_array: np.ndarray | None = None
    drift_array: np.ndarray | None = None

    def as_dict(self) -> dict:
        """Per slot ``(d, J_d, drift)``."""
        J = self.J
        return {i: (d, J[j], dj) for j, (i, d, dj) in enumerate(zip(self.slots, self.d, self.drift))}


class WitnessQuery:
    """The slots of a scene-collision constraint's candidate pairs and its geometries' body
    poses. ``slot_gids``: per row slot its geometry pair ``(g_A, g_B)``; ``plant_gids``: the
    geometries of plant bodies, in the order of the stacked arrays ``g_slot`` (kinematics slot
    of the body), ``g_R``, ``g_p`` (pose in the body) that
    :meth:`~vfi_drake.constraints.scene_geometry.SceneKinematics.witness_rows` takes; a moving
    obstacle's geometry is in none (its point adds nothing to ``J_d``)."""

    def __init__(self, slot_gids: list, plant_gids: list, kinematics, g_slot: np.ndarray, g_R: np.ndarray,
                 g_p: np.ndarray, balls: dict | None = None) -> None:
        self.kinematics = kinematics
        self._g_slot, self._g_R, self._g_p = g_slot, g_R, g_p
        gidx = {g.get_value(): j for j, g in enumerate(plant_gids)}
        #: By the ordered pair of the ids' integer values (both orders; hashing a GeometryId
        #: costs more than reading its value): the slot and the A and B geometries' indices.
        self._entry = {}
        for i, (a, b) in enumerate(slot_gids):
            va, vb = a.get_value(), b.get_value()
            ia, ib = gidx.get(va, -1), gidx.get(vb, -1)
            self._entry[(va, vb)] = (i, ia, ib)
            self._entry[(vb, va)] = (i, ib, ia)
        # Per slot, as Drake reports the pair (id_A < id_B): the ids and the stacked-array indices.
        ordered = [(a, b) if a.get_value() < b.get_value() else (b, a) for a, b in slot_gids]
        self._gid_A, self._gid_B = [a for a, _ in ordered], [b for _, b in ordered]
        self._ix = [(i, gidx.get(a.get_value(), -1), gidx.get(b.get_value(), -1)) for i, (a, b) in enumerate(ordered)]
        #: Per slot, the stacked-array indices of its A and B geometries (as ``_ix``), for array indexing.
        self._ia = np.array([e[1] for e in self._ix], dtype=np.int64)
        self._ib = np.array([e[2] for e in self._ix], dtype=np.int64)
        # The cull's per-geometry balls ((c, r) in the geometry frame holding it; none: always asked)
        # and per slot the geometry whose motion is bounded (the smaller ball) and the other one.
        balls = balls or {}
        G = len(plant_gids)
        self._ball_c, self._ball_r = np.zeros((G, 3)), np.full(G, -1.0)
        for j, g in enumerate(plant_gids):
            if balls.get(g) is not None:
                self._ball_c[j], self._ball_r[j] = balls[g][0], balls[g][1]
        mg, fg = [], []
        for _, ia, ib in self._ix:
            swap = ia >= 0 and ib >= 0 and self._ball_r[ib] >= 0.0 and (self._ball_r[ia] < 0.0
                                                                        or self._ball_r[ib] < self._ball_r[ia])
            mg.append(ib if swap else ia)
            fg.append(ia if swap else ib)
        S = len(slot_gids)
        self._mg, self._fg = np.array(mg, dtype=np.int64), np.array(fg, dtype=np.int64)
        #: Per slot, the distance and relative pose of its last two queries (``_valid``: there was one).
        self._d0, self._R0, self._p0 = np.zeros((S, 2)), np.zeros((S, 2, 3, 3)), np.zeros((S, 2, 3))
        self._valid = np.zeros((S, 2), dtype=bool)
        self._out = np.zeros(S, dtype=np.int64)
        #: Pairs asked by the last :meth:`query` (all slots without a cull).
        self.last_asked = 0

    def slot_of(self, pair) -> int | None:
        """The row slot of a reported pair (None: not one of the constraint's)."""
        e = self._entry.get((pair.id_A.get_value(), pair.id_B.get_value()))
        return None if e is None else e[0]

    def forget(self) -> None:
        """Drop every pair's last distance: the next :meth:`query` asks all of them."""
        self._valid[:] = False

    def query(self, qo, max_distance: float, slots=None, with_bias: bool = True, witness: bool = False) -> WitnessTerms:
        """:meth:`terms` of SceneGraph's pairs within ``max_distance`` (those its all-pairs query
        reports, ``qo`` a QueryObject at the kinematics' state), asked pair by pair: of the
        ``slots`` given, else of every slot the motion bound does not rule out (module
        docstring). Slots come in increasing order."""
        f = qo.ComputeSignedDistancePairClosestPoints
        if slots is None:
            R, p = self.kinematics.poses()
            k = pair_cull_kernel(self._mg, self._fg, self._g_slot, self._g_R, self._g_p, R, p, self._ball_c,
                                 self._ball_r, self._R0, self._p0, self._d0, self._valid,
                                 float(max_distance) + CULL_SLACK, self._out)
            asked = self._out[:k].tolist()
        else:
            asked = sorted(slots)
        gA, gB = self._gid_A, self._gid_B
        ps = [f(gA[i], gB[i]) for i in asked]
        ds = list(map(_DISTANCE, ps))
        if slots is None and asked:
            at = self._out[:k]
            self._d0[at, 0] = ds
            self._valid[at, 0] = True
        self.last_asked = len(asked)
        keep = [j for j, d in enumerate(ds) if d <= max_distance]
        wit = {} if witness else None
        if not keep:
            return WitnessTerms([], [], np.zeros((0, self.kinematics.plant.num_velocities())), [], wit, _NO_SLOTS, _NO_D,
                                _NO_D)
        if len(keep) < len(ps):
            ps, ds, asked = [ps[j] for j in keep], [ds[j] for j in keep], [asked[j] for j in keep]
            at = np.array(asked, dtype=np.intp)
        elif slots is not None:
            at = np.array(asked, dtype=np.intp)
        else:
            at = at.copy()  # the cull's buffer is the next query's
        pa, pb, nh = list(map(_P_ACA, ps)), list(map(_P_BCB, ps)), list(map(_NHAT, ps))
        if witness:
            for i, a, b, n in zip(asked, pa, pb, nh):
                wit[i] = (gA[i], np.asarray(a, float), np.asarray(b, float), np.asarray(n, float))
        g = np.concatenate((self._ia[at], self._ib[at]))  # every pair's A geometry, then its B geometry
        m = len(ps)
        P = _stack(pa + pb + nh)  # one copy; the points and the normals are C-ordered row blocks of it
        J, drift = self.kinematics.witness_rows(g, P[:2 * m], P[2 * m:], self._g_slot, self._g_R, self._g_p, with_bias)
        return WitnessTerms(asked, ds, J, drift.tolist(), wit, at, np.array(ds), drift)

    def terms(self, results, slots=None, with_bias: bool = True, witness: bool = False) -> WitnessTerms:
        """The :class:`WitnessTerms` of the closest reported pair of each slot (only of those in
        ``slots`` if given) among ``results`` (SceneGraph's signed-distance pairs); ``witness``:
        also keep each one's witness geometry."""
        results = results if isinstance(results, list) else list(results)
        # The reads below are pybind attribute reads, most of this method's time: map() runs
        # them without a Python loop.
        es = list(map(self._entry.get, zip(map(_value, map(_ID_A, results)), map(_value, map(_ID_B, results)))))
        if slots is None and None not in es:
            ps = results
        else:
            keep = [j for j, e in enumerate(es) if e is not None and (slots is None or e[0] in slots)]
            es, ps = [es[j] for j in keep], [results[j] for j in keep]
        ds = list(map(_DISTANCE, ps))
        if len({e[0] for e in es}) < len(es):
            es, ps, ds = (list(x) for x in zip(*_closest_per_slot(list(zip(es, ps, ds)))))
        wit = {} if witness else None
        if not es:
            return WitnessTerms([], [], np.zeros((0, self.kinematics.plant.num_velocities())), [], wit)
        pa, pb, nh = list(map(_P_ACA, ps)), list(map(_P_BCB, ps)), list(map(_NHAT, ps))
        if witness:
            for e, p, a, b, n in zip(es, ps, pa, pb, nh):
                wit[e[0]] = (p.id_A, np.asarray(a, float), np.asarray(b, float), np.asarray(n, float))
        # Entries: every pair's A point (rows 0..m−1) then its B point.
        g = np.array([e[1] for e in es] + [e[2] for e in es], dtype=np.int64)
        p_G, n = _stack(pa + pb), _stack(nh)
        J, drift = self.kinematics.witness_rows(g, p_G, n, self._g_slot, self._g_R, self._g_p, with_bias)
        return WitnessTerms([e[0] for e in es], list(map(float, ds)), J, drift.tolist(), wit)


def _stack(vectors: list) -> np.ndarray:
    """Drake's 3-vectors (float arrays) as one (m, 3) array: np.concatenate copies them as
    np.array would, in about 60 % of its time (it need not discover the nesting)."""
    return np.concatenate(vectors).reshape(-1, 3)


def _closest_per_slot(chosen: list) -> list:
    """``(entry, pair, d)`` entries with one per slot: a slot's first unless a later one is closer,
    at the first one's place (a slot reported twice: SceneGraph reports each geometry pair once,
    and a slot is one geometry pair, so this is a guard)."""
    pos: dict = {}
    out: list = []
    for c in chosen:
        j = pos.get(c[0][0])
        if j is None:
            pos[c[0][0]] = len(out)
            out.append(c)
        elif c[2] < out[j][2]:
            out[j] = c
    return out


__all__ = ["WitnessTerms", "WitnessQuery", "CULL_SLACK"]
