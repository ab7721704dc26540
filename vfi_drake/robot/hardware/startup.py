"""Bringing the robot up for a run: the station's hardware backend.

:func:`make_hardware_backend` is the station's backend for ``MakePoppyStation(..., hardware=True)``:
it connects, checks the rate against the scenario's ``time_step`` (:func:`check_rate`) and moves
the robot slowly to the scenario's initial positions before the controller starts, after checking
that the straight joint-space path there makes no new contact (:func:`new_contacts_along`, on the
scene of :func:`vfi_drake.robot.scene.build_scene_model`). :func:`capture_backends` lets a caller
reach the interfaces built this way.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.core.config import require
from vfi_drake.robot.hardware.config import HardwareConfig
from vfi_drake.robot.hardware.interface import PoppyHardwareInterface
from vfi_drake.robot.hardware.link import connect_poppy
from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.robot.scenario import Scenario
from vfi_drake.robot.scene import build_scene_model

logger = logging.getLogger(__name__)

# One list per open capture_backends() block (they may nest); make_hardware_backend appends to each.
_capture_lists: list[list[PoppyHardwareInterface]] = []


@contextmanager
def capture_backends() -> Iterator[list[PoppyHardwareInterface]]:
    """Collect every interface :func:`make_hardware_backend` creates inside the ``with`` block.

    ``simulate`` (:mod:`vfi_drake.runs.closed_loop`) builds (and owns) the station, so this is
    how a caller reaches the robot it opened: to read the status after the run, or to be sure it
    is shut down when the run failed before ``simulate``'s own ``finally`` was entered.
    """
    made: list[PoppyHardwareInterface] = []
    _capture_lists.append(made)
    try:
        yield made
    finally:
        _capture_lists.remove(made)


def check_rate(scenario: Scenario, config: HardwareConfig) -> None:
    """The interface must run at the scenario's control period: the controller and the step logger
    are periodic at ``time_step``, and a different servo rate would integrate q̇ over the wrong
    interval. Neither silently wins; a mismatch is a ``ConfigError``."""
    require(
        math.isclose(config.period_s, scenario.time_step, rel_tol=1e-9, abs_tol=1e-12),
        "hardware.control_rate_hz", config.control_rate_hz,
        f"must equal 1 / time_step = {1.0 / scenario.time_step:g} Hz (time_step = {scenario.time_step})",
    )


def new_contacts_along(scenario: Scenario, q_from: np.ndarray, q_to: np.ndarray,
                       max_step_rad: float = 0.02) -> list[tuple[float, str, str]]:
    """Contacts (SceneGraph point-pair penetration) on the straight line ``q_from → q_to`` that are
    not already present at ``q_from``: ``[(fraction along the line, body A, body B), ...]``."""
    scene = build_scene_model(scenario)
    inspector = scene.scene_graph.model_inspector()

    def name(gid) -> str:
        body = scene.plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
        return body.name() if body is not None else inspector.GetName(gid)

    def contacts(q: np.ndarray) -> set[tuple[str, str]]:
        scene.set_positions(q)
        return {tuple(sorted((name(p.id_A), name(p.id_B)))) for p in scene.query_object().ComputePointPairPenetration()}

    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    already = contacts(q_from)
    samples = max(2, int(np.ceil(np.max(np.abs(q_to - q_from)) / max_step_rad)) + 1)
    found = []
    for s in np.linspace(0.0, 1.0, samples)[1:]:
        for a, b in sorted(contacts(q_from + s * (q_to - q_from)) - already):
            found.append((float(s), a, b))
    return found


def make_hardware_backend(scenario: Scenario, plant: MultibodyPlant) -> PoppyHardwareInterface:
    """The station's hardware backend: connect the robot (pypot dummy IO with ``dry_run``), build
    the interface with ``plant``'s joint limits, and (``move_to_initial``) bring the robot slowly
    to ``scenario.initial_positions`` so the controller starts where the simulation does.

    ``scenario.hardware`` configures it (``HardwareConfig()`` when ``None``); its rate must match
    ``scenario.time_step`` (:func:`check_rate`). Anything failing after the robot is opened shuts
    it down again (Ctrl-C during the move included) before the error propagates.
    """
    config = scenario.hardware if scenario.hardware is not None else HardwareConfig()
    require(isinstance(config, HardwareConfig), "hardware", config, "must be a HardwareConfig")
    check_rate(scenario, config)
    lower, upper = joint_limits(plant, POPPY_JOINTS)
    robot = connect_poppy(config, POPPY_JOINTS)
    try:
        hw = PoppyHardwareInterface(robot, POPPY_JOINTS, lower, upper, config)
    except BaseException:
        robot.close()
        raise
    try:
        for made in _capture_lists:
            made.append(hw)
        if config.move_to_initial:
            q0 = scenario.initial_q()
            q_now, _ = hw.measure()
            if config.check_initial_path:
                hits = new_contacts_along(scenario, q_now, q0)
                if hits:
                    s, a, b = hits[0]
                    raise RuntimeError(
                        f"start-up move refused: the straight joint path to initial_positions puts {a} and {b} "
                        f"in contact at {100 * s:.0f}% of the way ({len(hits)} contact sample(s)). Move the robot "
                        f"(compliant) closer to the start pose by hand, or set hardware.check_initial_path: false.")
            logger.info("Poppy hardware: moving to the initial positions (max %.3f rad at %.2f rad/s)",
                        float(np.max(np.abs(q0 - q_now))), config.initial_speed_rad_s)
            hw.move_to(q0, config.initial_speed_rad_s, config.initial_tolerance_rad)
    except BaseException:
        hw.shutdown()
        raise
    return hw


__all__ = ["capture_backends", "check_rate", "make_hardware_backend", "new_contacts_along"]
