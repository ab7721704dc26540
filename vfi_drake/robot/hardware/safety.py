"""The safety logic of the hardware interface, as plain functions of NumPy arrays: testable
without pypot or Drake, and the LeafSystem only sequences them."""

from __future__ import annotations

import numpy as np

from vfi_drake.core.config import ConfigError


def command_is_finite(qdot_cmd: np.ndarray) -> bool:
    """True when every commanded velocity is a finite number."""
    return bool(np.all(np.isfinite(qdot_cmd)))


def safe_limits(lower: np.ndarray, upper: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Limits shrunk by ``margin`` on both sides; raises if a joint range is narrower than 2·margin."""
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    lo, hi = lower + margin, upper - margin
    bad = np.flatnonzero(lo > hi)
    if bad.size:
        raise ConfigError(
            f"limit_margin_rad = {margin!r}: larger than half the range of joint(s) {bad.tolist()} "
            f"(ranges {(upper - lower)[bad].tolist()} rad)"
        )
    return lo, hi


def integration_base(
    q_meas: np.ndarray, goal_prev: np.ndarray, mode: str, max_tracking_error: float
) -> np.ndarray:
    """Position the commanded velocity is integrated from.

    ``"measured"``: the measurement. ``"goal"``: the previous goal, kept within
    ``max_tracking_error`` of the measurement (so a blocked joint cannot wind the goal up).
    """
    q_meas = np.asarray(q_meas, dtype=float)
    if mode == "measured":
        return q_meas.copy()
    if mode == "goal":
        return np.clip(np.asarray(goal_prev, dtype=float), q_meas - max_tracking_error, q_meas + max_tracking_error)
    raise ValueError(f"integrate_from = {mode!r}: must be 'goal' or 'measured'")


def clamp_goal(
    q_base: np.ndarray,
    qdot_cmd: np.ndarray,
    dt: float,
    lower: np.ndarray,
    upper: np.ndarray,
    max_step: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """Next goal ``q_base + qdot_cmd·dt``, with the step limited to ``±max_step`` and the result to
    ``[lower, upper]`` (pass limits already shrunk by the margin, see :func:`safe_limits`).

    Returns ``(goal, clamped)`` where ``clamped`` is a boolean mask of the joints that were changed.
    If ``q_base`` itself is outside the limits the goal is the nearest limit, which may be more
    than ``max_step`` away; the speed cap wins then: the goal moves toward the limit by at most
    ``max_step`` per call.
    """
    q_base = np.asarray(q_base, dtype=float)
    qdot_cmd = np.asarray(qdot_cmd, dtype=float)
    max_step = np.broadcast_to(np.asarray(max_step, dtype=float), q_base.shape)
    step_raw = qdot_cmd * dt
    step = np.clip(step_raw, -max_step, max_step)
    target = np.clip(q_base + step, lower, upper)
    # Re-apply the speed cap relative to the base (matters only when q_base is outside the limits).
    goal = np.clip(target, q_base - max_step, q_base + max_step)
    clamped = ~np.isclose(goal, q_base + step_raw, rtol=0.0, atol=1e-12)
    return goal, clamped


def watchdog_expired(now: float, last_change: float, timeout: float | None) -> bool:
    """True when the command has not changed for more than ``timeout`` seconds (``None``: never)."""
    return timeout is not None and (now - last_change) > timeout


def deadline_missed(now: float, previous: float | None, period: float, factor: float = 1.5) -> bool:
    """True when this update is more than ``factor`` periods after the previous one."""
    return previous is not None and (now - previous) > factor * period


def stale_joints(age_s: np.ndarray, q: np.ndarray, bound_s: float) -> np.ndarray:
    """Mask of the joints whose reading is older than ``bound_s`` (never read: age ``inf``) or
    not a finite number."""
    age_s = np.asarray(age_s, dtype=float)
    return ~(age_s <= bound_s) | ~np.isfinite(np.asarray(q, dtype=float))


def finite_difference_velocity(q_now: np.ndarray, q_prev: np.ndarray, dt: float) -> np.ndarray:
    """Backward-difference velocity; zeros when ``dt`` is not positive."""
    if not dt > 0:
        return np.zeros_like(np.asarray(q_now, dtype=float))
    return (np.asarray(q_now, dtype=float) - np.asarray(q_prev, dtype=float)) / dt


__all__ = [
    "clamp_goal",
    "command_is_finite",
    "deadline_missed",
    "finite_difference_velocity",
    "integration_base",
    "safe_limits",
    "stale_joints",
    "watchdog_expired",
]
