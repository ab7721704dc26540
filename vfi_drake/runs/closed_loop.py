"""Closed-loop runs of a scenario and the referee that scores them (paper Sec. VI).

:func:`build_closed_loop` wires the station, a controller on its own controller plant, a step
logger and (optionally) Meshcat. :func:`simulate` runs it and returns a :class:`RunLog`;
:func:`referee` scores a log *independently of what the controller enforced*: the primitive
distances of the scenario's constraints are recomputed from the logged joint positions, and
SceneGraph's penetration query, evaluated at every step, counts collisions.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from vfi_drake.constraints.base import (
    ConeConstraint,
    ConeConstraintConfig,
    PairData,
    PlaneConstraintConfig,
    TorsoArmConstraint,
    TorsoArmConstraintConfig,
)
from vfi_drake.control.controllers import VfiDiagnostics, make_controller
from vfi_drake.core.distances import DistanceBatch
from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.robot.scenario import Scenario
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.robot.station import MakePoppyStation

TOLERANCE_M = 1e-3
TOLERANCE_RAD = 1e-3
TASK_TOLERANCE_M = 5e-3


class StepLogger(LeafSystem):
    """Records state, command, collisions and the controller's diagnostics once per control step."""

    def __init__(self, nx: int, nu: int, period: float) -> None:
        super().__init__()
        self.state = self.DeclareVectorInputPort("state", nx)
        self.command = self.DeclareVectorInputPort("command", nu)
        self.collisions = self.DeclareAbstractInputPort("collisions", AbstractValue.Make([]))
        self.diagnostics = self.DeclareAbstractInputPort("diagnostics", AbstractValue.Make(VfiDiagnostics()))
        self.rows: list[tuple] = []
        self.DeclarePeriodicPublishEvent(period, 0.0, self._log)

    def _log(self, context) -> None:
        diag: VfiDiagnostics = self.diagnostics.Eval(context)
        self.rows.append((
            context.get_time(),
            np.array(self.state.Eval(context)),
            np.array(self.command.Eval(context)),
            list(self.collisions.Eval(context)),
            diag,
        ))


@dataclass
class RunLog:
    """Per-step arrays of one run (N steps)."""

    scenario: Scenario
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    command: np.ndarray
    u: np.ndarray
    task_error: np.ndarray
    status: np.ndarray
    fallback: np.ndarray
    solve_time_s: np.ndarray
    step_time_s: np.ndarray
    collisions: list[list]
    row_names: list[str]
    row_measure: np.ndarray
    wall_time_s: float
    lemma1: dict[str, bool] = field(default_factory=dict)

    @property
    def qdd(self) -> np.ndarray:
        """Joint accelerations by finite differences of the logged velocities."""
        if len(self.t) < 2:
            return np.zeros_like(self.v)
        return np.gradient(self.v, self.t, axis=0)


@dataclass
class ClosedLoop:
    diagram: object
    station: object
    controller: object
    logger: StepLogger
    drawer: object | None
    meshcat: Meshcat | None


def build_closed_loop(scenario: Scenario, meshcat: Meshcat | None = None, hardware: bool = False) -> ClosedLoop:
    """Station + controller (+ Meshcat drawings) for ``scenario``, ready to simulate."""
    station = MakePoppyStation(scenario, meshcat, hardware=hardware)
    plant = make_controller_plant(scenario)
    controller = make_controller(scenario.mode, plant, scenario.controller, scenario.controlled_joints, scenario)
    builder = DiagramBuilder()
    builder.AddSystem(station)
    builder.AddSystem(controller)
    builder.Connect(station.GetOutputPort("state"), controller.GetInputPort("state"))
    builder.Connect(controller.GetOutputPort("command"), station.GetInputPort("command"))
    n = len(POPPY_JOINTS)
    logger = builder.AddSystem(StepLogger(2 * n, controller.GetOutputPort("command").size(), scenario.time_step))
    builder.Connect(station.GetOutputPort("state"), logger.state)
    builder.Connect(controller.GetOutputPort("command"), logger.command)
    builder.Connect(station.GetOutputPort("collisions"), logger.collisions)
    builder.Connect(controller.GetOutputPort("diagnostics"), logger.diagnostics)
    drawer = None
    if meshcat is not None and scenario.visualization.draw_primitives:
        from vfi_drake.runs.drawing import PrimitiveDrawer

        drawer = builder.AddSystem(PrimitiveDrawer(meshcat, station.visualizer, make_controller_plant(scenario), scenario))
        builder.Connect(station.GetOutputPort("state"), drawer.get_input_port(0))
    diagram = builder.Build()
    return ClosedLoop(diagram, station, controller, logger, drawer, meshcat)


