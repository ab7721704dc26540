"""Temporal coherence for :func:`~vfi_drake.core.shape_features.pair_features`: the features of a
pair within range, from a cached candidate set re-validated by a bound on the relative motion.

Every feature distance is 1-Lipschitz in the motion of either shape: if every point of A moves
by at most δ relative to B (in B's frame), a vertex's distance to the other solid and a pair of
edges' segment distance change by at most δ. So the features within ``max_distance`` at a pose
are among the *candidates* found within ``max_distance + margin`` at an earlier pose from which
the shapes have moved by δ ≤ ``margin``: every vertex, and every edge pair whose segments come
that close, crossing or not (an edge pair can become a crossing as it moves). With A's
relative pose ``(R, p)`` in B's frame, a point ``x`` of A's core moves by
``‖(R' − R) x + p' − p‖ ≤ δ`` (:func:`motion_bound`).

:class:`FeatureCache` keeps, per key (a pair of the scene), the candidates and the pose they were
found at; while the bound holds it evaluates only the candidates (exact: the same features as the
full search, ``tests/test_shape_features.py``), else it searches again. A pair of two convex
hulls has hundreds of vertices and thousands of edge pairs; a dozen to a few dozen are
candidates.
"""

from __future__ import annotations

import math

import numpy as np

from vfi_drake.core.candidate_kernel import relative_motion_kernel
from vfi_drake.core.shape_batch import candidate_ids, features_at
from vfi_drake.core.shape_features import ConvexCore

#: Default margin (m): the relative motion a candidate set stays valid for. Near contact the
#: scene's pairs move by well under a millimetre per control period.
MARGIN = 2e-3


def relative_pose(X_WA: np.ndarray, X_WB: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R, p)``: A's geometry frame in B's."""
    RB = X_WB[:3, :3]
    return RB.T @ X_WA[:3, :3], RB.T @ (X_WA[:3, 3] - X_WB[:3, 3])


def motion_bound(core_A: ConvexCore, pose0: tuple, pose1: tuple) -> float:
    """δ: how far any point of A's core moves relative to B between the relative poses
    ``pose0`` and ``pose1`` (:func:`relative_pose`; module docstring).

    About the centre ``c`` of a ball of radius ``r`` holding the core's vertices (so all of the
    core), a point ``c + y`` moves by ``‖(R₁ − R₀)c + p₁ − p₀‖ + ‖R₁ − R₀‖₂ r``, and the spectral
    norm of a difference of rotations is ``2 sin(θ/2) = √(3 − tr(R₀ᵀR₁))``, θ the angle between
    them (a hair added under the root covers its rounding)."""
    (R0, p0), (R1, p1) = pose0, pose1
    c, r = core_A.vertex_ball
    spin = math.sqrt(max(3.0 - float(np.einsum("ij,ij->", R0, R1)), 0.0) + 1e-12)
    m = (R1 - R0) @ c + p1 - p0
    return math.sqrt(float(m.dot(m))) + spin * r  # np.linalg.norm's own arithmetic, without its wrapper


_NO_POSE = (np.eye(3), np.zeros(3))
_NO_POSE_BALL = (*_NO_POSE, (np.zeros(3), 0.0))


def _c44(X: np.ndarray) -> np.ndarray:
    """A 4×4 pose as a C-ordered float array (one compiled signature)."""
    return X if type(X) is np.ndarray and X.dtype == float and X.flags.c_contiguous else np.ascontiguousarray(X, float)


class FeatureCache:
    """Candidate features per key, re-validated by the motion bound (module docstring).

    ``hits``/``misses`` count the calls answered from the cache and those that searched."""

    def __init__(self, margin: float = MARGIN) -> None:
        if not (np.isfinite(margin) and margin > 0.0):
            raise ValueError(f"margin = {margin}: must be a positive number")
        self.margin = float(margin)
        self._entries: dict = {}
        self.hits = 0
        self.misses = 0

    def clear(self) -> None:
        self._entries.clear()

    def pair_features(self, key, core_A: ConvexCore, X_WA: np.ndarray, core_B: ConvexCore, X_WB: np.ndarray,
                      max_distance: float, shifted: tuple[np.ndarray, np.ndarray] | None = None):
        """:func:`~vfi_drake.core.shape_features.pair_features` within ``max_distance``
        (finite), from the candidates cached under ``key`` when still valid.

        With ``shifted`` (a second pose pair ``(X_WA', X_WB')``), returns ``(features,
        shifted_features)``: the latter every candidate that exists at the second poses, at any
        distance (every feature of the first that still exists there among them), from the same
        batch of array operations."""
        X_WA, X_WB = _c44(X_WA), _c44(X_WB)
        ids = self.candidates(key, core_A, X_WA, core_B, X_WB, max_distance)
        if shifted is None:
            return features_at(core_A, X_WA, core_B, X_WB, ids, max_distance, ids_sorted=True)[0]
        # np.concatenate stacks the two 4×4 poses as np.stack does, without its wrapper's cost.
        f0, f1 = features_at(core_A, _pair(X_WA, shifted[0]), core_B, _pair(X_WB, shifted[1]), ids,
                             [max_distance, np.inf], ids_sorted=True)
        return f0, f1

    def candidates(self, key, core_A: ConvexCore, X_WA: np.ndarray, core_B: ConvexCore, X_WB: np.ndarray,
                   max_distance: float) -> np.ndarray:
        """The candidate ids (sorted) of the pair ``key`` at the 4×4 poses ``X_WA``, ``X_WB``
        (C-ordered float): the cached ones while the motion bound holds, else a new search
        (cached). :meth:`pair_features` evaluates them; so does
        :meth:`~vfi_drake.constraints.scene_features.FeatureRows.terms`, through
        :func:`~vfi_drake.core.shape_batch.kernel_features` on its own stack of poses."""
        if not math.isfinite(max_distance):
            raise ValueError("FeatureCache: max_distance must be finite (the candidates lie within it)")
        entry = self._entries.get(key)
        same = entry is not None and entry[0] is core_A and entry[1] is core_B and entry[2] == max_distance
        # relative_pose and motion_bound in one compiled call (it only decides the reuse).
        # (R0, p0) and A's vertex ball (c, r) are read only with an entry to compare with.
        R0, p0, (c, r) = (entry[3][0], entry[3][1], entry[5]) if same else _NO_POSE_BALL
        R, p, moved = relative_motion_kernel(X_WA, X_WB, R0, p0, c, r, same)
        if same and moved <= self.margin:
            self.hits += 1
            return entry[4]
        self.misses += 1
        # The compiled search (a superset of pair_features' candidates: the same features).
        ids = candidate_ids(core_A, X_WA, core_B, X_WB, max_distance + self.margin)
        self._entries[key] = (core_A, core_B, max_distance, (R, p), ids, _ball(core_A))
        return ids


_BALLS: dict = {}


def _ball(core: ConvexCore) -> tuple[np.ndarray, float]:
    """The core's vertex ball as the kernel's ``(c, r)`` (float array, float), once per core object."""
    hit = _BALLS.get(id(core))
    if hit is not None and hit[0] is core:
        return hit[1]
    c, r = core.vertex_ball
    out = (np.asarray(c, float), float(r))
    _BALLS[id(core)] = (core, out)
    return out


def _pair(X0: np.ndarray, X1: np.ndarray) -> np.ndarray:
    """Two 4×4 poses stacked (2, 4, 4), C-ordered float."""
    return np.concatenate((X0, X1), axis=0, dtype=float).reshape(2, 4, 4)


__all__ = ["FeatureCache", "MARGIN", "relative_pose", "motion_bound"]
