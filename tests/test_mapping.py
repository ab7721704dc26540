"""Tests of the pypot-degrees <-> model-radians joint-angle mapping (vfi_drake.robot.mapping)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vfi_drake.robot import mapping
from vfi_drake.robot.mapping import pypot_from_urdf, pypot_from_urdf_all, urdf_from_pypot, urdf_from_pypot_all
from vfi_drake.robot.model import POPPY_JOINTS, PYPOT_ZERO_Q

# Extracted Poppy data (provenance and CC BY-SA 4.0 attribution in tests/data/README.md).
JSON_PATH = Path(__file__).resolve().parent / "data" / "poppy_upper_body.json"
SAMPLE_DEG = (-180.0, -90.0, -37.5, -1e-9, 0.0, 12.25, 45.0, 90.0, 155.0, 210.0)
SAMPLE_RAD = (-3.0, -math.pi / 2, -0.3, 0.0, 1e-12, 0.7, math.pi / 2, 2.5)


@pytest.fixture(scope="module")
def data() -> dict:
    return json.loads(JSON_PATH.read_text())


def test_table_covers_the_15_joints() -> None:
    assert tuple(mapping.JOINT_MAPS) == POPPY_JOINTS


def test_table_matches_json(data: dict) -> None:
    for joint in data["joints"]:
        m = joint["urdf_from_pypot"]
        assert mapping.JOINT_MAPS[joint["name"]] == (m["dir"], m["offset_deg"], m["extra_sign"]), joint["name"]


@pytest.mark.parametrize("name", POPPY_JOINTS)
def test_round_trip_both_directions(name: str) -> None:
    for deg in SAMPLE_DEG:
        assert pypot_from_urdf(name, urdf_from_pypot(name, deg)) == pytest.approx(deg, rel=1e-13, abs=1e-12)
    for rad in SAMPLE_RAD:
        assert urdf_from_pypot(name, pypot_from_urdf(name, rad)) == pytest.approx(rad, rel=1e-13, abs=1e-14)


@given(st.sampled_from(POPPY_JOINTS), st.floats(-360.0, 360.0))
def test_round_trip_property(name: str, deg: float) -> None:
    assert pypot_from_urdf(name, urdf_from_pypot(name, deg)) == pytest.approx(deg, rel=1e-12, abs=1e-11)


def test_formula_per_joint() -> None:
    for name, (d, offset, sign) in mapping.JOINT_MAPS.items():
        for deg in SAMPLE_DEG:
            assert urdf_from_pypot(name, deg) == pytest.approx(sign * math.radians(d * (deg + offset)), abs=1e-15)


def test_known_values() -> None:
    # Arms hang down at pypot zero: both shoulder_x at +90 deg, shoulder_y at +-90 deg.
    assert urdf_from_pypot("l_shoulder_y", 0.0) == pytest.approx(math.pi / 2)
    assert urdf_from_pypot("r_shoulder_y", 0.0) == pytest.approx(-math.pi / 2)
    assert urdf_from_pypot("l_shoulder_x", 0.0) == pytest.approx(math.pi / 2)
    assert urdf_from_pypot("head_y", 0.0) == pytest.approx(math.radians(-20.0))
    assert urdf_from_pypot("abs_y", 10.0) == pytest.approx(math.radians(-10.0))
    assert urdf_from_pypot("l_elbow_y", -90.0) == pytest.approx(-math.pi / 2)
    assert urdf_from_pypot("r_elbow_y", -90.0) == pytest.approx(math.pi / 2)  # indirect motor
    assert pypot_from_urdf("head_y", 0.0) == pytest.approx(-20.0)


def test_r_shoulder_x_flip() -> None:
    # extra_sign = -1: q = deg2rad(pypot + 90), not -deg2rad(pypot + 90) as dir alone would give.
    for deg in SAMPLE_DEG:
        assert urdf_from_pypot("r_shoulder_x", deg) == pytest.approx(math.radians(deg + 90.0), abs=1e-15)
    assert urdf_from_pypot("r_shoulder_x", 0.0) == pytest.approx(urdf_from_pypot("l_shoulder_x", 0.0))
    # Mirror image: the same model angle on both sides is the mirrored (negated) pypot angle.
    for deg in (-20.0, 0.0, 35.0, 100.0):
        assert pypot_from_urdf("r_shoulder_x", urdf_from_pypot("l_shoulder_x", deg)) == pytest.approx(-deg)


def test_pypot_zero_matches_json(data: dict) -> None:
    ref = data["derived_geometry"]["pypot_zero_q_rad"]
    q = urdf_from_pypot_all({name: 0.0 for name in POPPY_JOINTS})
    for name in POPPY_JOINTS:
        assert q[name] == pytest.approx(ref[name], abs=1e-6), name
        assert PYPOT_ZERO_Q[name] == q[name]


def test_vectorised() -> None:
    degs = {"l_elbow_y": -45.0, "r_shoulder_x": 10.0, "head_y": 3.0}
    rads = urdf_from_pypot_all(degs)
    assert set(rads) == set(degs)
    assert rads["r_shoulder_x"] == urdf_from_pypot("r_shoulder_x", 10.0)
    back = pypot_from_urdf_all(rads)
    assert back == pytest.approx(degs)
    assert urdf_from_pypot_all({}) == {}


def test_errors() -> None:
    with pytest.raises(ValueError, match="l_wrist_y"):
        urdf_from_pypot("l_wrist_y", 0.0)
    with pytest.raises(ValueError, match="r_knee_y"):  # leg joints are not in the upper-body model
        pypot_from_urdf("r_knee_y", 0.0)
    with pytest.raises(ValueError, match="bogus"):
        urdf_from_pypot_all({"head_z": 1.0, "bogus": 2.0})
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="head_z"):
            urdf_from_pypot("head_z", bad)
        with pytest.raises(ValueError, match="abs_x"):
            pypot_from_urdf("abs_x", bad)
        with pytest.raises(ValueError):
            pypot_from_urdf_all({"l_arm_z": bad})
