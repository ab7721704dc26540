"""Constraint rows: every row's Jacobian against finite differences of its own distance, the
joint-limit construction, the torso–arm switch and config validation."""

from __future__ import annotations

import numpy as np
import pytest

from vfi_drake.core.config import ConfigError, from_dict
from vfi_drake.constraints.base import BuildContext, PairData, StepState
from vfi_drake.constraints.cone import ConeConstraintConfig
from vfi_drake.constraints.cylinder import CylinderConstraintConfig
from vfi_drake.constraints.joint_bounds import JointBoundsConstraintConfig
from vfi_drake.constraints.joint_limits import JointLimitsConstraintConfig
from vfi_drake.constraints.plane import PlaneConstraintConfig
from vfi_drake.constraints.sphere import SphereConstraintConfig
from vfi_drake.constraints.torso_arm import TorsoArmConstraintConfig
from vfi_drake.core.distances import DistanceBatch
from vfi_drake.robot.model import LEFT_ARM_JOINTS, POPPY_JOINTS, TORSO_JOINTS, joint_limits
from vfi_drake.core.primitive_configs import LineConfig, PlaneConfig, PointConfig
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.core.vfi import VfiGains

CONTROLLED = list(TORSO_JOINTS + LEFT_ARM_JOINTS)


@pytest.fixture(scope="module")
def plant():
    return make_controller_plant(load_scenario("cup_on_table"))


def all_configs():
    return [
        PlaneConstraintConfig(name="plane", point=PointConfig("l_hand"), plane=PlaneConfig("world", (0.3, -0.2, 1.0), (0, 0, 0.1)), d_safe=0.01),
        PlaneConstraintConfig(name="plane_in", point=PointConfig("l_elbow"), plane=PlaneConfig("world", (1, 0, 0), (0.3, 0, 0)), d_safe=0.01, side="keep_in"),
        SphereConstraintConfig(name="sphere", point=PointConfig("l_hand"), center=PointConfig("world", (0.1, -0.3, 0.1)), radius=0.05),
        SphereConstraintConfig(name="sphere_robot", point=PointConfig("l_hand"), center=PointConfig("head", (0, 0.02, 0.03)), radius=0.06),
        CylinderConstraintConfig(name="cylinder", point=PointConfig("l_elbow"), axis=LineConfig("world", (0, 0.3, 1), (0.2, -0.1, 0)), radius=0.03),
        ConeConstraintConfig(name="cone", phi_safe=0.3),
        JointLimitsConstraintConfig(name="limits"),
        JointBoundsConstraintConfig(name="bounds"),
        TorsoArmConstraintConfig(name="torso_arm"),
    ]


def evaluate(plant, constraint, q, v, order=1):
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    pairs = constraint.pairs()
    if pairs:
        batch = DistanceBatch(plant, pairs)
        ev = batch.evaluate(ctx)
        data = PairData(ev.values, ev.jacobians, ev.biases, ev.xa, ev.xb)
        kin = batch.kinematics
    else:
        data, kin = PairData(*(np.zeros((0,)),) * 5), None
    return constraint.rows(data, StepState(0.0, q, v, order, VfiGains(), kin))


def random_q(plant, rng):
    lo, hi = joint_limits(plant, POPPY_JOINTS)
    return lo + (hi - lo) * rng.uniform(0.1, 0.9, len(lo))


@pytest.mark.parametrize("index", range(len(all_configs())))
def test_row_jacobian_matches_finite_differences_of_its_distance(plant, index):
    cfg = all_configs()[index]
    constraint = cfg.build(plant, BuildContext(controlled_joints=tuple(CONTROLLED)))
    rng = np.random.default_rng(index)
    h = 1e-6
    for _ in range(5):
        q = random_q(plant, rng)
        dq = rng.standard_normal(len(q))
        block = evaluate(plant, constraint, q, dq)
        plus = evaluate(plant, constraint, q + h * dq, dq)
        minus = evaluate(plant, constraint, q - h * dq, dq)
        if getattr(constraint, "mode", None) is not None and not (plus.names == minus.names == block.names):
            continue  # a torso–arm switch inside the stencil: FD straddles two functions
        fd = (plus.D - minus.D) / (2 * h)
        sign = np.where(block.keep_in, 1.0, -1.0)
        J = block.A / sign[:, None]
        np.testing.assert_allclose(J @ dq, fd, rtol=1e-5, atol=1e-7, err_msg=str(block.names))
        assert np.allclose(block.rate, J @ dq)


