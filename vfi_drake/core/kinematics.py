"""Per-step kinematic cache: world coordinates, Jacobians and bias terms of primitives.

For every primitive the robot side provides its world coordinates ``x``, the Jacobian ``J_x``
(w.r.t. ``v``, ``JacobianWrtVariable.kV``) and the bias acceleration ``a_x`` with
``ẋ = J_x v`` and ``ẍ = J_x v̇ + a_x`` (the line Jacobian is paper eq. 8).
They all derive from per-body quantities (every plant frame F is fixed in a body B, and
primitive coordinates are mapped to B once with ``X_BF``), computed once per
:meth:`FrameKinematics.update` because the Drake calls dominate the per-step cost:

* ``R_WB``, ``p_WB`` (pose of B in W),
* ``J_WB = [J_ω; J_v]`` (6×nv spatial velocity Jacobian of B's origin, in W, ``kV``),
* ``A_bias = [α_b; a_b]`` (bias spatial acceleration of B's origin, in W), ``ω = J_ω v``.

For a vector ``r = R_WB r_B`` fixed in B:

* point ``p = p_WB + r``:   ``J_p = J_v − [r]× J_ω``,  ``a_p = a_b + α_b × r + ω × (ω × r)``;
* direction ``l = r``:      ``J_l = −[l]× J_ω``,       ``a_l = α_b × l + ω × (ω × l)``.

A world-frame primitive has ``J = 0`` and ``a = 0`` and triggers no Drake calls.
"""

from __future__ import annotations

from operator import itemgetter
from typing import Any, Iterable

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialAcceleration
from pydrake.multibody.tree import JacobianWrtVariable

from vfi_drake.core.geometry import cross
from vfi_drake.core.motion_kernel import (body_jacobian_kernel, body_origins_kernel, body_rows_kernel,
                                          body_update_kernel, origin_velocity_kernel, twist_bias_kernel,
                                          twist_rows_kernel, vector_motion_kernel)
from vfi_drake.core.motion_kernel import warm_up as warm_up_motion
from vfi_drake.core.primitives import Line, Plane, Point, Primitive
from vfi_drake.core.share_kernel import attached_bodies_kernel
from vfi_drake.core.tree import reach_bounds, welded_to_world

_ZERO3 = np.zeros(3)
# Unbound pybind methods for map(): the per-body conversions iterate in C, not in bytecode.
_MATRIX34 = RigidTransform.GetAsMatrix34
_COEFFS = SpatialAcceleration.get_coeffs
# r @ _NEG_SKEW_3x18 is the row-major flattening of the 3×6 block [−[r]× | 0].
_NEG_SKEW_3x18 = np.zeros((3, 18))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    # For cyclic (i, j, k): [r]×[i, j] = −r_k and [r]×[j, i] = +r_k.
    _NEG_SKEW_3x18[_k, 6 * _i + _j] = 1.0
    _NEG_SKEW_3x18[_k, 6 * _j + _i] = -1.0
_ZERO_EYE_3x6 = np.hstack((np.zeros((3, 3)), np.eye(3)))


def _frame_label(frame: Any) -> str:
    try:
        return f"{frame.scoped_name()}"
    except Exception:  # noqa: BLE001 - a label for an error message must never raise itself
        return repr(frame)


def check_frame_in_plant(plant: Any, frame: Any, argument: str = "frame") -> None:
    """Raise ``ValueError`` (naming ``argument`` and the frame) unless ``frame`` is in ``plant``.

    pydrake returns the same Python object for a plant from ``Frame.GetParentPlant()``, so an
    identity test distinguishes structurally identical plants (e.g. two copies of one model).
    """
    if not (hasattr(frame, "GetParentPlant") and hasattr(frame, "index")):
        raise TypeError(f"{argument} must be a pydrake Frame, got {type(frame).__name__}")
    try:
        parent = frame.GetParentPlant()
    except Exception as exc:  # noqa: BLE001 - frame not yet added to any plant
        raise ValueError(f"{argument} {_frame_label(frame)!r} is not part of any plant") from exc
    if parent is not plant:
        raise ValueError(
            f"{argument} {_frame_label(frame)!r} belongs to a different MultibodyPlant than the "
            "one given"
        )


