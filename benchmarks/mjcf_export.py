"""An MJCF (MuJoCo) model of a scenario's scene, written at run time from our own MultibodyPlant and
SceneGraph, so that a MuJoCo-based peer (mink, ``whole_body.py``) does the same work as we do.

What is carried over, body by body in Drake's tree order:

* the body frames: each body's pose in its parent body at q = 0 (MJCF ``pos``/``quat``);
* the joints: a revolute joint becomes a ``hinge`` through the origin of its child frame M (in the
  child body), axis ``R_BM · axis_F``; its position limits become ``range``; a weld becomes no
  joint (MuJoCo's welded bodies, as ours are one rigid body for collision filtering);
* the inertias (mass, centre of mass, rotational inertia about it), though mink never uses them;
* every proximity geometry: boxes, spheres, cylinders, capsules, half-spaces (``plane``) and the
  convex meshes as the vertices of the very hull SceneGraph uses (``Convex.GetConvexHull()``),
  which MuJoCo turns back into the same hull;
* named frames as ``site``s (the task frames; extra points on request).

The joint coordinates are the same numbers on both sides (``qpos0`` = 0 = Drake's zero); only
the order may differ: :attr:`MjcfScene.qpos_index` maps Drake's q order to MuJoCo's qpos.
Obstacles that move on their own (SceneGraph frames of another source) are not supported.

    python benchmarks/mjcf_export.py [--scenario whole_body] [--out DIR]   # writes DIR/<scenario>.xml
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Capsule, Convex, Cylinder, HalfSpace, Mesh, Role, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex, FixedOffsetFrame, FrameIndex

from vfi_drake.robot.scenario import Scenario, load_scenario
from vfi_drake.robot.scene import SceneModel, build_scene_model


@dataclass
class MjcfScene:
    """The exported model: ``xml`` (self-contained MJCF text), the MuJoCo name of every Drake
    proximity geometry (``geom_of``: GeometryId → geom name), the body of each geom
    (``geom_body``), the joints in Drake's q order (``joints``) and the sites (``sites``:
    site name → (Drake frame name, offset in that frame))."""

    xml: str
    geom_of: dict
    geom_body: dict[str, str]
    joints: list[str]
    sites: dict[str, tuple[str, tuple[float, float, float]]] = field(default_factory=dict)

    def model(self):
        """The compiled ``mujoco.MjModel``."""
        import mujoco

        return mujoco.MjModel.from_xml_string(self.xml)

    def qpos_index(self, model) -> np.ndarray:
        """For each Drake joint in q order, its MuJoCo qpos address."""
        return np.array([model.jnt_qposadr[model.joint(name).id] for name in self.joints], dtype=int)

    def min_distance(self, model, pairs, qs, max_distance: float = 0.2) -> float:
        """MuJoCo's minimum ``mj_geomDistance`` over the geom-name ``pairs`` along the Drake-order
        positions ``qs`` (capped at ``max_distance``)."""
        import mujoco

        data = mujoco.MjData(model)
        qi = self.qpos_index(model)
        ids = [(model.geom(a).id, model.geom(b).id) for a, b in pairs]
        fromto = np.zeros(6)
        best = max_distance
        for q in qs:
            data.qpos[qi] = q
            mujoco.mj_kinematics(model, data)
            for a, b in ids:
                best = min(best, mujoco.mj_geomDistance(model, data, a, b, max_distance, fromto))
        return float(best)

    def write(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.xml)
        return path


def _fmt(values) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(values))


def _pose_attrs(X: RigidTransform) -> dict[str, str]:
    q = X.rotation().ToQuaternion()
    return {"pos": _fmt(X.translation()), "quat": _fmt([q.w(), q.x(), q.y(), q.z()])}


def _inertial(body) -> dict[str, str] | None:
    M = body.default_spatial_inertia()
    mass = float(M.get_mass())
    if not np.isfinite(mass) or mass <= 0.0:
        return None
    p = np.asarray(M.get_com())
    I = M.Shift(p).CalcRotationalInertia().CopyToFullMatrix3()
    return {"pos": _fmt(p), "mass": repr(mass),
            "fullinertia": _fmt([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}


def hull_vertices(shape) -> np.ndarray:
    hull = shape.GetConvexHull()
    return np.array([hull.vertex(i) for i in range(hull.num_vertices())])


def _geom(shape, name: str, X_BG: RigidTransform, assets: ET.Element) -> ET.Element:
    """One MJCF geom (and its mesh asset) for a Drake shape posed at ``X_BG`` in its body."""
    attrs = {"name": name, **_pose_attrs(X_BG)}
    if isinstance(shape, Box):
        attrs.update(type="box", size=_fmt([shape.width() / 2, shape.depth() / 2, shape.height() / 2]))
    elif isinstance(shape, Sphere):
        attrs.update(type="sphere", size=_fmt([shape.radius()]))
    elif isinstance(shape, Cylinder):
        attrs.update(type="cylinder", size=_fmt([shape.radius(), shape.length() / 2]))
    elif isinstance(shape, Capsule):
        attrs.update(type="capsule", size=_fmt([shape.radius(), shape.length() / 2]))
    elif isinstance(shape, HalfSpace):
        # Drake's half-space is z ≤ 0 of its frame, MuJoCo's plane the same (infinite; size is visual).
        attrs.update(type="plane", size="0 0 1")
    elif isinstance(shape, (Convex, Mesh)):
        # SceneGraph takes both as their convex hull for distances; so does MuJoCo's collision.
        V = hull_vertices(shape)
        ET.SubElement(assets, "mesh", {"name": name, "vertex": _fmt(V), "inertia": "convex"})
        attrs.update(type="mesh", mesh=name)
    else:
        raise NotImplementedError(f"geometry {name!r}: no MJCF export for {type(shape).__name__}")
    return ET.Element("geom", attrs)


def _named_frames(plant, joint_frames: set) -> list:
    """The plant's FixedOffsetFrames that are neither joint frames nor model frames."""
    out = []
    for i in range(plant.num_frames()):
        f = plant.get_frame(FrameIndex(i))
        if isinstance(f, FixedOffsetFrame) and f.index() not in joint_frames and not f.name().startswith("__"):
            out.append(f)
    return out


