"""The hardware station and ``vfi-drake hardware`` on pypot's dummy robot.

Everything runs real pypot code (``from_config(..., use_dummy_io=True)``: pypot motor objects and
its 50 Hz DummyController thread moving present_position toward goal_position at 360 deg/s);
nothing is mocked. The closed-loop runs are real time (50 Hz), so this file takes ~20 s. The
same runs on an emulated serial bus, faults included, are in test_hardware_bus.py.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
from argparse import Namespace

import numpy as np
import pytest

try:
    import pypot.robot  # noqa: F401
except ImportError as e:
    pytest.skip(f"pypot is not importable ({e}): pip install 'vfi-drake[poppy]' (see docs/hardware.md)",
                allow_module_level=True)

from pydrake.common.value import AbstractValue  # noqa: E402
from pydrake.systems.framework import PortDataType  # noqa: E402

from vfi_drake.runs import hardware_run  # noqa: E402
from vfi_drake.core.config import ConfigError  # noqa: E402
from vfi_drake.constraints.cone import ConeConstraintConfig  # noqa: E402
from vfi_drake.constraints.plane import PlaneConstraintConfig  # noqa: E402
from vfi_drake.runs.closed_loop import simulate  # noqa: E402
from vfi_drake.runs.referee import referee_log  # noqa: E402
from vfi_drake.runs.reports import summarize  # noqa: E402
from vfi_drake.robot.hardware.startup import capture_backends, make_hardware_backend, new_contacts_along  # noqa: E402
from vfi_drake.robot.mapping import urdf_from_pypot  # noqa: E402
from vfi_drake.robot.model import POPPY_JOINTS  # noqa: E402
from vfi_drake.robot.scenario import load_scenario  # noqa: E402
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.robot.station import MakePoppyStation  # noqa: E402

SCENARIO = hardware_run.DEFAULT_SCENARIO
# Test runs: no atexit hook, a quick shutdown, and a faster start-up move than the robot default.
FAST = dict(dry_run=True, register_atexit=False, shutdown_settle_s=0.0, initial_speed_rad_s=1.0)


def hardware_scenario(duration: float | None = None, **hw):
    scenario = load_scenario(SCENARIO)
    scenario = scenario.replace(hardware=dataclasses.replace(scenario.hardware, **{**FAST, **hw}))
    return scenario if duration is None else scenario.replace(duration=duration)


def port_signature(system) -> list[tuple]:
    """(direction, name, data type, size or value type) of every port of ``system``."""

    def sig(kind, port):
        if port.get_data_type() == PortDataType.kVectorValued:
            return (kind, port.get_name(), "vector", port.size())
        value = port.Allocate()
        return (kind, port.get_name(), "abstract", type(value.get_value()).__name__ if isinstance(value, AbstractValue) else "?")

    return ([sig("in", system.get_input_port(i)) for i in range(system.num_input_ports())]
            + [sig("out", system.get_output_port(i)) for i in range(system.num_output_ports())])


def dummy_q(hw) -> np.ndarray:
    """The dummy motors' present_position, in model radians."""
    return np.array([urdf_from_pypot(n, getattr(hw.robot, n).present_position) for n in POPPY_JOINTS])


def test_hardware_station_ports_match_simulated_and_scene_graph_follows_the_robot():
    scenario = hardware_scenario(move_to_initial=False)  # the dummy stays at raw 0 = model T-pose
    sim_station = MakePoppyStation(scenario)
    hw_station = MakePoppyStation(scenario, hardware=True)
    try:
        expected = [("in", "command", "vector", 15), ("out", "state", "vector", 30),
                    ("out", "query_object", "abstract", "QueryObject"), ("out", "collisions", "abstract", "list")]
        assert port_signature(sim_station) == expected
        assert port_signature(hw_station) == port_signature(sim_station)
        # SceneGraph poses come from the measured positions (the dummy's T-pose), not from the
        # scenario's initial positions that the simulated station starts at.
        ctx = hw_station.CreateDefaultContext()
        hw_station.GetInputPort("command").FixValue(ctx, np.zeros(15))
        hw_station.ExecuteInitializationEvents(ctx)
        q_meas = hw_station.GetOutputPort("state").Eval(ctx)[:15]
        np.testing.assert_allclose(q_meas, dummy_q(hw_station.hardware_interface), atol=1e-12)
        assert np.max(np.abs(q_meas - scenario.initial_q())) > 1.0
        plant = hw_station._kinematic_plant
        body = plant.GetBodyByName("l_forearm")
        query = hw_station.GetOutputPort("query_object").Eval(ctx)
        pose = query.GetPoseInWorld(plant.GetBodyFrameIdOrThrow(body.index()))
        plant_ctx = plant.CreateDefaultContext()
        plant.SetPositions(plant_ctx, q_meas)
        np.testing.assert_allclose(pose.GetAsMatrix4(), plant.EvalBodyPoseInWorld(plant_ctx, body).GetAsMatrix4(), atol=1e-12)
        assert hw_station.GetOutputPort("collisions").Eval(ctx) == []
    finally:
        hw_station.hardware_interface.shutdown()
    assert hw_station.hardware_interface.closed


