"""Every task kind's error, Jacobian, drift and feedforward against finite differences along a
motion ``q(s) = q + s·v``, ``t(s) = t + s`` (so ``x̃̇ = J v − ẋ_d`` and, with ``v̇ = 0``,
``x̃̈ = J̇v − ẍ_d``), against Drake (rotation log, roll-pitch-yaw rates, centre of mass by autodiff)
and against the paper's line-to-line-angle primitive (eqs. 9–10); the registry and the scenario
format of every kind."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from vfi_drake.control.config import TASK_KINDS, ControllerConfig
from vfi_drake.control.tasks.base import TaskInput
from vfi_drake.control.tasks.com import ComTaskConfig
from vfi_drake.control.tasks.line import LineTaskConfig, unit_motion
from vfi_drake.control.tasks.multi import MultiTaskConfig
from vfi_drake.control.tasks.orientation import OrientationTaskConfig
from vfi_drake.control.tasks.point_position import PointPositionTaskConfig
from vfi_drake.control.tasks.point_to_plane import PointToPlaneTaskConfig
from vfi_drake.control.tasks.pose import PoseTaskConfig
from vfi_drake.control.tasks.posture import PostureTaskConfig
from vfi_drake.control.tasks.priorities import PrioritiesTaskConfig
from vfi_drake.control.tasks.registry import KINDS
from vfi_drake.control.tasks.relative_pose import RelativePoseTaskConfig
from vfi_drake.control.tasks.so3 import left_jacobian_inverse, log_so3, rpy_angular_motion, rpy_matrix
from vfi_drake.core.config import ConfigError, convert, from_dict
from vfi_drake.core.distances import DistanceBatch, line_to_line_angle
from vfi_drake.core.primitive_configs import PlaneConfig, PointConfig
from vfi_drake.core.primitives import Line
from vfi_drake.core.trajectories import SinusoidTrajectoryConfig
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller_plant

H = 1e-6


def sinusoid(start, amplitude, omega=1.3, phase=0.4):
    return SinusoidTrajectoryConfig(start=start, amplitude=amplitude, omega=omega, phase=phase)


@pytest.fixture(scope="module")
def plant():
    return make_controller_plant(load_scenario("cup_on_table"))


@pytest.fixture(scope="module")
def state(plant):
    rng = np.random.default_rng(21)
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    q = lo + (hi - lo) * rng.uniform(0.25, 0.75, plant.num_positions())
    v = rng.normal(0.0, 0.6, plant.num_velocities())
    return q, v, 0.7


def evaluate(plant, task, q, v, t, drift=True):
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    pairs = task.pairs()
    if pairs:
        ev = DistanceBatch(plant, pairs).evaluate(ctx, bias=True)
        values, jac, bias = ev.values, ev.jacobians, ev.biases
    else:
        nv = plant.num_velocities()
        values, jac, bias = np.zeros(0), np.zeros((0, nv)), np.zeros(0)
    return task.evaluate(TaskInput(plant, ctx, t, values, jac, bias, drift))


def along(plant, task, q, v, t, s):
    return evaluate(plant, task, q + s * v, v, t + s)


#: Every single kind with a moving target where the kind has trajectories.
CASES = {
    "point_to_plane": PointToPlaneTaskConfig(point=PointConfig("l_cup", (0.0, 0.0, -0.05)),
                                             plane=PlaneConfig("world", (0.1, 0.2, 1.0), (0.0, 0.0, 0.05)),
                                             target_distance=0.02, weight=2.0),
    "point_position": PointPositionTaskConfig(point=PointConfig("r_hand"), trajectory=sinusoid(
        (0.1, -0.2, 0.1), (0.03, 0.0, 0.02)), weights=(1.0, 0.5, 2.0)),
    "pose": PoseTaskConfig(frame="l_cup", p=(0.0, 0.0, -0.05), xyz=(0.1, -0.3, 0.1), rpy=(0.3, -0.2, 0.5),
                           position_weights=(1.0, 1.0, 0.5), orientation_weights=(1.0, 2.0, 0.3),
                           trajectory=sinusoid((0.1, -0.3, 0.1), (0.02, 0.03, 0.0)),
                           orientation_trajectory=sinusoid((0.3, -0.2, 0.5), (0.2, 0.1, -0.3), omega=0.9)),
    "orientation": OrientationTaskConfig(frame="l_hand", rpy=(1.0, 0.2, -0.4), weights=(1.0, 1.0, 0.0)),
    "relative_pose": RelativePoseTaskConfig(frame="r_hand", relative_to="l_cup", p=(0.01, 0.0, 0.02),
                                            xyz=(0.0, 0.1, 0.0), rpy=(0.0, 1.2, 0.3),
                                            orientation_trajectory=sinusoid((0.0, 1.2, 0.3), (0.3, 0.0, 0.2))),
    "posture": PostureTaskConfig(positions={"abs_y": 0.1, "bust_x": -0.05, "l_elbow_y": -0.5}, weight=3.0),
    "com": ComTaskConfig(xyz=(0.0, 0.0, 0.2), weights=(1.0, 1.0, 0.0),
                         trajectory=sinusoid((0.0, -0.02, 0.2), (0.01, 0.01, 0.0))),
    "line": LineTaskConfig(frame="l_cup", axis=(0.0, 0.0, 1.0), trajectory=sinusoid((0.1, 0.0, 1.0), (0.3, 0.2, 0.0))),
}


def test_every_single_kind_has_a_case_and_the_table_is_complete():
    assert set(CASES) == set(KINDS)
    assert set(TASK_KINDS) == set(KINDS) | {"multi", "priorities"}


@pytest.mark.parametrize("kind", sorted(CASES))
def test_jacobian_matches_finite_differences_of_the_error(plant, state, kind):
    q, v, t = state
    task = CASES[kind].build(plant)
    ev = evaluate(plant, task, q, v, t)
    assert ev.error.shape == (task.size,) and ev.jacobian.shape == (task.size, plant.num_velocities())
    J_fd = np.zeros_like(ev.jacobian)
    for i in range(plant.num_velocities()):
        dq = np.zeros_like(q)
        dq[i] = H
        J_fd[:, i] = (evaluate(plant, task, q + dq, v, t).error - evaluate(plant, task, q - dq, v, t).error) / (2 * H)
    np.testing.assert_allclose(ev.jacobian, J_fd, atol=2e-6 * (1.0 + np.abs(J_fd).max()))


@pytest.mark.parametrize("kind", sorted(CASES))
def test_error_rate_and_acceleration_along_a_motion(plant, state, kind):
    """``d/ds x̃ = J v − ẋ_d`` and ``d²/ds² x̃ = J̇v − ẍ_d`` (``v̇ = 0``) — the drift and the
    target's feedforward together, with the target moving where the kind has trajectories."""
    q, v, t = state
    task = CASES[kind].build(plant)
    ev = evaluate(plant, task, q, v, t)
    rate = ev.jacobian @ v - (0.0 if ev.target_rate is None else ev.target_rate)
    h = 1e-5
    e_p, e_0, e_m = (along(plant, task, q, v, t, s).error for s in (h, 0.0, -h))
    np.testing.assert_allclose(rate, (e_p - e_m) / (2 * h), atol=1e-6 * (1.0 + np.abs(rate).max()))
    acc = ev.drift - (0.0 if ev.target_acceleration is None else ev.target_acceleration)
    h2 = 1e-4
    e_p, e_m = along(plant, task, q, v, t, h2).error, along(plant, task, q, v, t, -h2).error
    np.testing.assert_allclose(acc, (e_p - 2 * e_0 + e_m) / h2**2, atol=2e-5 * (1.0 + np.abs(acc).max()))


