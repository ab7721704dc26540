"""The pieces of the hardware path that need neither pypot nor a bus: the start-up path planner
(vfi_drake.robot.hardware.path, on SceneGraph), the update log's stale mask and timing
(vfi_drake.robot.hardware.updates), the driver's angle conversions and the run outcomes."""

from __future__ import annotations

import types

import numpy as np
import pytest

from vfi_drake.robot.hardware.config import HardwareStatus
from vfi_drake.robot.hardware.exchange import Layout, raw_from_user, user_from_raw
from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS
from vfi_drake.robot.hardware.path import PathChecker, plan_startup_path
from vfi_drake.robot.hardware.updates import UpdateLog
from vfi_drake.robot.mapping import pypot_from_urdf, urdf_from_pypot
from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.runs import hardware_run


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(hardware_run.DEFAULT_SCENARIO)


def test_start_from_rest_is_planned_through_the_t_pose(scenario):
    lower, upper = joint_limits(make_controller_plant(scenario), POPPY_JOINTS)
    lower, upper = lower + 0.02, upper - 0.02
    rest = np.array([urdf_from_pypot(n, 0.0) for n in POPPY_JOINTS])  # pypot zero pose: arms down
    q0 = np.clip(scenario.initial_q(), lower, upper)
    checker = PathChecker(scenario)
    hits = checker.new_contacts(rest, q0)
    # The left forearm (holding the cup) sweeps through the table top about 40 % of the way.
    assert hits and {hits[0][1], hits[0][2]} in ({"l_forearm", "table_top"}, {"cup", "table_top"})
    assert hits[0][0] == pytest.approx(0.4, abs=0.05)
    path = plan_startup_path(scenario, rest, q0, lower, upper)
    assert len(path) == 2 and np.allclose(path[0], np.clip(np.zeros(15), lower, upper))
    assert checker.new_contacts(rest, path[0]) == [] and checker.new_contacts(path[0], q0) == []
    # A clear straight line needs no intermediate pose ...
    assert len(plan_startup_path(scenario, path[0], q0, lower, upper)) == 1
    # ... and a start pose with the cup in the table has no clear path at all.
    bent = q0.copy()
    bent[POPPY_JOINTS.index("abs_y")] = -0.83
    with pytest.raises(RuntimeError, match="start-up move refused.*cup and table_top.*no intermediate pose"):
        plan_startup_path(scenario, q0, bent, lower, upper)


def test_update_log_marks_stale_steps_and_times_the_control_phase():
    log = UpdateLog(2)
    s = HardwareStatus()
    for k in range(6):  # updates at sim 0.00 .. 0.10, 25 ms of wall time apart
        log.append(0.02 * k, 100.0 + 0.025 * k, np.zeros(2), np.zeros(2), s, stale=k in (2, 3), max_age_s=0.01 * k)
    np.testing.assert_array_equal(log.stale_at(np.array([0.0, 0.02, 0.04, 0.06, 0.08, 0.1])),
                                  [False, False, True, True, False, False])
    timing = log.timing(0.02)
    assert timing["stale_updates"] == 2 and timing["updates"] == 6
    assert timing["control_realtime_factor"] == pytest.approx(0.8) and timing["max_reading_age_ms"] == pytest.approx(50)
    assert UpdateLog(2).stale_at(np.array([0.0])).tolist() == [False]


def test_driver_conversions_match_the_joint_mapping():
    for name, spec in POPPY_UPPER_BODY_MOTORS.items():
        for q in (-0.5, 0.0, 0.7):
            user = pypot_from_urdf(name, q)
            raw = raw_from_user(spec, user)
            assert user_from_raw(spec, raw) == pytest.approx(user)
            # pypot's rule: user = dir · raw − offset.
            assert user == pytest.approx((1 if spec.orientation == "direct" else -1) * raw - spec.offset_deg)
    lay = Layout(15)
    assert lay.readings_size() == 60 + 10 and lay.commands_size() == 32 and lay.block(2) == slice(30, 45)


def test_outcomes_and_exit_codes():
    def hw(lost=False, episodes=0, unconfirmed=()):
        return types.SimpleNamespace(bus_lost=lost, stale_episodes=episodes,
                                     shutdown_report=types.SimpleNamespace(unconfirmed=list(unconfirmed)))

    assert hardware_run.outcome_of("completed", hw()) == "completed"
    assert hardware_run.outcome_of("completed", hw(episodes=1)) == "degraded"
    assert hardware_run.outcome_of("completed", hw(unconfirmed=["l_elbow_y"])) == "degraded"
    assert hardware_run.outcome_of("completed", hw(lost=True, episodes=1)) == "bus_lost"
    assert hardware_run.outcome_of("interrupted", hw(lost=True)) == "interrupted"
    assert hardware_run.EXIT_CODES == {"completed": 0, "error": 2, "degraded": 3, "bus_lost": 4, "interrupted": 130}