def run_closed_loop(scenario: Scenario, *, meshcat: Meshcat | None = None, html: Path | None = None,
                    progress: Callable[[float], None] | None = None, realtime_rate: float = 0.0,
                    hardware: bool = False, initial_velocity: np.ndarray | None = None) -> tuple[ClosedLoop, float]:
    """Build and run ``scenario`` for its duration; return the loop and the wall time (s).

    ``html`` records Meshcat to a standalone file; ``initial_velocity`` (15 joint velocities)
    starts a torque-mode plant moving.
    """
    if html is not None and meshcat is None:
        meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
        # Frame the robot and the table (the default camera is set for much larger scenes).
        meshcat.SetCameraPose([0.75, -0.95, 0.55], [0.05, -0.2, 0.1])
        meshcat.SetProperty("/Axes", "visible", False)
    loop = build_closed_loop(scenario, meshcat, hardware=hardware)
    simulator = Simulator(loop.diagram)
    simulator.set_target_realtime_rate(realtime_rate)
    if initial_velocity is not None and np.any(initial_velocity):
        plant = loop.station.GetSubsystemByName("plant")
        plant.SetVelocities(plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), initial_velocity)
    recording = html is not None and loop.station.visualizer is not None
    if recording:
        loop.station.visualizer.StartRecording()
        for system in (loop.station.painter, loop.drawer):
            if system is not None:
                system.set_recording(True)
    simulator.Initialize()
    start = time.perf_counter()
    chunks = 20
    try:
        for i in range(1, chunks + 1):
            simulator.AdvanceTo(scenario.duration * i / chunks)
            if progress is not None:
                progress(i / chunks)
    finally:
        if loop.station.hardware_interface is not None:
            loop.station.hardware_interface.shutdown()
    wall = time.perf_counter() - start
    if recording:
        loop.station.visualizer.StopRecording()
        loop.station.visualizer.PublishRecording()
        Path(html).write_text(meshcat.StaticHtml())
    return loop, wall


def simulate(scenario: Scenario, *, meshcat: Meshcat | None = None, html: Path | None = None,
             progress: Callable[[float], None] | None = None, realtime_rate: float = 0.0,
             hardware: bool = False) -> RunLog:
    """Run ``scenario`` for its duration and return its log (see :func:`run_closed_loop`)."""
    loop, wall = run_closed_loop(scenario, meshcat=meshcat, html=html, progress=progress,
                                 realtime_rate=realtime_rate, hardware=hardware)
    return _to_log(scenario, loop.logger.rows, wall, loop.controller)


def _to_log(scenario: Scenario, rows: list[tuple], wall: float, controller) -> RunLog:
    n = len(POPPY_JOINTS)
    t = np.array([r[0] for r in rows])
    x = np.array([r[1] for r in rows])
    diags: list[VfiDiagnostics] = [r[4] for r in rows]
    names = next((d.row_names for d in diags if d.row_names), [])
    measure = np.full((len(rows), len(names)), np.nan)
    for i, d in enumerate(diags):
        if d.row_names == names and len(d.row_measure) == len(names):
            measure[i] = d.row_measure
    return RunLog(
        scenario=scenario,
        t=t,
        q=x[:, :n],
        v=x[:, n:],
        command=np.array([r[2] for r in rows]),
        u=np.array([np.asarray(d.u) if len(d.u) else np.zeros(len(scenario.controlled_joints)) for d in diags]),
        task_error=np.array([float(np.linalg.norm(d.task_error)) if len(d.task_error) else np.nan for d in diags]),
        status=np.array([d.status for d in diags]),
        fallback=np.array([d.fallback for d in diags]),
        solve_time_s=np.array([d.solve_time_s for d in diags]),
        step_time_s=np.array([d.step_time_s for d in diags]),
        collisions=[r[3] for r in rows],
        row_names=names,
        row_measure=measure,
        wall_time_s=wall,
        lemma1=dict(getattr(controller, "_lemma1", None) or {}),
    )


@dataclass
class RefereeTrace:
    """Per-step referee measurements (metres / radians)."""

    cup_angle: np.ndarray
    plane_distance: np.ndarray  # (N, planes)
    torso_arm_distance: np.ndarray
    joint_violation: np.ndarray  # (N, joints) ≥ 0
    collisions: np.ndarray  # penetrating pairs per step


