#!/usr/bin/env python3
"""Generate ``models/poppy_upper_body.sdf`` from the extracted Poppy Humanoid data file.

Usage (from the repository root)::

    python models/build_poppy_model.py [path/to/poppy_upper_body.json] [-o models/poppy_upper_body.sdf]

The json (default ``tests/data/poppy_upper_body.json``, a copy of the Poppy data with its attribution) holds numbers read out of the
Poppy Humanoid URDF, its STL meshes and the pypot motor configuration. This script turns those
numbers into an SDFormat 1.9 model whose links show the Poppy visual meshes and collide as the
convex hulls of its collision ("respondable") meshes — the OBJ files in ``models/meshes/`` that
``models/convert_meshes.py`` writes from the STL originals — so that the project never needs the
STL files or the json at run time. See ``models/README.md`` for how every number is derived and
for the CC BY-SA 4.0 attribution the Poppy data require.

Only numpy and the standard library are used (no Drake), so regeneration is deterministic and
fast; ``tests/test_model.py`` checks the output with Drake.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_JSON = REPO_ROOT / "tests" / "data" / "poppy_upper_body.json"
DEFAULT_OUT = REPO_ROOT / "models" / "poppy_upper_body.sdf"

MODEL_NAME = "poppy"
#: Where the link meshes are, relative to the SDF (``models/convert_meshes.py`` writes them).
MESH_DIR = "meshes"

# Links whose collision geometry is filtered against each other. The torso is a stack of
# nested motor housings (two 2-DoF "universal" joints, abs_y/abs_x and bust_y/bust_x, whose
# links interpenetrate by design), plus neck and head; their mutual motion is bounded by the
# joint limits, and the controller only needs arm-vs-body and arm-vs-arm distances.
TORSO_FILTER_GROUP = ("pelvis", "abs_motors", "abdomen", "spine", "bust_motors", "chest", "neck", "head")
# The shoulder_x motor housing sits in a notch of the chest: their hulls overlap at every pose
# (the hull of the chest fills the notch), so each shoulder mount (l_/r_shoulder,
# l_/r_shoulder_motor) is filtered against the chest only. Upper arm and forearm still collide
# with the chest.
SHOULDER_MOUNT_FILTER_GROUPS = {
    "l_shoulder_mount": ("l_shoulder", "l_shoulder_motor"),
    "r_shoulder_mount": ("r_shoulder", "r_shoulder_motor"),
}

CUP_FRAME_COMMENT = (
    "z-axis = cup axis. It is perpendicular to the forearm and points to pelvis/world +z (up) "
    "in the pose with the shoulders at the pypot zero (upper arm hanging down), the elbow flexed "
    "90 deg (l_elbow_y = -pi/2, r_elbow_y = +pi/2, forearm pointing forward, i.e. pelvis -y) and "
    "the torso at q = 0; x-axis = along the forearm towards the hand. Computed by FK in "
    "models/build_poppy_model.py."
)


# --------------------------------------------------------------------------------------------
# Small rigid-transform helpers (URDF/SDF rpy: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)).
# --------------------------------------------------------------------------------------------
def rot_rpy(rpy: Sequence[float]) -> np.ndarray:
    """Rotation matrix of fixed-axis roll-pitch-yaw angles (URDF and SDFormat convention)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def rpy_from_rot(rot: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rot_rpy` (pitch in [-pi/2, pi/2])."""
    pitch = math.asin(max(-1.0, min(1.0, -rot[2, 0])))
    if abs(rot[2, 0]) < 1.0 - 1e-12:
        roll = math.atan2(rot[2, 1], rot[2, 2])
        yaw = math.atan2(rot[1, 0], rot[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-rot[0, 1], rot[1, 1])
    return roll, pitch, yaw


def rot_axis_angle(axis: Sequence[float], angle: float) -> np.ndarray:
    """Rodrigues rotation about a unit ``axis`` by ``angle``."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def transform(rot: np.ndarray, xyz: Sequence[float]) -> np.ndarray:
    x = np.eye(4)
    x[:3, :3] = rot
    x[:3, 3] = xyz
    return x


# --------------------------------------------------------------------------------------------
# Model data.
# --------------------------------------------------------------------------------------------
def _bbox(link: dict) -> tuple[np.ndarray, np.ndarray]:
    mesh = link["collision"]["mesh"]
    if link["collision"]["origin"]["xyz"] != [0.0, 0.0, 0.0] or link["collision"]["origin"]["rpy"] != [0.0, 0.0, 0.0]:
        raise ValueError(f"{link['name']}: non-identity collision origin is not supported")
    return np.array(mesh["bbox_min_m"], dtype=float), np.array(mesh["bbox_max_m"], dtype=float)


def mesh_uri(link: dict, role: str) -> str:
    """``meshes/<link>_visual.obj`` or ``meshes/<link>_respondable.obj`` (``role``: visual | collision)."""
    if link[role]["origin"]["xyz"] != [0.0, 0.0, 0.0] or link[role]["origin"]["rpy"] != [0.0, 0.0, 0.0]:
        raise ValueError(f"{link['name']}: non-identity {role} origin is not supported")
    return f"{MESH_DIR}/{link['name']}_{'visual' if role == 'visual' else 'respondable'}.obj"


def pypot_zero_q(joint: dict) -> float:
    """URDF angle at pypot user angle 0: extra_sign * deg2rad(dir * offset_deg) (json formula)."""
    m = joint["urdf_from_pypot"]
    return m["extra_sign"] * math.radians(m["dir"] * m["offset_deg"])


def arm_chain_fk(data: dict, side: str, q: dict[str, float]) -> dict[str, np.ndarray]:
    """Pose of every link from ``chest`` down one arm in the chest frame (numpy FK)."""
    by_child = {j["child"]: j for j in data["joints"]}
    poses = {"chest": np.eye(4)}
    for link in (f"{side}_shoulder", f"{side}_shoulder_motor", f"{side}_upper_arm", f"{side}_forearm"):
        j = by_child[link]
        x_pj = transform(rot_rpy(j["origin"]["rpy"]), j["origin"]["xyz"])
        x_jc = transform(rot_axis_angle(j["axis"], q.get(j["name"], 0.0)), (0, 0, 0))
        poses[link] = poses[j["parent"]] @ x_pj @ x_jc
    return poses


@dataclass(frozen=True)
class Frame:
    name: str
    attached_to: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    comment: str


def _frame_rot(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotation whose z-axis is ``z`` and whose x-axis is ``x_hint`` made orthogonal to z."""
    z = z / np.linalg.norm(z)
    x = x_hint - (x_hint @ z) * z
    x = x / np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def named_frames(data: dict, links: dict[str, dict]) -> list[Frame]:
    """The public frames (see models/README.md). All arm frames live on the forearm link."""
    frames: list[Frame] = []
    # pypot zero pose from the mapping formula (exact; derived_geometry rounds to 1e-6 rad).
    by_name = {j["name"]: j for j in data["joints"]}
    pz = {n: pypot_zero_q(by_name[n]) for n in by_name}
    for s in ("l", "r"):
        forearm = f"{s}_forearm"
        lo, hi = _bbox(links[forearm])
        c = (lo + hi) / 2
        # Far end of the bbox along its long axis, centred; rounded to 0.1 um (the bbox data are
        # given to 1 um) so the SDF does not carry float noise.
        hand = np.round(np.array([c[0], hi[1], c[2]]), 7)
        along = hand / np.linalg.norm(hand)  # elbow (= forearm link origin) -> hand
        r_line = _frame_rot(along, np.array([1.0, 0.0, 0.0]))
        frames.append(Frame(f"{s}_elbow", forearm, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                            "elbow point: the elbow joint origin (forearm link origin)"))
        frames.append(Frame(f"{s}_forearm_line", forearm, (0.0, 0.0, 0.0), rpy_from_rot(r_line),
                            "origin at the elbow point, z-axis along the forearm towards the hand"))
        frames.append(Frame(f"{s}_hand", forearm, tuple(map(float, hand)), rpy_from_rot(r_line),
                            "hand tip: far end of the forearm collision bbox along the forearm, centred; "
                            "same orientation as the forearm_line frame"))
        # Cup axis by FK: shoulders at pypot zero, elbow flexed 90 deg so the forearm points forward.
        q = {n: pz[n] for n in (f"{s}_shoulder_y", f"{s}_shoulder_x", f"{s}_arm_z")}
        q[f"{s}_elbow_y"] = -math.pi / 2 if s == "l" else math.pi / 2
        x_cf = arm_chain_fk(data, s, q)[forearm]
        # At q = 0 the chest frame is the pelvis frame rotated by the abs_y origin rpy; chain the
        # torso joint origins (all torso q = 0) to get the pelvis -> chest rotation.
        r_pc = _torso_rotation_pelvis_chest(data)
        r_pf = r_pc @ x_cf[:3, :3]
        forward_p = r_pf @ along
        if forward_p @ np.array([0.0, -1.0, 0.0]) < 0.99:
            raise RuntimeError(f"{s}: elbow-90 pose does not point the forearm forward ({forward_p})")
        up_f = r_pf.T @ np.array([0.0, 0.0, 1.0])
        frames.append(Frame(f"{s}_cup", forearm, tuple(map(float, hand)), rpy_from_rot(_frame_rot(up_f, along)),
                            CUP_FRAME_COMMENT))
    chest_lo, chest_hi = _bbox(links["chest"])
    cc = (chest_lo + chest_hi) / 2
    # Rx(-pi/2) maps the frame's z onto chest +y, which is pelvis +z at q = 0.
    frames.append(Frame("torso_line", "chest", (0.0, float(cc[1]), float(cc[2])), (-math.pi / 2, 0.0, 0.0),
                        "origin at the chest centre (chest collision bbox centre, x = 0 on the symmetry plane), "
                        "z-axis along the torso centre line: world +z (up) at q = 0"))
    return frames


def _torso_rotation_pelvis_chest(data: dict) -> np.ndarray:
    by_child = {j["child"]: j for j in data["joints"]}
    chain = []
    link = "chest"
    while link != data["root_link"]:
        j = by_child[link]
        chain.append(j)
        link = j["parent"]
    r = np.eye(3)
    for j in reversed(chain):
        r = r @ rot_rpy(j["origin"]["rpy"])
    return r


# --------------------------------------------------------------------------------------------
# SDF writing.
# --------------------------------------------------------------------------------------------
def _f(x: float) -> str:
    """Shortest exact float text (repr) so the SDF reproduces the json numbers bit for bit."""
    x = float(x)
    if x == 0.0:
        return "0"
    return repr(x)


def _v(xs: Sequence[float]) -> str:
    return " ".join(_f(x) for x in xs)


def _link_xml(link: dict, joint: dict | None, rgba: Sequence[float]) -> str:
    name = link["name"]
    inertial = link["inertial"]
    inertia = inertial["inertia_kgm2"]
    out = [f'    <link name="{name}">\n']
    if joint is not None:
        # URDF joint origin = pose of the child (= joint) frame in the parent link frame, with the
        # same fixed-axis rpy convention as SDFormat; the SDF joint then sits at the child origin.
        out.append(f'      <pose relative_to="{joint["parent"]}">{_v(joint["origin"]["xyz"])} {_v(joint["origin"]["rpy"])}</pose>\n')
    out.append("      <inertial>\n")
    out.append(f"        <pose>{_v(inertial['com_origin']['xyz'])} {_v(inertial['com_origin']['rpy'])}</pose>\n")
    out.append(f"        <mass>{_f(inertial['mass_kg'])}</mass>\n")
    out.append("        <inertia>")
    out.append("".join(f"<{k}>{_f(inertia[k])}</{k}>" for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")))
    out.append("</inertia>\n")
    out.append("      </inertial>\n")
    # Declared convex, the respondable mesh is a Convex shape in SceneGraph, which every proximity
    # query supports: its hull, which is the mesh itself for all links but the chest and the
    # abdomen, whose concave notches the hull fills.
    out.append(f'      <collision name="{name}_collision">\n')
    out.append(f"        <geometry><mesh><uri>{mesh_uri(link, 'collision')}</uri><drake:declare_convex/></mesh></geometry>\n")
    out.append("      </collision>\n")
    out.append(f'      <visual name="{name}_visual">\n')
    out.append(f"        <geometry><mesh><uri>{mesh_uri(link, 'visual')}</uri></mesh></geometry>\n")
    out.append(f"        <material><diffuse>{_v(rgba)}</diffuse></material>\n")
    out.append("      </visual>\n")
    out.append("    </link>\n")
    return "".join(out)


def corrected_limits(joint: dict) -> tuple[float, float]:
    """Position limits in the model (URDF) coordinate.

    The URDF limits are deg2rad(raw motor angle limits). For a joint whose URDF coordinate is the
    negated raw angle (``extra_sign = -1``: r_shoulder_x), the true limits in the URDF coordinate
    are the negated, swapped ones (json ``joint_angle_mapping.urdf_limits_for_flipped_joint``).
    """
    lower, upper = joint["limit"]["lower"], joint["limit"]["upper"]
    if joint["urdf_from_pypot"]["extra_sign"] == -1:
        return -upper, -lower
    return lower, upper


def _joint_xml(joint: dict) -> str:
    lower, upper = corrected_limits(joint)
    lim = joint["limit"]
    return (
        f'    <joint name="{joint["name"]}" type="revolute">\n'
        f"      <parent>{joint['parent']}</parent>\n"
        f"      <child>{joint['child']}</child>\n"
        "      <axis>\n"
        f"        <xyz>{_v(joint['axis'])}</xyz>\n"
        f"        <limit><lower>{_f(lower)}</lower><upper>{_f(upper)}</upper>"
        f"<effort>{_f(lim['effort'])}</effort><velocity>{_f(lim['velocity'])}</velocity></limit>\n"
        "      </axis>\n"
        "    </joint>\n"
    )


def _frame_xml(frame: Frame) -> str:
    # Drop float noise (~1e-18) from the text: 0.1 um and 1e-12 rad are far below any use.
    xyz = [round(x, 7) for x in frame.xyz]
    rpy = [round(a, 12) for a in frame.rpy]
    return (
        f"    <!-- {frame.name}: {frame.comment} -->\n"
        f'    <frame name="{frame.name}" attached_to="{frame.attached_to}">\n'
        f"      <pose>{_v(xyz)} {_v(rpy)}</pose>\n"
        "    </frame>\n"
    )


def _filter_group_xml(name: str, members: Sequence[str], ignored: str | None) -> str:
    out = [f'    <drake:collision_filter_group name="{name}">\n']
    out += [f"      <drake:member>{m}</drake:member>\n" for m in members]
    if ignored is not None:
        out.append(f"      <drake:ignored_collision_filter_group>{ignored}</drake:ignored_collision_filter_group>\n")
    out.append("    </drake:collision_filter_group>\n")
    return "".join(out)


HEADER = """<?xml version="1.0"?>
<!--
  Poppy Humanoid upper body (pelvis welded to the world, 15 revolute joints): the Poppy visual
  meshes, and the convex hulls of its collision ("respondable") meshes for proximity.
  GENERATED by models/build_poppy_model.py from poppy_upper_body.json - do not edit by hand.

  Adapted Material under CC BY-SA 4.0 (https://creativecommons.org/licenses/by-sa/4.0/):
  "Poppy Humanoid" by the Poppy Project (Inria Flowers, www.poppy-project.org; authors listed in
  the poppy-humanoid repository's doc/authors.md), from github.com/poppy-project/poppy-humanoid
  hardware/URDF/robots/Poppy_Humanoid.URDF (commit {commit}). Changes: lower body removed, pelvis
  welded to the world, meshes converted to OBJ (visual ones decimated, models/convert_meshes.py),
  actuators, collision filters and named frames added, r_shoulder_x limits expressed in the URDF
  coordinate. See models/README.md.

  Frames: pelvis +z up, +x robot's left, -y forward.
-->
"""


def build_sdf(data: dict) -> str:
    """Return the SDF text for the upper-body model described by ``data`` (the json)."""
    links = {link["name"]: link for link in data["links"]}
    joints = data["joints"]
    if [j["name"] for j in joints] != data["upper_body_joint_order"]:
        raise ValueError("json joints are not in upper_body_joint_order")
    root = data["root_link"]
    out = [HEADER.format(commit=data["source"]["commit"])]
    out.append('<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n')
    out.append(f'  <model name="{MODEL_NAME}">\n')
    out.append(_link_xml(links[root], None, links[root]["visual"]["rgba"]))
    out.append(f'    <joint name="world_to_{root}" type="fixed">\n      <parent>world</parent>\n      <child>{root}</child>\n    </joint>\n')
    for joint in joints:
        child = links[joint["child"]]
        out.append(_link_xml(child, joint, child["visual"]["rgba"]))
        out.append(_joint_xml(joint))
    for frame in named_frames(data, links):
        out.append(_frame_xml(frame))
    out.append(_filter_group_xml("torso", TORSO_FILTER_GROUP, "torso"))
    out.append(_filter_group_xml("chest_only", ("chest",), None))
    for group, members in SHOULDER_MOUNT_FILTER_GROUPS.items():
        out.append(_filter_group_xml(group, members, "chest_only"))
    out.append("  </model>\n</sdf>\n")
    return "".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("json", nargs="?", type=Path, default=DEFAULT_JSON, help="poppy_upper_body.json")
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_OUT, help="output SDF path")
    args = parser.parse_args(argv)
    json_path: Path = args.json
    if not json_path.is_absolute() and not json_path.exists():
        json_path = REPO_ROOT / json_path  # documented default is relative to the repo root
    data = json.loads(json_path.read_text())
    args.output.write_text(build_sdf(data))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
