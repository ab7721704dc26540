"""The one referee: every constraint kind's margin is its true distance to its boundary, and
``vfi-drake simulate`` gives a truthful verdict and exit status on scenes beyond the paper's —
spheres, cylinders, keep-in planes, moving spheres, scene collision, scenes without a cup."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from scenes import HAND_START, base_data
from vfi_drake.constraints.registry import KINDS, check_kind
from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.robot.scenario import scenario_from_dict
from vfi_drake.robot.scene import make_controller
from vfi_drake.runs.cli import main as cli
from vfi_drake.runs.referee import Referee

HAND = {"frame": "l_hand"}


def every_kind() -> list[dict]:
    """One constraint of every registered kind, placed around the paper's start pose."""
    traj = {"kind": "linear", "start": [0.105, -0.384, 0.40], "velocity": [0.0, 0.0, -0.05]}
    return [
        {"kind": "plane", "name": "plane_out", "point": HAND, "plane": {"normal": [0, 0, 1], "p": [0, 0, 0.1]}, "d_safe": 0.01},
        {"kind": "plane", "name": "plane_in", "point": HAND, "plane": {"normal": [0, 0, 1], "p": [0, 0, 0.3]},
         "d_safe": 0.01, "side": "keep_in"},
        {"kind": "sphere", "name": "sphere_out", "point": HAND, "center": {"p": [0.2, -0.4, 0.15]}, "radius": 0.04,
         "point_radius": 0.01},
        {"kind": "sphere", "name": "sphere_in", "point": HAND, "center": {"p": [0.1, -0.38, 0.2]}, "radius": 0.2,
         "side": "keep_in"},
        {"kind": "cylinder", "name": "cylinder_out", "point": HAND, "axis": {"direction": [0, 0, 1], "p": [0.3, -0.3, 0]},
         "radius": 0.03},
        {"kind": "cylinder", "name": "cylinder_in", "point": HAND, "axis": {"direction": [0, 0, 1], "p": [0.1, -0.38, 0]},
         "radius": 0.3, "side": "keep_in"},
        {"kind": "cone", "name": "cone", "line": {"frame": "l_cup"}, "reference": {}, "phi_safe": 0.4},
        {"kind": "joint_limits", "name": "limits", "margin": 0.01},
        {"kind": "joint_bounds", "name": "bounds"},
        {"kind": "torso_arm", "name": "torso_arm", "d_safe": 0.05},
        {"kind": "scene_collision", "name": "scene", "d_safe": 0.005, "influence_distance": 0.05, "tunnelling_check": "off"},
        {"kind": "moving_sphere", "name": "ball", "point": HAND, "radius": 0.03, "trajectory": traj},
        {"kind": "moving_plane", "name": "wall", "point": HAND, "normal": [0, 0, -1], "trajectory": traj},
        {"kind": "moving_scene_collision", "name": "moving_scene", "d_safe": 0.005, "influence_distance": 0.15,
         "tunnelling_check": "off"},
    ]


@pytest.fixture(scope="module")
def referee():
    data = base_data()
    data["controller"]["constraints"] = every_kind()
    data["obstacles"] = [{"name": "drone", "shape": {"sphere": {"radius": 0.03}},
                          "trajectory": {"kind": "linear", "start": [0.105, -0.384, 0.30], "velocity": [0.0, 0.0, -0.02]}}]
    return Referee(scenario_from_dict(data))


def test_every_registered_kind_is_complete_and_scored(referee):
    assert set(referee.kinds) == set(KINDS)
    for cls in KINDS.values():
        check_kind(cls)
    assert referee.units[referee.names.index("cone")] == "rad"
    assert referee.units[referee.names.index("scene")] == "m"
    assert [referee.moving[referee.names.index(n)] for n in ("ball", "wall", "plane_out")] == [True, True, False]


def test_a_kind_without_margin_fails_when_registered():
    from dataclasses import dataclass
    from typing import Literal

    from vfi_drake.constraints.base import Constraint

    class NoMargin(Constraint):
        kind = "no_margin"

        def pairs(self):
            return []

    @dataclass
    class NoMarginConfig:
        kind: Literal["no_margin"] = "no_margin"
        name: str = "x"

        def build(self, plant, context=None) -> NoMargin:
            return NoMargin()

    NoMarginConfig.build.__annotations__["return"] = NoMargin
    with pytest.raises(TypeError, match="margin"):
        check_kind(NoMarginConfig)


def rows_margin(row_block) -> np.ndarray:
    """The margin the controller's own rows imply: measure vs limit, on the safe side."""
    sign = np.where(row_block.keep_in, -1.0, 1.0)
    return sign * (row_block.measure - row_block.limit)


