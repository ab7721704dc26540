"""VFI distance functions with their Jacobians and drift (bias) terms (paper Sec. III-IV).

For a pair of primitives with distance ``D = g(x_a, x_b)`` (:mod:`vfi_drake.core.geometry`) and
primitive states ``ẋ = J_x v``, ``ẍ = J_x v̇ + a_x`` (:mod:`vfi_drake.core.kinematics`):

    Ḋ = J_D v,   J_D = ∇_a gᵀ J_a + ∇_b gᵀ J_b                      (paper eqs. 5, 10)
    D̈ = J_D v̇ + bias,   bias = ∇gᵀ a_x + ẋᵀ ∇²g ẋ  (= J̇_D v, the paper's J̇_d q̇ in eq. 6)

Both primitives may move (self-collision pairs such as torso vs forearm, eq. 13); a world
primitive contributes ``J = 0``, ``a = 0``. With ``v = q̇`` (revolute joints) ``J_D`` is the
paper's ``J_d``.

:class:`DistanceBatch` is the control-loop path: the pair list is compiled once into index
arrays, and :meth:`DistanceBatch.evaluate` does one :class:`FrameKinematics` update plus the
vectors' states, the pairs' kernels and the Jacobian and bias contraction: one compiled call
(:func:`~vfi_drake.core.pair_scalar_kernel.batch_step_kernel`) for one group of small kinds,
else three and one vectorised kernel per large line-kind group. The one-pair functions (:func:`point_to_point`,
…) are thin wrappers around a 1-pair batch, so both paths share every formula.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from vfi_drake.core.geometry import CURVATURE_KERNELS, PAIR_KERNELS, PAIR_KINDS, vecdot
from vfi_drake.core.kinematics import FrameKinematics, check_frame_in_plant
from vfi_drake.core.pair_scalar import QUADRATIC_KINDS, SCALAR_MAX_PAIRS
from vfi_drake.core.pair_scalar_kernel import (KIND_CODES, batch_step_kernel, curvature_rows_kernel, distance_rows_kernel,
                                               scalar_group_kernel, warm_up as warm_up_step)
from vfi_drake.core.primitives import Line, Plane, Point, Primitive
from vfi_drake.core.screen_kernel import screen_need_kernel

_NO_CURV = np.zeros(0)  # the rows kernel's curvatures without bias

#: Pair kind -> required (type of a, type of b).
PAIR_TYPES: dict[str, tuple[type, type]] = {
    "point_to_point": (Point, Point),
    "point_to_line": (Point, Line),
    "point_to_plane": (Point, Plane),
    "line_to_line": (Line, Line),
    "line_to_line_angle": (Line, Line),
}


@dataclass
class DistanceEvaluation:
    """One distance: ``value`` D, ``jacobian`` J_D (nv,) and ``bias`` with
    ``Ḋ = jacobian · v`` and ``D̈ = jacobian · v̇ + bias``."""

    value: float
    jacobian: np.ndarray
    bias: float


@dataclass
class BatchEvaluation:
    """Results for ``k`` pairs, in the order they were given to :class:`DistanceBatch`.

    ``values`` (k,), ``jacobians`` (k, nv), ``biases`` (k,) as in :class:`DistanceEvaluation`.
    ``xa``, ``xb`` (k, 6): world coordinates of the primitives (Point ``p``, Line ``(o, l)``,
    Plane ``(o, n)``), zero-padded to 6. ``grad_a``, ``grad_b`` (k, 6): ``∂g/∂x_a``,
    ``∂g/∂x_b``, zero-padded the same way — e.g. ``grad_b · ẋ_b`` is the rate caused by a
    moving obstacle (Marinho's residual ζ) when ``b`` is moved outside the plant.
    """

    values: np.ndarray
    jacobians: np.ndarray
    biases: np.ndarray
    xa: np.ndarray
    xb: np.ndarray
    grad_a: np.ndarray
    grad_b: np.ndarray


def _check_pair(plant: Any, i: int, pair: Any) -> tuple[str, Primitive, Primitive]:
    if not isinstance(pair, tuple) or len(pair) != 3:
        raise TypeError(f"pairs[{i}] must be a tuple (kind, a, b), got {pair!r}")
    kind, a, b = pair
    if kind not in PAIR_TYPES:
        raise ValueError(f"pairs[{i}][0] (kind) must be one of {PAIR_KINDS}, got {kind!r}")
    ta, tb = PAIR_TYPES[kind]
    for j, (prim, tp) in enumerate(((a, ta), (b, tb)), start=1):
        name = "a" if j == 1 else "b"
        if not isinstance(prim, tp):
            raise TypeError(
                f"pairs[{i}][{j}] ({name}) of a {kind} pair must be a {tp.__name__}, "
                f"got {type(prim).__name__}"
            )
        check_frame_in_plant(plant, prim.frame, f"pairs[{i}][{j}] ({name}).frame")
    return kind, a, b


class DistanceBatch:
    """A fixed list of primitive pairs evaluated together every control step.

    ``pairs`` are ``(kind, a, b)`` with ``kind`` in :data:`~vfi_drake.core.geometry.PAIR_KINDS`
    and primitive types per :data:`PAIR_TYPES`. Construction validates the pairs, registers
    every frame with one :class:`FrameKinematics` and compiles index arrays; evaluation then
    touches each frame once (pose, Jacobian, bias) regardless of how many primitives or pairs
    use it.
    """

    def __init__(self, plant: Any, pairs: Sequence[tuple[str, Primitive, Primitive]]) -> None:
        if not hasattr(plant, "CalcJacobianSpatialVelocity"):
            raise TypeError(f"plant must be a MultibodyPlant, got {type(plant).__name__}")
        pairs = list(pairs)
        checked = [_check_pair(plant, i, pair) for i, pair in enumerate(pairs)]
        self.plant = plant
        self.pairs: tuple[tuple[str, Primitive, Primitive], ...] = tuple(checked)
        self.num_pairs: int = len(checked)
        prims = [p for _, a, b in checked for p in (a, b)]
        self.kinematics = FrameKinematics(plant, [p.frame for p in prims])
        self.nv: int = self.kinematics.nv

        # Every pair occupies four 3-vector rows [a0, a1, b0, b1] (geometry's 12-column kernel
        # layout): a point fills a0/b0 and its second row is a zero vector on the world slot
        # (x = 0, J = 0, a = 0), so kernels and contractions need no per-kind special cases.
        # Pairs are grouped by kind so each kernel sees a contiguous slice; _unsort restores
        # the caller's order once at the end.
        world = self.kinematics.world_slot
        slots: list[int] = []
        vecs: list[np.ndarray] = []
        is_point: list[bool] = []

        def add_rows(prim: Primitive) -> None:
            entries = [(prim.p_F, True)]
            if isinstance(prim, (Line, Plane)):
                entries.append((prim.direction_F if isinstance(prim, Line) else prim.normal_F, False))
            for r_F, pt in entries:
                s, r_B = self.kinematics.to_body(prim.frame, r_F, pt)
                slots.append(s)
                vecs.append(r_B)
                is_point.append(pt)
            if len(entries) == 1:
                slots.append(world)
                vecs.append(np.zeros(3))
                is_point.append(False)

        by_kind: dict[str, list[int]] = {}
        for i, (kind, _, _) in enumerate(checked):
            by_kind.setdefault(kind, []).append(i)
        order: list[int] = []
        # Per group: (kernel, first internal row, last+1). A line kind (point-line, line-line)
        # with more pairs than SCALAR_MAX_PAIRS is one vectorised group; every other pair comes
        # last, in the caller's order, as one group evaluated pair by pair in plain floats,
        # compiled (pair_scalar_kernel: one call for all of them). For the quadratic kinds that
        # kernel is the vectorised one (pair_scalar.quadratic_kernel) bit for bit at any group size
        # (tests/test_motion_kernel.py), and ~5x cheaper a call.
        self._groups: list[tuple] = []
        self._curvature_kernels: list = []
        scalar = {kind for kind, members in by_kind.items()
                  if kind in QUADRATIC_KINDS or len(members) <= SCALAR_MAX_PAIRS[kind]}
        for kind, members in by_kind.items():
            if kind in scalar:
                continue
            r0 = len(order)
            for i in members:
                _, a, b = checked[i]
                add_rows(a)
                add_rows(b)
                order.append(i)
            self._groups.append((PAIR_KERNELS[kind], r0, len(order)))
            self._curvature_kernels.append(_vector_curvature(kind))
        in_scalar = [i for i, (kind, _, _) in enumerate(checked) if kind in scalar]
        if in_scalar:
            r0 = len(order)
            for i in in_scalar:
                _, a, b = checked[i]
                add_rows(a)
                add_rows(b)
                order.append(i)
            codes = np.array([KIND_CODES[checked[i][0]] for i in in_scalar], dtype=np.intp)
            kernel = functools.partial(_small_group, codes)
            kernel(np.zeros((0, 12)), None)  # compiled (or loaded from numba's cache) here, not in a step
            self._groups.append((kernel, r0, len(order)))
            self._curvature_kernels.append(lambda X, Xd, kernel=kernel: kernel(X, Xd)[2])
        self._slots = np.array(slots, dtype=np.intp)
        self._vecs = np.array(vecs, dtype=float).reshape(-1, 3)
        self._is_point = np.array(is_point, dtype=bool)
        self._plan = self.kinematics.plan(self._slots, self._vecs, self._is_point)
        # Internal row j holds pair order[j] (_dest); _unsort maps back (None if already in order).
        order_arr = np.array(order, dtype=np.intp)
        self._dest = order_arr
        self._unsort: np.ndarray | None = (
            None if np.array_equal(order_arr, np.arange(len(order))) else np.argsort(order_arr)
        )
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._plan_bounds(plant, [checked[i][0] for i in order])
        # One group of small kinds (the paper's and whole-body batches): evaluate's arithmetic in
        # one compiled call (batch_step_kernel), its scratch (T, Xd, a, curv) allocated here once.
        self._step_scratch: tuple | None = None
        if len(self._groups) == 1 and in_scalar and self.num_pairs:
            k, n = self.num_pairs, len(slots)
            self._step_scratch = (codes, np.empty((self.kinematics.R.shape[0], 9, 4)), np.empty((k, 12)),
                                  np.empty((n, 3)), np.empty(k))
            warm_up_step()  # compiled (or loaded from numba's cache) here, not in a step

    def _plan_bounds(self, plant: Any, kinds: list[str]) -> None:
        """The constants of :meth:`curvature_bounds`, per pair in the caller's order."""
        kin = self.kinematics
        world = kin.world_slot
        k = len(kinds)
        # The bound's kinematics (∂²x/∂q_i∂q_j = ω × ∂x/∂q) needs v = q̇ and unit joint axes:
        # revolute joints and welds only (FrameKinematics.reach_bound is inf otherwise).
        norms = np.sqrt(vecdot(self._vecs, self._vecs))
        # τ per vector: max_j ‖∂x/∂q_j‖ ≤ τ_B + ‖r‖ (point), ≤ ‖l‖ (direction); 0 on the world.
        moving = self._slots != world
        with np.errstate(invalid="ignore"):  # a direction below an unbounded joint: 0·inf
            tau = np.where(moving, np.where(self._is_point, kin.reach_bound()[self._slots], 0.0) + norms, 0.0).reshape(k, 4)
        # Per pair, the bound K = c0 + c1·s + c2·r + c3·s·r + c4·r² on |uᵀ∇²D u|/‖u‖₁², with
        # s = √D and r = ‖x_a0 − x_b0‖ (curvature_bounds' docstring).
        C = np.zeros((k, 5))
        with np.errstate(invalid="ignore"):  # 0·inf below an unbounded joint: NaN, then inf
            for j, kind in enumerate(kinds):
                t0, t1, t2, t3 = tau[j]
                if kind == "line_to_line_angle":
                    T = t1 + t3
                    C[j, :2] = 2.0 * T * T, 2.0 * T
                elif kind == "point_to_point":
                    T = t0 + t2
                    C[j, :2] = 2.0 * T * T, 2.0 * T
                elif kind == "point_to_plane":
                    tr, tl = t0 + t2, t3
                    C[j, 0] = norms[4 * j + 3] * tr + 2.0 * tl * tr
                    C[j, 2] = tl
                elif kind == "point_to_line":
                    tr, tl, L = t0 + t2, t3, norms[4 * j + 3]
                    C[j] = 2.0 * tr * tr * L * L, 2.0 * L * tr + 8.0 * tr * tl, 4.0 * tr * L * tl, 2.0 * tl, 2.0 * tl * tl
                else:  # line_to_line: no closed-form bound (its 1/‖l_a × l_b‖² grows without one)
                    C[j, 0] = np.inf
        C[~np.isfinite(C).all(axis=1)] = np.inf
        C[:, 1:][np.isinf(C[:, 0])] = 0.0
        self._internal = np.arange(k) if self._unsort is None else self._unsort
        self._bound_C = C[self._internal]  # caller order
        self._bounds_key: bytes | None = None
        self._bounds_of: tuple = ()
        self._screen_key: bytes | None = None
        self._screen_of: tuple = ()
        self._at_key: tuple | None = None
        self._at_of: tuple = ()
        self._internal_list = self._internal.tolist()
        # Per pair (kernel order), its blocks on moving bodies: (column offset, slot, is point).
        slots, pts = self._slots.tolist(), self._is_point.tolist()
        self._moving_blocks = [[(3 * b, slots[4 * j + b], pts[4 * j + b]) for b in range(4) if slots[4 * j + b] != world]
                               for j in range(k)]
        # The same blocks as arrays for the compiled curvature_at (slot −1: on the world).
        self._blk_slot = np.where(self._slots.reshape(k, 4) != world, self._slots.reshape(k, 4), -1).astype(np.intp)
        self._blk_point = np.ascontiguousarray(self._is_point.reshape(k, 4))
        self._codes = np.array([KIND_CODES[kind] for kind in kinds], dtype=np.intp)
        #: Whether :meth:`curvature_bounds` bounds any pair (some kinds and joints have no bound).
        self.bounds_curvature = bool(np.isfinite(self._bound_C[:, 0]).any())

    def evaluate(self, context: Any, bias: bool = True, v: np.ndarray | None = None) -> BatchEvaluation:
        """Distances, Jacobians and biases of all pairs at ``context`` (one kinematics update).

        ``bias=False`` skips the bias terms (``biases`` is then all zeros): first-order VFIs and
        the velocity-level task do not use them, and they cost about a third of the evaluation.
        ``v``: the context's velocities, if the caller has them (:meth:`FrameKinematics.update`).
        """
        k, nv = self.num_pairs, self.nv
        kin = self.kinematics
        kin.update(context, bias=bias, v=v)
        if k == 0:
            z6 = np.zeros((0, 6))
            return BatchEvaluation(np.zeros(0), np.zeros((0, nv)), np.zeros(0), z6, z6, z6, z6)
        scratch = self._step_scratch
        if scratch is not None:
            # Fresh outputs every call (callers keep an evaluation while taking another one).
            codes, T, Xd, a, curv = scratch
            X, grad, values = np.empty((k, 12)), np.empty((k, 12)), np.empty(k)
            jacobians, biases = np.empty((k, nv)), np.empty(k)
            plan = self._plan
            batch_step_kernel(kin.R, kin.p, kin.V, kin.A_bias if bias else kin.V, kin.omega, plan.slots, plan.r_F,
                              plan.h, codes, kin.J_origin, kin.world_slot, self._dest, bias, X, grad, values,
                              jacobians, biases, T, Xd, a, curv)
            self._last = (X, grad, values)
            return BatchEvaluation(values, jacobians, biases, X[:, :6], X[:, 6:], grad[:, :6], grad[:, 6:])
        x, xd, a = kin.vector_motion(self._plan, rates=bias)
        X = x.reshape(k, 12)
        Xd = xd.reshape(k, 12) if bias else None
        groups = self._groups
        if len(groups) == 1:
            kernel, r0, r1 = groups[0]
            values, grad, curv = kernel(X, Xd)
        else:
            parts = [kernel(X[r0:r1], None if Xd is None else Xd[r0:r1]) for kernel, r0, r1 in groups]
            values = np.concatenate([p[0] for p in parts])
            grad = np.concatenate([p[1] for p in parts])
            curv = np.concatenate([p[2] for p in parts]) if bias else None
        # J_D = Σ_vectors w·J_origin[slot]: each vector's gradient g as the wrench
        # w = [x × g; δ_point g] on its body's velocity field at the world origin; the biases
        # ∇g·a + curvature. One compiled loop, its rows written in the caller's order.
        grad = np.ascontiguousarray(grad)
        jacobians, biases = distance_rows_kernel(x, grad, a if bias else x, curv if bias else _NO_CURV, self._slots,
                                                 self._plan.h, kin.J_origin, kin.world_slot, self._dest, bias)
        Xi, gi = X, grad
        u = self._unsort
        if u is not None:
            values, X, grad = values[u], X[u], grad[u]
        # Kernel order for X and the gradients, the caller's for the values.
        self._last = (Xi, gi, values)
        return BatchEvaluation(values, jacobians, biases, X[:, :6], X[:, 6:], grad[:, :6], grad[:, 6:])


    def curvature_along(self, context: Any, v: np.ndarray) -> np.ndarray:
        """Every pair's ``D̈`` at the velocity ``v`` with ``v̇ = 0`` — ``vᵀ∇²D v`` (v = q̇) — at
        the positions of the last :meth:`evaluate` (whose poses, Jacobians and gradients it
        reuses), in the caller's pair order. Sets ``context``'s velocities to ``v``; its
        positions must be those of that evaluation."""
        k = self.num_pairs
        if k == 0:
            return np.zeros(0)
        if self._last is None:
            raise RuntimeError("DistanceBatch.curvature_along: evaluate(context) must be called first")
        kin = self.kinematics
        self.plant.SetVelocities(context, v)
        X, grad, _ = self._last
        _, xd, a = kin.vector_motion(self._plan, rates=True, motion=kin.motion_along(context, v))
        Xd = xd.reshape(k, 12)
        if len(self._groups) == 1:
            curv = self._curvature_kernels[0](X, Xd)
        else:
            curv = np.concatenate([ck(X[r0:r1], Xd[r0:r1]) for ck, (_, r0, r1) in zip(self._curvature_kernels,
                                                                                      self._groups)])
        out = vecdot(grad, a.reshape(k, 12)) + curv
        return out if self._unsort is None else out[self._unsort]


    def curvature_bounds(self, speed_l1: float, pairs: np.ndarray) -> np.ndarray:
        """For the pairs ``pairs`` (caller indices), an upper bound on ``|uᵀ∇²D u|`` over every
        velocity ``u`` with ``‖u‖₁ ≤ speed_l1``, at the positions of the last :meth:`evaluate`
        (``inf`` for line–line pairs and below joints other than revolute ones and welds).

        ``D̈ = ∇g·a + ẋᵀ∇²g ẋ`` (v̇ = 0). With unit joint twists and v = q̇, a vector ``x`` fixed
        in a body has ``∂²x/∂q_i∂q_j = ω_min(i,j) × ∂x/∂q_max(i,j)`` (the proximal joint's axis
        crossed with the distal one's tangent), so with ``τ ≥ max_j ‖∂x/∂q_j‖``: ``‖ẋ‖ ≤ τ‖u‖₁``
        and ``‖a‖ ≤ τ‖u‖₁²``. For a point ``τ = τ_B + ‖r‖`` (``τ_B``:
        :meth:`FrameKinematics.reach_bound`, ``r`` from the body origin), for a direction
        ``τ = ‖l‖``. Then ``|∇g·a| ≤ Σ_blocks ‖∇g_blk‖ τ_blk ‖u‖₁²``, with the gradients' norms
        from ``s = √D`` and ``r = ‖x_a0 − x_b0‖`` (point–point ``2s``, angle ``2s`` on each
        line, point–plane ``‖n‖`` and ``r`` on the normal, point–line ``2s‖l‖`` and ``2s·r``),
        and the curvature terms from geometry's kernels: point–point ``2‖ṙ‖²``, point–plane
        ``2‖ṅ‖‖ṙ‖``, angle ``2‖l̇_a − l̇_b‖²``, point–line ``2(‖ṙ‖‖l‖ + r‖l̇‖)² + 8s‖ṙ‖‖l̇‖``
        (``‖r × l‖ = s``)."""
        if self._last is None:
            raise RuntimeError("DistanceBatch.curvature_bounds: evaluate(context) must be called first")
        X, _, values = self._last
        pairs = np.asarray(pairs, dtype=np.intp)
        key = pairs.tobytes()
        if key != self._bounds_key:
            # The rows' constants (the screen asks for the same rows step after step).
            Cp = self._bound_C[pairs]
            at = np.flatnonzero(Cp[:, 2:].any(axis=1))  # the rows whose bound needs r
            self._bounds_key, self._bounds_of = key, (Cp[:, 0].copy(), Cp[:, 1].copy(), at, Cp[at],
                                                      self._internal[pairs[at]])
        c0, c1, at, Cr, rows = self._bounds_of
        s = np.sqrt(np.maximum(values[pairs], 0.0))
        K = c0 + c1 * s
        if len(at):
            Xr = X[rows]  # one gather for both points
            d = Xr[:, 0:3] - Xr[:, 6:9]
            r = np.sqrt(vecdot(d, d))
            K[at] += r * (Cr[:, 2] + Cr[:, 3] * s[at] + Cr[:, 4] * r)
        # (1 + 1e-9): room for the rounding of this bound and of the exact value it stands for.
        return K * (speed_l1 * speed_l1 * (1.0 + 1e-9))

    def screen_need(self, speed_l1: float, pairs: np.ndarray, A_u1: np.ndarray, b0: np.ndarray, dt: float,
                    tolerance: float, fraction: float) -> np.ndarray:
        """Per row of the curvature re-check's screen (pair ``pairs[i]``, ``A u₁`` and ``b0``), whether
        it needs its exact curvature: ``screen_needs_exact(A_u1, b0, curvature_bounds(speed_l1,
        pairs), dt, tolerance)`` with the screen's ``fraction`` (``CURVATURE_SCREEN_FRACTION``), in
        one compiled loop (:mod:`vfi_drake.core.screen_kernel`), at the positions of the last
        :meth:`evaluate`."""
        if self._last is None:
            raise RuntimeError("DistanceBatch.screen_need: evaluate(context) must be called first")
        X, _, values = self._last
        pairs = np.ascontiguousarray(pairs, dtype=np.intp)
        key = pairs.tobytes()
        if key != self._screen_key:
            # The rows' constants (the screen asks for the same rows step after step).
            self._screen_key = key
            self._screen_of = (np.ascontiguousarray(self._bound_C[pairs]), np.ascontiguousarray(self._internal[pairs]))
        C, rows = self._screen_of
        return screen_need_kernel(np.ascontiguousarray(values), np.ascontiguousarray(X), pairs, rows, C,
                                  np.ascontiguousarray(A_u1, dtype=float),
                                  np.ascontiguousarray(b0, dtype=float), float(speed_l1), float(dt), float(tolerance),
                                  float(fraction))

    def curvature_at(self, context: Any, v: np.ndarray, pairs) -> np.ndarray:
        """``vᵀ∇²D v`` (``D̈`` at ``v`` with ``v̇ = 0``) of the pairs ``pairs`` (caller indices),
        what :meth:`curvature_along` gives them, evaluated pair by pair in plain floats (compiled:
        :func:`~vfi_drake.core.pair_scalar_kernel.curvature_rows_kernel`; for a few pairs: no array
        operation per pair kind). Sets ``context``'s velocities to ``v`` where the bias
        accelerations come from Drake (not :attr:`FrameKinematics.bias_from_twists`: then the
        context is left as it is); its positions must be those of the last :meth:`evaluate`."""
        if self._last is None:
            raise RuntimeError("DistanceBatch.curvature_at: evaluate(context) must be called first")
        kin = self.kinematics
        if not kin.bias_from_twists:  # body_motion asks Drake for the biases at the context's v
            self.plant.SetVelocities(context, v)
        # A range compares by its bounds, an index array by its bytes (what tuple(pairs) tells, cheaper).
        key = (pairs if type(pairs) is range else (pairs.dtype.str, pairs.ndim, pairs.tobytes())
               if type(pairs) is np.ndarray else tuple(pairs))
        if key != self._at_key:  # the rows' kernel order and moving bodies (the same rows step after step)
            js = [self._internal_list[i] for i in pairs]
            self._at_key = key
            self._at_of = (np.array(js, dtype=np.intp), sorted({s for j in js for _, s, _ in self._moving_blocks[j]}))
        rows, slots = self._at_of
        VO, A = kin.body_motion(context, v, slots)
        X, grad, _ = self._last
        return curvature_rows_kernel(rows, np.ascontiguousarray(X), np.ascontiguousarray(grad),
                                     self._blk_slot, self._blk_point, kin.p, VO, A, self._codes)


def _small_group(codes: np.ndarray, X: np.ndarray, Xd: np.ndarray | None):
    """The group of small kinds through the compiled plain-float kernels
    (:func:`~vfi_drake.core.pair_scalar_kernel.scalar_group_kernel`, bit for bit
    :func:`~vfi_drake.core.pair_scalar.scalar_rows`): ``(values, gradients, curvatures | None)``."""
    X = np.ascontiguousarray(X)
    if Xd is None:
        values, grad, _ = scalar_group_kernel(codes, X, X, False)
        return values, grad, None
    return scalar_group_kernel(codes, X, np.ascontiguousarray(Xd), True)


def _vector_curvature(kind: str):
    """The curvature alone for a vectorised group (the kernel's own expression where geometry
    has it)."""
    if kind in CURVATURE_KERNELS:
        return CURVATURE_KERNELS[kind]
    kernel = PAIR_KERNELS[kind]
    return lambda X, Xd: kernel(X, Xd)[2]


def _one_pair(kind: str, plant: Any, context: Any, a: Any, b: Any) -> DistanceEvaluation:
    if not hasattr(plant, "CalcJacobianSpatialVelocity"):
        raise TypeError(f"plant must be a MultibodyPlant, got {type(plant).__name__}")
    ta, tb = PAIR_TYPES[kind]
    if not isinstance(a, ta):
        raise TypeError(f"a must be a {ta.__name__} for {kind}, got {type(a).__name__}")
    if not isinstance(b, tb):
        raise TypeError(f"b must be a {tb.__name__} for {kind}, got {type(b).__name__}")
    check_frame_in_plant(plant, a.frame, "a.frame")
    check_frame_in_plant(plant, b.frame, "b.frame")
    r = DistanceBatch(plant, [(kind, a, b)]).evaluate(context)
    return DistanceEvaluation(float(r.values[0]), r.jacobians[0], float(r.biases[0]))


def point_to_point(plant: Any, context: Any, a: Point, b: Point) -> DistanceEvaluation:
    """Squared point–point distance ``‖p_a − p_b‖²`` ([17]), with Jacobian and bias."""
    return _one_pair("point_to_point", plant, context, a, b)


def point_to_line(plant: Any, context: Any, a: Point, b: Line) -> DistanceEvaluation:
    """Squared point–line distance ``‖(p − o) × l‖²`` ([17]; point–static-line in eq. 13)."""
    return _one_pair("point_to_line", plant, context, a, b)


def point_to_plane(plant: Any, context: Any, a: Point, b: Plane) -> DistanceEvaluation:
    """Signed point–plane distance ``nᵀ(p − o)`` ([17]; eq. 14), positive on the normal side."""
    return _one_pair("point_to_plane", plant, context, a, b)


def line_to_line(plant: Any, context: Any, a: Line, b: Line) -> DistanceEvaluation:
    """Squared distance between infinite lines ([17]; eq. 13). Discontinuous at parallelism:
    see :func:`vfi_drake.core.geometry.line_to_line`."""
    return _one_pair("line_to_line", plant, context, a, b)


def line_to_line_angle(plant: Any, context: Any, a: Line, b: Line) -> DistanceEvaluation:
    """Angle distance ``‖l_a − l_b‖² = 2 − 2cos φ`` (eq. 9) with Jacobian (eq. 10) and bias."""
    return _one_pair("line_to_line_angle", plant, context, a, b)


PAIR_EVALUATORS = {
    "point_to_point": point_to_point,
    "point_to_line": point_to_line,
    "point_to_plane": point_to_plane,
    "line_to_line": line_to_line,
    "line_to_line_angle": line_to_line_angle,
}

__all__ = [
    "BatchEvaluation",
    "DistanceBatch",
    "DistanceEvaluation",
    "PAIR_EVALUATORS",
    "PAIR_TYPES",
    "line_to_line",
    "line_to_line_angle",
    "point_to_line",
    "point_to_plane",
    "point_to_point",
]