def test_rate_must_match_time_step_and_unsafe_start_moves_are_refused():
    scenario = hardware_scenario(control_rate_hz=25.0)
    plant = make_controller_plant(scenario)
    with pytest.raises(ConfigError, match=r"hardware.control_rate_hz = 25.0: must equal 1 / time_step = 50 Hz"):
        make_hardware_backend(scenario, plant)
    # Bending the torso far forward from the start pose drives the cup into the table.
    q0 = scenario.initial_q()
    q_bent = q0.copy()
    q_bent[POPPY_JOINTS.index("abs_y")] = -0.83
    hits = new_contacts_along(scenario, q0, q_bent)
    assert hits and hits[0][1:] == ("cup", "table_top") and 0.0 < hits[0][0] < 1.0  # the cup touches first
    assert new_contacts_along(scenario, np.zeros(15), q0) == []  # the dummy's T-pose -> start is clear
    # The backend refuses such a start-up move and leaves the (dummy) robot shut down, compliant.
    bad = hardware_scenario().replace(initial_positions={**scenario.initial_positions, "abs_y": -0.83})
    with capture_backends() as made, pytest.raises(RuntimeError, match="start-up move refused.*cup and table_top"):
        make_hardware_backend(bad, plant)
    assert len(made) == 1 and made[0].closed and all(m.compliant for m in made[0].robot.upper_body)
    assert np.allclose(dummy_q(made[0]), 0.0)  # it never moved


def test_closed_loop_dry_run_matches_simulation_and_respects_constraints():
    scenario = hardware_scenario(duration=5.0)
    sim_log = simulate(scenario)
    with capture_backends() as made:
        hw_log = simulate(scenario, hardware=True, realtime_rate=1.0)
    hw = made[0]
    assert hw.closed and all(m.compliant for m in hw.robot.upper_body)  # simulate's finally shut it down
    # The start-up move brought the dummy to the scenario's start (r_elbow_y pulled inside the margin).
    np.testing.assert_allclose(hw_log.q[0], scenario.initial_q(), atol=hw.config.initial_tolerance_rad)
    # The logged (measured) positions are the dummy motors' own readings.
    np.testing.assert_allclose(hw_log.q[-1], dummy_q(hw), atol=0.02)
    dq_sim = sim_log.q[-1] - sim_log.q[0]
    dq_hw = hw_log.q[-1] - hw_log.q[0]
    moving = np.flatnonzero(np.abs(dq_sim) > 0.05)
    assert len(moving) >= 5, dq_sim  # the CQP moves the torso and the left arm
    np.testing.assert_array_equal(np.sign(dq_hw[moving]), np.sign(dq_sim[moving]))
    assert np.all(np.abs(dq_hw[moving]) > 0.5 * np.abs(dq_sim[moving]))
    # Every constraint holds on the measured positions (SceneGraph referee included).
    summary = summarize(scenario, hw_log, referee_log(hw_log))
    cons = scenario.controller.constraints
    phi_safe = next(c.phi_safe for c in cons if isinstance(c, ConeConstraintConfig))
    d_safe = min(c.d_safe for c in cons if isinstance(c, PlaneConstraintConfig))
    assert summary["max_cup_angle_rad"] <= phi_safe + 1e-3
    assert summary["min_plane_distance_m"] >= d_safe - 1e-3
    assert summary["max_joint_limit_violation_rad"] <= 1e-3
    assert summary["scenegraph_collisions"] == 0 and summary["qp_failures"] == 0
    assert summary["constraints_respected"]
    assert hw_log.task_error[-1] < 0.8 * hw_log.task_error[0]  # the cup goes down toward the table
    status = hw.last_status
    assert (status.nan_commands, status.bus_errors, status.watchdog_trips) == (0, 0, 0) and status.bus_ok
    assert hw.timing_summary()["updates"] == pytest.approx(250, abs=2)


def test_main_dry_run_writes_summary_csv_and_png(tmp_path):
    out = tmp_path / "hw"
    code = hardware_run.main(Namespace(dry_run=True, scenario=str(_fast_scenario_file(tmp_path)), out=str(out), duration=1.0))
    assert code == 0
    name = "cup_on_table_hardware"
    summary = json.loads((out / "summary.json").read_text())[name]
    assert summary["outcome"] == "completed" and summary["constraints_respected"]
    assert summary["steps"] == 51 and summary["control_period_s"] == 0.02
    assert summary["hardware"]["dry_run"] and summary["hardware"]["bus_errors"] == 0
    assert {"missed_deadlines", "clamped", "watchdog_trips", "update_interval_ms_median"} <= set(summary["hardware"])
    header = (out / f"{name}.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["t", "task_error_m", "margin_cup_cone_rad"] and "q_l_elbow_y" in header
    assert len((out / f"{name}.csv").read_text().splitlines()) == 52
    assert (out / f"{name}_hardware.csv").read_text().startswith("t,wall_s,nan_commands")
    assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_main_ctrl_c_shuts_the_robot_down_and_still_reports(tmp_path):
    out = tmp_path / "hw"

    def on_event(event, hw):
        if event == "update" and hw.updates == 30:  # mid-run, whatever the wall clock says
            os.kill(os.getpid(), signal.SIGINT)

    with capture_backends(on_event) as made:
        code = hardware_run.main(Namespace(dry_run=True, scenario=str(_fast_scenario_file(tmp_path)),
                                           out=str(out), duration=6.0))
    assert code == 130
    summary = json.loads((out / "summary.json").read_text())["cup_on_table_hardware"]
    assert summary["outcome"] == "interrupted" and summary["hardware"]["connected"]
    assert summary["hardware"]["updates"] == 30
    assert made[0].closed and all(m.compliant for m in made[0].robot.upper_body)
    assert len((out / "cup_on_table_hardware_hardware.csv").read_text().splitlines()) == 31


def _fast_scenario_file(tmp_path):
    path = tmp_path / "fast.yaml"
    path.write_text(f"base: {SCENARIO}\nhardware: {{initial_speed_rad_s: 1.0, register_atexit: false, shutdown_settle_s: 0.0}}\n")
    return path
