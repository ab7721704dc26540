"""The hardware interface's safety logic (vfi_drake.robot.hardware.safety) as plain functions:
no pypot, no Drake."""

from __future__ import annotations

import numpy as np
import pytest

from vfi_drake.core.config import ConfigError
from vfi_drake.robot.hardware.safety import (
    clamp_goal,
    command_is_finite,
    deadline_missed,
    finite_difference_velocity,
    integration_base,
    safe_limits,
    stale_joints,
    watchdog_expired,
)


def test_clamp_goal_speed_and_limits():
    lower, upper = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])
    base = np.array([0.0, 0.99, 0.5])
    cmd = np.array([10.0, 1.0, -0.5])
    goal, clamped = clamp_goal(base, cmd, 0.02, lower, upper, max_step=0.02)
    np.testing.assert_allclose(goal, [0.02, 1.0, 0.49])  # speed cap, joint limit, untouched
    assert clamped.tolist() == [True, True, False]
    # Per-joint step caps.
    goal, _ = clamp_goal(np.zeros(3), np.full(3, 100.0), 0.1, lower, upper, max_step=np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(goal, [0.1, 0.2, 0.3])


def test_clamp_goal_base_outside_limits_moves_back_at_capped_speed():
    goal, clamped = clamp_goal(np.array([1.5]), np.array([1.0]), 0.02, np.array([-1.0]), np.array([1.0]), 0.02)
    np.testing.assert_allclose(goal, [1.48])  # toward the limit, but no faster than max_step
    assert clamped.all()


def test_integration_base_modes():
    q = np.array([0.0, 1.0])
    goal_prev = np.array([0.05, 0.0])
    np.testing.assert_allclose(integration_base(q, goal_prev, "measured", 0.1), q)
    np.testing.assert_allclose(integration_base(q, goal_prev, "goal", 0.1), [0.05, 0.9])  # re-anchored
    with pytest.raises(ValueError, match="integrate_from"):
        integration_base(q, goal_prev, "bogus", 0.1)


def test_small_predicates():
    assert command_is_finite(np.zeros(3))
    assert not command_is_finite(np.array([0.0, np.nan]))
    assert not command_is_finite(np.array([np.inf]))
    assert not watchdog_expired(1.0, 0.9, 0.2)
    assert watchdog_expired(1.3, 1.0, 0.2)
    assert not watchdog_expired(100.0, 0.0, None)
    assert not deadline_missed(1.0, None, 0.02)
    assert not deadline_missed(1.029, 1.0, 0.02)
    assert deadline_missed(1.031, 1.0, 0.02)
    np.testing.assert_allclose(finite_difference_velocity(np.array([1.0]), np.array([0.5]), 0.5), [1.0])
    np.testing.assert_allclose(finite_difference_velocity(np.array([1.0]), np.array([0.5]), 0.0), [0.0])


def test_safe_limits_margin_too_large():
    lo, hi = safe_limits(np.array([-1.0, 0.0]), np.array([1.0, 0.1]), 0.05)
    np.testing.assert_allclose(lo, [-0.95, 0.05])
    np.testing.assert_allclose(hi, [0.95, 0.05])
    with pytest.raises(ConfigError, match="limit_margin_rad"):
        safe_limits(np.array([0.0]), np.array([0.1]), 0.06)


def test_stale_joints_by_age_and_value():
    age = np.array([0.0, 0.08, 0.0801, np.inf, 0.01])
    q = np.array([0.0, 0.0, 0.0, 0.0, np.nan])
    assert stale_joints(age, q, 0.08).tolist() == [False, False, True, True, True]  # never read: inf
    assert stale_joints(np.array([np.nan]), np.zeros(1), 0.08).tolist() == [True]
