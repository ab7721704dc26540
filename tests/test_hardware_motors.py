"""The Dynamixel motor table and the pypot configuration built from it
(vfi_drake.robot.hardware.motors): no pypot needed."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.core.config import ConfigError
from vfi_drake.robot import model
from vfi_drake.robot.hardware.motors import POPPY_UPPER_BODY_MOTORS, pypot_config, servo_speed_limits

JOINTS = model.POPPY_JOINTS
N = len(JOINTS)
IDX = {name: i for i, name in enumerate(JOINTS)}


def test_pypot_config_table_matches_model():
    cfg = pypot_config(JOINTS)
    assert list(cfg["motors"]) == list(JOINTS)
    ids = [m["id"] for m in cfg["motors"].values()]
    assert len(set(ids)) == N
    # URDF limits are deg2rad(raw angle limits) (except the sign-flipped r_shoulder_x frame).
    plant = MultibodyPlant(0.0)
    model.add_poppy(plant)
    plant.Finalize()
    lower, upper = model.joint_limits(plant, JOINTS)
    for name in JOINTS:
        raw = np.radians(POPPY_UPPER_BODY_MOTORS[name].angle_limit_deg)
        expect = sorted(-raw) if name == "r_shoulder_x" else raw
        np.testing.assert_allclose([lower[IDX[name]], upper[IDX[name]]], expect, atol=1e-9)
    assert servo_speed_limits(JOINTS).shape == (N,)
    with pytest.raises(ConfigError, match="l_knee_y"):
        pypot_config(["l_knee_y"])