@pytest.mark.parametrize("kind", sorted(CASES))
def test_drift_and_target_acceleration_apart(plant, state, kind):
    """``J̇v`` is the rate of ``J(q(s), t(s))·v`` and ``ẍ_d`` the rate of ``ẋ_d(q(s), t(s))``."""
    q, v, t = state
    task = CASES[kind].build(plant)
    ev = evaluate(plant, task, q, v, t)
    h = 1e-6
    p, m = along(plant, task, q, v, t, h), along(plant, task, q, v, t, -h)
    drift_fd = (p.jacobian @ v - m.jacobian @ v) / (2 * h)
    np.testing.assert_allclose(ev.drift, drift_fd, atol=2e-6 * (1.0 + np.abs(drift_fd).max()))
    if ev.target_rate is None:
        assert task.target.follows_trajectory is False
        return
    acc_fd = (p.target_rate - m.target_rate) / (2 * h)
    np.testing.assert_allclose(ev.target_acceleration, acc_fd, atol=2e-6 * (1.0 + np.abs(acc_fd).max()))


def test_moving_targets_report_feedforward_and_fixed_ones_none(plant, state):
    q, v, t = state
    for kind in ("point_position", "pose", "relative_pose", "com", "line"):
        assert evaluate(plant, CASES[kind].build(plant), q, v, t).target_rate is not None, kind
    for kind in ("point_to_plane", "orientation", "posture"):
        assert evaluate(plant, CASES[kind].build(plant), q, v, t).target_rate is None, kind