@pytest.mark.parametrize("seed", range(6))
def test_margins_agree_with_the_controllers_rows_at_random_states(referee, seed):
    """Two computations of each constraint's distance — the referee's numpy from frame poses
    (or SceneGraph), the controller's batched pair kernels — agree at random configurations."""
    rng = np.random.default_rng(seed)
    s = referee.scenario
    lo, hi = joint_limits(referee.plant, POPPY_JOINTS)
    q = s.initial_q()
    idx = [POPPY_JOINTS.index(j) for j in s.controlled_joints]
    q[idx] = np.clip(q[idx] + rng.uniform(-0.3, 0.3, len(idx)), lo[idx] + 0.02, hi[idx] - 0.02)
    t = float(rng.uniform(0.0, 2.0))
    margins = referee.margins(q, t)
    by_name = {n: margins[referee.entry_constraint == i] for i, n in enumerate(referee.names)}
    ctrl = make_controller("velocity", referee.plant, s.controller, s.controlled_joints, s)
    blocks = ctrl.rows_at(q, np.zeros(len(q)), t)
    names = [n for blk in blocks for n in blk.names]
    implied = np.concatenate([rows_margin(blk) for blk in blocks])
    measure = np.concatenate([blk.measure for blk in blocks])
    for c in ctrl.constraints:
        mine = np.array([n == c.name or n.startswith((f"{c.name}[", f"{c.name}:")) for n in names])
        assert mine.any(), c.name
        if c.kind == "joint_bounds":
            n = int(mine.sum()) // 2
            np.testing.assert_allclose(by_name[c.name], np.minimum(implied[mine][:n], implied[mine][n:]), atol=1e-12)
        elif c.kind in ("scene_collision", "moving_scene_collision"):
            live = mine & np.isfinite(measure)
            if live.any():  # a pair within the influence distance: the closest one
                assert by_name[c.name][0] == pytest.approx(np.min(implied[live]), abs=1e-4)
            else:
                assert by_name[c.name][0] > c.config.influence_distance - c.config.d_safe - 1e-9
        else:
            # joint_limits: the row's angle |q − q_mid| against the half-range is the distance
            # to the nearer limit; torso_arm: the switching row is the segment–line distance.
            np.testing.assert_allclose(by_name[c.name], implied[mine], atol=1e-9, err_msg=c.name)


# --------------------------------------------------------------------------- simulate verdicts


def run_cli(tmp_path, data: dict, *flags: str) -> tuple[int, dict]:
    path = tmp_path / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    code = cli(["simulate", str(path), "--out", str(out), "--no-html", *flags])
    summary = json.loads((out / f"{data['name']}_summary.json").read_text())[data["name"]]
    return code, summary


def scene(name: str, constraints: list, target, duration: float = 3.0, **top) -> dict:
    data = base_data()
    data.update(name=name, duration=duration, **top)
    data["controller"]["constraints"] = constraints + [{"kind": "joint_limits", "name": "joint_limits"}]
    data["controller"]["task"] = {"kind": "point_position", "point": HAND, "target": list(target)}
    return data


BELOW = (HAND_START[0], HAND_START[1], HAND_START[2] - 0.15)


@pytest.mark.parametrize("kind", ["sphere", "cylinder"])
def test_simulate_scores_an_obstacle_in_the_way(tmp_path, kind):
    if kind == "sphere":
        c = {"kind": "sphere", "name": "ball", "point": HAND, "center": {"p": [0.105, -0.384, 0.13]}, "radius": 0.03}
    else:
        c = {"kind": "cylinder", "name": "pole", "point": HAND, "radius": 0.02,
             "axis": {"direction": [1, 0, 0], "p": [0.0, -0.384, 0.14]}}
    data = scene(f"{kind}_in_the_way", [c], BELOW)
    code, s = run_cli(tmp_path, data)
    assert code == 0 and s["constraints_respected"] and s["violated"] == []
    assert s["constraint_margins"][c["name"]] >= -1e-3
    code, s = run_cli(tmp_path, data, "--qp")
    assert code == 1 and not s["constraints_respected"] and c["name"] in s["violated"]
    assert s["constraint_margins"][c["name"]] < -0.005


