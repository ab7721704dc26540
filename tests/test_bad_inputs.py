"""Bad-input catalogue (docs/reliability.md, "Bad inputs"): every entry is rejected with a
message naming the field and the bad value. One test per entry; scenario entries start from the
paper's diagrams/cup_on_table.yaml and break one thing."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from vfi_drake.core.config import ConfigError, from_dict
from vfi_drake.control.config import ControllerConfig
from vfi_drake.robot.scene import make_controller
from vfi_drake.core.primitives import Line, Plane, Point
from vfi_drake.control.qp import QpConfig
from vfi_drake.robot.scenario import load_scenario, load_scenario_data, scenario_from_dict
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.robot.station import MakePoppyStation
from vfi_drake.core.vfi import VfiGains

BASE = load_scenario_data("cup_on_table")
CONE, LATERAL_1, JOINT_LIMITS, TORSO_ARM = 0, 1, 5, 6


def build(mutate) -> None:
    """Load the mutated paper scenario and build its controller (where frame/joint names resolve)."""
    data = copy.deepcopy(BASE)
    mutate(data)
    s = scenario_from_dict(data)
    make_controller(s.mode, make_controller_plant(s), s.controller, s.controlled_joints, s)


def rejected(mutate, *fragments: str) -> str:
    with pytest.raises(ConfigError) as e:
        build(mutate)
    msg = str(e.value)
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    return msg


def ctrl(d):
    return d["controller"]


def con(d, i):
    return d["controller"]["constraints"][i]


def test_sanity_unmodified_scenario_builds():
    build(lambda d: None)  # the catalogue's baseline is valid


def test_misspelled_top_level_key():
    msg = rejected(lambda d: d.__setitem__("time_stp", 0.02), "scenario", "'time_stp'")
    assert "did you mean 'time_step'" in msg


def test_misspelled_nested_key():
    rejected(lambda d: ctrl(d).__setitem__("etta", 0.3), "scenario.controller", "'etta'", "did you mean 'eta'")


def test_missing_kind_key():
    rejected(lambda d: ctrl(d)["task"].pop("kind"), "scenario.controller.task.kind = None")


def test_missing_required_key_of_dataclass():
    from dataclasses import dataclass

    @dataclass
    class Needs:
        gain: float

    with pytest.raises(ConfigError, match=r"cfg\.gain: missing required key"):
        from_dict(Needs, {}, "cfg")


def test_unknown_constraint_kind():
    rejected(lambda d: con(d, JOINT_LIMITS).__setitem__("kind", "box"), "constraints[5].kind = 'box'", "must be one of")


def test_wrong_type_number():
    rejected(lambda d: d.__setitem__("time_step", "fast"), "scenario.time_step = 'fast'", "must be a number")


def test_wrong_type_bool_for_number():
    rejected(lambda d: d.__setitem__("duration", True), "scenario.duration = True", "must be a number")


def test_wrong_type_list():
    rejected(lambda d: d.__setitem__("controlled_joints", "abs_y"), "scenario.controlled_joints = 'abs_y'", "must be a list")


def test_wrong_vector_length():
    rejected(lambda d: con(d, LATERAL_1)["point"].__setitem__("p", [0, 0]), "constraints[1].point.p = [0, 0]", "3 entries")


def test_non_finite_gain():
    rejected(lambda d: ctrl(d).__setitem__("eta", float("nan")), "scenario.controller.eta = nan", "finite")


def test_task_gain_wrong_sign():
    rejected(lambda d: ctrl(d).__setitem__("eta", -0.36), "scenario.controller.eta = -0.36", "> 0")


def test_vfi_gain_wrong_sign():
    rejected(lambda d: ctrl(d)["vfi"].__setitem__("eta", -1.0), "scenario.controller.vfi.eta = -1.0", ">= 0")


def test_eta1_squared_not_above_4_eta2():
    # Equality is rejected too: Lemma 1 needs a strictly non-oscillatory approach.
    rejected(lambda d: ctrl(d)["vfi"].update(eta1=1.0, eta2=0.25), "scenario.controller.vfi.eta1 = 1.0", "eta2 = 0.25")
    with pytest.raises(ConfigError, match=r"eta1 = 0\.5: .*eta2 = 1"):
        VfiGains(eta=0.3, eta1=0.5, eta2=1.0)


def test_kd_squared_not_above_4_kp():
    rejected(lambda d: ctrl(d).update(kd=1.0, kp=0.25), "scenario.controller.kd = 1.0", "kp = 0.25")


def test_phi_safe_zero():
    rejected(lambda d: con(d, CONE).__setitem__("phi_safe", 0.0), "constraints[0].phi_safe = 0.0")


def test_phi_safe_above_pi():
    rejected(lambda d: con(d, CONE).__setitem__("phi_safe", 4.0), "constraints[0].phi_safe = 4.0", "(0, π]")


def test_d_safe_negative():
    rejected(lambda d: con(d, LATERAL_1).__setitem__("d_safe", -0.01), "constraints[1].d_safe = -0.01", ">= 0")


def test_torso_arm_d_safe_negative():
    rejected(lambda d: con(d, TORSO_ARM).__setitem__("d_safe", -0.07), "constraints[6].d_safe = -0.07")


def test_keep_in_sphere_without_room():
    new = {"kind": "sphere", "name": "room", "radius": 0.01, "d_safe": 0.02, "side": "keep_in"}
    rejected(lambda d: ctrl(d)["constraints"].append(new), "constraints[7].radius = 0.01", "keep_in")


def test_unknown_side():
    rejected(lambda d: con(d, LATERAL_1).__setitem__("side", "outside"), "constraints[1].side = 'outside'")


def test_zero_length_line_in_config():
    rejected(lambda d: con(d, CONE)["line"].__setitem__("direction", [0, 0, 0]),
             "constraints[0].line.direction = (0.0, 0.0, 0.0)", "zero-length")


def test_zero_length_plane_normal_in_config():
    rejected(lambda d: con(d, LATERAL_1)["plane"].__setitem__("normal", [0, 0, 0]),
             "constraints[1].plane.normal = (0.0, 0.0, 0.0)", "zero-length")


def test_zero_length_primitives():
    plant = MultibodyPlant(0.0)
    plant.Finalize()
    with pytest.raises(ValueError, match=r"direction_F .*\[0, 0, 0\]"):
        Line(plant.world_frame(), [0, 0, 0])
    with pytest.raises(ValueError, match=r"normal_F .*\[0, 0, 0\]"):
        Plane(plant.world_frame(), [0, 0, 0])
    with pytest.raises(ValueError, match=r"p_F must be finite, got \[nan"):
        Point(plant.world_frame(), [np.nan, 0, 0])


def test_unknown_frame_name():
    rejected(lambda d: con(d, LATERAL_1)["point"].__setitem__("frame", "l_handd"),
             "lateral_1.point.frame = 'l_handd'", "no such frame")


def test_unknown_controlled_joint():
    rejected(lambda d: d.__setitem__("controlled_joints", ["abs_y", "l_elbow"]), "controlled_joints = 'l_elbow'", "unknown joint")


def test_unknown_initial_position_joint():
    rejected(lambda d: d["initial_positions"].__setitem__("l_knee", 0.1), "initial_positions = 'l_knee'", "unknown joint")


def test_unknown_joint_in_joint_limits():
    rejected(lambda d: con(d, JOINT_LIMITS).__setitem__("joints", ["abs_y", "nope"]), "joint_limits.joints", "'nope'")


def test_joint_limit_margin_too_large():
    rejected(lambda d: con(d, JOINT_LIMITS).__setitem__("margin", 2.0), "joint_limits.margin = 2.0", "abs_y")


def test_duplicate_constraint_names():
    rejected(lambda d: con(d, 2).__setitem__("name", "lateral_1"), "constraints = ['lateral_1']", "unique")


def test_unknown_mode():
    rejected(lambda d: d.__setitem__("mode", "position"), "scenario.mode = 'position'")


def test_time_step_zero():
    rejected(lambda d: d.__setitem__("time_step", 0.0), "scenario.time_step = 0.0", "> 0")


def test_qp_max_iter_not_integer():
    rejected(lambda d: ctrl(d).__setitem__("qp", {"max_iter": 1.5}), "scenario.controller.qp.max_iter = 1.5")
    with pytest.raises(ConfigError, match="max_iter = 0"):
        QpConfig(max_iter=0)


def test_unknown_solver():
    rejected(lambda d: ctrl(d).__setitem__("qp", {"solver": "gurobi"}), "scenario.controller.qp.solver = 'gurobi'")


def test_table_size_negative():
    rejected(lambda d: d["table"].__setitem__("size", [0.4, -0.3, 0.02]), "scenario.table.size[1] = -0.3")


def test_base_file_missing(tmp_path):
    (tmp_path / "a.yaml").write_text("base: nonexistent.yaml\n")
    with pytest.raises(FileNotFoundError, match="'nonexistent.yaml' not found"):
        load_scenario(tmp_path / "a.yaml")


def test_invalid_yaml(tmp_path):
    (tmp_path / "b.yaml").write_text("time_step: [1\n")
    with pytest.raises(ConfigError, match=r"b\.yaml: not valid YAML"):
        load_scenario(tmp_path / "b.yaml")


def test_controller_config_type_direct():
    with pytest.raises(ConfigError, match=r"config\.kd = 'high'"):
        from_dict(ControllerConfig, {"kd": "high"})


@pytest.fixture(scope="module")
def paper():
    s = load_scenario("cup_on_table")
    return s, make_controller("velocity", make_controller_plant(s), s.controller, s.controlled_joints, s)


def test_wrong_size_state_connected_to_controller(paper):
    _, controller = paper
    builder = DiagramBuilder()
    builder.AddSystem(controller)
    src = builder.AddSystem(ConstantVectorSource(np.zeros(20)))
    with pytest.raises(RuntimeError, match=r"Mismatched vector sizes.*\(size 20\) to input port state.*\(size 30\)"):
        builder.Connect(src.get_output_port(), controller.GetInputPort("state"))


def test_wrong_size_state_fixed_on_controller(paper):
    _, controller = paper
    ctx = controller.CreateDefaultContext()
    with pytest.raises(RuntimeError, match=r"size=30 for input port 'state'.*size=20"):
        controller.GetInputPort("state").FixValue(ctx, np.zeros(20))


def test_wrong_size_station_command(paper):
    scenario, _ = paper
    station = MakePoppyStation(scenario)
    ctx = station.CreateDefaultContext()
    with pytest.raises(RuntimeError, match=r"size=15 for input port 'command'.*size=9"):
        station.GetInputPort("command").FixValue(ctx, np.zeros(9))


def test_qp_unknown_retry_solver():
    rejected(lambda d: ctrl(d).__setitem__("qp", {"retry_solver": "gurobi"}),
             "scenario.controller.qp.retry_solver = 'gurobi'")


def _scene(**kw):
    return {"kind": "scene_collision", "name": "scene", "influence_distance": 0.05, "d_safe": 0.005, **kw}


def test_scene_feature_rows_negative():
    rejected(lambda d: ctrl(d)["constraints"].append(_scene(feature_rows=-1)), "feature_rows = -1")


def test_scene_feature_rows_not_integer():
    rejected(lambda d: ctrl(d)["constraints"].append(_scene(feature_rows=2.5)), "feature_rows = 2.5")


def test_scene_feature_zone_negative():
    rejected(lambda d: ctrl(d)["constraints"].append(_scene(feature_zone=-0.01)), "feature_zone = -0.01")


def test_moving_slack_weight_not_positive():
    rejected(lambda d: ctrl(d).__setitem__("moving_slack_weight", 0.0), "scenario.controller.moving_slack_weight = 0.0")


def test_braking_not_a_bool():
    rejected(lambda d: ctrl(d)["vfi"].__setitem__("braking", "yes"), "scenario.controller.vfi.braking = 'yes'")


def test_softened_static_gain_scale_below_one():
    rejected(lambda d: ctrl(d).__setitem__("softened_static_gain_scale", 0.5),
             "scenario.controller.softened_static_gain_scale = 0.5", "must be >= 1")
