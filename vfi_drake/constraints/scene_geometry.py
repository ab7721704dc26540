"""Geometry helpers of the scene-collision kind: shape descriptions for the feature rows, witness
jumps, body look-up, the per-state kinematics of the bodies carrying collision geometry and the
tunnelling guard's bounds (see :mod:`vfi_drake.constraints.scene_collision`)."""

from __future__ import annotations

import functools
import operator

import numpy as np
from pydrake.geometry import Box, Capsule, Convex, Cylinder, Mesh, Sphere
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex

from vfi_drake.core.geometry import cross
from vfi_drake.core.feature_row_kernel import feature_drift_kernel, feature_rows_kernel, warm_up as warm_up_feature_rows
from vfi_drake.core.kinematics import FrameKinematics
from vfi_drake.core.rate_kernel import point_rates_kernel, warm_up as warm_up_rates
from vfi_drake.core.row_kernel import NO_BIAS, normal_rows_kernel, warm_up as warm_up_rows, witness_rows_kernel
from vfi_drake.core.share_kernel import warm_up as warm_up_share
from vfi_drake.core.shape_features import ConvexCore, box_core, capsule_core, cylinder_core, polytope_core, sphere_core
from vfi_drake.core.tree import inboard_joints


_COEFFS = operator.methodcaller("get_coeffs")
_EYE4 = np.eye(4)


def witness_jump(w0, w1, tol: float) -> bool:
    """Whether the witness geometry ``(id_A, p_ACa, p_BCb, n̂)`` changed by more than ``tol``
    (either witness point in its geometry frame, or the unit normal) between two queries."""
    id0, a0, b0, n0 = w0
    id1, a1, b1, n1 = w1
    if id1 != id0:  # the same pair reported the other way round
        a1, b1, n1 = b1, a1, -n1
    return bool(np.linalg.norm(a1 - a0) > tol or np.linalg.norm(b1 - b0) > tol or np.linalg.norm(n1 - n0) > tol)


def convex_core(shape) -> ConvexCore | None:
    """The ``shape_features`` description of a box, capsule, sphere, cylinder (its
    circumscribed prism) or convex mesh (its hull, as SceneGraph takes a mesh for proximity);
    None for anything else."""
    if isinstance(shape, Box):
        return box_core([shape.width(), shape.depth(), shape.height()])
    if isinstance(shape, Capsule):
        return capsule_core(shape.radius(), shape.length())
    if isinstance(shape, Sphere):
        return sphere_core(shape.radius())
    if isinstance(shape, Cylinder):
        return _cylinder_core(float(shape.radius()), float(shape.length()))
    if isinstance(shape, (Convex, Mesh)):
        if shape.source().is_path():
            return _mesh_file_core(str(shape.source().path()), tuple(float(x) for x in shape.scale3()))
        return _hull_core(shape)
    return None


@functools.lru_cache(maxsize=256)
def _cylinder_core(radius: float, length: float) -> ConvexCore:
    """A cylinder's prism core (cached: it is rebuilt for every scene model otherwise)."""
    return cylinder_core(radius, length)


@functools.lru_cache(maxsize=256)
def _mesh_file_core(path: str, scale: tuple[float, float, float]) -> ConvexCore:
    """The hull core of a mesh file (cached: every scene model of a scenario loads the same meshes)."""
    return _hull_core(Convex(path, np.array(scale)))


def _hull_core(shape) -> ConvexCore:
    hull = shape.GetConvexHull()
    V = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    faces = [[hull.element(f).vertex(k) for k in range(hull.element(f).num_vertices())] for f in range(hull.num_faces())]
    return polytope_core(V, faces, "convex")