def test_velocity_level_skips_the_drift(plant, state):
    q, v, t = state
    for kind, cfg in CASES.items():
        assert evaluate(plant, cfg.build(plant), q, v, t, drift=False).drift is None, kind


def test_log_map_against_drake_angle_axis():
    from pydrake.common.eigen_geometry import AngleAxis
    rng = np.random.default_rng(3)
    for angle in [0.0, 1e-9, 1e-4, 0.3, 2.0, np.pi - 1e-6, np.pi]:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        Rm = RotationMatrix(AngleAxis(angle, axis)).matrix()
        e = log_so3(Rm)
        assert abs(np.linalg.norm(e) - angle) < 1e-9
        if 1e-6 < angle < np.pi - 1e-6:
            np.testing.assert_allclose(e, angle * axis, atol=1e-9)
        # exp(log(R)) = R, through Drake.
        th = np.linalg.norm(e)
        back = RotationMatrix(AngleAxis(th, e / th if th else np.array([1.0, 0, 0]))).matrix()
        np.testing.assert_allclose(back, Rm, atol=1e-9)


def test_left_jacobian_inverse_maps_spatial_rate_to_log_rate():
    from pydrake.common.eigen_geometry import AngleAxis
    rng = np.random.default_rng(5)
    for angle in (1e-5, 5e-3, 0.02, 1.0, 2.8):
        e = angle * rng.normal(size=3) / np.linalg.norm(rng.normal(size=3))
        e *= angle / np.linalg.norm(e)
        R = RotationMatrix(AngleAxis(angle, e / angle)).matrix()
        w = rng.normal(size=3)
        h = 1e-7
        Rp = RotationMatrix(AngleAxis(h * np.linalg.norm(w), w / np.linalg.norm(w))).matrix() @ R
        Rm = RotationMatrix(AngleAxis(-h * np.linalg.norm(w), w / np.linalg.norm(w))).matrix() @ R
        np.testing.assert_allclose(left_jacobian_inverse(e) @ w, (log_so3(Rp) - log_so3(Rm)) / (2 * h), atol=1e-6)


