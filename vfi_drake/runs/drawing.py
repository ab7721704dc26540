"""Meshcat drawings of a scenario's constraints (cup axis and φ_safe cone, planes, torso and
forearm lines, spheres, cylinders, moving obstacles), live and into the visualizer's recording,
as in the paper's Fig. 6. What each kind shows is its own
:meth:`~vfi_drake.constraints.base.Constraint.drawings`; this system moves them and colours
each constraint by its :meth:`~vfi_drake.constraints.base.Constraint.margin`:

- green (``far``): the margin exceeds the constraint's influence distance
  (:func:`influence_distance`);
- amber (``near``): inside its influence distance, where its VFI starts to slow the approach
  (eq. 5: the allowed approach speed is ``η d̃``, proportional to the margin left);
- red (``active``): violated (margin ≤ 0), or one of its rows is in the QP's active set at the
  latest control step (the ``diagnostics`` input, when connected).

Constraints whose rows come from SceneGraph queries (``queries_scene``, the scene-collision
kind) also get a witness segment between the closest points of each of their body pairs closer
than their influence distance: amber, red below ``d_safe``.

:class:`Readout` draws lines of text fixed to Meshcat's camera (the live session's read-out).
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
from pydrake.common import MemoryFile
from pydrake.common.value import AbstractValue
from pydrake.geometry import Cylinder, InMemoryMesh, Mesh, Meshcat, MeshcatVisualizer, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from vfi_drake.control.diagnostics import VfiDiagnostics
from vfi_drake.robot.scenario import Scenario
from vfi_drake.robot.scene import build_context, build_scene_model, make_controller_plant

#: Influence distance by margin unit: 3 cm (three times the paper's 1 cm d_safe of the lateral
#: planes, Sec. VI-A) and 0.05 rad (half the cup cone's φ_safe = 0.1 rad, eq. 11).
INFLUENCE_BY_UNIT = {"m": 0.03, "rad": 0.05}
FAR, NEAR, ACTIVE = "far", "near", "active"
STATE_RGB = {FAR: (0.15, 0.75, 0.3), NEAR: (1.0, 0.62, 0.0), ACTIVE: (0.9, 0.08, 0.08)}
#: Witness segments drawn per scene-querying constraint (its closest pairs first).
WITNESS_SLOTS = 8
WITNESS_RADIUS = 0.0015
#: Where :class:`Readout` puts its text: a child of Meshcat's camera, so it moves with the view.
READOUT_PATH = "/Cameras/default/rotated/<object>/vfi_readout"


def influence_distance(constraint) -> float:
    """The margin below which ``constraint`` is drawn amber: for a kind whose config has an
    ``influence_distance`` (the distance at which its rows switch on, scene collision) that
    distance less its ``d_safe``, so amber means "has live rows"; otherwise
    :data:`INFLUENCE_BY_UNIT` for its ``margin_unit``."""
    config = getattr(constraint, "config", None)
    reach = getattr(config, "influence_distance", None)
    if reach is not None:
        return float(reach) - float(getattr(config, "d_safe", 0.0))
    if constraint.margin_unit not in INFLUENCE_BY_UNIT:
        raise ValueError(f"{constraint.name}.margin_unit = {constraint.margin_unit!r}: expected one of "
                         f"{sorted(INFLUENCE_BY_UNIT)}")
    return INFLUENCE_BY_UNIT[constraint.margin_unit]


def margin_state(margin: float, influence: float, active: bool = False) -> str:
    """:data:`ACTIVE` if violated (``margin ≤ 0``) or active in the QP, :data:`NEAR` inside the
    influence distance, else :data:`FAR`."""
    if active or not margin > 0.0:
        return ACTIVE
    return NEAR if margin < influence else FAR


def owns_row(constraint_name: str, row: str) -> bool:
    """Whether the controller row called ``row`` belongs to the constraint ``constraint_name``
    (rows are named ``name`` or ``name[...]``)."""
    return row == constraint_name or row.startswith(constraint_name + "[") or row.startswith(constraint_name + ".")


@dataclass
class MarginReading:
    """One constraint's worst margin at the latest publish: ``value`` in ``unit``, the
    :meth:`~vfi_drake.constraints.base.Constraint.margin_names` entry it came from, what the
    constraint found closest (a body pair, for scene collision), its influence distance and the
    colour state."""

    constraint: str
    value: float
    unit: str
    entry: str
    closest: str
    influence: float
    state: str

    @property
    def fraction(self) -> float:
        """The margin as a fraction of the influence distance (compares metres with radians)."""
        return self.value / self.influence


class WitnessSegments:
    """Segments between the closest points of a scene-querying constraint's body pairs within
    its influence distance, on its own SceneGraph model of the scene; a fixed pool of
    :data:`WITNESS_SLOTS` cylinders so that their poses, lengths and visibility also go into a
    recording."""

    def __init__(self, meshcat: Meshcat, scenario: Scenario, constraint, root: str) -> None:
        self._meshcat = meshcat
        self._scene = build_scene_model(scenario)
        self._pairs = {frozenset(p) for p in constraint.body_pairs}
        self.reach = float(constraint.config.influence_distance)
        self.d_safe = float(constraint.config.d_safe)
        self._body_of: dict = {}
        self.paths = [f"{root}/{constraint.name}/witness/{k}" for k in range(WITNESS_SLOTS)]
        self._shown = [True] * WITNESS_SLOTS
        self._rgb: list = [None] * WITNESS_SLOTS
        for path in self.paths:
            meshcat.SetObject(path, Cylinder(WITNESS_RADIUS, 1.0), Rgba(*STATE_RGB[NEAR], 1.0))
        #: The latest segments: ``(body_a, body_b, distance, p_WCa, p_WCb)``, closest first.
        self.segments: list[tuple[str, str, float, np.ndarray, np.ndarray]] = []

    def _body(self, gid) -> str:
        if gid not in self._body_of:
            inspector = self._scene.scene_graph.model_inspector()
            self._body_of[gid] = self._scene.plant.GetBodyFromFrameId(inspector.GetFrameId(gid)).name()
        return self._body_of[gid]

    def update(self, q: np.ndarray, recording=None, frame=None) -> None:
        self._scene.set_positions(q)
        qo = self._scene.query_object()
        found = []
        for p in qo.ComputeSignedDistancePairwiseClosestPoints(self.reach):
            a, b = self._body(p.id_A), self._body(p.id_B)
            if frozenset((a, b)) not in self._pairs:
                continue
            p_a = qo.GetPoseInWorld(p.id_A).multiply(np.asarray(p.p_ACa, float))
            p_b = qo.GetPoseInWorld(p.id_B).multiply(np.asarray(p.p_BCb, float))
            found.append((a, b, float(p.distance), p_a, p_b))
        found.sort(key=lambda s: s[2])
        self.segments = found[:WITNESS_SLOTS]
        for k, path in enumerate(self.paths):
            shown = k < len(self.segments)
            if shown:
                _, _, d, p_a, p_b = self.segments[k]
                X, length = segment_pose(p_a, p_b)
                rgb = STATE_RGB[ACTIVE if d < self.d_safe else NEAR]
                self._set(path, "transform", X, recording, frame)
                self._set(path, "scale", [1.0, 1.0, length], recording, frame)
                if rgb != self._rgb[k]:
                    self._set(path, "color", [*rgb, 1.0], recording, frame)
                    self._rgb[k] = rgb
            if shown != self._shown[k]:
                self._set(path, "visible", shown, recording, frame)
                self._shown[k] = shown

    def _set(self, path: str, prop: str, value, recording, frame) -> None:
        if prop == "transform":
            self._meshcat.SetTransform(path, value)
            if recording is not None:
                recording.SetTransform(frame, path, value)
            return
        self._meshcat.SetProperty(path, prop, value)
        if recording is not None:
            recording.SetProperty(frame, path, prop, value)


def segment_pose(p_a: np.ndarray, p_b: np.ndarray) -> tuple[RigidTransform, float]:
    """The pose of a unit cylinder's centre and axis (+z) on the segment ``p_a → p_b``, and the
    segment's length (at least 0.1 mm, so a touching pair still shows a dot)."""
    d = np.asarray(p_b, float) - np.asarray(p_a, float)
    length = float(np.linalg.norm(d))
    R = RotationMatrix.MakeFromOneVector(d / length, 2) if length > 1e-9 else RotationMatrix()
    return RigidTransform(R, (np.asarray(p_a, float) + np.asarray(p_b, float)) / 2), max(length, 1e-4)


