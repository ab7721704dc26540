"""Scene-driven collision VFIs: one row per collision-geometry pair SceneGraph reports close.

Beyond the paper, which hand-picks primitive pairs (eqs. 13–14), this constraint asks SceneGraph
for the signed distance of *every* pair of collision geometries of the controller's own model
(robot–robot and robot–environment: boxes, spheres, cylinders, capsules, the table) that is
closer than ``influence_distance``, and turns each into a VFI row (eqs. 5–7):

- ``d`` = the pair's signed distance, ``D_safe = d_safe`` (metres, not squared);
- ``J_d = n̂ᵀ (J_A − J_B)``: ``n̂ = nhat_BA_W`` (unit, from B towards A) and ``J_A``, ``J_B``
  the translational Jacobians of the witness points ``C_a``, ``C_b`` taken as points fixed in
  their bodies. For convex shapes ``ḋ = n̂ᵀ(v_Ca − v_Cb)`` exactly (the witness points' sliding
  on the surfaces is tangential, i.e. ⊥ n̂), so the first-order row is exact;
- second order, ``d̈ = J_d v̇ + J̇_d v``. Two drift estimates (``drift``):

  * ``hybrid`` (default): the finite difference below, except for pairs whose witness points
    (in their geometry frames) or normal move by more than ``jump_tolerance`` between the two
    queries — a witness jump (flat faces, box edges), where ``J_d`` is discontinuous and the
    quotient is O(1)/h — which get the fixed-normal estimate.
  * ``finite_difference``: ``J̇_d v ≈ (J_d(q + h v) − J_d(q)) v / h`` with
    ``h = fd_step / ‖v‖`` (a second SceneGraph query at the shifted configuration). Because
    ``ḋ = J_d(q) v`` holds exactly, this captures everything — the witness points' bias
    accelerations, the rotation of the normal and the witness points sliding — to ``O(h)``.
  * ``fixed_normal``: ``n̂ᵀ(a_A − a_B)`` (bias accelerations of the witness points, normal and
    witness points held fixed). It drops ``ṅ̂ᵀ(v_Ca − v_Cb)``: ``≥ 0`` for two spheres (so
    conservative), of either sign and as large as the drift itself for a face normal.

  ``tests/test_scene_collision.py`` checks them against finite differences of ``d``.
  ``eta1``/``eta2`` optionally give these rows their own second-order gains (a drift error ``e``
  shifts the distance held by ``e / eta2``; docs/collisions.md).

Box and capsule pairs closer than ``d_safe + feature_zone`` also get *feature rows*: their
distance is the minimum of smooth vertex–solid and edge–edge feature distances
(:mod:`vfi_drake.core.shape_features`), and one witness row per pair misses the kink where that
minimum switches feature; the closest ``feature_rows`` features get rows of their own (Jacobian
``n̂ᵀ(J_pA − J_pB)`` of the feature points, drift by a finite difference of the feature rate),
and the pair's witness row is padded out while the pair is separated.

The model's collision filters hold (adjacent links, the torso group, bodies welded together)
and ``exclude`` adds body pairs, applied with a ``CollisionFilterDeclaration`` through
``scene_graph.collision_filter_manager(context)``.

The row block has a fixed size (one row per candidate pair, named by body pair; pairs beyond
``influence_distance`` padded as ``0·u ≤ 1``), so the QP is not rebuilt as pairs come and go.

Tunnelling guard: only pairs within ``influence_distance`` get a row, so a pair just outside it
may close ``v_max Δt`` in one control period before it is seen; ``influence_distance − d_safe``
must exceed that (see :func:`tunnelling_margin` and ``docs/collisions.md``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, Role, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from vfi_drake.constraints.base import BuildContext, Constraint, PairData, RowBlock, StepState, assemble_rows
from vfi_drake.constraints.scene_geometry import convex_core, robot_body, tunnelling_margin, witness_jump
from vfi_drake.core.config import ConfigError, require, require_nonnegative, require_positive
from vfi_drake.core.shape_features import pair_features
from vfi_drake.core.vfi import VfiGains

_INACTIVE_RHS = 1.0  # padded rows read 0·u ≤ 1: always satisfied, never active
# SceneGraph's box/capsule distances can exceed the exact value by this much (tests/test_shape_features.py).
_SCENEGRAPH_TOLERANCE = 1e-4


@dataclass
class SceneCollisionConstraintConfig:
    """Signed-distance VFIs for all collision-geometry pairs of the scene (module docstring).

    ``influence_distance`` (m): pairs closer than this get a live row; ``d_safe`` (m): the
    distance kept; ``exclude``: extra ``[body_a, body_b]`` pairs never checked (on top of the
    model's filters); ``bodies``: if given, only pairs with at least one of these bodies;
    ``max_closing_speed`` (m/s, the fastest two geometries are expected to approach) and
    ``tunnelling_check`` (``warn``, ``error`` or ``off``) set the build-time guard of
    :func:`tunnelling_margin`; :func:`max_closing_speed_bound` gives the kinematic worst case.
    ``drift`` picks the second-order drift estimate, ``fd_step`` (m or rad of joint travel)
    its finite-difference step and ``jump_tolerance`` (m, and rad for the normal) the witness
    motion over that step beyond which ``hybrid`` calls the witness geometry discontinuous
    (module docstring). ``feature_rows``: extra row slots for the feature distances of the
    box/capsule pairs closer than ``d_safe + feature_zone`` (m) — vertex–solid and edge–edge
    distances, ``shape_features`` — filled closest first each step; 0 leaves each pair with
    SceneGraph's single witness row. The zone should cover what another feature can close in a
    control period (``max_closing_speed · Δt``).
    """

    kind: Literal["scene_collision"] = "scene_collision"
    name: str = "scene_collision"
    influence_distance: float = 0.05
    d_safe: float = 0.01
    exclude: list[tuple[str, str]] = field(default_factory=list)
    bodies: list[str] | None = None
    max_closing_speed: float = 0.5
    drift: Literal["hybrid", "finite_difference", "fixed_normal"] = "hybrid"
    fd_step: float = 1e-5
    jump_tolerance: float = 1e-4
    eta1: float | None = None
    eta2: float | None = None
    tunnelling_check: Literal["warn", "error", "off"] = "warn"
    feature_rows: int = 16
    feature_zone: float = 0.01

    def __post_init__(self) -> None:
        require_nonnegative("d_safe", self.d_safe)
        require(isinstance(self.feature_rows, int) and not isinstance(self.feature_rows, bool) and self.feature_rows >= 0,
                "feature_rows", self.feature_rows, "must be an integer >= 0")
        require_nonnegative("feature_zone", self.feature_zone)
        require_positive("influence_distance", self.influence_distance)
        require(self.influence_distance > self.d_safe, "influence_distance", self.influence_distance,
                f"must exceed d_safe = {self.d_safe}")
        require_positive("max_closing_speed", self.max_closing_speed)
        require_positive("fd_step", self.fd_step)
        require_positive("jump_tolerance", self.jump_tolerance)
        if (self.eta1 is None) != (self.eta2 is None):
            raise ConfigError(f"{self.name}: give both eta1 and eta2 (second-order gains of these rows) or neither")
        if self.eta1 is not None:
            VfiGains(eta1=self.eta1, eta2=self.eta2)  # validates eta1² > 4·eta2
        self.exclude = [tuple(p) for p in self.exclude]
        for i, p in enumerate(self.exclude):
            require(len(p) == 2 and all(isinstance(s, str) for s in p), f"exclude[{i}]", list(p),
                    "must be a pair of body names")

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> SceneCollisionConstraint:
        if context is None or context.scene_model is None:
            raise ConfigError(f"{self.name}: a scene_collision constraint needs the scene's SceneGraph model "
                              "(build it with a BuildContext that has scene_model)")
        return SceneCollisionConstraint(self, plant, context)


class SceneCollisionConstraint(Constraint):
    """The built constraint: owns a small Diagram (plant + SceneGraph of the same scene)."""

    kind: ClassVar[str] = "scene_collision"
    queries_scene: ClassVar[bool] = True

    def __init__(self, config: SceneCollisionConstraintConfig, controller_plant: MultibodyPlant,
                 context: BuildContext) -> None:
        self.name = config.name
        self.config = config
        self._robot_model = context.robot_model
        scene = context.scene_model()
        plant, scene_graph = scene.plant, scene.scene_graph
        self._scene = scene  # owns the diagram the contexts below belong to
        self.plant: MultibodyPlant = plant
        self.scene_graph: SceneGraph = scene_graph
        self._plant_context = scene.plant_context
        self._sg_context = scene.scene_graph_context
        if (plant.num_positions(), plant.num_velocities()) != (controller_plant.num_positions(), controller_plant.num_velocities()):
            raise ValueError(f"{self.name}: the scene model ({plant.num_positions()} q) differs from the controller plant "
                             f"({controller_plant.num_positions()} q)")
        self._inspector = scene_graph.model_inspector()
        self._W = plant.world_frame()
        self._jw = JacobianWrtVariable.kV

        def body_of(gid):
            return plant.GetBodyFromFrameId(self._inspector.GetFrameId(gid))

        known = {plant.get_body(i).name() for i in plant.GetBodyIndices(plant.GetModelInstanceByName(context.robot_model))}
        known |= {body_of(g).name() for g in self._inspector.GetAllGeometryIds(Role.kProximity)}
        for i, (a, b) in enumerate(config.exclude):
            for s in (a, b):
                if s not in known:
                    raise ConfigError(f"{self.name}.exclude[{i}] = {[a, b]!r}: no body {s!r} (known: {sorted(known)})")
        for s in config.bodies or []:
            if s not in known:
                raise ConfigError(f"{self.name}.bodies: no body {s!r} (known: {sorted(known)})")

        excluded = {frozenset(p) for p in config.exclude}
        if config.exclude:
            decl = CollisionFilterDeclaration()
            for a, b in config.exclude:
                ga = GeometrySet(plant.GetCollisionGeometriesForBody(robot_body(plant, a, context.robot_model)))
                gb = GeometrySet(plant.GetCollisionGeometriesForBody(robot_body(plant, b, context.robot_model)))
                decl.ExcludeBetween(ga, gb)
            scene_graph.collision_filter_manager(self._sg_context).Apply(decl)

        # One row per candidate pair, in a stable order; the query reports a subset each step.
        self._gid_body = {}
        rows = []
        for ga, gb in self._inspector.GetCollisionCandidates():
            A, B = body_of(ga), body_of(gb)
            if frozenset((A.name(), B.name())) in excluded:
                continue
            if config.bodies is not None and not ({A.name(), B.name()} & set(config.bodies)):
                continue
            self._gid_body[ga], self._gid_body[gb] = A, B
            rows.append((ga, gb, A.name(), B.name()))
        rows.sort(key=lambda r: (r[2], r[3], self._inspector.GetName(r[0]), self._inspector.GetName(r[1])))
        self._slot = {frozenset((r[0], r[1])): i for i, r in enumerate(rows)}
        self.body_pairs: list[tuple[str, str]] = [(r[2], r[3]) for r in rows]
        counts: dict[tuple[str, str], int] = {}
        self.row_names: list[str] = []
        for a, b in self.body_pairs:
            k = counts.get((a, b), 0)
            counts[(a, b)] = k + 1
            self.row_names.append(f"{self.name}[{a}|{b}]" + (f"#{k}" if k else ""))
        self._X_BG = {g: self._inspector.GetPoseInFrame(g) for r in rows for g in r[:2]}
        # Feature rows (shape_features): the slots whose two shapes are boxes or capsules, whose
        # distance is a minimum over several smooth features; SceneGraph's witness row sees one.
        cores = {g: convex_core(self._inspector.GetShape(g)) for r in rows for g in r[:2]}
        self._featured = {i: (r[0], r[1]) for i, r in enumerate(rows)
                          if all(cores[g] is not None and cores[g].kind != "point" for g in r[:2])}
        self._cores = cores
        self._X_BG_matrix = {g: X.GetAsMatrix4() for g, X in self._X_BG.items()}
        self._n_pair_rows = len(self.row_names)
        k_feat = config.feature_rows if self._featured else 0
        self.row_names += [f"{self.name}[feature#{j}]" for j in range(k_feat)]
        self.last_jumps: list[int] = []
        self._check_tunnelling(context.time_step)

    # ------------------------------------------------------------------ public helpers

    @property
    def num_rows(self) -> int:
        return len(self.row_names)

    def pairs(self):
        return []

    def set_state(self, q: np.ndarray, v: np.ndarray | None = None) -> None:
        """Set the scene model's state (same q/v indexing as the controller plant)."""
        self.plant.SetPositions(self._plant_context, q)
        self.plant.SetVelocities(self._plant_context, np.zeros(self.plant.num_velocities()) if v is None else v)

    def query(self, max_distance: float | None = None):
        """SceneGraph's signed-distance pairs at the current state, within ``max_distance``."""
        qo = self.plant.get_geometry_query_input_port().Eval(self._plant_context)
        d = self.config.influence_distance if max_distance is None else max_distance
        return [p for p in qo.ComputeSignedDistancePairwiseClosestPoints(d)
                if frozenset((p.id_A, p.id_B)) in self._slot]

    def distances(self, q: np.ndarray, max_distance: float = 1.0) -> np.ndarray:
        """Signed distance of every row's pair at ``q`` (``inf`` beyond ``max_distance``)."""
        self.set_state(q)
        out = np.full(self.num_rows, np.inf)
        for p in self.query(max_distance):
            i = self._slot[frozenset((p.id_A, p.id_B))]
            out[i] = min(out[i], p.distance)
        return out

    # ------------------------------------------------------------------ rows

    def _live_terms(self, q, v, max_distance=None, witness: dict | None = None) -> dict:
        """Per row slot ``(d, J_d, fixed-normal drift)`` of the closest pair of that slot.

        ``witness``, if given, receives per slot ``(id_A, p_ACa, p_BCb, nhat_BA_W)``."""
        self.set_state(q, v)
        best: dict[int, object] = {}
        for p in self.query(max_distance):
            i = self._slot[frozenset((p.id_A, p.id_B))]
            if i not in best or p.distance < best[i].distance:
                best[i] = p
        if witness is not None:
            for i, p in best.items():
                witness[i] = (p.id_A, np.asarray(p.p_ACa, float), np.asarray(p.p_BCb, float),
                              np.asarray(p.nhat_BA_W, float))
        return self._batched_witness_terms(best)

    def _batched_witness_terms(self, best: dict) -> dict:
        """``(d, J_d, drift)`` of every slot's pair (``J_d = n̂ᵀ(J_A − J_B)`` and the fixed-normal drift
        ``n̂ᵀ(a_A − a_B)`` of the witness points), with one Jacobian and one bias call per
        body."""
        slots = list(best)
        entries = []
        for j, i in enumerate(slots):
            p = best[i]
            n = np.asarray(p.nhat_BA_W, float)
            for gid, p_G, sgn in ((p.id_A, p.p_ACa, 1.0), (p.id_B, p.p_BCb, -1.0)):
                entries.append((j, self._gid_body[gid], self._X_BG[gid] @ np.asarray(p_G, float), sgn * n))
        J, drift = self._normal_jacobians(entries, len(slots), with_bias=True)
        return {i: (float(best[i].distance), J[j], float(drift[j])) for j, i in enumerate(slots)}

    def _normal_jacobians(self, entries, k: int, with_bias: bool = False):
        """Rows ``Σ n̂ᵀ J_p`` (and ``Σ n̂ᵀ a_p``, the bias accelerations) over ``entries`` =
        ``(row, body, p in the body frame, n̂ in the world)``, one Drake call per body."""
        plant, ctx, W, jw = self.plant, self._plant_context, self._W, self._jw
        per_body: dict = {}
        for j, body, p_B, n in entries:
            per_body.setdefault(body, []).append((j, p_B, n))
        J = np.zeros((k, plant.num_velocities()))
        bias = np.zeros(k)
        for body, items in per_body.items():
            P = np.array([p for _, p, _ in items]).T  # (3, m)
            Jp = plant.CalcJacobianTranslationalVelocity(ctx, jw, body.body_frame(), P, W, W)  # (3m, nv)
            ap = plant.CalcBiasTranslationalAcceleration(ctx, jw, body.body_frame(), P, W, W) if with_bias else None
            for m, (j, _, n) in enumerate(items):
                J[j] += n @ Jp[3 * m:3 * m + 3]
                if with_bias:
                    bias[j] += float(n @ ap[:, m])
        return J, bias

    def drift_finite_difference(self, q, v, live: dict, witness: dict | None = None) -> dict:
        """``J̇_d v ≈ (J_d(q + h v) − J_d(q)) v / h`` per slot of ``live`` (module docstring).

        With ``witness`` (the witness geometry at ``q``, from :meth:`_live_terms`), a slot whose
        witness points (in their geometry frames) or normal move by more than
        ``jump_tolerance`` over the step ``h v`` — a witness jump, where ``J_d`` is
        discontinuous — gets its fixed-normal drift instead (``hybrid``); the slots so treated
        are left in :attr:`last_jumps`."""
        self.last_jumps = []
        speed = float(np.linalg.norm(v))
        if speed == 0.0:
            return {i: 0.0 for i in live}
        h = self.config.fd_step / speed
        # A pair may leave the influence zone over h: look a little further.
        shifted_witness: dict = {}
        shifted = self._live_terms(q + h * v, v, self.config.influence_distance + 2 * self.config.fd_step + 1e-3,
                                   shifted_witness if witness is not None else None)
        out = {}
        tol = self.config.jump_tolerance
        for i, (_, J, bias) in live.items():
            if i not in shifted:
                out[i] = bias
                continue
            if witness is not None and witness_jump(witness[i], shifted_witness[i], tol):
                self.last_jumps.append(i)
                out[i] = bias
                continue
            out[i] = (float(shifted[i][1] @ v) - float(J @ v)) / h
        return out

    # ------------------------------------------------------------------ feature rows

    def _features(self, slots, max_distance: float, count: int | None = None,
                  pair_distance: dict | None = None, ids: dict | None = None) -> list[tuple]:
        """Feature distances of the featured ``slots`` at the current state, closest first:
        ``(d, n, p_A, p_B, body_A, body_B, key)`` in world coordinates, ``key = (slot, id)``.

        With ``count`` and ``pair_distance`` (SceneGraph's distance per slot, a lower bound of
        its features up to SceneGraph's tolerance), pairs are visited closest first and the
        search stops once ``count`` features are closer than every pair not yet visited. With
        ``ids`` (per slot), only those features are evaluated."""
        plant, ctx = self.plant, self._plant_context
        order = sorted(slots, key=lambda i: pair_distance[i]) if pair_distance is not None else list(slots)
        out: list[tuple] = []
        for i in order:
            if count is not None and pair_distance is not None and len(out) >= count:
                out.sort(key=lambda e: e[0])
                if out[count - 1][0] < pair_distance[i] - _SCENEGRAPH_TOLERANCE:
                    break
            ga, gb = self._featured[i]
            A, B = self._gid_body[ga], self._gid_body[gb]
            X_WA = plant.EvalBodyPoseInWorld(ctx, A).GetAsMatrix4() @ self._X_BG_matrix[ga]
            X_WB = plant.EvalBodyPoseInWorld(ctx, B).GetAsMatrix4() @ self._X_BG_matrix[gb]
            f = pair_features(self._cores[ga], X_WA, self._cores[gb], X_WB, max_distance,
                              None if ids is None else ids[i])
            out.extend((float(f.d[j]), f.n[j], f.p_A[j], f.p_B[j], A, B, (i, int(f.ids[j])), f) for j in range(len(f)))
        out.sort(key=lambda e: e[0])
        return out if count is None else out[:count]

    def _feature_rates(self, feats: list[tuple]) -> np.ndarray:
        """``n̂ᵀ(v_pA − v_pB)`` of each feature from the bodies' spatial velocities."""
        plant, ctx = self.plant, self._plant_context
        twist = {}
        rates = np.empty(len(feats))
        for j, (_, n, pA, pB, A, B, *_rest) in enumerate(feats):
            vel = []
            for body, p in ((A, pA), (B, pB)):
                if body not in twist:
                    V = plant.EvalBodySpatialVelocityInWorld(ctx, body)
                    twist[body] = (V.translational(), V.rotational(), plant.EvalBodyPoseInWorld(ctx, body).translation())
                v_o, w, o = twist[body]
                d = p - o
                vel.append(v_o + np.array([w[1] * d[2] - w[2] * d[1], w[2] * d[0] - w[0] * d[2], w[0] * d[1] - w[1] * d[0]]))
            rates[j] = float(n @ (vel[0] - vel[1]))
        return rates

    def feature_terms(self, q, v, slots, count: int, with_drift: bool, pair_distance: dict | None = None):
        """``(d, J_d, drift, labels, slots)`` of the ``count`` closest features of the featured
        ``slots`` at ``(q, v)``; the drift ``J̇_d v`` is the finite difference of the feature
        rate along ``h v`` (each feature is C¹ with a Lipschitz gradient, so it is bounded)."""
        plant, ctx = self.plant, self._plant_context
        self.set_state(q, v)
        feats = self._features(slots, self.config.d_safe + self.config.feature_zone, count, pair_distance)
        k = len(feats)
        d = np.array([f[0] for f in feats])
        X_BW = {}
        entries = []
        for j, (_, n, pA, pB, A, B, *_rest) in enumerate(feats):
            for body, p, n_j in ((A, pA, n), (B, pB, -n)):
                if body not in X_BW:
                    X_BW[body] = plant.EvalBodyPoseInWorld(ctx, body).inverse()
                entries.append((j, body, X_BW[body] @ p, n_j))
        J, _ = self._normal_jacobians(entries, k)
        drift = np.zeros(k)
        speed = float(np.linalg.norm(v))
        if with_drift and k and speed > 0.0:
            rate0 = self._feature_rates(feats)
            h = self.config.fd_step / speed
            self.set_state(q + h * v, v)
            wanted: dict = {}
            for f in feats:
                wanted.setdefault(f[6][0], []).append(f[6][1])
            ids = {i: np.array(feature_ids) for i, feature_ids in wanted.items()}
            shifted = {f[6]: f for f in self._features(wanted, np.inf, ids=ids)}
            moved = [(j, shifted[f[6]]) for j, f in enumerate(feats) if f[6] in shifted]
            # A feature that ends over h (an edge crossing reaching an edge's end, where the
            # vertex features take over) keeps drift 0.
            if moved:
                rate1 = self._feature_rates([g for _, g in moved])
                for (j, _), r1 in zip(moved, rate1):
                    drift[j] = (r1 - rate0[j]) / h
            self.set_state(q, v)
        labels = [f"{f[4].name()}|{f[5].name()}: {f[7].label(int(np.flatnonzero(f[7].ids == f[6][1])[0]))}" for f in feats]
        return d, J, drift, labels, [f[6][0] for f in feats]

    def rows(self, data: PairData, step: StepState) -> RowBlock:
        k, nv = self.num_rows, self.plant.num_velocities()
        cfg = self.config
        D = np.full(k, cfg.influence_distance)
        J = np.zeros((k, nv))
        bias = np.zeros(k)
        live = np.zeros(k, bool)
        measure = np.full(k, np.nan)
        witness: dict = {}
        terms = self._live_terms(step.q, step.v, witness=witness if cfg.drift == "hybrid" else None)
        if step.order == 2 and cfg.drift != "fixed_normal" and terms:
            fd = self.drift_finite_difference(step.q, step.v, terms, witness if cfg.drift == "hybrid" else None)
            terms = {i: (d, Jd, fd[i]) for i, (d, Jd, _) in terms.items()}
            self.set_state(step.q, step.v)
        for i, (d, Jd, drift) in terms.items():
            D[i], J[i], bias[i] = d, Jd, drift
            live[i] = True
            measure[i] = d
        names = self.row_names
        n_feat = k - self._n_pair_rows
        featured = [i for i in terms if i in self._featured and terms[i][0] < cfg.d_safe + cfg.feature_zone]
        if n_feat and featured:
            with_drift = step.order == 2 or step.dt > 0.0
            fd, fJ, fdrift, labels, fslots = self.feature_terms(step.q, step.v, featured, n_feat, with_drift,
                                                                {i: terms[i][0] for i in featured})
            sl = slice(self._n_pair_rows, self._n_pair_rows + len(fd))
            D[sl], J[sl], bias[sl], live[sl], measure[sl] = fd, fJ, fdrift, True, fd
            # A separated pair whose closest feature has a row needs no witness row: the features
            # are exact and complete there, and the duplicate row slows OSQP down. Overlapping
            # pairs keep it (their features do not see the overlap).
            for i in set(fslots):
                if terms[i][0] > 0.0:
                    live[i] = False
                    measure[i] = np.nan
            names = list(names)
            for j, lab in enumerate(labels):
                names[self._n_pair_rows + j] = f"{self.name}[{lab}]"
        D_safe = np.full(k, cfg.d_safe)
        gains = None
        if cfg.eta1 is not None:
            g = step.gains
            gains = VfiGains(eta=g.eta, eta1=cfg.eta1, eta2=cfg.eta2, braking=g.braking)
        block = assemble_rows(D, J, bias, step, names=list(names), D_safe=D_safe, keep_in=np.zeros(k, bool),
                              limit=D_safe.copy(), measure=measure, gains=gains)
        block.A[~live] = 0.0
        block.b[~live] = _INACTIVE_RHS
        return block

    # ------------------------------------------------------------------ referee

    #: How far the margin's SceneGraph query looks (m); farther pairs count as this far.
    MARGIN_RANGE = 0.2

    def margin(self, plant, context) -> np.ndarray:
        """SceneGraph's signed distance of the closest of this constraint's pairs (its own
        filters and exclusions), minus ``d_safe``, at the positions of ``context``."""
        d = self.distances(plant.GetPositions(context), self.MARGIN_RANGE)
        i = int(np.argmin(d))
        self._closest = "|".join(self.body_pairs[i]) if np.isfinite(d[i]) else ""
        return np.array([min(float(d[i]), self.MARGIN_RANGE) - self.config.d_safe])

    def closest(self) -> str:
        return getattr(self, "_closest", "")

    # ------------------------------------------------------------------ guard

    def _check_tunnelling(self, period: float) -> None:
        cfg = self.config
        if cfg.tunnelling_check == "off":
            return
        v_max = cfg.max_closing_speed
        margin = tunnelling_margin(cfg.influence_distance, cfg.d_safe, period, v_max)
        if margin < 0:
            msg = (f"{self.name}.influence_distance = {cfg.influence_distance}: a pair outside it can close "
                   f"{v_max * period:.4g} m in one control period ({period} s at "
                   f"max_closing_speed = {v_max:.3g} m/s), more than "
                   f"influence_distance − d_safe = {cfg.influence_distance - cfg.d_safe:.4g} m (docs/collisions.md)")
            if cfg.tunnelling_check == "error":
                raise ConfigError(msg)
            warnings.warn(msg, stacklevel=3)


__all__ = [
    "SceneCollisionConstraintConfig",
    "SceneCollisionConstraint",
    "tunnelling_margin",
    "max_closing_speed_bound",
    "displacement_bound_rhs",
]