def test_first_and_second_order_right_hand_sides(plant):
    cfg = PlaneConstraintConfig(name="p", point=PointConfig("l_hand"), plane=PlaneConfig("world", (0, 0, 1), (0, 0, 0.0)), d_safe=0.02)
    c = cfg.build(plant)
    q = load_scenario("cup_on_table").initial_q()
    v = np.linspace(-0.2, 0.2, 15)
    g = VfiGains()
    b1 = evaluate(plant, c, q, v, order=1)
    assert np.allclose(b1.b, g.eta * (b1.D - 0.02))  # eq. (5)
    b2 = evaluate(plant, c, q, v, order=2)
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    ev = DistanceBatch(plant, c.pairs()).evaluate(ctx)
    # eq. (6): β_d = (η₁ J_d + J̇_d) q̇ + η₂ d̃
    assert np.allclose(b2.b, g.eta1 * ev.jacobians[0] @ v + ev.biases[0] + g.eta2 * (b2.D - 0.02))
    assert np.allclose(b2.A, -ev.jacobians)


def test_joint_limit_rows_measure_the_distance_to_the_middle_of_the_range(plant):
    c = JointLimitsConstraintConfig().build(plant, BuildContext(controlled_joints=tuple(CONTROLLED)))
    lo, hi = joint_limits(plant, CONTROLLED)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = random_q(plant, rng)
        block = evaluate(plant, c, q, np.zeros(15))
        idx = [POPPY_JOINTS.index(j) for j in CONTROLLED]
        np.testing.assert_allclose(block.measure, np.abs(q[idx] - (lo + hi) / 2), atol=1e-9)
        np.testing.assert_allclose(block.limit, (hi - lo) / 2)
        # Inside the range ⇔ inside the cone: the row is right whatever the earlier joints do.
        assert np.all(block.D <= block.D_safe + 1e-12)
    # Outside the range the row's distance error has the right sign.
    q = random_q(plant, rng)
    q[POPPY_JOINTS.index("l_elbow_y")] = hi[-1] + 0.05
    block = evaluate(plant, c, q, np.zeros(15))
    assert block.D[-1] > block.D_safe[-1]


def test_joint_limit_margin_validation(plant):
    with pytest.raises(ConfigError, match="margin"):
        JointLimitsConstraintConfig(margin=2.0).build(plant, BuildContext(controlled_joints=tuple(CONTROLLED)))
    with pytest.raises(ConfigError, match="nope"):
        JointLimitsConstraintConfig(joints=["nope"]).build(plant, BuildContext(controlled_joints=tuple(CONTROLLED)))


