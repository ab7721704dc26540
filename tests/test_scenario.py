"""Scenario loading: the shipped files, `base:` inheritance and strict errors."""

from __future__ import annotations

import pytest
import yaml

from vfi_drake.core.config import ConfigError, from_dict, to_dict
from vfi_drake.control.config import ControllerConfig
from vfi_drake.robot.scenario import DIAGRAMS_DIR, Scenario, load_scenario, scenario_from_dict, scenario_to_yaml


@pytest.mark.parametrize("path", sorted(DIAGRAMS_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_scenario_loads(path):
    s = load_scenario(path)
    assert s.duration > 0 and s.time_step > 0


def test_the_paper_parameters():
    v = load_scenario("cup_on_table")
    t = load_scenario("cup_on_table_torque")
    assert (v.controller.eta, v.controller.damping) == (0.36, 0.01)
    assert (t.controller.kd, t.controller.kp) == (1.5, 0.3)
    assert (t.controller.vfi.eta1, t.controller.vfi.eta2) == (1.5, 0.3)
    kinds = [c.kind for c in v.controller.constraints]
    assert kinds.count("plane") == 4 and "cone" in kinds and "joint_limits" in kinds and "torso_arm" in kinds
    cone = next(c for c in v.controller.constraints if c.kind == "cone")
    assert cone.phi_safe == 0.1
    assert all(c.d_safe == 0.01 for c in v.controller.constraints if c.kind == "plane")
    assert next(c for c in v.controller.constraints if c.kind == "torso_arm").d_safe == 0.07
    assert len(v.controlled_joints) == 9 and t.controller.constraints == v.controller.constraints
    assert (v.mode, v.time_step, t.mode, t.time_step) == ("velocity", 0.02, "torque", 0.001)


def test_base_inheritance_merges_and_detects_loops(tmp_path):
    (tmp_path / "a.yaml").write_text("base: b.yaml\nduration: 3.0\n")
    (tmp_path / "b.yaml").write_text(f"base: {DIAGRAMS_DIR / 'cup_on_table.yaml'}\ncontroller: {{eta: 0.5}}\n")
    s = load_scenario(tmp_path / "a.yaml")
    assert s.duration == 3.0 and s.controller.eta == 0.5 and s.controller.damping == 0.01
    assert len(s.controller.constraints) == 7
    (tmp_path / "c.yaml").write_text("base: d.yaml\n")
    (tmp_path / "d.yaml").write_text("base: c.yaml\n")
    with pytest.raises(ConfigError, match="loops"):
        load_scenario(tmp_path / "c.yaml")


def test_yaml_round_trip():
    s = load_scenario("cup_on_table")
    again = scenario_from_dict(yaml.safe_load(scenario_to_yaml(s)))
    assert to_dict(again) == to_dict(s)


def test_errors_name_the_field_and_value(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['durration'\].*did you mean 'duration'"):
        scenario_from_dict({"durration": 3})
    with pytest.raises(ConfigError, match=r"scenario\.time_step = 'fast': must be a number"):
        scenario_from_dict({"time_step": "fast"})
    with pytest.raises(ConfigError, match=r"controlled_joints = 'l_elbow'"):
        scenario_from_dict({"controlled_joints": ["l_elbow"]})
    with pytest.raises(ConfigError, match=r"scenario\.controller\.kd = 1.0"):
        scenario_from_dict({"controller": {"kd": 1.0, "kp": 0.3}})
    with pytest.raises(ConfigError, match=r"constraints\[0\]\.kind = 'wall'"):
        scenario_from_dict({"controller": {"constraints": [{"kind": "wall"}]}})
    with pytest.raises(ConfigError, match=r"constraints\[0\]\.d_safe"):
        scenario_from_dict({"controller": {"constraints": [{"kind": "plane", "d_safe": -1}]}})
    with pytest.raises(ConfigError, match="mode"):
        scenario_from_dict({"mode": "position"})
    with pytest.raises(FileNotFoundError, match="nope"):
        load_scenario("nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration: [1\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(bad)


def test_missing_required_key():
    from dataclasses import dataclass

    @dataclass
    class Needs:
        x: float

    with pytest.raises(ConfigError, match=r"cfg\.x: missing required key"):
        from_dict(Needs, {}, "cfg")


def test_defaults_are_valid():
    assert isinstance(Scenario(), Scenario) and isinstance(ControllerConfig(), ControllerConfig)
