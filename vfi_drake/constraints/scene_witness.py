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
"""

from __future__ import annotations

from operator import attrgetter
from typing import NamedTuple

import numpy as np
from pydrake.geometry import GeometryId

_ID_A, _ID_B, _DISTANCE = attrgetter("id_A"), attrgetter("id_B"), attrgetter("distance")
_P_ACA, _P_BCB, _NHAT = attrgetter("p_ACa"), attrgetter("p_BCb"), attrgetter("nhat_BA_W")
_value = GeometryId.get_value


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
                 g_p: np.ndarray) -> None:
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

    def slot_of(self, pair) -> int | None:
        """The row slot of a reported pair (None: not one of the constraint's)."""
        e = self._entry.get((pair.id_A.get_value(), pair.id_B.get_value()))
        return None if e is None else e[0]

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
        p_G = np.array(pa + pb, dtype=float).reshape(-1, 3)
        n = np.array(nh, dtype=float).reshape(-1, 3)
        J, drift = self.kinematics.witness_rows(g, p_G, n, self._g_slot, self._g_R, self._g_p, with_bias)
        return WitnessTerms([e[0] for e in es], list(map(float, ds)), J, drift.tolist(), wit)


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


__all__ = ["WitnessTerms", "WitnessQuery"]