class ConstraintDrawer(LeafSystem):
    """Draws every constraint of ``scenario`` at each publish, following the robot ``state``
    input (and the time, for moving obstacles), coloured by margin (module docstring); the
    optional ``diagnostics`` input (the controller's) marks constraints with an active row.

    :attr:`readings` holds each constraint's latest :class:`MarginReading`; :meth:`worst` the
    one closest to its boundary relative to its influence distance."""

    ROOT = "/constraints"

    def __init__(self, meshcat: Meshcat, visualizer: MeshcatVisualizer | None, scenario: Scenario) -> None:
        super().__init__()
        self._meshcat = meshcat
        self._visualizer = visualizer
        self._plant = plant = make_controller_plant(scenario)
        self._ctx = plant.CreateDefaultContext()
        self._nq = plant.num_positions()
        self._recording = False
        plant.SetPositions(self._ctx, scenario.initial_q())
        context = build_context(scenario)
        self.constraints = [c.build(plant, context) for c in scenario.controller.constraints]
        self._drawn = {c.name: c.draw(meshcat, plant, self._ctx, self.ROOT) for c in self.constraints}
        self.drawings = [d for c in self.constraints for d in self._drawn[c.name]]
        self.influence = {c.name: influence_distance(c) for c in self.constraints}
        self.witnesses = {c.name: WitnessSegments(meshcat, scenario, c, self.ROOT) for c in self.constraints
                          if c.queries_scene and hasattr(c, "body_pairs")}
        self.readings: dict[str, MarginReading] = {}
        self._painted: dict[str, str] = {}
        self._state = self.DeclareVectorInputPort("state", plant.num_positions() + plant.num_velocities())
        self._diagnostics = self.DeclareAbstractInputPort("diagnostics", AbstractValue.Make(VfiDiagnostics()))
        self.DeclarePeriodicPublishEvent(scenario.visualization.publish_period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)

    def set_recording(self, recording: bool) -> None:
        self._recording = recording

    def worst(self) -> MarginReading | None:
        """The reading with the smallest margin relative to its influence distance."""
        return min(self.readings.values(), key=lambda r: r.fraction, default=None)

    def _active_constraints(self, context) -> set[str]:
        if not self._diagnostics.HasValue(context):
            return set()
        diag: VfiDiagnostics = self._diagnostics.Eval(context)
        if len(diag.active) != len(diag.row_names):
            return set()
        rows = [diag.row_names[i] for i in np.flatnonzero(diag.active)]
        return {c.name for c in self.constraints if any(owns_row(c.name, r) for r in rows)}

    def _publish(self, context) -> None:
        x = self._state.Eval(context)
        if not np.all(np.isfinite(x)):
            return
        t = context.get_time()
        self._ctx.SetTime(t)
        self._plant.SetPositions(self._ctx, x[: self._nq])
        recording = self._visualizer.get_mutable_recording() if (self._recording and self._visualizer) else None
        frame_index = recording.frame(t) if recording is not None else None
        for d in self.drawings:
            if d.trajectory is not None:
                X_WG = RigidTransform(d.X_FG.rotation(), np.asarray(d.trajectory.position(t), float))
            else:
                X_WG = d.frame.CalcPoseInWorld(self._ctx).multiply(d.X_FG)
                if d.world_aligned:
                    X_WG = RigidTransform(X_WG.translation())
            self._meshcat.SetTransform(d.path, X_WG)
            if recording is not None:
                recording.SetTransform(frame_index, d.path, X_WG)
        active = self._active_constraints(context)
        for c in self.constraints:
            self._read(c, c.name in active)
            self._paint(c.name, recording, frame_index)
        for witness in self.witnesses.values():
            witness.update(x[: self._nq], recording, frame_index)

    def _read(self, constraint, active: bool) -> None:
        margins = np.asarray(constraint.margin(self._plant, self._ctx), float).reshape(-1)
        names = constraint.margin_names()
        i = int(np.argmin(margins)) if margins.size else 0
        value = float(margins[i]) if margins.size else float("inf")
        influence = self.influence[constraint.name]
        self.readings[constraint.name] = MarginReading(
            constraint.name, value, constraint.margin_unit, names[i] if i < len(names) else constraint.name,
            constraint.closest(), influence, margin_state(value, influence, active))

    def _paint(self, name: str, recording, frame_index) -> None:
        state = self.readings[name].state
        if self._painted.get(name) == state:
            return
        self._painted[name] = state
        for d in self._drawn[name]:
            alpha = d.rgba.a() if hasattr(d.rgba, "a") else 1.0
            value = [*STATE_RGB[state], alpha]
            self._meshcat.SetProperty(d.path, "color", value)
            if recording is not None:
                recording.SetProperty(frame_index, d.path, "color", value)


