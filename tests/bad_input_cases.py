"""The bad-input catalogue: every case, how it is made and the whole message it must give.

``tests/test_bad_inputs.py`` asserts each message in full; ``docs/render.py`` renders the
catalogue table of docs/reliability.md from the same cases, so the documented message is the
asserted one. Scenario cases start from the paper's ``diagrams/cup_on_table.yaml`` and break
one thing; loaded from a file, a message starts with the file's name instead of ``scenario``
(the catalogue's "names the file" case). ``expected`` is the exact message, or a regular expression (``pattern=True``) for
messages that carry machine-dependent text (paths, Drake's system names). ``error`` is the
exception's type, or ``"exit code 2"`` for a command line that prints the message on stderr.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

from vfi_drake.robot.scenario import load_scenario_data

BASE = load_scenario_data("cup_on_table")
CONE, LATERAL_1, JOINT_LIMITS, TORSO_ARM = 0, 1, 5, 6


@dataclass(frozen=True)
class Case:
    """One catalogue row: ``title`` and ``example`` for the docs, ``mutate`` the scenario data
    (or ``call`` anything else), ``error`` the exception type and ``expected`` its message."""

    title: str
    example: str
    expected: str
    mutate: Callable[[dict], None] | None = None
    call: str | None = None
    error: str = "ConfigError"
    pattern: bool = False


def scenario_data(case: Case) -> dict:
    data = copy.deepcopy(BASE)
    case.mutate(data)
    return data


def ctrl(d):
    return d["controller"]


def con(d, i):
    return d["controller"]["constraints"][i]


def scene(**kw) -> dict:
    return {"kind": "scene_collision", "name": "scene", "influence_distance": 0.05, "d_safe": 0.005, **kw}


CASES: list[Case] = [
    Case("misspelled top-level key", "`time_stp: 0.02`", "scenario: unknown key(s) ['time_stp'] for Scenario (allowed: ['collision_protection', 'controlled_joints', 'controller', 'cup', 'duration', 'hardware', 'initial_positions', 'mode', 'name', 'obstacles', 'plant_joint_limits', 'table', 'time_step', 'visualization']) — did you mean 'time_step'?", lambda d: d.__setitem__("time_stp", 0.02)),
    Case("misspelled nested key", "`controller.etta`", "scenario.controller: unknown key(s) ['etta'] for ControllerConfig (allowed: ['constrained', 'constraints', 'control_period', 'curvature_at_command', 'damping', 'discrete_correction', 'eta', 'g_error_gain', 'hold_kd', 'hold_kp', 'k', 'kd', 'kp', 'max_joint_acceleration', 'max_joint_speed', 'moving_slack_weight', 'qp', 'relax_eq3_on_infeasible', 'soften_moving_on_infeasible', 'softened_static_gain_scale', 'task', 'vfi']) — did you mean 'eta'?", lambda d: ctrl(d).__setitem__("etta", 0.3)),
    Case("missing `kind`", "task without `kind`", "scenario.controller.task.kind = None: must be one of ['com', 'line', 'multi', 'orientation', 'point_position', 'point_to_plane', 'pose', 'posture', 'priorities', 'relative_pose']", lambda d: ctrl(d)["task"].pop("kind")),
    Case("missing required key", "dataclass field without default", 'cfg.gain: missing required key for Needs', call="missing_required_key"),
    Case("unknown constraint kind", "`kind: box`", "scenario.controller.constraints[5].kind = 'box': must be one of ['cone', 'cylinder', 'joint_bounds', 'joint_limits', 'moving_plane', 'moving_scene_collision', 'moving_sphere', 'plane', 'scene_collision', 'sphere', 'torso_arm']", lambda d: con(d, JOINT_LIMITS).__setitem__("kind", "box")),
    Case("wrong type (number)", "`time_step: fast`", "scenario.time_step = 'fast': must be a number", lambda d: d.__setitem__("time_step", "fast")),
    Case("bool where a number is due", "`duration: true`", 'scenario.duration = True: must be a number', lambda d: d.__setitem__("duration", True)),
    Case("wrong type (list)", "`controlled_joints: abs_y`", "scenario.controlled_joints = 'abs_y': must be a list", lambda d: d.__setitem__("controlled_joints", "abs_y")),
    Case("wrong vector length", "`point.p: [0, 0]`", 'scenario.controller.constraints[1].point.p = [0, 0]: must have 3 entries', lambda d: con(d, LATERAL_1)["point"].__setitem__("p", [0, 0])),
    Case("non-finite gain", "`eta: .nan`", 'scenario.controller.eta = nan: must be a finite number', lambda d: ctrl(d).__setitem__("eta", float("nan"))),
    Case("task gain of the wrong sign", "`eta: -0.36`", 'scenario.controller.eta = -0.36: must be > 0', lambda d: ctrl(d).__setitem__("eta", -0.36)),
    Case("VFI gain of the wrong sign", "`vfi.eta: -1`", 'scenario.controller.vfi.eta = -1.0: must be >= 0', lambda d: ctrl(d)["vfi"].__setitem__("eta", -1.0)),
    Case("η₁² ≤ 4η₂ (equality included)", "`eta1: 1, eta2: 0.25`", 'scenario.controller.vfi.eta1 = 1.0: eta1² − 4·eta2 = 0 must be > 0 (eta2 = 0.25)',
         lambda d: ctrl(d)["vfi"].update(eta1=1.0, eta2=0.25)),
    Case("η₁² ≤ 4η₂ (API)", "`VfiGains(eta1=0.5, eta2=1)`", 'eta1 = 0.5: eta1² − 4·eta2 = -3.75 must be > 0 (eta2 = 1.0)', call="vfi_gains"),
    Case("kd² ≤ 4kp", "`kd: 1, kp: 0.25`", 'scenario.controller.kd = 1.0: kd² − 4·kp must be > 0 (kp = 0.25)', lambda d: ctrl(d).update(kd=1.0, kp=0.25)),
    Case("φ_safe = 0", "`phi_safe: 0`", 'scenario.controller.constraints[0].phi_safe = 0.0: must be > 0', lambda d: con(d, CONE).__setitem__("phi_safe", 0.0)),
    Case("φ_safe > π", "`phi_safe: 4`", 'scenario.controller.constraints[0].phi_safe = 4.0: must be in (0, π]', lambda d: con(d, CONE).__setitem__("phi_safe", 4.0)),
    Case("d_safe < 0", "`d_safe: -0.01`", 'scenario.controller.constraints[1].d_safe = -0.01: must be >= 0', lambda d: con(d, LATERAL_1).__setitem__("d_safe", -0.01)),
    Case("torso–arm d_safe < 0", "`d_safe: -0.07`", 'scenario.controller.constraints[6].d_safe = -0.07: must be > 0', lambda d: con(d, TORSO_ARM).__setitem__("d_safe", -0.07)),
    Case("keep-in sphere with no room", "`radius 0.01, d_safe 0.02`", 'scenario.controller.constraints[7].radius = 0.01: keep_in needs radius > point_radius + d_safe',
         lambda d: ctrl(d)["constraints"].append(
             {"kind": "sphere", "name": "room", "radius": 0.01, "d_safe": 0.02, "side": "keep_in"})),
    Case("unknown side", "`side: outside`", "scenario.controller.constraints[1].side = 'outside': must be one of ['keep_out', 'keep_in']", lambda d: con(d, LATERAL_1).__setitem__("side", "outside")),
    Case("zero-length line (config)", "`direction: [0,0,0]`", 'scenario.controller.constraints[0].line.direction = (0.0, 0.0, 0.0): must not be zero-length',
         lambda d: con(d, CONE)["line"].__setitem__("direction", [0, 0, 0])),
    Case("zero-length plane normal", "`normal: [0,0,0]`", 'scenario.controller.constraints[1].plane.normal = (0.0, 0.0, 0.0): must not be zero-length',
         lambda d: con(d, LATERAL_1)["plane"].__setitem__("normal", [0, 0, 0])),
    Case("zero-length line (API)", "`Line(frame, [0,0,0])`", 'direction_F must be non-zero (norm >= 1e-12), got [0, 0, 0]', call="zero_line", error="ValueError"),
    Case("zero-length plane normal (API)", "`Plane(frame, [0,0,0])`", 'normal_F must be non-zero (norm >= 1e-12), got [0, 0, 0]', call="zero_plane", error="ValueError"),
    Case("non-finite point (API)", "`Point(frame, [nan,0,0])`", 'p_F must be finite, got [nan, 0, 0]', call="nan_point", error="ValueError"),
    Case("unknown frame name", "`frame: l_handd`", "lateral_1.point.frame = 'l_handd': no such frame in the plant (known: ['__model__', 'abdomen', 'abs_motors', 'abs_x_child', 'abs_x_parent', 'abs_y_abs_y_child_M', 'abs_y_abs_y_parent_F', 'abs_y_child', 'abs_y_parent', 'abs_z_child', 'abs_z_parent', 'bust_motors', 'bust_x_child', 'bust_x_parent', 'bust_y_bust_y_child_M', 'bust_y_bust_y_parent_F', 'bust_y_child', 'bust_y_parent', 'chest', 'cup', 'head', 'head_y_child', 'head_y_head_y_child_M', 'head_y_head_y_parent_F', 'head_y_parent', 'head_z_child', 'head_z_parent', 'l_arm_z_child', 'l_arm_z_parent', 'l_cup', 'l_cup_welds_to_cup_l_cup_F', 'l_elbow', 'l_elbow_y_child', 'l_elbow_y_parent', 'l_forearm', 'l_forearm_line', 'l_hand', 'l_shoulder', 'l_shoulder_motor', 'l_shoulder_x_child', 'l_shoulder_x_parent', 'l_shoulder_y_child', 'l_shoulder_y_parent', 'l_upper_arm', 'neck', 'pelvis', 'r_arm_z_child', 'r_arm_z_parent', 'r_cup', 'r_elbow', 'r_elbow_y_child', 'r_elbow_y_parent', 'r_elbow_y_r_elbow_y_child_M', 'r_elbow_y_r_elbow_y_parent_F', 'r_forearm', 'r_forearm_line', 'r_hand', 'r_shoulder', 'r_shoulder_motor', 'r_shoulder_x_child', 'r_shoulder_x_parent', 'r_shoulder_x_r_shoulder_x_child_M', 'r_shoulder_x_r_shoulder_x_parent_F', 'r_shoulder_y_child', 'r_shoulder_y_parent', 'r_shoulder_y_r_shoulder_y_child_M', 'r_shoulder_y_r_shoulder_y_parent_F', 'r_upper_arm', 'spine', 'table_top', 'torso_line', 'world', 'world_to_pelvis_child', 'world_welds_to_table_top_world_F'])",
         lambda d: con(d, LATERAL_1)["point"].__setitem__("frame", "l_handd")),
    Case("unknown controlled joint", "`l_elbow`", "scenario.controlled_joints = 'l_elbow': unknown joint (known: ['abs_y', 'abs_x', 'abs_z', 'bust_y', 'bust_x', 'head_z', 'head_y', 'l_shoulder_y', 'l_shoulder_x', 'l_arm_z', 'l_elbow_y', 'r_shoulder_y', 'r_shoulder_x', 'r_arm_z', 'r_elbow_y'])", lambda d: d.__setitem__("controlled_joints", ["abs_y", "l_elbow"])),
    Case("unknown joint in `initial_positions`", "`l_knee`", "scenario.initial_positions = 'l_knee': unknown joint (known: ['abs_y', 'abs_x', 'abs_z', 'bust_y', 'bust_x', 'head_z', 'head_y', 'l_shoulder_y', 'l_shoulder_x', 'l_arm_z', 'l_elbow_y', 'r_shoulder_y', 'r_shoulder_x', 'r_arm_z', 'r_elbow_y'])", lambda d: d["initial_positions"].__setitem__("l_knee", 0.1)),
    Case("unknown joint in `joint_limits.joints`", "`nope`", "joint_limits.joints: joint 'nope' does not exist (known: ['world_to_pelvis', 'abs_y', 'abs_x', 'abs_z', 'bust_y', 'bust_x', 'head_z', 'head_y', 'l_shoulder_y', 'l_shoulder_x', 'l_arm_z', 'l_elbow_y', 'r_shoulder_y', 'r_shoulder_x', 'r_arm_z', 'r_elbow_y', 'l_cup_welds_to_cup', 'world_welds_to_table_top'])",
         lambda d: con(d, JOINT_LIMITS).__setitem__("joints", ["abs_y", "nope"])),
    Case("joint-limit margin too large", "`margin: 2`", "joint_limits.margin = 2.0: leaves joint 'abs_y' a half-range of -1.459 rad, not in (0, π]", lambda d: con(d, JOINT_LIMITS).__setitem__("margin", 2.0)),
    Case("duplicate constraint names", "two `lateral_1`", "scenario.controller.constraints = ['lateral_1']: constraint names must be unique", lambda d: con(d, 2).__setitem__("name", "lateral_1")),
    Case("unknown mode", "`mode: position`", "scenario.mode = 'position': must be one of ['velocity', 'torque']", lambda d: d.__setitem__("mode", "position")),
    Case("non-positive time step", "`time_step: 0`", 'scenario.time_step = 0.0: must be > 0', lambda d: d.__setitem__("time_step", 0.0)),
    Case("non-integer `max_iter`", "`qp: {max_iter: 1.5}`", 'scenario.controller.qp.max_iter = 1.5: must be an integer', lambda d: ctrl(d).__setitem__("qp", {"max_iter": 1.5})),
    Case("`max_iter` below 1 (API)", "`QpConfig(max_iter=0)`", 'max_iter = 0: must be a positive integer', call="qp_max_iter_zero"),
    Case("unknown solver", "`qp: {solver: gurobi}`", "scenario.controller.qp.solver = 'gurobi': must be one of ['osqp', 'clarabel', 'osqp_persistent', 'daqp']", lambda d: ctrl(d).__setitem__("qp", {"solver": "gurobi"})),
    Case("unknown retry solver", "`qp: {retry_solver: gurobi}`", "scenario.controller.qp.retry_solver = 'gurobi': must be one of ['clarabel', 'none']",
         lambda d: ctrl(d).__setitem__("qp", {"retry_solver": "gurobi"})),
    Case("non-boolean warm start", "`qp: {warm_start: 'yes'}`", "scenario.controller.qp.warm_start = 'yes': must be true or false",
         lambda d: ctrl(d).__setitem__("qp", {"warm_start": "yes"})),
    Case("negative feature-row count", "`scene_collision` `feature_rows: -1`", 'scenario.controller.constraints[7].feature_rows = -1: must be an integer >= 0',
         lambda d: ctrl(d)["constraints"].append(scene(feature_rows=-1))),
    Case("non-integer feature-row count", "`scene_collision` `feature_rows: 2.5`", 'scenario.controller.constraints[7].feature_rows = 2.5: must be an integer',
         lambda d: ctrl(d)["constraints"].append(scene(feature_rows=2.5))),
    Case("negative feature zone", "`scene_collision` `feature_zone: -0.01`", 'scenario.controller.constraints[7].feature_zone = -0.01: must be >= 0',
         lambda d: ctrl(d)["constraints"].append(scene(feature_zone=-0.01))),
    Case("non-positive moving-row slack weight", "`moving_slack_weight: 0`", 'scenario.controller.moving_slack_weight = 0.0: must be > 0',
         lambda d: ctrl(d).__setitem__("moving_slack_weight", 0.0)),
    Case("soft-stage gain scale below 1", "`softened_static_gain_scale: 0.5`", 'scenario.controller.softened_static_gain_scale = 0.5: must be >= 1 (1: the static rows keep their gains)',
         lambda d: ctrl(d).__setitem__("softened_static_gain_scale", 0.5)),
    Case("braking switch not a bool", "`vfi: {braking: 'yes'}`", "scenario.controller.vfi.braking = 'yes': must be true or false", lambda d: ctrl(d)["vfi"].__setitem__("braking", "yes")),
    Case("negative table size", "`size: [0.4, -0.3, 0.02]`", 'scenario.table.size[1] = -0.3: must be > 0', lambda d: d["table"].__setitem__("size", [0.4, -0.3, 0.02])),
    Case("wrong type in a controller config (API)", "`from_dict(ControllerConfig, {kd: high})`", "config.kd = 'high': must be a number",
         call="controller_config_type"),
    Case("an error in a scenario file names the file", "`my_scene.yaml`: `controller: {eta: -1}`",
         "my_scene.controller.eta = -1.0: must be > 0", call="file_root"),
    Case("the same through the command line", "`vfi-drake simulate my_scene.yaml`, `controller: {eta: -1}`",
         "vfi-drake simulate: error: my_scene.controller.eta = -1.0: must be > 0", call="cli_file_root", error="exit code 2"),
    Case("missing `base:` file", "`base: nonexistent.yaml`", "scenario file 'nonexistent\\.yaml' not found \\(looked for .*/nonexistent\\.yaml\\)", call="missing_base", error="FileNotFoundError", pattern=True),
    Case("invalid YAML", "`time_step: [1`",
         r"/\S+/b\.yaml: not valid YAML: while parsing a flow sequence\n  in \"<unicode string>\", line 1, column 12:\n"
         r"    time_step: \[1\n               \^\nexpected ',' or '\]', but got '<stream end>'\n"
         r"  in \"<unicode string>\", line 2, column 1:\n    \n    \^",
         call="invalid_yaml", pattern=True),
    Case("wrong-size state connected to a controller", "20-vector into `state` (30)", 'DiagramBuilder::Connect: Mismatched vector sizes while connecting output port y0 of System \\S+ \\(size 20\\) to input port state of System \\S+ \\(size 30\\)\\.?', call="state_connect",
         error="RuntimeError", pattern=True),
    Case("wrong-size state fixed on a controller", "`FixValue(state, 20)`", "System::FixInputPortTypeCheck\\(\\): expected value of type drake::systems::BasicVector<double> with size=30 for input port 'state' \\(index 0\\) but the actual type was drake::systems::BasicVector<double> with size=20\\. \\(System \\S*\\)", call="state_fix", error="RuntimeError", pattern=True),
    Case("station command of the wrong size", "9-vector into `command` (15)", "System::FixInputPortTypeCheck\\(\\): expected value of type drake::systems::BasicVector<double> with size=15 for input port 'command' \\(index 0\\) but the actual type was drake::systems::BasicVector<double> with size=9\\. \\(System \\S*\\)", call="command_fix",
         error="RuntimeError", pattern=True),
]

__all__ = ["CASES", "Case", "BASE", "scenario_data"]
