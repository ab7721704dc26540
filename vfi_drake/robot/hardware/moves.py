"""Slow, paced moves of the robot before the controller runs (the start-up move).

The goal walks along straight joint-space segments at a bounded speed and is written once per
period as plain ``goal_position``. pypot's ``goto_position``/minjerk and ``goal_speed`` are
broken on Python ≥ 3.10 / NumPy 2, and a goal that jumps would make the servos move at full
speed. While any reading is stale the goal stops advancing: the move holds and retries, for at
most ``startup_bus_timeout_s`` in a row, and then gives up with
:class:`~vfi_drake.robot.hardware.bus.BusLostError`. Time spent holding extends the move's
deadline, so a transient bus error never ends the run.

The functions take a :class:`~vfi_drake.robot.hardware.interface.PoppyHardwareInterface`
(``hw``); they only use its public methods.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence

import numpy as np

from vfi_drake.core.config import require
from vfi_drake.robot.hardware.bus import BusLostError

logger = logging.getLogger(__name__)


def inside_margin(hw, target: np.ndarray, tolerance_rad: float) -> np.ndarray:
    """``target`` pulled inside the safe limits. A pose inside the limits but within the margin of
    one (the scenario's ``r_elbow_y = 0`` is 1° from its stop) moves by at most the tolerance;
    anything further out is a ``ConfigError``."""
    target = np.asarray(target, dtype=float).ravel()
    require(target.shape == (hw.n,) and bool(np.all(np.isfinite(target))), "q_target", target.tolist(),
            f"must be {hw.n} finite joint positions")
    inside = np.clip(target, hw.safe_lower, hw.safe_upper)
    off = np.abs(inside - target)
    outside = {nm: float(x) for nm, x, d in zip(hw.joint_names, target, off) if d > tolerance_rad}
    require(not outside, "initial_positions", outside,
            f"outside the joint limits less limit_margin_rad = {hw.config.limit_margin_rad}")
    return inside


def wait_fresh(hw, timeout_s: float, sleep: Callable[[float], None] = time.sleep):
    """Block until every joint has a fresh, finite reading; return that measurement. Raises
    :class:`BusLostError` naming the joints still stale after ``timeout_s``."""
    t0 = time.monotonic()
    while True:
        m = hw.look()
        if m.fresh:
            return m
        if time.monotonic() - t0 > timeout_s:
            raise BusLostError(f"no fresh reading within {timeout_s:g} s from {hw.describe_stale(m)}")
        sleep(0.005)  # the bus publishes a reading every period; look again shortly


def move_along(hw, waypoints: Sequence[np.ndarray], speed_rad_s: float, tolerance_rad: float,
               bus_timeout_s: float, sleep: Callable[[float], None] = time.sleep) -> np.ndarray:
    """Move through ``waypoints`` (model rad), stopping at each until every joint is within
    ``tolerance_rad``. Returns the last measurement. Raises ``TimeoutError`` (holding the present
    pose) when the joints do not arrive by distance/speed + 2 s plus the time spent holding, and
    :class:`BusLostError` when the readings stay stale longer than ``bus_timeout_s``."""
    targets = [inside_margin(hw, w, tolerance_rad) for w in waypoints]
    m = wait_fresh(hw, bus_timeout_s, sleep)
    hw.engage()
    step = np.minimum(speed_rad_s, hw.max_speed) * hw.dt
    goal = np.clip(m.q, hw.safe_lower, hw.safe_upper)
    q = m.q
    next_t = time.monotonic()
    for target in targets:
        deadline = time.monotonic() + float(np.max(np.abs(target - goal) / (step / hw.dt))) + 2.0
        stale_since: float | None = None
        while True:
            next_t += hw.dt
            sleep(max(0.0, next_t - time.monotonic()))  # one goal per control period
            now = time.monotonic()
            m = hw.look()
            hw.startup_steps += 1
            hw.notify("startup_step")
            if not m.fresh:
                # Hold: the goal does not advance, and the held time does not count against the move.
                hw.startup_holds += 1
                if stale_since is None:
                    stale_since = now
                    logger.warning("Poppy hardware: start-up move holding: %s", hw.describe_stale(m))
                if m.stale_for(stale_since, now) > bus_timeout_s:
                    raise BusLostError(f"start-up move: {hw.describe_stale(m)} for more than {bus_timeout_s:g} s")
                hw.retry_write(goal)
                deadline += hw.dt
                continue
            if stale_since is not None:
                logger.info("Poppy hardware: start-up move resumes after %.0f ms", 1e3 * (now - stale_since))
                stale_since = None
            q = m.q
            if np.array_equal(goal, target) and np.all(np.abs(q - target) <= tolerance_rad):
                break
            if now > deadline:
                hw.retry_write(q)
                worst = int(np.argmax(np.abs(q - target)))
                raise TimeoutError(
                    f"start-up move: {hw.joint_names[worst]} is {abs(q[worst] - target[worst]):.3f} rad from its "
                    f"target (blocked, or the servo is too weak / compliant?)")
            goal = goal + np.clip(target - goal, -step, step)
            hw.write_goal(goal)
    hw.set_start_goal(goal)
    return q


__all__ = ["inside_margin", "move_along", "wait_fresh"]