class FrameKinematics:
    """Cache of the kinematics of the frames of one plant, refreshed by :meth:`update`.

    Every plant frame is rigidly fixed to a body, so the cache works per distinct *body*:
    frames (and the primitives on them) are mapped once, at construction, to body
    coordinates with ``X_BF``, and :meth:`update` computes per body ``R_WB``, ``p_WB``, the
    6×nv Jacobian ``J_WB`` (angular rows first) and ``ω = J_ω v``, plus all bodies' bias
    spatial accelerations ``J̇ v`` at their origins (Drake's ``CalcBiasSpatialAcceleration``):
    from the joints' twists in one compiled loop where that is exact (``_check_twist_bias``),
    else in one ``CalcSpatialAccelerationsFromVdot(v̇ = 0)`` call. Several
    frames on one body (joint frames, hand/elbow markers) thus cost one Drake Jacobian.

    The world body occupies a constant slot (identity pose, zero Jacobian and bias) so
    vectorised code needs no special case for static primitives; it triggers no Drake call.
    """

    def __init__(self, plant: Any, frames: Iterable[Any]) -> None:
        if not hasattr(plant, "CalcJacobianSpatialVelocity"):
            raise TypeError(f"plant must be a MultibodyPlant, got {type(plant).__name__}")
        if not plant.is_finalized():
            raise ValueError("plant must be finalized before building FrameKinematics")
        warm_up_motion()  # the per-step kernels compiled (or loaded from numba's cache) here, not in a step
        self.plant = plant
        self.nv: int = plant.num_velocities()
        self._world = plant.world_frame()
        self._bodies: list[Any] = []
        self._body_slot: dict[int, int] = {}
        # frame index -> (body slot or -1 for world, R_BF, p_BF)
        self._frame_map: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        world_body = int(plant.world_body().index())
        entries: list[tuple[int, int, np.ndarray]] = []  # (frame index, body index or -1, X_BF)
        bodies: dict[int, Any] = {}
        for i, frame in enumerate(frames):
            check_frame_in_plant(plant, frame, f"frames[{i}]")
            key = int(frame.index())
            body = frame.body()
            bkey = int(body.index())
            if bkey != world_body:
                bodies.setdefault(bkey, body)
            entries.append((key, -1 if bkey == world_body else bkey, frame.GetFixedPoseInBodyFrame().GetAsMatrix34()))
        # Bodies welded to the world (directly or through other welds) come last: their Jacobian
        # and bias are zero, so update makes no Jacobian or bias call for them (their pose is read
        # every update: a weld's offset is a context parameter).
        static = welded_to_world(plant, list(bodies.values()))
        for bkey in sorted(bodies, key=lambda b: b in static):  # stable: first-seen order otherwise
            self._body_slot[bkey] = len(self._bodies)
            self._bodies.append(bodies[bkey])
        for key, bkey, X_BF in entries:
            if key not in self._frame_map:
                self._frame_map[key] = (-1 if bkey < 0 else self._body_slot[bkey], X_BF[:, :3].copy(), X_BF[:, 3].copy())
        self._num_moving = len(self._bodies) - len(static)
        self._moving_bodies = self._bodies[:self._num_moving]
        self._static_bodies = self._bodies[self._num_moving:]
        m = len(self._bodies)
        #: Slot of the world body in the stacked arrays (the last one).
        self.world_slot: int = m
        self._body_frames = [body.body_frame() for body in self._bodies]
        self._body_indices = [int(body.index()) for body in self._bodies]
        self._moving_indices = self._body_indices[:self._num_moving]
        # The moving bodies' entries of CalcSpatialAccelerationsFromVdot's list, picked in C.
        self._pick_moving = (itemgetter(*self._moving_indices) if self._num_moving > 1
                             else (lambda accs: (accs[self._moving_indices[0]],)) if self._num_moving else None)
        self.R = np.zeros((m + 1, 3, 3))
        self.R[m] = np.eye(3)
        self.p = np.zeros((m + 1, 3))
        self._J_body = np.zeros((m + 1, 6, self.nv))  # rows: angular (3) then translational (3)
        self._A_bias = np.zeros((m + 1, 6))  # [α_b; a_b], see the A_bias property
        self._bias_valid = True
        self._bias_context = None
        self.omega = np.zeros((m + 1, 3))
        self.V = np.zeros((m + 1, 6))  # V_WB = J v, [ω; v]
        self.v = np.zeros(self.nv)
        #: The positions of the last update, once :meth:`track_positions` was called (else None).
        self.q: np.ndarray | None = None
        self._track_q = False
        self._vdot0 = np.zeros(self.nv)
        self._jw = JacobianWrtVariable.kV
        self._J_body_valid = True
        self._J_origin = np.zeros((m + 1, 6, self.nv))
        self._reach: np.ndarray | None = None
        self._motion_plans: dict[tuple, tuple] = {}  # body_motion's slots -> (kept slots, frames, index)
        self._plan_jacobians()
        self._twist_bias = self._check_twist_bias()
        self._updated = False

    def _plan_jacobians(self) -> None:
        """Which Drake Jacobians an update needs. Column j of a body's spatial Jacobian at the
        world origin is joint j's twist, the same for every body the joint moves, so the bodies
        on one branch share the Jacobian of the branch's deepest body (masked to each body's own
        joints): one Drake call per branch ("source") instead of one per body. Checked here, at a
        random configuration, body by body against Drake; a body whose check fails is its own
        source."""
        plant, m, nv = self.plant, len(self._bodies), self.nv
        self._sources: list[int] = []
        self._source_of = np.zeros(m, dtype=np.intp)
        self._mask = np.zeros((m, nv))
        if not m:
            return
        ctx = plant.CreateDefaultContext()
        rng = np.random.default_rng(0)
        plant.SetPositions(ctx, plant.GetPositions(ctx) + rng.uniform(-0.5, 0.5, plant.num_positions()))
        W = self._world
        J0 = []
        for b, f in zip(self._bodies, self._body_frames):
            X = plant.EvalBodyPoseInWorld(ctx, b)
            p_BO = X.rotation().inverse().multiply(-X.translation())
            J0.append(plant.CalcJacobianSpatialVelocity(ctx, self._jw, f, p_BO, W, W))
        masks = [np.any(np.abs(J) > 0.0, axis=0) for J in J0]
        for i in sorted(range(m), key=lambda i: -int(masks[i].sum())):
            for k, src in enumerate(self._sources):
                if np.all(masks[src] >= masks[i]) and np.allclose(J0[src] * masks[i], J0[i], rtol=0.0, atol=1e-12):
                    self._source_of[i] = k
                    break
            else:
                self._source_of[i] = len(self._sources)
                self._sources.append(i)
            self._mask[i] = masks[i]
        self._source_frames = [self._body_frames[i] for i in self._sources]
        self._source_slots = np.array(self._sources, dtype=np.intp)

    def _check_twist_bias(self) -> bool:
        """Whether the bias accelerations can come from the joints' twists, the columns of
        ``J_origin`` (:func:`~vfi_drake.core.motion_kernel.twist_bias_kernel`: exact for trees of
        1-DOF joints whose twists are fixed in their parents, numbered parent first, as Drake
        numbers revolute and prismatic joints) instead of Drake's ``CalcSpatialAccelerationsFromVdot``
        (~10 µs a step, most of it converting its list). Checked here, at a random state,
        against Drake; a plant that fails (e.g. a ball or floating joint) keeps Drake's call."""
        if not self._num_moving:
            return False
        plant = self.plant
        ctx = plant.CreateDefaultContext()
        rng = np.random.default_rng(2)
        plant.SetPositions(ctx, plant.GetPositions(ctx) + rng.uniform(-0.5, 0.5, plant.num_positions()))
        plant.SetVelocities(ctx, rng.uniform(-1.0, 1.0, self.nv))
        self._twist_bias = False
        self.update(ctx, bias=True)
        ref = self._A_bias.copy()
        got = np.zeros_like(ref)
        twist_bias_kernel(self._J_origin, self.v, self.p, self._num_moving, got)
        return bool(np.allclose(got, ref, rtol=1e-9, atol=1e-9 * (1.0 + float(np.max(np.abs(ref))))))

    @property
    def bias_from_twists(self) -> bool:
        """Whether the bias accelerations come from the joints' twists (``_check_twist_bias``):
        then a bias at another velocity (:meth:`body_motion`, :meth:`motion_along`) costs one
        compiled loop and no Drake call."""
        return self._twist_bias

    @property
    def bodies(self) -> tuple[Any, ...]:
        """The distinct non-world bodies carrying the registered frames, in slot order."""
        return tuple(self._bodies)

    def _lookup(self, frame: Any) -> tuple[int, np.ndarray, np.ndarray]:
        check_frame_in_plant(self.plant, frame)
        try:
            slot, R_BF, p_BF = self._frame_map[int(frame.index())]
        except KeyError:
            raise ValueError(
                f"frame {_frame_label(frame)!r} was not registered with this FrameKinematics"
            ) from None
        return (self.world_slot if slot < 0 else slot), R_BF, p_BF

    def slot(self, frame: Any) -> int:
        """Row of ``frame``'s body in the stacked arrays (``world_slot`` for the world body)."""
        return self._lookup(frame)[0]

    def to_body(self, frame: Any, r_F: np.ndarray, is_point: bool) -> tuple[int, np.ndarray]:
        """``(slot, r_B)``: a point (``p_B = X_BF p_F``) or direction (``R_BF l_F``) of ``frame``
        in its body's coordinates, as :meth:`vector_states` expects."""
        slot, R_BF, p_BF = self._lookup(frame)
        r_B = R_BF @ np.asarray(r_F, dtype=float)
        return slot, (r_B + p_BF if is_point else r_B)

    def update(self, context: Any, bias: bool = True, v: np.ndarray | None = None) -> None:
        """Recompute every body's pose, Jacobian, velocity and (``bias``) bias acceleration.

        ``bias=False`` defers the bias accelerations until something asks for them
        (:meth:`vector_states`, :meth:`state`, ``vector_motion(rates=True)``, the ``A_bias``
        attribute): first-order (velocity-level) control without a discrete-time correction never
        does. Where they come from Drake (no twist identity, :attr:`bias_from_twists`),
        ``context`` must then be left unchanged until the next update. ``v``: the context's
        velocities, when the caller has them (saves reading them back).
        """
        plant = self.plant
        m = len(self._bodies)
        self.v = plant.GetVelocities(context) if v is None else np.ascontiguousarray(v, dtype=float)
        self.q = plant.GetPositions(context) if self._track_q else None
        if m:
            W, jw = self._world, self._jw
            # Lists first and one bulk copy each: per-element numpy assignment costs more
            # than the Drake calls themselves (this runs every control step).
            pose = plant.EvalBodyPoseInWorld
            # Every pose read, the static bodies' too: a weld's offset is a context parameter
            # (FixedOffsetFrame), which a caller may change between updates.
            X = np.array([*map(_MATRIX34, map(pose, [context] * len(self._bodies), self._bodies))])
            # One Jacobian at the world origin per branch (_plan_jacobians), transposed: Drake's
            # are column-major, their transposes C-ordered views.
            O = body_origins_kernel(X, self._source_slots)  # the world origin in each source's frame
            if len(self._sources) == 1:  # one branch (the usual case): no stacking
                src_T = plant.CalcJacobianSpatialVelocity(context, jw, self._source_frames[0], O[0], W, W).T[None]
            else:
                src_T = np.array([plant.CalcJacobianSpatialVelocity(context, jw, f, O[k], W, W).T
                                  for k, f in enumerate(self._source_frames)])
            # R, p, the masked Jacobians and the body-origin velocities v_Bo = v_O + ω × p_B.
            body_update_kernel(X, src_T, self._source_of, self._mask, self.v, self.R, self.p, self._J_origin,
                               self.omega, self.V)
        else:
            origin_velocity_kernel(self._J_origin, self.v, self.p, self.omega, self.V)
        self._J_body_valid = False
        self._bias_context = context
        self._bias_valid = not m
        if bias:
            self._calc_bias()
        elif m and self._twist_bias:
            self.v = self.v.copy()  # the deferred twist bias reads it later; the caller's array may change
        self._updated = True

    def track_positions(self) -> None:
        """From the next :meth:`update` on, record its positions in :attr:`q` (~1 µs an update)."""
        self._track_q = True

    def copy_from(self, source: "FrameKinematics", slots: np.ndarray, R_off: np.ndarray, p_off: np.ndarray,
                  context: Any) -> None:
        """:meth:`update` at ``source``'s last state without a Drake call (its plant may be another
        copy of the model): body slot i is fixed in ``source``'s slot ``slots[i]`` (``world_slot``:
        the world) at the pose ``(R_off[i], p_off[i])``, so it has that body's velocity field
        (``J_origin``) and its pose composed with the offset. ``context``: this plant's at that state."""
        m = len(self._bodies)
        if len(slots) != m or source.nv != self.nv:
            raise ValueError(f"copy_from: {len(slots)} slots for {m} bodies, nv {source.nv} for {self.nv}")
        self.v, self.q = source.v.copy(), source.q if self._track_q else None
        if m:  # one compiled loop (the numpy version is tests/test_scene_shared_kinematics.py's reference)
            attached_bodies_kernel(source.R, source.p, source.J_origin, slots, R_off, p_off, self.R, self.p,
                                   self._J_origin)
        origin_velocity_kernel(self._J_origin, self.v, self.p, self.omega, self.V)
        self._J_body_valid, self._bias_context, self._bias_valid, self._updated = False, context, not m, True

    @property
    def J(self) -> np.ndarray:
        """Every slot's spatial velocity Jacobian of its body's origin (m+1, 6, nv), ``[J_ω; J_v]``
        (``J_v = J_v^O − [p_WB]× J_ω``), computed on first use after an update."""
        if not self._J_body_valid:
            self._J_body = body_jacobian_kernel(self._J_origin, self.p)
            self._J_body_valid = True
        return self._J_body

    @property
    def J_origin(self) -> np.ndarray:
        """Every slot's spatial velocity Jacobian at the *world origin* (m+1, 6, nv):
        ``[J_ω; J_v + [p_WB]× J_ω]``, the velocity field of the body at the origin, so that a
        point or direction ``x`` (world coordinates) moves with ``ẋ = J_v^O v + δ_point ω × x``
        whatever its body. Column j is joint j's twist (zero if j does not move the body)."""
        return self._J_origin

    def motion_along(self, context: Any, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(V, A, ω)`` of every body slot for the velocity ``v`` at the positions of the last
        :meth:`update` (its poses and Jacobians are reused): ``V = J v``, the bias spatial
        accelerations ``A`` at velocity ``v`` (``v̇ = 0``) and ``ω``. ``context`` must hold those
        positions and velocities ``v`` (the caller sets them). Leaves the cache as it was."""
        m = len(self._bodies)
        V, A, omega = np.empty((m + 1, 6)), np.zeros((m + 1, 6)), np.empty((m + 1, 3))
        origin_velocity_kernel(self._J_origin, np.ascontiguousarray(v, dtype=float), self.p, omega, V)
        if m and self._twist_bias:
            twist_bias_kernel(self._J_origin, np.ascontiguousarray(v, dtype=float), self.p, self._num_moving, A)
        elif m:
            accs = self.plant.CalcSpatialAccelerationsFromVdot(context, self._vdot0)
            if self._num_moving:  # faster than from a list; the static bodies' rows stay zero
                A[:self._num_moving] = np.array([*map(_COEFFS, self._pick_moving(accs))])
        return V, A, omega

    def reach_bound(self) -> np.ndarray:
        """Per slot (m+1,), a bound on ``max_j ‖∂p_B/∂q_j‖`` at every configuration: the largest
        speed one joint at unit rate can give the body's origin (world slot: 0). A revolute
        joint's is ``‖p_B − o_j‖`` at most (``o_j`` its frame origin, on its unit axis), and that
        distance at most the sum of the fixed offsets along the tree from B up to the joint
        (body origin → inboard joint's origin → parent's origin, every offset fixed in one
        body). ``inf`` for a body below a joint that is neither revolute nor a weld."""
        if self._reach is None:
            self._reach = reach_bounds(self.plant, self._bodies)
        return self._reach

    def body_motion(self, context: Any, v: np.ndarray, slots: Iterable[int]) -> tuple[np.ndarray, np.ndarray]:
        """``(VO, A)`` (each (m+1, 6)), filled on the rows of the body slots in ``slots`` (world
        excluded; the other rows are zero): the velocity field at the world origin ``J_origin v``
        (``[ω; v_O]``) and the bias acceleration ``[α; a_B]`` of the body's origin (``v̇ = 0``), at the
        velocity ``v`` and the positions of the last :meth:`update` (their positions: :attr:`p`).
        ``context`` must hold those positions and velocities ``v`` (the caller sets them). Leaves
        the cache as it was."""
        key = tuple(slots)
        plan = self._motion_plans.get(key)
        if plan is None:  # the slots' frames and kernel index, the same ones step after step
            kept = [s for s in key if s != self.world_slot]
            if len(self._motion_plans) >= 256:
                self._motion_plans.clear()
            plan = self._motion_plans[key] = (kept, [self._body_frames[s] for s in kept],
                                              np.array(kept, dtype=np.intp))
        slots, frames, index = plan
        if not slots:
            m1 = len(self._bodies) + 1
            return np.zeros((m1, 6)), np.zeros((m1, 6))
        if self._twist_bias:
            return twist_rows_kernel(self._J_origin, np.ascontiguousarray(v, dtype=float), self.p, index)
        plant = self.plant
        if len(slots) <= 4:  # one bias call per body costs less than all bodies' accelerations
            W, jw, bias = self._world, self._jw, plant.CalcBiasSpatialAcceleration
            A = [bias(context, jw, f, _ZERO3, W, W).get_coeffs() for f in frames]
        else:
            accs = plant.CalcSpatialAccelerationsFromVdot(context, self._vdot0)
            A = [accs[self._body_indices[s]].get_coeffs() for s in slots]
        return body_rows_kernel(self._J_origin, np.ascontiguousarray(v, dtype=float), index, np.array(A))

    def _calc_bias(self) -> None:
        m = len(self._bodies)
        if m and not self._bias_valid and self._twist_bias:
            twist_bias_kernel(self._J_origin, self.v, self.p, self._num_moving, self._A_bias)
        elif m and not self._bias_valid:
            accs = self.plant.CalcSpatialAccelerationsFromVdot(self._bias_context, self._vdot0)
            if self._num_moving:  # the static bodies' rows stay zero
                self._A_bias[:self._num_moving] = np.array([*map(_COEFFS, self._pick_moving(accs))])
        self._bias_valid = True

    @property
    def A_bias(self) -> np.ndarray:
        """Bias spatial accelerations ``[α_b; a_b]`` (m+1, 6), computed on first use after an update."""
        if not self._bias_valid:
            self._calc_bias()
        return self._A_bias

    def vector_states(
        self, slots: np.ndarray, r_F: np.ndarray, is_point: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised states of ``n`` vectors fixed in bodies.

        ``slots`` (n,) body slots, ``r_F`` (n, 3) coordinates in those bodies' frames (see
        :meth:`to_body`), ``is_point`` (n,) bool: points get the body origin's
        position/velocity/acceleration added, directions do not. Returns ``x`` (n, 3), ``J`` (n, 3, nv), ``a`` (n, 3).
        """
        if not self._updated:
            raise RuntimeError("FrameKinematics.update(context) must be called first")
        n = len(slots)
        r = np.einsum("nij,nj->ni", self.R[slots], r_F)
        pt = is_point.astype(float)[:, None]
        x = r + pt * self.p[slots]
        # G = [−[r]× | δ_point I] (n, 3, 6) maps the frame's spatial quantities [ω; v] to the
        # vector's, so the Jacobian and the velocity-independent bias are one matmul each.
        G = (r @ _NEG_SKEW_3x18).reshape(n, 3, 6) + pt[:, :, None] * _ZERO_EYE_3x6
        Jx = G @ self.J[slots]
        w = self.omega[slots]
        a = (G @ self.A_bias[slots][:, :, None])[:, :, 0] + cross(w, cross(w, r))
        return x, Jx, a

    def plan(self, slots: np.ndarray, r_F: np.ndarray, is_point: np.ndarray) -> "VectorPlan":
        """Precompute what :meth:`vector_states` needs for a fixed set of vectors."""
        return VectorPlan(np.asarray(slots, dtype=np.intp), np.asarray(r_F, dtype=float).reshape(-1, 3),
                          np.asarray(is_point, dtype=bool))

    def vector_motion(self, plan: "VectorPlan", rates: bool = True, motion: tuple | None = None
                      ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """The control-loop form of :meth:`vector_states` for a :class:`VectorPlan`.

        Returns ``x`` (n, 3), ``ẋ`` (n, 3) and ``a`` (n, 3); the Jacobians themselves are never
        formed: callers contract their gradients with :attr:`J_origin` (``g·ẋ = w·V^O`` with the
        wrench ``w = [x × g; δ_point g]``). ``rates=False`` returns ``None`` for ``ẋ`` and ``a``
        (and needs no bias accelerations). ``motion``: ``(V, A, ω)`` of :meth:`motion_along` to
        use instead of the cached ones.

        Per body, ``[x; ẋ; a] = T_B [r_B; δ_point]`` with the 9×4 matrix
        ``T_B = [[R, p], [[ω]×R, v_B], [([α]× + [ω]×²)R, a_B]]`` (``ẋ = v_B + ω × r``,
        ``a = a_B + α × r + ω × (ω × r)``, ``r = R r_B``), so every vector costs one row of one
        batched product (one compiled loop: :func:`~vfi_drake.core.motion_kernel.vector_motion_kernel`).
        """
        if not self._updated:
            raise RuntimeError("FrameKinematics.update(context) must be called first")
        if not rates:
            x, _, _ = vector_motion_kernel(self.R, self.p, self.V, self._A_bias, self.omega, plan.slots, plan.r_F,
                                           plan.h, False)
            return x, None, None
        if motion is None:  # the cache's own arrays, C-ordered
            return vector_motion_kernel(self.R, self.p, self.V, self.A_bias, self.omega, plan.slots, plan.r_F, plan.h,
                                        True)
        V, A, omega = motion
        return vector_motion_kernel(self.R, self.p, np.ascontiguousarray(V), np.ascontiguousarray(A),
                                    np.ascontiguousarray(omega), plan.slots, plan.r_F, plan.h, True)

    def state(self, primitive: Primitive) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, J_x, a_x)`` of one primitive: shapes (d,), (d, nv), (d,), d = 3 or 6.

        Point: ``x = p``; Line: ``x = (o, l)``; Plane: ``x = (o, n)``.
        """
        if isinstance(primitive, Point):
            entries = [(primitive.p_F, True)]
        elif isinstance(primitive, (Line, Plane)):
            d_F = primitive.direction_F if isinstance(primitive, Line) else primitive.normal_F
            entries = [(primitive.p_F, True), (d_F, False)]
        else:
            raise TypeError(f"primitive must be a Point, Line or Plane, got {type(primitive).__name__}")
        mapped = [self.to_body(primitive.frame, r, pt) for r, pt in entries]
        s = mapped[0][0]
        vecs = np.stack([r_B for _, r_B in mapped])
        is_pt = np.array([pt for _, pt in entries])
        x, Jx, a = self.vector_states(np.full(len(vecs), s), vecs, is_pt)
        return x.reshape(-1), Jx.reshape(-1, self.nv), a.reshape(-1)


class VectorPlan:
    """Fixed per-vector data for :meth:`FrameKinematics.vector_motion` (built by ``plan``):
    ``slots`` (n,), ``r_F`` (n, 3) the vectors in their bodies' frames, ``h`` (n,) = ``δ_point``
    (1.0 for a point, 0.0 for a direction), each C-ordered for the compiled kernel."""

    def __init__(self, slots: np.ndarray, r_F: np.ndarray, is_point: np.ndarray) -> None:
        self.slots = np.ascontiguousarray(slots, dtype=np.intp)
        self.r_F = np.ascontiguousarray(r_F, dtype=float)
        self.h = np.ascontiguousarray(is_point, dtype=float)


__all__ = ["FrameKinematics", "VectorPlan", "check_frame_in_plant"]