class Readout:
    """Lines of text drawn as a texture on a quad fixed to Meshcat's camera, so it stays in the
    corner of the view whatever the camera does (Meshcat has no text overlay of its own)."""

    #: Pose in the camera frame (three.js: looking down −z, y up): top left of a 4:3 or wider
    #: view at 0.5 m with Meshcat's 75° vertical field of view.
    WIDTH, DEPTH = 0.46, 0.5
    PIXELS = 900

    def __init__(self, meshcat: Meshcat, path: str = READOUT_PATH) -> None:
        self._meshcat = meshcat
        self.path = path
        self.text = ""
        self._lines_shown = 0
        from PIL import ImageFont  # matplotlib's dependency; only the live page needs it

        try:
            self._font = ImageFont.load_default(size=26)
        except TypeError:  # Pillow < 10.1 has one bitmap size
            self._font = ImageFont.load_default()

    def show(self, lines: list[tuple[str, tuple[float, float, float]]]) -> None:
        """Draw ``lines`` (text, rgb in [0, 1]); unchanged text is not sent again."""
        text = "\n".join(s for s, _ in lines)
        if text == self.text:
            return
        self.text = text
        from PIL import Image, ImageDraw

        line_px, pad = 34, 12
        w, h = self.PIXELS, 2 * pad + line_px * len(lines)
        image = Image.new("RGB", (w, h), (18, 20, 28))
        draw = ImageDraw.Draw(image)
        for k, (s, rgb) in enumerate(lines):
            draw.text((pad, pad + k * line_px), s, fill=tuple(int(255 * c) for c in rgb), font=self._font)
        png = io.BytesIO()
        image.save(png, "PNG")
        aspect = h / w
        obj = ("mtllib readout.mtl\nv -0.5 {0} 0\nv 0.5 {0} 0\nv 0.5 {1} 0\nv -0.5 {1} 0\n"
               "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nusemtl readout\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n"
               ).format(-aspect / 2, aspect / 2)
        # Black diffuse and the text as emissive map: the read-out is not shaded by the lights.
        mtl = "newmtl readout\nKa 0 0 0\nKd 0 0 0\nKs 0 0 0\nKe 1 1 1\nmap_Ke readout.png\n"
        mesh = InMemoryMesh(mesh_file=MemoryFile(obj, ".obj", "readout.obj"),
                            supporting_files={"readout.mtl": MemoryFile(mtl, ".mtl", "readout.mtl"),
                                              "readout.png": MemoryFile(png.getvalue(), ".png", "readout.png")})
        self._meshcat.SetObject(self.path, Mesh(mesh, self.WIDTH), Rgba(1, 1, 1, 1))
        if len(lines) != self._lines_shown:
            half_h = self.DEPTH * np.tan(np.radians(75.0) / 2)
            height = self.WIDTH * aspect
            x = -0.95 * half_h * 4 / 3 + self.WIDTH / 2
            y = 0.8 * half_h - height / 2
            self._meshcat.SetTransform(self.path, RigidTransform([x, y, -self.DEPTH]))
            self._lines_shown = len(lines)


__all__ = ["ConstraintDrawer", "MarginReading", "Readout", "READOUT_PATH", "WitnessSegments", "influence_distance", "margin_state",
           "owns_row", "segment_pose", "INFLUENCE_BY_UNIT", "STATE_RGB", "FAR", "NEAR", "ACTIVE",
           "WITNESS_SLOTS"]