def test_torso_arm_switch_is_continuous(plant):
    """Sweep the elbow so the lines' common perpendicular leaves the forearm segment: the
    row's value and Jacobian must not jump at the switch (eq. 13 and its fallback)."""
    c = TorsoArmConstraintConfig().build(plant)
    # Arm held forward, elbow at 90°: spinning l_arm_z swings the forearm from pointing up to
    # pointing across the chest. The sweep starts 0.2 rad away from the forearm being parallel
    # to the torso line: near parallelism the lines' closest point races along the forearm
    # (the documented steep/discontinuous zone of the line–line distance).
    q = load_scenario("cup_on_table").initial_q()
    q[POPPY_JOINTS.index("l_elbow_y")] = -np.pi / 2
    i = POPPY_JOINTS.index("l_arm_z")
    modes, values, jacobians = [], [], []
    for a in np.linspace(0.2, 1.5, 600):
        q[i] = a
        block = evaluate(plant, c, q, np.zeros(15))
        modes.append(block.names[0])
        values.append(block.D[0])
        jacobians.append(block.A[0].copy())
    switches = [k for k in range(1, len(modes)) if modes[k] != modes[k - 1]]
    assert switches, "the sweep should cross a switch between line–line and point–line"
    step_values = np.abs(np.diff(values))
    typical = np.median(step_values)
    step_jac = [np.linalg.norm(jacobians[j] - jacobians[j - 1]) for j in range(1, len(jacobians))]
    line_switches = 0
    for k in switches:
        # The distance itself never jumps: at every switch both candidates are equally far.
        assert step_values[k - 1] < 5 * typical + 1e-9, (modes[k - 1], modes[k])
        if any(m.endswith(":line_to_line") for m in (modes[k - 1], modes[k])):
            # Line–line ↔ point–line: the point–line distance touches the line–line one from
            # above at the segment end, so the gradient is continuous there too. (Hand ↔ elbow
            # swaps the point, and so the Jacobian: that jump is what the switch implies.)
            line_switches += 1
            assert step_jac[k - 1] < 5 * np.median(step_jac) + 1e-6, (modes[k - 1], modes[k])
    assert line_switches >= 1


def test_config_validation_names_field_and_value():
    with pytest.raises(ConfigError, match=r"d_safe = -0.1"):
        PlaneConstraintConfig(d_safe=-0.1)
    with pytest.raises(ConfigError, match=r"phi_safe = 4"):
        ConeConstraintConfig(phi_safe=4.0)
    with pytest.raises(ConfigError, match=r"phi_safe = 0"):
        ConeConstraintConfig(phi_safe=0.0)
    with pytest.raises(ConfigError, match="direction"):
        LineConfig("world", (0, 0, 0))
    with pytest.raises(ConfigError, match="keep_in needs radius"):
        SphereConstraintConfig(radius=0.01, d_safe=0.02, side="keep_in")
    with pytest.raises(ConfigError, match=r"constraints\.plane\.side"):
        from_dict(PlaneConstraintConfig, {"side": "sideways"}, "constraints.plane")


def test_unknown_frame_is_named(plant):
    cfg = PlaneConstraintConfig(name="p", point=PointConfig("l_hnad"))
    with pytest.raises(ConfigError, match="l_hnad"):
        cfg.build(plant)


def test_torso_arm_select_follows_the_closest_point_rule():
    """TorsoArmConstraint.select (compiled): the line–line pair while the forearm's closest point to
    the torso line lies between hand and elbow (not parallel), else the nearer of hand and elbow."""
    from types import SimpleNamespace

    from vfi_drake.constraints.torso_arm import TorsoArmConstraint
    from vfi_drake.core.geometry import PARALLEL_EPS, line_to_line_closest_parameters

    rng = np.random.default_rng(4)
    seen = set()
    for trial in range(500):
        X = rng.normal(size=(3, 12))  # rows: line-line (forearm, torso), hand-torso, elbow-torso
        if trial % 10 == 0:
            X[0, 9:12] = X[0, 3:6] * 2.0  # parallel
        values = rng.random(3)
        xa, xb = X[:, :6], X[:, 6:]
        s, _ = line_to_line_closest_parameters(xa[:1], xb[:1])
        la, oa = xa[0, 3:6], xa[0, :3]
        ends = [float(la @ (xa[i, :3] - oa)) for i in (1, 2)]
        c = np.cross(la, xb[0, 3:6])
        inside = c @ c >= PARALLEL_EPS**2 and min(ends) <= s[0] <= max(ends)
        want = 0 if inside else (1 if values[1] <= values[2] else 2)
        got = TorsoArmConstraint.select(None, SimpleNamespace(xa=xa, xb=xb, values=values))
        assert got == want
        seen.add(got)
    assert seen == {0, 1, 2}