def test_simulate_scores_a_keep_in_plane_as_keep_in(tmp_path):
    ceiling = {"kind": "plane", "name": "ceiling", "point": HAND, "side": "keep_in", "d_safe": 0.0,
               "plane": {"normal": [0, 0, 1], "p": [0, 0, HAND_START[2] + 0.03]}}
    data = scene("keep_in_plane", [ceiling], (HAND_START[0], HAND_START[1], HAND_START[2] + 0.12))
    code, s = run_cli(tmp_path, data)
    assert code == 0 and s["constraints_respected"]
    assert 0.0 <= s["constraint_margins"]["ceiling"] < 0.02  # pressed toward the plane from below (starts 0.03)
    assert s["min_plane_distance_m"] is None  # the keep-out plane figure does not apply
    code, s = run_cli(tmp_path, data, "--qp")
    assert code == 1 and s["violated"] == ["ceiling"]


def test_simulate_without_a_cup_scores_no_cone(tmp_path):
    data = scene("no_cup", [], BELOW, cup=None)
    code, s = run_cli(tmp_path, data)
    assert code == 0 and s["constraints_respected"]
    assert s["max_cup_angle_rad"] is None and set(s["constraint_margins"]) == {"joint_limits"}


def test_simulate_scores_a_moving_sphere(tmp_path):
    ball = {"kind": "moving_sphere", "name": "ball", "point": HAND, "radius": 0.03, "d_safe": 0.02,
            "trajectory": {"kind": "linear", "start": [0.105, -0.384, 0.40], "velocity": [0.0, 0.0, -0.15],
                           "t_start": 0.2, "t_stop": 1.6}}
    data = scene("moving_ball", [ball], HAND_START)
    code, s = run_cli(tmp_path, data)
    # The ball pushes the hand down and the tilted cup strikes the table, which nothing protects:
    # a truthful verdict says so.
    assert code == 1 and s["violated"] == [] and s["scenegraph_collisions"] > 0
    assert s["colliding_bodies"] == ["cup–table_top"]
    data["table"] = None
    code, s = run_cli(tmp_path, data)
    assert code == 0 and s["constraint_margins"]["ball"] >= -1e-3
    code, s = run_cli(tmp_path, data, "--qp")
    assert code == 1 and s["violated"] == ["ball"] and s["constraint_margins"]["ball"] < -0.02


def test_simulate_scores_scene_collision_against_a_wall(tmp_path):
    # The table stood on edge as a wall in front of the forearm, the target behind it.
    collide = {"kind": "scene_collision", "name": "scene", "d_safe": 0.01, "influence_distance": 0.06,
               "tunnelling_check": "off"}
    data = scene("wall", [collide], (0.105, -0.60, 0.15), duration=2.5,
                 table={"pose": {"xyz": [0.105, -0.47, 0.15]}, "size": [0.40, 0.02, 0.50]})
    code, s = run_cli(tmp_path, data)
    assert code == 0 and s["scenegraph_collisions"] == 0 and s["constraint_margins"]["scene"] >= -1e-3
    code, s = run_cli(tmp_path, data, "--qp")
    assert code == 1 and "scene" in s["violated"]
    assert s["min_protected_distance_m"] < 0.01 - 1e-3 and s["min_protected_pair"]


def test_rows_are_logged_in_long_format_when_they_change_every_step(tmp_path):
    collide = {"kind": "scene_collision", "name": "scene", "d_safe": 0.01, "influence_distance": 0.06,
               "tunnelling_check": "off"}
    data = scene("wall_rows", [collide], (0.105, -0.60, 0.15), duration=1.0,
                 table={"pose": {"xyz": [0.105, -0.47, 0.15]}, "size": [0.40, 0.02, 0.50]})
    run_cli(tmp_path, data)
    lines = (tmp_path / "out" / "wall_rows_rows.csv").read_text().splitlines()
    assert lines[0] == "t,row,measure,limit,slack"
    steps = {ln.split(",")[0] for ln in lines[1:]}
    n_steps = len((tmp_path / "out" / "wall_rows.csv").read_text().splitlines()) - 1
    assert len(steps) == n_steps == 51  # every step keeps its rows, renamed or not
    assert any(",scene[" in ln for ln in lines[1:])
    header = (tmp_path / "out" / "wall_rows.csv").read_text().splitlines()[0].split(",")
    assert "margin_scene_m" in header and "margin_joint_limits_rad" in header


def test_referee_step_state_is_independent_of_the_controller():
    """The referee builds its own constraints: a controller's state (e.g. the torso–arm mode)
    never enters the verdict."""
    data = base_data()
    s = scenario_from_dict(data)
    ref = Referee(s)
    ctrl = make_controller("velocity", ref.plant, s.controller, s.controlled_joints, s)
    assert not any(a is b for a in ref.constraints for b in ctrl.constraints)
    q = s.initial_q()
    before = ref.margins(q)
    ctrl.rows_at(q, np.zeros(len(q)))
    np.testing.assert_array_equal(before, ref.margins(q))