def referee_trace(scenario: Scenario, log: RunLog) -> RefereeTrace:
    """Recompute every constraint's distance from the logged positions, whatever was enforced."""
    plant = make_controller_plant(scenario)
    ctx = plant.CreateDefaultContext()
    cons = scenario.controller.constraints
    cone_cfg = next((c for c in cons if isinstance(c, ConeConstraintConfig)), ConeConstraintConfig())
    cone = cone_cfg.build(plant)
    planes = [c.build(plant) for c in cons if isinstance(c, PlaneConstraintConfig)]
    ta_cfg = next((c for c in cons if isinstance(c, TorsoArmConstraintConfig)), TorsoArmConstraintConfig())
    torso_arm: TorsoArmConstraint = ta_cfg.build(plant)
    pairs = list(cone.pairs()) + [p for pl in planes for p in pl.pairs()] + list(torso_arm.pairs())
    batch = DistanceBatch(plant, pairs)
    N = len(log.t)
    cup = np.zeros(N)
    plane_d = np.zeros((N, len(planes)))
    ta = np.zeros(N)
    nplanes = len(planes)
    for i in range(N):
        plant.SetPositions(ctx, log.q[i])
        ev = batch.evaluate(ctx)
        cup[i] = float(np.arccos(np.clip(1.0 - ev.values[0] / 2.0, -1.0, 1.0)))
        plane_d[i] = ev.values[1:1 + nplanes]
        sl = slice(1 + nplanes, 4 + nplanes)
        data = PairData(ev.values[sl], ev.jacobians[sl], ev.biases[sl], ev.xa[sl], ev.xb[sl])
        ta[i] = np.sqrt(max(float(data.values[torso_arm.select(data)]), 0.0))
    lo, hi = joint_limits(plant, scenario.controlled_joints)
    idx = [POPPY_JOINTS.index(j) for j in scenario.controlled_joints]
    qj = log.q[:, idx]
    violation = np.maximum(0.0, np.maximum(qj - hi, lo - qj))
    collisions = np.array([len(c) for c in log.collisions])
    return RefereeTrace(cup, plane_d, ta, violation, collisions)


def summarize(scenario: Scenario, log: RunLog, trace: RefereeTrace | None = None) -> dict:
    """The ``summary.json`` entry of one run (issue #5's keys)."""
    trace = trace or referee_trace(scenario, log)
    cons = scenario.controller.constraints
    cone = next((c for c in cons if isinstance(c, ConeConstraintConfig)), ConeConstraintConfig())
    planes = [c for c in cons if isinstance(c, PlaneConstraintConfig)]
    ta = next((c for c in cons if isinstance(c, TorsoArmConstraintConfig)), TorsoArmConstraintConfig())
    d_pi_safe = min((p.d_safe for p in planes), default=0.0)
    out = {
        "final_task_error_m": float(log.task_error[-1]),
        "max_cup_angle_rad": float(np.max(trace.cup_angle)),
        "min_plane_distance_m": float(np.min(trace.plane_distance)) if planes else None,
        "min_torso_arm_distance_m": float(np.min(trace.torso_arm_distance)),
        "max_joint_limit_violation_rad": float(np.max(trace.joint_violation)),
        "scenegraph_collisions": int(np.count_nonzero(trace.collisions)),
        "colliding_bodies": sorted({f"{p.body_a}–{p.body_b}" for c in log.collisions for p in c}),
        "qp_failures": int(np.count_nonzero(log.fallback)),
        "steps": int(len(log.t)),
        "control_period_s": float(scenario.time_step),
        "step_time_us_median": float(np.median(log.step_time_s) * 1e6),
        "solve_time_us_median": float(np.median(log.solve_time_s) * 1e6),
        "wall_time_s": float(log.wall_time_s),
        "realtime_factor": float(scenario.duration / log.wall_time_s) if log.wall_time_s > 0 else None,
        "final_joint_speed_rad_s": float(np.linalg.norm(log.v[-1])),
        "lemma1_holds_at_start": all(log.lemma1.values()) if log.lemma1 else None,
    }
    out["constraints_respected"] = bool(
        out["max_cup_angle_rad"] <= cone.phi_safe + TOLERANCE_RAD
        and (not planes or out["min_plane_distance_m"] >= d_pi_safe - TOLERANCE_M)
        and out["min_torso_arm_distance_m"] >= ta.d_safe - TOLERANCE_M
        and out["max_joint_limit_violation_rad"] <= TOLERANCE_RAD
        and out["scenegraph_collisions"] == 0
    )
    out["task_reached"] = bool(out["final_task_error_m"] <= TASK_TOLERANCE_M)
    return out


def progress_printer(label: str, stream=sys.stderr) -> Callable[[float], None]:
    """A one-line progress bar for ``simulate``."""
    start = time.perf_counter()

    def show(fraction: float) -> None:
        bar = "#" * int(30 * fraction)
        stream.write(f"\r{label:14s} [{bar:30s}] {100 * fraction:5.1f}%  {time.perf_counter() - start:6.1f} s")
        if fraction >= 1.0:
            stream.write("\n")
        stream.flush()

    return show


def variant(scenario: Scenario, constrained: bool) -> Scenario:
    """The same scenario as the paper's QP (``constrained=False``) or CQP."""
    return dataclasses.replace(scenario, controller=dataclasses.replace(scenario.controller, constrained=constrained))


__all__ = [
    "StepLogger",
    "RunLog",
    "RefereeTrace",
    "ClosedLoop",
    "build_closed_loop",
    "simulate",
    "run_closed_loop",
    "referee_trace",
    "summarize",
    "progress_printer",
    "variant",
]