class SceneKinematics:
    """Poses, Jacobians and bias accelerations of the bodies carrying collision geometry, for
    the rows of many points at once (:class:`~vfi_drake.core.kinematics.FrameKinematics`: one
    Drake Jacobian per kinematic branch and one bias call per state, instead of one of each per
    body and query). Refreshed on first use after :meth:`invalidate` (the owner calls it
    whenever it sets the plant's state).

    ``source_plant``: another copy of the model (the controller's plant, the same q/v indexing):
    at a state where a :class:`FrameKinematics` of that plant is already up to date, :meth:`share`
    has the refresh copy its arrays instead of asking Drake again (:meth:`FrameKinematics.copy_from`),
    for every body here that is one of its bodies (by model instance and name) or welded to one
    of them or to the world. Which bodies correspond is checked here, at a random state, against
    this plant's own update (``SHARE_TOLERANCE``); the weld offsets are this plant's default
    parameters. ``sharing`` (on) switches it off."""

    #: How close (absolute, scaled by the largest entry) shared arrays must be to the own update's.
    SHARE_TOLERANCE = 1e-12

    def __init__(self, plant: MultibodyPlant, context, bodies, source_plant: MultibodyPlant | None = None) -> None:
        self.context = context
        self.plant = plant
        bodies = sorted({int(b.index()): b for b in bodies}.values(), key=lambda b: int(b.index()))
        self._kin = FrameKinematics(plant, [b.body_frame() for b in bodies])
        self._slot = {int(b.index()): self._kin.slot(b.body_frame()) for b in bodies}
        self._fresh = False
        self._other = None
        self._armed = None  # the plan of the next refresh (share)
        self._plan: tuple | None = None  # (source, its slots, R_off, p_off) of the last source shared
        #: Whether :meth:`share` may be used; whether the last refresh copied a source's arrays.
        self.sharing, self.last_shared = True, False
        self._source_plant = source_plant
        self._attach = self._plan_share(source_plant) if source_plant is not None else None
        warm_up_rows()  # the row kernels compiled (or loaded from numba's cache) here, not in a step
        warm_up_rates()
        warm_up_feature_rows()
        warm_up_share()

    def _plan_share(self, source_plant: MultibodyPlant) -> tuple | None:
        """Per body slot, the bodies of ``source_plant`` it is fixed in, nearest first (the body
        itself, then up its welds), by index, ``-1`` for the world, with the offsets ``R_off``,
        ``p_off`` per slot and candidate; None when a body has none or the check fails."""
        plant, kin = self.plant, self._kin
        if (plant.num_positions(), plant.num_velocities()) != (source_plant.num_positions(), source_plant.num_velocities()):
            return None
        inboard, world = inboard_joints(plant), int(plant.world_body().index())

        def key(p, b):
            return p.GetModelInstanceName(b.model_instance()), b.name()

        source_of = {key(source_plant, source_plant.get_body(i)): i for i in map(BodyIndex, range(source_plant.num_bodies()))}
        ctx, src_ctx = plant.CreateDefaultContext(), source_plant.CreateDefaultContext()
        rng = np.random.default_rng(3)
        x = np.concatenate((plant.GetPositions(ctx) + rng.uniform(-0.5, 0.5, plant.num_positions()),
                            rng.uniform(-1.0, 1.0, plant.num_velocities())))
        plant.SetPositionsAndVelocities(ctx, x)
        source_plant.SetPositionsAndVelocities(src_ctx, x)
        chains = []  # per slot: [(source body index or -1, X_CB 3x4), ...]
        for body in kin.bodies:
            X_WB, chain, b = plant.EvalBodyPoseInWorld(ctx, body), [], body
            while True:
                if int(b.index()) == world:
                    chain.append((-1, X_WB.GetAsMatrix34()))
                    break
                i = source_of.get(key(plant, b))
                if i is not None:  # the body itself at exactly the identity (a copy), else the weld's offset
                    chain.append((int(i), np.hstack((np.eye(3), np.zeros((3, 1)))) if b is body
                                  else plant.EvalBodyPoseInWorld(ctx, b).InvertAndCompose(X_WB).GetAsMatrix34()))
                joint = inboard.get(int(b.index()))
                if joint is None or joint.type_name() != "weld":
                    break
                b = joint.parent_body()
            if not chain:
                return None
            chains.append(chain)
        # Every candidate against this plant's own update at the random state: pose and velocity
        # field one by one, then the whole copy (all arrays, the lazy Jacobians and biases too).
        kin.update(ctx, bias=True)
        ref = [a.copy() for a in (kin.R, kin.p, kin.J_origin, kin.omega, kin.V, kin.J, kin.A_bias)]
        cands = sorted({i for chain in chains for i, _ in chain if i >= 0})
        frames = [source_plant.get_body(BodyIndex(i)).body_frame() for i in cands]
        src = FrameKinematics(source_plant, frames)
        src.update(src_ctx, bias=False)
        src_slot = {i: src.slot(f) for i, f in zip(cands, frames)}
        src_slot[-1] = src.world_slot
        close = self._close
        kept = []
        for s, chain in enumerate(chains):
            ok = []
            for i, X in chain:
                R_s, p_s = src.R[src_slot[i]], src.p[src_slot[i]]
                if (close(R_s @ X[:, :3], ref[0][s]) and close(p_s + R_s @ X[:, 3], ref[1][s])
                        and close(src.J_origin[src_slot[i]], ref[2][s])):
                    ok.append((i, X))
            if not ok:
                return None
            kept.append(ok)
        # The whole copy from each slot's nearest candidate (the others' poses and fields were
        # checked above; the rest follows from them through the same kernels).
        slots = np.array([src_slot[ok[0][0]] for ok in kept], dtype=np.intp)
        kin.copy_from(src, slots, *self._offsets([ok[0][1] for ok in kept]), ctx)
        got = (kin.R, kin.p, kin.J_origin, kin.omega, kin.V, kin.J, kin.A_bias)
        return kept if all(close(a, b) for a, b in zip(got, ref)) else None

    @staticmethod
    def _offsets(X: list) -> tuple[np.ndarray, np.ndarray]:
        """``R_off`` (m, 3, 3) and ``p_off`` (m, 3) of m 3×4 offsets, C-ordered."""
        X = np.array(X, dtype=float).reshape(-1, 3, 4)
        return np.ascontiguousarray(X[:, :, :3]), np.ascontiguousarray(X[:, :, 3])

    @classmethod
    def _close(cls, a: np.ndarray, b: np.ndarray) -> bool:
        return bool(np.allclose(a, b, rtol=0.0, atol=cls.SHARE_TOLERANCE * (1.0 + float(np.max(np.abs(b), initial=0.0)))))

    def invalidate(self) -> None:
        self._fresh = False
        self._armed = None

    def share(self, source: FrameKinematics, q: np.ndarray, v: np.ndarray) -> bool:
        """Have the next refresh (until :meth:`invalidate`) copy ``source``'s arrays: when sharing
        is on and planned (``source_plant``), ``source`` is a cache of that plant covering this
        one's bodies (themselves or a body they are welded to) and its last update was at exactly
        ``(q, v)``, the state the owner set (it records its positions from the first call with it
        on: :meth:`FrameKinematics.track_positions`). Returns whether it will."""
        attach = self._attach
        if attach is None or not self.sharing or not isinstance(source, FrameKinematics):
            return False
        plan = self._plan
        if plan is None or plan[0] is not source:
            plan = self._plan = (source, None)
            if source.plant is self._source_plant:
                index = {int(b.index()): s for s, b in enumerate(source.bodies)}
                index[-1] = source.world_slot
                # Per slot its nearest candidate the source covers (the body, else up its welds).
                pick = [next(((index[i], X) for i, X in ok if i in index), None) for ok in attach]
                if None not in pick:
                    source.track_positions()  # its q from its next update on
                    plan = self._plan = (source, np.array([s for s, _ in pick], dtype=np.intp),
                                         *self._offsets([X for _, X in pick]))
        if plan[1] is None or source.q is None:
            return False
        if source.q.tobytes() != np.asarray(q, dtype=float).tobytes() or \
                source.v.tobytes() != np.asarray(v, dtype=float).tobytes():
            return False
        self._armed = plan
        return True

    def _cache(self) -> FrameKinematics:
        if not self._fresh:
            armed = self._armed
            if armed is not None:
                self._kin.copy_from(armed[0], armed[1], armed[2], armed[3], self.context)
            else:
                self._kin.update(self.context, bias=False)
            self._fresh, self.last_shared = True, armed is not None
        return self._kin

    @property
    def cache(self) -> FrameKinematics:
        """The per-body cache at the owner's state (refreshed here if it is not)."""
        return self._cache()

    def slot(self, body) -> int:
        """The row of ``body`` in the stacked per-body arrays."""
        return self._slot[int(body.index())]

    def pose(self, body) -> np.ndarray:
        """4×4 pose of ``body`` in the world."""
        return self.slot_pose(self._slot[int(body.index())])

    def slot_pose(self, i: int) -> np.ndarray:
        """4×4 world pose of the body in slot ``i`` (:meth:`slot`)."""
        kin = self._cache()
        X = _EYE4.copy()  # np.eye(4)'s values, without its Python wrapper
        X[:3, :3], X[:3, 3] = kin.R[i], kin.p[i]
        return X

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Every body's world rotation (m+1, 3, 3) and origin (m+1, 3), by :meth:`slot` (the
        cache's own arrays: read them, do not write)."""
        kin = self._cache()
        return kin.R, kin.p

    def to_body(self, slots: np.ndarray, p_W: np.ndarray) -> np.ndarray:
        """World points ``p_W`` (m, 3) in the frames of the bodies ``slots`` (m,)."""
        kin = self._cache()
        return np.einsum("mji,mj->mi", kin.R[slots], p_W - kin.p[slots])

    def normal_rows(self, rows: np.ndarray, slots: np.ndarray, p_B: np.ndarray, n: np.ndarray, k: int,
                    with_bias: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``J[j] = Σ n̂ᵀ J_p`` and ``bias[j] = Σ n̂ᵀ a_p`` (k rows) over the entries ``(rows[e],
        body slot slots[e], point p_B[e] in that body, world direction n[e])``: the translational
        Jacobian ``J_p`` and bias acceleration ``a_p`` of each point fixed in its body."""
        kin = self._cache()
        if not len(rows):
            return np.zeros((k, kin.nv)), np.zeros(k)
        # One compiled loop over the entries (vfi_drake.core.row_kernel; the numpy version is
        # the reference of tests/test_row_kernel.py).
        c = np.ascontiguousarray
        return normal_rows_kernel(c(rows, dtype=np.int64), c(slots, dtype=np.int64), c(p_B, dtype=float),
                                  c(n, dtype=float), kin.R, kin.J, kin.A_bias if with_bias else NO_BIAS, kin.omega,
                                  int(k), bool(with_bias))

    def feature_rows(self, s_A: np.ndarray, s_B: np.ndarray, p_A: np.ndarray, p_B: np.ndarray,
                     n: np.ndarray) -> np.ndarray:
        """``J[j] = n̂ᵀ(J_pA − J_pB)`` of k pairs of world points ``p_A[j]`` (fixed in body slot
        ``s_A[j]``) and ``p_B[j]``, ``n[j]`` from B to A: :meth:`to_body` and :meth:`normal_rows`
        of both points in one compiled call (:mod:`vfi_drake.core.feature_row_kernel`, the same
        values)."""
        kin = self._cache()
        c = np.ascontiguousarray
        return feature_rows_kernel(c(s_A, dtype=np.intp), c(s_B, dtype=np.intp), c(p_A, dtype=float),
                                   c(p_B, dtype=float), c(n, dtype=float), kin.R, kin.p, kin.J)

    def witness_rows(self, g: np.ndarray, p_G: np.ndarray, n: np.ndarray, g_slot: np.ndarray, g_R: np.ndarray,
                     g_p: np.ndarray, with_bias: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`normal_rows` of m witness pairs: ``J[j] = n̂ᵀ(J_A − J_B)`` and the fixed-normal
        drift ``n̂ᵀ(a_A − a_B)`` of pair j's points ``p_G[j]`` (A) and ``p_G[m + j]`` (B) in the
        frames of the geometries ``g`` (``g_slot``, ``g_R``, ``g_p``: each geometry's body slot
        and pose in it; ``g < 0``: a point that adds nothing), ``n[j]`` from B to A."""
        kin = self._cache()
        c = np.ascontiguousarray
        return witness_rows_kernel(c(g, dtype=np.int64), c(p_G, dtype=float), c(n, dtype=float), g_slot, g_R, g_p,
                                   kin.R, kin.J, kin.A_bias if with_bias else NO_BIAS, kin.omega, bool(with_bias))

    def body_motion_at(self, bodies, q: np.ndarray, v: np.ndarray) -> tuple[dict, dict]:
        """:meth:`body_motion` at the state ``(q, v)``, on a context of its own: the owner's
        context and this cache keep their state (a finite difference's shifted state)."""
        if self._other is None:
            self._other = self.plant.CreateDefaultContext()
        self.plant.SetPositionsAndVelocities(self._other, np.concatenate((q, v)))  # one Drake call for both
        return self.body_motion(bodies, self._other)

    def body_states_at(self, bodies: dict, q: np.ndarray, v: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray]:
        """The ``bodies`` (a dict by body index) at the state ``(q, v)`` on the context of
        :meth:`body_motion_at`: per body index its 4×4 world pose (Drake's matrix), and, in the
        dict's order, the origins (nb, 3) and twists ``[ω; v_o]`` (nb, 6) stacked for
        :meth:`feature_drift`."""
        if self._other is None:
            self._other = self.plant.CreateDefaultContext()
        ctx = self._other
        self.plant.SetPositionsAndVelocities(ctx, np.concatenate((q, v)))  # one Drake call for both
        bs = list(bodies.values())
        ctxs = [ctx] * len(bs)
        mats = [X.GetAsMatrix4() for X in map(self.plant.EvalBodyPoseInWorld, ctxs, bs)]
        V = np.array([*map(_COEFFS, map(self.plant.EvalBodySpatialVelocityInWorld, ctxs, bs))], dtype=float)
        O = np.array([X[:3, 3] for X in mats], dtype=float).reshape(-1, 3)
        return dict(zip(bodies, mats)), O, V.reshape(-1, 6)

    def feature_drift(self, bodies: dict, O1: np.ndarray, V1: np.ndarray, jA: np.ndarray, jB: np.ndarray,
                      pA: np.ndarray, pB: np.ndarray, n: np.ndarray, moved: np.ndarray, p1A: np.ndarray,
                      p1B: np.ndarray, n1: np.ndarray, h: float) -> np.ndarray:
        """The finite-difference drift ``(rate₁ − rate₀)/h`` of the features ``moved`` (0 for the
        others): ``rate₀`` at the owner's state from the plant's twists of ``bodies`` (a dict by
        body index; their origins from this cache, the same numbers as the plant's poses),
        ``rate₁`` from :meth:`body_states_at`'s ``O1``, ``V1``; ``jA``, ``jB`` rows into
        ``bodies``. One compiled call (:func:`~vfi_drake.core.feature_row_kernel.feature_drift_kernel`),
        the values of :meth:`direct_point_rates_of` on both states and numpy's difference."""
        kin = self._cache()
        ctx = self.context
        bs = list(bodies.values())
        V0 = np.array([*map(_COEFFS, map(self.plant.EvalBodySpatialVelocityInWorld, [ctx] * len(bs), bs))],
                      dtype=float).reshape(-1, 6)
        O0 = kin.p[np.array([self._slot[b] for b in bodies], dtype=np.intp)]
        c = np.ascontiguousarray
        return feature_drift_kernel(O0, V0, O1, V1, c(jA, dtype=np.intp), c(jB, dtype=np.intp), c(pA, dtype=float),
                                    c(pB, dtype=float), c(n, dtype=float), c(moved, dtype=np.intp),
                                    c(p1A, dtype=float), c(p1B, dtype=float), c(n1, dtype=float), float(h))

    def body_motion(self, bodies, context=None) -> tuple[dict, dict]:
        """``(pose, twist)`` of ``bodies`` straight from the plant at the context's current state,
        without the per-branch Jacobians of the cache (for a few bodies at a state visited once):
        per body index its 4×4 pose in the world and ``(ω, v_Bo)`` in the world. ``bodies``: the
        bodies, or a dict of them by body index (saves reading the indices back)."""
        plant, ctx = self.plant, self.context if context is None else context
        pose, twist = {}, {}
        items = bodies.items() if isinstance(bodies, dict) else ((int(b.index()), b) for b in bodies)
        for i, b in items:
            if i not in pose:
                pose[i] = plant.EvalBodyPoseInWorld(ctx, b).GetAsMatrix4()
                V = plant.EvalBodySpatialVelocityInWorld(ctx, b).get_coeffs()
                twist[i] = (V[:3], V[3:])
        return pose, twist

    @staticmethod
    def direct_point_rates(pose: dict, twist: dict, bodies_A, p_A: np.ndarray, bodies_B, p_B: np.ndarray,
                           n: np.ndarray) -> np.ndarray:
        """:meth:`point_rates` from :meth:`body_motion`'s poses and twists (``bodies_*``: body
        indices per point)."""
        return SceneKinematics.direct_point_rates_of([(pose, twist, bodies_A, p_A, bodies_B, p_B, n)])[0]

    @staticmethod
    def direct_point_rates_of(groups: list) -> list[np.ndarray]:
        """:meth:`direct_point_rates` of several ``(pose, twist, bodies_A, p_A, bodies_B, p_B, n)``
        groups (e.g. two states) in one compiled call, one rate array per group."""
        # Each group's bodies' twists and origins once, then one compiled loop over all points
        # (vfi_drake.core.rate_kernel: the arithmetic of v_o + ω × (p − o) and n̂ᵀ(v_A − v_B),
        # per point, so grouping changes no value).
        W, V_o, O, jA, jB, PA, PB, N, sizes = [], [], [], [], [], [], [], [], []
        for pose, twist, bodies_A, p_A, bodies_B, p_B, n in groups:
            row = {b: len(W) + j for j, b in enumerate(twist)}
            for b, (w, v_o) in twist.items():
                W.append(w)
                V_o.append(v_o)
                O.append(pose[b][:3, 3])
            jA.extend(map(row.__getitem__, bodies_A))
            jB.extend(map(row.__getitem__, bodies_B))
            PA.append(np.reshape(p_A, (-1, 3)))
            PB.append(np.reshape(p_B, (-1, 3)))
            N.append(np.reshape(n, (-1, 3)))
            sizes.append(len(PA[-1]))
        c = np.ascontiguousarray
        rates = point_rates_kernel(np.array(W, dtype=float).reshape(-1, 3), np.array(V_o, dtype=float).reshape(-1, 3),
                                   np.array(O, dtype=float).reshape(-1, 3), np.array(jA + jB, dtype=np.intp),
                                   c(np.concatenate(PA + PB), dtype=float), c(np.concatenate(N), dtype=float))
        out, start = [], 0
        for m in sizes:
            out.append(rates[start:start + m])
            start += m
        return out

    def point_rates(self, slots_A: np.ndarray, p_A: np.ndarray, slots_B: np.ndarray, p_B: np.ndarray,
                    n: np.ndarray) -> np.ndarray:
        """``n̂ᵀ(v_pA − v_pB)`` of world points ``p_A`` (fixed in bodies ``slots_A``) and ``p_B``."""
        kin = self._cache()

        def velocity(slots, p):
            w, v_o = kin.V[slots, :3], kin.V[slots, 3:]
            r = p - kin.p[slots]
            return v_o + cross(w, r)

        return np.einsum("mk,mk->m", n, velocity(slots_A, p_A) - velocity(slots_B, p_B))


def robot_body(plant: MultibodyPlant, name: str, robot_model: str):
    """The body called ``name``, preferring the robot's model instance (the scene may repeat names)."""
    for i in plant.GetBodyIndices(plant.GetModelInstanceByName(robot_model)):
        if plant.get_body(i).name() == name:
            return plant.get_body(i)
    return plant.GetBodyByName(name)


def tunnelling_margin(influence_distance: float, d_safe: float, period: float, max_closing_speed: float,
                      max_closing_acceleration: float = 0.0) -> float:
    """``(influence_distance − d_safe) − (v Δt + ½ a Δt²)``: ≥ 0 means no pair can jump from
    outside the influence zone to below ``d_safe`` within one control period unseen."""
    return (influence_distance - d_safe) - (max_closing_speed * period + 0.5 * max_closing_acceleration * period**2)


def displacement_bound_rhs(D_tilde: np.ndarray, eta: float, period: float, *, scale_by_period: bool = True) -> np.ndarray:
    """Right-hand side, in velocity units, of a keep-out bound written per control step.

    Per step the displacement ``Δd = J_d Δq`` with ``Δq = q̇ Δt`` must satisfy
    ``−Δd ≤ (η Δt) d̃`` — the rate bound ``ḋ ≥ −η d̃`` integrated over one period. Divided by
    ``Δt`` this is the VFI row ``−J_d q̇ ≤ η d̃``. Forgetting the ``Δt`` on the right
    (``scale_by_period=False``: ``−Δd ≤ η d̃``) mixes a rate gain with a displacement and gives
    ``−J_d q̇ ≤ η d̃ / Δt``: the distance may then drop by ``η d̃`` per step, which overshoots
    ``d_safe`` once ``η ≥ 1`` (docs/collisions.md). Kept for the test that catches that bug.
    """
    D_tilde = np.asarray(D_tilde, float)
    return eta * D_tilde if scale_by_period else eta * D_tilde / period


def max_closing_speed_bound(plant: MultibodyPlant, inspector, joints: list[str], joint_speed: float) -> float:
    """An upper bound (m/s) on how fast two collision geometries can approach each other.

    A point of a body moves at most ``Σ_j |q̇_j| R_j`` over the controlled joints ``j`` between
    the body and the world, where ``R_j`` bounds the point's distance to joint ``j``: the sum,
    along the kinematic path, of the configuration-independent distances between successive
    joint origins plus the body's collision bounding radius (triangle inequality). Two
    geometries approach at most at the sum of the two largest such speeds.
    """
    context = plant.CreateDefaultContext()
    controlled = {plant.GetJointByName(n).index() for n in joints}
    inboard = {plant.get_joint(ji).child_body().index(): plant.get_joint(ji) for ji in plant.GetJointIndices()}
    speeds = []
    for bi in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(bi))
        gids = plant.GetCollisionGeometriesForBody(body)
        if not gids:
            continue
        reach = max(bounding_radius(inspector, g) for g in gids)
        speed = 0.0
        p_here = body.EvalPoseInWorld(context).translation()
        b = body
        while b.index() in inboard:
            j = inboard[b.index()]
            p_joint = j.frame_on_child().CalcPoseInWorld(context).translation()
            reach += float(np.linalg.norm(p_here - p_joint))
            p_here = p_joint
            if j.index() in controlled:
                speed += joint_speed * reach
            b = j.parent_body()
        speeds.append(speed)
    speeds.sort(reverse=True)
    return float(sum(speeds[:2]))


def bounding_radius(inspector, gid) -> float:
    """Radius of a ball about the body origin containing geometry ``gid``."""
    shape = inspector.GetShape(gid)
    X_BG = inspector.GetPoseInFrame(gid)
    if isinstance(shape, Box):
        r = 0.5 * float(np.linalg.norm([shape.width(), shape.depth(), shape.height()]))
    elif isinstance(shape, Sphere):
        r = shape.radius()
    elif isinstance(shape, Capsule):
        r = shape.radius() + 0.5 * shape.length()
    elif isinstance(shape, Cylinder):
        r = float(np.hypot(shape.radius(), 0.5 * shape.length()))
    else:
        r = 0.5
    return r + float(np.linalg.norm(X_BG.translation()))


__all__ = ["witness_jump", "convex_core", "SceneKinematics", "robot_body", "tunnelling_margin", "displacement_bound_rhs",
           "max_closing_speed_bound", "bounding_radius"]
