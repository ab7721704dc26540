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

import math
import warnings
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, Role, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from vfi_drake.constraints.base import BuildContext, Constraint, PairData, RowBlock, StepState, assemble_rows
from vfi_drake.constraints.scene_features import FeatureRows, is_featured
from vfi_drake.constraints.scene_rows import feature_row_names, pad_rows, row_templates, witness_arrays
from vfi_drake.constraints.scene_geometry import SceneKinematics, convex_core, robot_body, tunnelling_margin, witness_jump
from vfi_drake.constraints.scene_witness import WitnessQuery, WitnessTerms
from vfi_drake.core.config import ConfigError, require, require_nonnegative, require_positive
from vfi_drake.core.vfi import VfiGains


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
    """The built constraint: owns a small Diagram (plant + SceneGraph of the same scene).

    ``covers_moving``: which candidate pairs it takes — those between plant bodies (robot,
    cup, static obstacles; this kind) or those with a moving obstacle, a frame of its own
    SceneGraph source (``moving_scene_collision``)."""

    kind: ClassVar[str] = "scene_collision"
    queries_scene: ClassVar[bool] = True
    covers_moving: ClassVar[bool] = False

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
        self._inspector = inspector = scene_graph.model_inspector()
        self._W = plant.world_frame()
        self._query_port, self._nv = plant.get_geometry_query_input_port(), plant.num_velocities()
        self._jw = JacobianWrtVariable.kV
        moving_frames = getattr(scene, "moving_frames", {}) or {}

        def body_of(gid):
            return plant.GetBodyFromFrameId(inspector.GetFrameId(gid))

        def name_of(gid) -> str:
            body = body_of(gid)
            return body.name() if body is not None else inspector.GetName(inspector.GetFrameId(gid))

        proximity = inspector.GetAllGeometryIds(Role.kProximity)
        #: Moving obstacle geometry → its config (``trajectory``), from the scene model.
        self._obstacle = {g: moving_frames[inspector.GetFrameId(g)] for g in proximity
                          if body_of(g) is None and inspector.GetFrameId(g) in moving_frames}
        known = {plant.get_body(i).name() for i in plant.GetBodyIndices(plant.GetModelInstanceByName(context.robot_model))}
        known |= {name_of(g) for g in proximity}
        for i, (a, b) in enumerate(config.exclude):
            for s in (a, b):
                if s not in known:
                    raise ConfigError(f"{self.name}.exclude[{i}] = {[a, b]!r}: no body {s!r} (known: {sorted(known)})")
        for s in config.bodies or []:
            if s not in known:
                raise ConfigError(f"{self.name}.bodies: no body {s!r} (known: {sorted(known)})")

        excluded = {frozenset(p) for p in config.exclude}
        plant_excluded = [(a, b) for a, b in config.exclude if plant.HasBodyNamed(a) and plant.HasBodyNamed(b)]
        if plant_excluded:
            decl = CollisionFilterDeclaration()
            for a, b in plant_excluded:
                ga = GeometrySet(plant.GetCollisionGeometriesForBody(robot_body(plant, a, context.robot_model)))
                gb = GeometrySet(plant.GetCollisionGeometriesForBody(robot_body(plant, b, context.robot_model)))
                decl.ExcludeBetween(ga, gb)
            scene_graph.collision_filter_manager(self._sg_context).Apply(decl)

        # One row per candidate pair, in a stable order; the query reports a subset each step.
        self._gid_body = {}
        rows = []
        for ga, gb in inspector.GetCollisionCandidates():
            if (ga in self._obstacle or gb in self._obstacle) != self.covers_moving:
                continue
            if body_of(ga) is None and ga not in self._obstacle or body_of(gb) is None and gb not in self._obstacle:
                continue  # geometry of another source that is no obstacle of the scene
            na, nb = name_of(ga), name_of(gb)
            if frozenset((na, nb)) in excluded:
                continue
            if config.bodies is not None and not ({na, nb} & set(config.bodies)):
                continue
            self._gid_body[ga], self._gid_body[gb] = body_of(ga), body_of(gb)
            rows.append((ga, gb, na, nb))
        rows.sort(key=lambda r: (r[2], r[3], inspector.GetName(r[0]), inspector.GetName(r[1])))
        self._slot = {frozenset((r[0], r[1])): i for i, r in enumerate(rows)}
        self._slot_gids = [(r[0], r[1]) for r in rows]
        self.body_pairs: list[tuple[str, str]] = [(r[2], r[3]) for r in rows]
        counts: dict[tuple[str, str], int] = {}
        self.row_names: list[str] = []
        for a, b in self.body_pairs:
            k = counts.get((a, b), 0)
            counts[(a, b)] = k + 1
            self.row_names.append(f"{self.name}[{a}|{b}]" + (f"#{k}" if k else ""))
        self._X_BG = {g: inspector.GetPoseInFrame(g) for r in rows for g in r[:2]}
        self._R_BG = {g: X.rotation().matrix() for g, X in self._X_BG.items()}
        self._p_BG = {g: X.translation() for g, X in self._X_BG.items()}
        # The rows at the step's state copy the controller's kinematics of the same bodies
        # (StepState.kinematics, SceneKinematics.share); moving obstacles' constraints keep their own.
        self.kinematics = SceneKinematics(plant, self._plant_context,
                                          [b for b in self._gid_body.values() if b is not None],
                                          source_plant=None if self.covers_moving else controller_plant)
        #: Per geometry of a plant body: (its body's kinematics slot, R_BG, p_BG).
        self._point_info = {g: (self.kinematics.slot(self._gid_body[g]), self._R_BG[g], self._p_BG[g])
                            for g in self._X_BG if g not in self._obstacle}
        cores = {g: convex_core(inspector.GetShape(g)) for g in {g for r in rows for g in r[:2]} if g not in self._obstacle}
        # The same as stacked arrays, indexed by a geometry's position (none: a moving obstacle's),
        # for the witness terms of the query's pairs; each core's ball bounds its motion (the cull).
        plant_gids = list(self._point_info)
        balls = {g: (c.vertex_ball[0], c.vertex_ball[1] + c.radius) for g, c in cores.items() if c is not None}
        self._witness = WitnessQuery(self._slot_gids, plant_gids, self.kinematics,
                                     np.array([self._point_info[g][0] for g in plant_gids], dtype=np.int64),
                                     np.array([self._point_info[g][1] for g in plant_gids], dtype=float).reshape(-1, 3, 3),
                                     np.array([self._point_info[g][2] for g in plant_gids], dtype=float).reshape(-1, 3),
                                     balls)
        # Feature rows (shape_features): the slots of two shapes with corners between plant
        # bodies, whose distance is a minimum over several smooth features; SceneGraph's witness
        # row sees one.
        featured = {i: (r[0], r[1]) for i, r in enumerate(rows)
                    if r[0] in cores and r[1] in cores and is_featured((cores[r[0]], cores[r[1]]))}
        self.features = FeatureRows(self.kinematics, featured, self._gid_body, cores,
                                    {g: X.GetAsMatrix4() for g, X in self._X_BG.items()}, self.set_state)
        self._n_pair_rows = len(self.row_names)
        k_feat = config.feature_rows if featured else 0
        self.row_names += [f"{self.name}[feature#{j}]" for j in range(k_feat)]
        self.last_jumps: list[int] = []
        self._feature_row_names: dict = {}  # feature label → its row name
        self._templates: tuple | None = None
        self._check_tunnelling(context.time_step)

    # ------------------------------------------------------------------ public helpers

    @property
    def num_rows(self) -> int:
        return len(self.row_names)

    def pairs(self):
        return []

    def set_state(self, q: np.ndarray, v: np.ndarray | None = None, t: float | None = None, shared=None) -> None:
        """Set the scene model's state (same q/v indexing as the controller plant) and, for
        moving obstacles, its time. ``shared``: a kinematics cache of the controller plant that may
        be at this state (``StepState.kinematics``), whose arrays the scene's then copies
        (:meth:`~vfi_drake.constraints.scene_geometry.SceneKinematics.share`)."""
        if v is None:
            self.plant.SetPositions(self._plant_context, q)
            self.plant.SetVelocities(self._plant_context, np.zeros(self.plant.num_velocities()))
        else:  # one Drake call for both (the same state)
            self.plant.SetPositionsAndVelocities(self._plant_context, np.concatenate((q, v)))
        self.kinematics.invalidate()
        if shared is not None and v is not None:
            self.kinematics.share(shared, q, v)
        if t is not None and self._obstacle:
            self._scene.set_time(t)

    def query(self, max_distance: float | None = None):
        """SceneGraph's signed-distance pairs at the current state, within ``max_distance``."""
        d = self.config.influence_distance if max_distance is None else max_distance
        return [p for _, p in self._query_slots(d)]

    def _query_slots(self, max_distance: float) -> list:
        """``(slot, pair)`` of SceneGraph's signed-distance pairs within ``max_distance``."""
        qo = self._query_port.Eval(self._plant_context)
        slot_of = self._witness.slot_of
        out = []
        for p in qo.ComputeSignedDistancePairwiseClosestPoints(max_distance):
            i = slot_of(p)
            if i is not None:
                out.append((i, p))
        return out

    def distances(self, q: np.ndarray, max_distance: float = 1.0, t: float | None = None) -> np.ndarray:
        """Signed distance of every row's pair at ``q`` (and time ``t``; ``inf`` beyond ``max_distance``)."""
        self.set_state(q, t=t)
        out = np.full(self.num_rows, np.inf)
        for i, p in self._query_slots(max_distance):
            d = p.distance
            if d < out[i]:
                out[i] = d
        return out

    # ------------------------------------------------------------------ rows

    def _live_terms(self, q, v, max_distance=None, witness: dict | None = None, t: float | None = None,
                    slots=None, with_bias: bool = True) -> dict:
        """Per row slot ``(d, J_d, fixed-normal drift)`` of the closest pair of that slot (only of
        ``slots`` if given; drift 0 without ``with_bias``).

        ``witness``, if given, receives per slot ``(id_A, p_ACa, p_BCb, nhat_BA_W)``."""
        terms = self._live(q, v, max_distance, witness is not None, t, slots, with_bias)
        if witness is not None:
            witness.update(terms.witness)
        return terms.as_dict()

    def _live(self, q, v, max_distance=None, witness: bool = False, t: float | None = None, slots=None,
              with_bias: bool = True, shared=None) -> WitnessTerms:
        """:meth:`_live_terms` as arrays (:class:`~vfi_drake.constraints.scene_witness.WitnessTerms`);
        ``shared`` as in :meth:`set_state`."""
        self.set_state(q, v, t, shared)
        qo = self._query_port.Eval(self._plant_context)
        # Pair by pair, the pairs the all-pairs query would report (scene_witness: the same answer).
        return self._witness.query(qo, self.config.influence_distance if max_distance is None else max_distance,
                                   slots, with_bias, witness)

    def obstacle_terms(self, witness: dict, t: float) -> dict:
        """Per slot with a moving obstacle, ``(ζ, ζ̇)``: the obstacle's part of the distance's
        rate and acceleration, ``±n̂ᵀċ`` and ``±n̂ᵀc̈`` (+ when it is A, − when B; it translates,
        so every point of it moves at ċ), the normal held fixed."""
        out = {}
        for i, (id_A, _, _, n) in witness.items():
            ga, gb = self._slot_gids[i]
            for gid, sgn in ((id_A, 1.0), (gb if id_A == ga else ga, -1.0)):
                if gid in self._obstacle:
                    tr = self._obstacle[gid].trajectory
                    out[i] = (sgn * float(n @ tr.velocity_at(t)), sgn * float(n @ tr.acceleration(t)))
        return out

    def drift_finite_difference(self, q, v, live: dict, witness: dict | None = None) -> dict:
        """``J̇_d v ≈ (J_d(q + h v) − J_d(q)) v / h`` per slot of ``live`` (module docstring).

        With ``witness`` (the witness geometry at ``q``, from :meth:`_live_terms`), a slot whose
        witness points (in their geometry frames) or normal move by more than
        ``jump_tolerance`` over the step ``h v`` — a witness jump, where ``J_d`` is
        discontinuous — gets its fixed-normal drift instead (``hybrid``); the slots so treated
        are left in :attr:`last_jumps`."""
        self.last_jumps = []
        speed = math.sqrt(float(np.dot(v, v)))  # np.linalg.norm's arithmetic (sqrt of the dot), without its wrapper
        if speed == 0.0:
            return {i: 0.0 for i in live}
        h = self.config.fd_step / speed
        # A pair may leave the influence zone over h: look a little further.
        shifted_witness: dict = {}
        # Only the Jacobians of the live slots are needed there.
        shifted = self._live_terms(q + h * v, v, self.config.influence_distance + 2 * self.config.fd_step + 1e-3,
                                   shifted_witness if witness is not None else None, slots=live, with_bias=False)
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

    def rows(self, data: PairData, step: StepState) -> RowBlock:
        k, nv = len(self.row_names), self._nv
        cfg = self.config
        key = (k, cfg.influence_distance, cfg.d_safe)
        if self._templates is None or self._templates[3] != key:
            self._templates = row_templates(k, cfg.influence_distance, cfg.d_safe, key)
        # Constant rows copied each step (cheaper than filling new arrays): D, measure, D_safe, σ.
        D = self._templates[0].copy()
        J = np.zeros((k, nv))
        bias = np.zeros(k)
        measure = self._templates[1].copy()
        sign = self._templates[4].copy()  # padded rows get σ = +1: their A = σ·0 is +0.0 already
        # The witness geometry serves the second-order drift's jump test and the moving obstacles' terms.
        want_witness = cfg.drift == "hybrid" and step.order == 2 or self.covers_moving
        terms = self._live(step.q, step.v, witness=want_witness, t=step.t, shared=step.kinematics)
        witness = terms.witness if want_witness else {}
        slots = terms.slots
        at, da, drift = witness_arrays(terms)
        # Rows of moving obstacles keep the fixed-normal drift: the finite difference along v
        # would hold the obstacle still.
        if step.order == 2 and cfg.drift != "fixed_normal" and slots and not self.covers_moving:
            fd = self.drift_finite_difference(step.q, step.v, terms.as_dict(), witness if cfg.drift == "hybrid" else None)
            drift = [fd[i] for i in slots]
            self.set_state(step.q, step.v, shared=step.kinematics)
        if slots:
            D[at], J[at], bias[at], sign[at], measure[at] = da, terms.J, drift, -1.0, da
        zeta, zeta_dot = 0.0, 0.0
        if self.covers_moving:
            zeta, zeta_dot = np.zeros(k), np.zeros(k)
            for i, (z, zd) in self.obstacle_terms(witness, step.t).items():
                zeta[i], zeta_dot[i] = z, zd
        names = None
        n_feat = k - self._n_pair_rows
        zone = cfg.d_safe + cfg.feature_zone
        padded = ()  # live-J rows padded out (their A is zeroed below)
        is_featured_slot = self.features.featured
        # The featured slots within the zone and their distances, in the answer's order.
        d_of = {i: d for i, d in zip(slots, terms.d) if i in is_featured_slot and d < zone} if n_feat else None
        if d_of:
            with_drift = step.order == 2 or step.dt > 0.0
            featured = list(d_of)
            fd, fJ, fdrift, labels, fslots = self.features.terms(step.q, step.v, featured, n_feat, with_drift, zone,
                                                                 cfg.fd_step, d_of, state_is_set=True)
            sl = slice(self._n_pair_rows, self._n_pair_rows + len(fd))
            D[sl], J[sl], bias[sl], sign[sl], measure[sl] = fd, fJ, fdrift, -1.0, fd
            # A separated pair whose closest feature has a row needs no witness row: the features
            # are exact and complete there, and the duplicate row slows OSQP down. Overlapping
            # pairs keep it (their features do not see the overlap).
            padded = [i for i in set(fslots) if d_of[i] > 0.0]
            for i in padded:
                sign[i] = 1.0
                measure[i] = np.nan
            names = feature_row_names(self.row_names, self._n_pair_rows, labels, self._feature_row_names, self.name)
        D_safe = self._templates[2].copy()
        gains = None
        if cfg.eta1 is not None:
            g = step.gains
            gains = VfiGains(eta=g.eta, eta1=cfg.eta1, eta2=cfg.eta2, braking=g.braking)
        # A fresh list of names per block (callers keep blocks).
        block = assemble_rows(D, J, bias, step, names=list(self.row_names) if names is None else names, D_safe=D_safe,
                              keep_in=np.zeros(k, bool), limit=D_safe.copy(), measure=measure, sign=sign, gains=gains,
                              zeta=zeta, zeta_dot=zeta_dot, moving=self.moving)
        pad_rows(block, sign, padded)
        return block

    # ------------------------------------------------------------------ referee

    #: How far the margin's SceneGraph query looks (m); farther pairs count as this far.
    MARGIN_RANGE = 0.2

    def margin(self, plant, context) -> np.ndarray:
        """SceneGraph's signed distance of the closest of this constraint's pairs (its own
        filters and exclusions), minus ``d_safe``, at the positions of ``context``."""
        q, t = plant.GetPositions(context), context.get_time()
        # The closest pair is the closest of those within any range that holds one: look near
        # first (SceneGraph reports far fewer pairs), then out to MARGIN_RANGE.
        near = min(self.config.influence_distance, self.MARGIN_RANGE)
        d = self.distances(q, near, t)
        if near < self.MARGIN_RANGE and not np.any(np.isfinite(d)):
            d = self.distances(q, self.MARGIN_RANGE, t)
        if not len(d):
            self._closest = ""
            return np.array([self.MARGIN_RANGE - self.config.d_safe])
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


__all__ = ["SceneCollisionConstraintConfig", "SceneCollisionConstraint", "tunnelling_margin", "max_closing_speed_bound",
           "displacement_bound_rhs"]
