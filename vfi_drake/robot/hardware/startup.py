"""Bringing the robot up for a run: the station's hardware backend.

:func:`make_hardware_backend` is the station's backend for ``MakePoppyStation(..., hardware=True)``.
It checks the rate against the scenario's ``time_step`` (:func:`check_rate`) and opens the bus
(:func:`open_bus`). It waits for a fresh reading of every joint, then moves the robot slowly to
the scenario's initial positions before the controller starts. That move goes along a path whose
segments make no new contact (:func:`vfi_drake.robot.hardware.path.plan_startup_path`), and stale
readings during it are held and retried within a bound (:mod:`vfi_drake.robot.hardware.moves`).
:func:`capture_backends` lets a caller reach the interfaces built this way, and listen to their
events.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.core.config import require
from vfi_drake.robot.hardware.bus import PypotRobotBus
from vfi_drake.robot.hardware.config import HardwareConfig
from vfi_drake.robot.hardware.interface import PoppyHardwareInterface
from vfi_drake.robot.hardware.link import connect_poppy
from vfi_drake.robot.hardware.moves import inside_margin, move_along, wait_fresh
from vfi_drake.robot.hardware.path import new_contacts_along, plan_startup_path
from vfi_drake.robot.hardware.process_bus import ProcessBus
from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.robot.scenario import Scenario

logger = logging.getLogger(__name__)

Listener = Callable[[str, PoppyHardwareInterface], None]

# One (list, listener) per open capture_backends() block (they may nest).
_captures: list[tuple[list[PoppyHardwareInterface], Listener | None]] = []


@contextmanager
def capture_backends(on_event: Listener | None = None) -> Iterator[list[PoppyHardwareInterface]]:
    """Collect every interface :func:`make_hardware_backend` creates inside the ``with`` block,
    and add ``on_event`` to its listeners before the robot moves
    (:meth:`~vfi_drake.robot.hardware.interface.PoppyHardwareInterface.notify` names the events).

    ``simulate`` (:mod:`vfi_drake.runs.closed_loop`) builds (and owns) the station, so this is
    how a caller reaches the robot it opened: to read the status after the run, to be sure it is
    shut down when the run failed before ``simulate``'s own ``finally`` was entered, or to act
    when the run reaches a state.
    """
    made: list[PoppyHardwareInterface] = []
    entry = (made, on_event)
    _captures.append(entry)
    try:
        yield made
    finally:
        _captures.remove(entry)


def check_rate(scenario: Scenario, config: HardwareConfig) -> None:
    """The interface must run at the scenario's control period: the controller and the step logger
    are periodic at ``time_step``, and a different servo rate would integrate q̇ over the wrong
    interval. Neither silently wins; a mismatch is a ``ConfigError``."""
    require(
        math.isclose(config.period_s, scenario.time_step, rel_tol=1e-9, abs_tol=1e-12),
        "hardware.control_rate_hz", config.control_rate_hz,
        f"must equal 1 / time_step = {1.0 / scenario.time_step:g} Hz (time_step = {scenario.time_step})",
    )


def open_bus(config: HardwareConfig, joint_names=POPPY_JOINTS):
    """The bus for ``config``: pypot's dummy robot in this process with ``dry_run``; the serial
    bus in its own driver process with ``bus_process`` (the default); else pypot's own sync
    threads in this process."""
    if config.dry_run or not config.bus_process:
        return PypotRobotBus(connect_poppy(config, joint_names), joint_names, config.shutdown_settle_s)
    return ProcessBus(config, joint_names)


def make_hardware_backend(scenario: Scenario, plant: MultibodyPlant) -> PoppyHardwareInterface:
    """The station's hardware backend: open the bus, build the interface with ``plant``'s joint
    limits, wait for a fresh reading of every joint, and (``move_to_initial``) bring the robot
    slowly to ``scenario.initial_positions`` so the controller starts where the simulation does.

    ``scenario.hardware`` configures it (``HardwareConfig()`` when ``None``); its rate must match
    ``scenario.time_step`` (:func:`check_rate`). Anything failing after the bus is opened shuts
    the robot down again (Ctrl-C during the move included) before the error propagates.
    """
    config = scenario.hardware if scenario.hardware is not None else HardwareConfig()
    require(isinstance(config, HardwareConfig), "hardware", config, "must be a HardwareConfig")
    check_rate(scenario, config)
    lower, upper = joint_limits(plant, POPPY_JOINTS)
    t0 = time.monotonic()
    bus = open_bus(config)
    try:
        hw = PoppyHardwareInterface(bus, POPPY_JOINTS, lower, upper, config)
    except BaseException:
        bus.close()
        raise
    hw.phase_times.update(connect_start=t0, connected=time.monotonic())
    try:
        for made, listener in _captures:
            made.append(hw)
            if listener is not None:
                hw.listeners.append(listener)
        m = wait_fresh(hw, config.fresh_timeout_s)
        if config.move_to_initial:
            q0 = inside_margin(hw, scenario.initial_q(), config.initial_tolerance_rad)
            path = (plan_startup_path(scenario, m.q, q0, hw.safe_lower, hw.safe_upper)
                    if config.check_initial_path else [q0])
            logger.info("Poppy hardware: moving to the initial positions (max %.3f rad at %.2f rad/s, %d segment(s))",
                        float(np.max(np.abs(q0 - m.q))), config.initial_speed_rad_s, len(path))
            hw.startup_path = path
            move_along(hw, path, config.initial_speed_rad_s, config.initial_tolerance_rad,
                       config.startup_bus_timeout_s)
        hw.phase_times["startup_done"] = time.monotonic()
        hw.notify("startup_done")
    except BaseException:
        hw.shutdown()
        raise
    return hw


__all__ = ["capture_backends", "check_rate", "make_hardware_backend", "new_contacts_along", "open_bus"]