def test_rpy_rates_to_angular_motion_against_drake():
    rng = np.random.default_rng(7)
    for _ in range(5):
        rpy, rd, rdd = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        w, a = rpy_angular_motion(rpy, rd, rdd)
        R = RollPitchYaw(rpy)
        np.testing.assert_allclose(w, R.CalcAngularVelocityInParentFromRpyDt(rd), atol=1e-12)
        np.testing.assert_allclose(R.CalcRpyDDtFromRpyDtAndAngularAccelInParent(rd, a), rdd, atol=1e-10)
        np.testing.assert_allclose(rpy_matrix(rpy), R.ToRotationMatrix().matrix(), atol=1e-15)


def test_unit_direction_rates_by_finite_differences():
    d, dd, ddd = np.array([0.3, -0.2, 1.1]), np.array([0.5, 0.1, -0.3]), np.array([-0.2, 0.4, 0.6])
    l0, l1, l2 = unit_motion(d, dd, ddd)
    h = 1e-5
    path = (lambda s: d + s * dd + 0.5 * s * s * ddd)
    unit = (lambda s: path(s) / np.linalg.norm(path(s)))
    np.testing.assert_allclose(l1, (unit(h) - unit(-h)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(l2, (unit(h) - 2 * unit(0) + unit(-h)) / h**2, atol=1e-4)


def test_line_task_is_the_papers_line_to_line_angle(plant, state):
    """For a fixed direction the line task's value, Jacobian and drift are eq. (9)–(10)'s, as the
    core's line_to_line_angle pair computes them."""
    q, v, t = state
    cfg = LineTaskConfig(frame="l_cup", axis=(0.0, 0.0, 1.0), direction=(0.2, -0.1, 1.0))
    ev = evaluate(plant, cfg.build(plant), q, v, t)
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    ref = line_to_line_angle(plant, ctx, Line(plant.GetFrameByName("l_cup"), (0.0, 0.0, 1.0)),
                             Line(plant.world_frame(), (0.2, -0.1, 1.0)))
    assert ev.error[0] == pytest.approx(ref.value, abs=1e-12)
    np.testing.assert_allclose(ev.jacobian[0], ref.jacobian, atol=1e-12)
    assert ev.drift[0] == pytest.approx(ref.bias, abs=1e-10)


def test_com_against_autodiff(plant, state):
    """The centre-of-mass Jacobian against Drake's autodiff of the centre-of-mass position."""
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
    q, v, t = state
    task = ComTaskConfig(xyz=(0.0, 0.0, 0.0)).build(plant)
    ev = evaluate(plant, task, q, v, t)
    ad = plant.ToAutoDiffXd()
    ctx = ad.CreateDefaultContext()
    ad.SetPositions(ctx, InitializeAutoDiff(q))
    p = ad.CalcCenterOfMassPositionInWorld(ctx, task.instances)
    np.testing.assert_allclose(ev.jacobian, ExtractGradient(p), atol=1e-12)
    names = {plant.GetModelInstanceName(i) for i in task.instances}
    assert names == {"poppy", "cup"}  # the table is welded to the world: not part of it


def test_orientation_weights_zero_leave_the_rotation_about_z_free(plant, state):
    """weights (1, 1, 0) about the target's axes: the error vanishes for any pure z-rotation of
    the target and not for a tilt."""
    q, v, t = state
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    R = plant.CalcRelativeTransform(ctx, plant.world_frame(), plant.GetFrameByName("l_hand")).rotation()
    rpy = RollPitchYaw(R)
    tilt = RollPitchYaw(R.matrix() @ RollPitchYaw(0.0, 0.0, 0.7).ToRotationMatrix().matrix().T).vector()
    level = OrientationTaskConfig(frame="l_hand", rpy=tuple(tilt), weights=(1.0, 1.0, 0.0)).build(plant)
    e = evaluate(plant, level, q, v, t).error
    assert np.abs(e).max() < 1e-9
    full = OrientationTaskConfig(frame="l_hand", rpy=tuple(tilt)).build(plant)
    assert abs(evaluate(plant, full, q, v, t).error[2]) == pytest.approx(0.7, abs=1e-9)
    off = OrientationTaskConfig(frame="l_hand", rpy=tuple(rpy.vector() + [0.2, 0, 0]), weights=(1, 1, 0)).build(plant)
    assert np.abs(evaluate(plant, off, q, v, t).error[:2]).max() > 0.1


def test_stacks_keep_members_rows_weights_and_levels(plant, state):
    q, v, t = state
    members = [CASES["point_to_plane"], CASES["posture"], CASES["pose"]]
    multi = MultiTaskConfig(tasks=members).build(plant)
    prio = PrioritiesTaskConfig(levels=[members[0], MultiTaskConfig(tasks=members[1:])]).build(plant)
    parts = [evaluate(plant, m.build(plant), q, v, t) for m in members]
    for stacked in (multi, prio):
        ev = evaluate(plant, stacked, q, v, t)
        np.testing.assert_array_equal(ev.error, np.concatenate([p.error for p in parts]))
        np.testing.assert_array_equal(ev.jacobian, np.concatenate([p.jacobian for p in parts]))
        np.testing.assert_array_equal(ev.drift, np.concatenate([p.drift for p in parts]))
        rate = np.concatenate([np.zeros(p.error.size) if p.target_rate is None else p.target_rate for p in parts])
        np.testing.assert_array_equal(ev.target_rate, rate)
    assert [s.stop - s.start for s in multi.slices] == [1, 3, 6]
    assert multi.levels == [slice(0, 10)]
    assert prio.levels == [slice(0, 1), slice(1, 10)]
    assert multi.x_d.size == 1 + 3 + 6


def test_set_target_splits_over_members_and_stops_trajectories(plant, state):
    q, v, t = state
    multi = MultiTaskConfig(tasks=[CASES["point_to_plane"], CASES["point_position"]]).build(plant)
    assert multi.target.follows_trajectory
    multi.set_target([0.01, 0.1, -0.2, 0.3], rate=[0.0, 0.1, 0.0, 0.0])
    assert not multi.target.follows_trajectory
    np.testing.assert_array_equal(multi.x_d, [0.01, 0.1, -0.2, 0.3])
    ev = evaluate(plant, multi, q, v, t)
    np.testing.assert_array_equal(ev.target_rate, [0.0, 0.1, 0.0, 0.0])
    with pytest.raises(ValueError, match="needs 4 finite numbers"):
        multi.set_target([0.0, 1.0])
    with pytest.raises(ValueError, match="rate"):
        multi.set_target([0.0] * 4, rate=[np.nan] * 4)


def test_every_kind_loads_from_scenario_data(plant):
    data = [
        {"kind": "point_to_plane", "point": {"frame": "l_cup", "p": [0, 0, -0.05]}, "target_distance": 0.01},
        {"kind": "point_position", "point": {"frame": "r_hand"}, "target": [0.1, -0.1, 0.02], "weights": [1, 1, 2]},
        {"kind": "pose", "frame": "l_cup", "xyz": [0.1, -0.3, 0.1], "rpy": [0, 0, 0], "orientation_weights": [1, 1, 0],
         "trajectory": {"kind": "linear", "start": [0.1, -0.3, 0.1], "velocity": [0.01, 0, 0], "t_stop": 2.0}},
        {"kind": "orientation", "frame": "l_cup", "rpy": [0, 0, 0], "weights": [1, 1, 0]},
        {"kind": "relative_pose", "frame": "r_hand", "relative_to": "l_cup", "xyz": [0, 0.12, 0], "rpy": [0, 0, 0]},
        {"kind": "posture", "positions": {"abs_y": 0.0, "bust_x": 0.0}, "weight": 0.3},
        {"kind": "com", "xyz": [0, 0, 0.2], "weights": [1, 1, 0], "models": ["poppy"]},
        {"kind": "line", "frame": "l_cup", "axis": [0, 0, 1], "direction": [0, 0, 1]},
    ]
    assert {d["kind"] for d in data} == set(KINDS)
    for d in data:
        cfg = from_dict(ControllerConfig, {"task": d}).task
        assert type(cfg) is KINDS[d["kind"]]
        assert cfg.build(plant).size >= 1
    stacked = from_dict(ControllerConfig, {"task": {"kind": "priorities", "levels": [
        data[3], {"kind": "multi", "tasks": data[:2]}, data[5]]}}).task
    built = stacked.build(plant)
    assert [sl.stop - sl.start for sl in built.levels] == [3, 4, 2]


@pytest.mark.parametrize("task, message", [
    ({"kind": "pose", "frame": "l_cup", "orientation_weights": [1, -1, 0]},
     "scenario.task.orientation_weights = (1.0, -1.0, 0.0): must be finite and >= 0"),
    ({"kind": "pose", "position_weights": [0, 0, 0], "orientation_weights": [0, 0, 0]},
     "scenario.task.position_weights + orientation_weights = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]: must not all be zero"),
    ({"kind": "posture", "positions": {}}, "scenario.task.positions = {}: must name at least one joint"),
    ({"kind": "relative_pose", "frame": "l_hand", "relative_to": "l_hand"},
     "scenario.task.relative_to = 'l_hand': must differ from frame"),
    ({"kind": "line", "direction": [0, 0, 0]}, "scenario.task.direction = (0.0, 0.0, 0.0): must not be zero-length"),
    ({"kind": "priorities", "levels": []}, "scenario.task.levels = []: must hold at least one level"),
    ({"kind": "priorities", "levels": [{"kind": "priorities", "levels": []}]},
     "scenario.task.levels[0].kind = 'priorities': must be one of"),
])
def test_bad_task_data_names_the_field_and_value(task, message):
    from vfi_drake.control.config import TaskConfig
    with pytest.raises(ConfigError) as err:
        convert(TaskConfig, task, "scenario.task")
    assert str(err.value).startswith(message)


@pytest.mark.parametrize("cfg, message", [
    (PostureTaskConfig(positions={"no_such_joint": 0.0}), "task.positions: joint 'no_such_joint' does not exist"),
    (ComTaskConfig(models=["nothing"]), "task.models: model instance 'nothing' does not exist"),
    (PoseTaskConfig(frame="no_frame"), "task.frame = 'no_frame': no such frame in the plant"),
    (RelativePoseTaskConfig(relative_to="nowhere"), "task.relative_to = 'nowhere': no such frame"),
])
def test_unknown_names_are_rejected_at_build(plant, cfg, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        cfg.build(plant)


def test_position_rows_use_drakes_jacobian_of_the_point(plant, state):
    q, v, t = state
    cfg = PoseTaskConfig(frame="l_cup", p=(0.0, 0.0, -0.05), xyz=(0.1, -0.3, 0.1))
    ev = evaluate(plant, cfg.build(plant), q, v, t)
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV, plant.GetFrameByName("l_cup"),
                                                [0.0, 0.0, -0.05], plant.world_frame(), plant.world_frame())
    np.testing.assert_allclose(ev.jacobian[:3], J, atol=1e-14)


@pytest.mark.parametrize("angle", [1e-6, 4e-3, 0.05, 1.5, 3.0])
def test_left_jacobian_inverse_rate_by_finite_differences(angle):
    from vfi_drake.control.tasks.so3 import left_jacobian_inverse_rate
    rng = np.random.default_rng(11)
    e = rng.normal(size=3)
    e *= angle / np.linalg.norm(e)
    e_dot = rng.normal(size=3)
    h = 1e-7 * max(angle, 1e-3)
    fd = (left_jacobian_inverse(e + h * e_dot) - left_jacobian_inverse(e - h * e_dot)) / (2 * h)
    np.testing.assert_allclose(left_jacobian_inverse_rate(e, e_dot), fd, atol=1e-6)
