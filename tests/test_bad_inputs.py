"""Bad-input catalogue (docs/reliability.md, "Bad inputs"): every entry is rejected before
anything runs, with the whole message asserted — the field's path, the bad value and the
reason. The cases and their messages live in ``tests/bad_input_cases.py``, from which the docs'
table is rendered."""

from __future__ import annotations

import re

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from bad_input_cases import CASES, Case, scenario_data
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.qp import QpConfig
from vfi_drake.core.config import ConfigError, from_dict
from vfi_drake.core.primitives import Line, Plane, Point
from vfi_drake.core.vfi import VfiGains
from vfi_drake.robot.scenario import DIAGRAMS_DIR, load_scenario, scenario_from_dict
from vfi_drake.robot.scene import make_controller, make_controller_plant
from vfi_drake.robot.station import MakePoppyStation

ERRORS = {"ConfigError": ConfigError, "ValueError": ValueError, "FileNotFoundError": FileNotFoundError,
          "RuntimeError": RuntimeError}


def build(data: dict) -> None:
    """Load scenario data and build its controller (where frame and joint names resolve)."""
    s = scenario_from_dict(data)
    make_controller(s.mode, make_controller_plant(s), s.controller, s.controlled_joints, s)


def world_frame():
    plant = MultibodyPlant(0.0)
    plant.Finalize()
    return plant, plant.world_frame()


def paper_controller():
    s = load_scenario("cup_on_table")
    return s, make_controller("velocity", make_controller_plant(s), s.controller, s.controlled_joints, s)


def missing_required_key(tmp_path):
    from dataclasses import dataclass

    @dataclass
    class Needs:
        gain: float

    from_dict(Needs, {}, "cfg")


def cli_file_root(tmp_path) -> tuple[int, str]:
    """``vfi-drake simulate`` on the file of ``file_root``: its exit code and what it printed."""
    import contextlib
    import io

    from vfi_drake.runs.cli import main

    (tmp_path / "cup_on_table.yaml").write_text((DIAGRAMS_DIR / "cup_on_table.yaml").read_text())
    (tmp_path / "my_scene.yaml").write_text("base: cup_on_table.yaml\ncontroller: {eta: -1}\n")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["simulate", str(tmp_path / "my_scene.yaml"), "--no-html", "--out", str(tmp_path / "out")])
    return rc, err.getvalue()


def missing_base(tmp_path):
    (tmp_path / "a.yaml").write_text("base: nonexistent.yaml\n")
    load_scenario(tmp_path / "a.yaml")


def file_root(tmp_path):
    (tmp_path / "cup_on_table.yaml").write_text((DIAGRAMS_DIR / "cup_on_table.yaml").read_text())
    (tmp_path / "my_scene.yaml").write_text("base: cup_on_table.yaml\ncontroller: {eta: -1}\n")
    load_scenario(tmp_path / "my_scene.yaml")


def invalid_yaml(tmp_path):
    (tmp_path / "b.yaml").write_text("time_step: [1\n")
    load_scenario(tmp_path / "b.yaml")


def state_connect(tmp_path):
    _, controller = paper_controller()
    builder = DiagramBuilder()
    builder.AddSystem(controller)
    src = builder.AddSystem(ConstantVectorSource(np.zeros(20)))
    builder.Connect(src.get_output_port(), controller.GetInputPort("state"))


def state_fix(tmp_path):
    _, controller = paper_controller()
    controller.GetInputPort("state").FixValue(controller.CreateDefaultContext(), np.zeros(20))


def command_fix(tmp_path):
    station = MakePoppyStation(load_scenario("cup_on_table"))
    station.GetInputPort("command").FixValue(station.CreateDefaultContext(), np.zeros(9))


CALLS = {
    "missing_required_key": missing_required_key,
    "vfi_gains": lambda tmp_path: VfiGains(eta=0.3, eta1=0.5, eta2=1.0),
    "zero_line": lambda tmp_path: Line(world_frame()[1], [0, 0, 0]),
    "zero_plane": lambda tmp_path: Plane(world_frame()[1], [0, 0, 0]),
    "nan_point": lambda tmp_path: Point(world_frame()[1], [np.nan, 0, 0]),
    "qp_max_iter_zero": lambda tmp_path: QpConfig(max_iter=0),
    "controller_config_type": lambda tmp_path: from_dict(ControllerConfig, {"kd": "high"}),
    "file_root": file_root,
    "cli_file_root": cli_file_root,
    "missing_base": missing_base,
    "invalid_yaml": invalid_yaml,
    "state_connect": state_connect,
    "state_fix": state_fix,
    "command_fix": command_fix,
}


def raise_case(case: Case, tmp_path) -> str:
    """Make the case's bad input; return the message of the error it raises (or, for the command
    line, the one line it prints, after checking its exit code)."""
    if case.error.startswith("exit code "):
        rc, err = CALLS[case.call](tmp_path)
        assert rc == int(case.error.split()[-1]), err
        assert err.endswith("\n") and err.count("\n") == 1, err
        return err[:-1]
    with pytest.raises(ERRORS[case.error]) as e:
        if case.call is not None:
            CALLS[case.call](tmp_path)
        else:
            build(scenario_data(case))
    return str(e.value)


def test_the_paper_scenario_itself_builds():
    build(scenario_data(Case("none", "", "", mutate=lambda d: None)))  # the catalogue's baseline is valid


@pytest.mark.parametrize("case", CASES, ids=[c.title for c in CASES])
def test_bad_input_is_rejected_with_the_whole_message(case, tmp_path):
    msg = raise_case(case, tmp_path)
    if case.pattern:
        assert re.fullmatch(case.expected, msg, flags=re.DOTALL), f"{msg!r} does not match {case.expected!r}"
    else:
        assert msg == case.expected


def test_every_call_case_has_its_maker():
    assert {c.call for c in CASES if c.call} == set(CALLS)