def export_mjcf(scene: SceneModel, name: str = "scene",
                points: dict[str, tuple[str, tuple[float, float, float]]] | None = None,
                ccd_tolerance: float = 1e-9) -> MjcfScene:
    """The MJCF of ``scene`` (module docstring). ``points``: extra sites, name → (Drake frame name,
    position in that frame). ``ccd_tolerance``: MuJoCo's convex-collision tolerance (its default,
    1e-6, leaves ~µm on distances; ours are exact to ~1e-12 in the tests)."""
    plant = scene.plant
    inspector = scene.scene_graph.model_inspector()
    context = plant.CreateDefaultContext()  # q = 0: MuJoCo's qpos0
    plant.SetPositions(context, np.zeros(plant.num_positions()))
    if scene.moving_frames:
        raise NotImplementedError("obstacles that move on their own have no MJCF export here")
    if any(plant.GetBodyFromFrameId(inspector.GetFrameId(g)) is None
           for g in inspector.GetAllGeometryIds(Role.kProximity)):
        raise NotImplementedError("proximity geometry outside the plant has no MJCF export here")

    root = ET.Element("mujoco", {"model": name})
    ET.SubElement(root, "compiler", {"angle": "radian", "autolimits": "true", "inertiafromgeom": "false"})
    ET.SubElement(root, "option", {"ccd_tolerance": repr(float(ccd_tolerance)), "ccd_iterations": "1000"})
    assets = ET.SubElement(root, "asset")
    world = ET.SubElement(root, "worldbody")

    inboard = {}
    joint_frames = set()
    for ji in plant.GetJointIndices():
        j = plant.get_joint(ji)
        inboard[j.child_body().index()] = j
        joint_frames |= {j.frame_on_parent().index(), j.frame_on_child().index()}

    elements = {plant.world_body().index(): world}
    geom_of: dict = {}
    geom_body: dict[str, str] = {}
    joints: list[tuple[int, str]] = []
    used_names: set[str] = set()
    for bi in range(1, plant.num_bodies()):
        body = plant.get_body(BodyIndex(bi))
        joint = inboard.get(body.index())
        parent = joint.parent_body() if joint is not None else plant.world_body()
        if parent.index() not in elements:
            raise NotImplementedError(f"body {body.name()!r}: its parent comes later in the body order")
        X_PB = parent.EvalPoseInWorld(context).InvertAndCompose(body.EvalPoseInWorld(context))
        bname = body.name() if body.name() not in used_names else f"{plant.GetModelInstanceName(body.model_instance())}_{body.name()}"
        used_names.add(bname)
        el = ET.SubElement(elements[parent.index()], "body", {"name": bname, **_pose_attrs(X_PB)})
        elements[body.index()] = el
        inertial = _inertial(body)
        if inertial is not None:
            ET.SubElement(el, "inertial", inertial)
        if joint is not None and joint.num_positions() > 0:
            if joint.type_name() != "revolute":
                raise NotImplementedError(f"joint {joint.name()!r}: only revolute and weld joints are exported")
            X_BM = joint.frame_on_child().GetFixedPoseInBodyFrame()
            axis = X_BM.rotation().multiply(np.asarray(joint.revolute_axis(), float))
            attrs = {"name": joint.name(), "type": "hinge", "pos": _fmt(X_BM.translation()), "axis": _fmt(axis)}
            lo, hi = float(joint.position_lower_limits()[0]), float(joint.position_upper_limits()[0])
            if np.isfinite(lo) and np.isfinite(hi):
                attrs["range"] = _fmt([lo, hi])
            ET.SubElement(el, "joint", attrs)
            joints.append((joint.position_start(), joint.name()))
        gids = plant.GetCollisionGeometriesForBody(body)
        for k, gid in enumerate(gids):
            gname = bname if len(gids) == 1 else f"{bname}#{k}"
            el.append(_geom(inspector.GetShape(gid), gname, inspector.GetPoseInFrame(gid), assets))
            geom_of[gid] = gname
            geom_body[gname] = body.name()

    sites: dict[str, tuple[str, tuple[float, float, float]]] = {}
    wanted = [(f.name(), f, (0.0, 0.0, 0.0)) for f in _named_frames(plant, joint_frames)]
    for sname, (fname, p) in (points or {}).items():
        wanted.append((sname, plant.GetFrameByName(fname), tuple(float(x) for x in p)))
    for sname, frame, p in wanted:
        if sname in sites:
            raise ValueError(f"site {sname!r} given twice")
        X_BS = frame.GetFixedPoseInBodyFrame().multiply(RigidTransform(np.asarray(p, float)))
        ET.SubElement(elements[frame.body().index()], "site", {"name": sname, **_pose_attrs(X_BS)})
        sites[sname] = (frame.name(), p)

    ET.indent(root)
    order = [n for _, n in sorted(joints)]
    return MjcfScene(ET.tostring(root, encoding="unicode"), geom_of, geom_body, order, sites)


def scenario_mjcf(scenario: Scenario, points=None) -> tuple[MjcfScene, SceneModel]:
    """The MJCF of ``scenario``'s scene and the SceneModel it was written from."""
    scene = build_scene_model(scenario)
    return export_mjcf(scene, scenario.name, points), scene


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="whole_body")
    ap.add_argument("--out", type=Path, default=Path("vfi-results/mjcf"))
    args = ap.parse_args(argv)
    mjcf, _ = scenario_mjcf(load_scenario(args.scenario))
    path = mjcf.write(args.out / f"{args.scenario}.xml")
    model = mjcf.model()
    print(f"wrote {path}: {model.nbody - 1} bodies, {model.njnt} joints, {model.ngeom} geoms, {model.nsite} sites")
    return 0


if __name__ == "__main__":
    sys.exit(main())
