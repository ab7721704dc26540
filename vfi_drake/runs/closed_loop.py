"""The one closed loop: a scenario's station, its controller on its own controller plant, a step
logger and (optionally) Meshcat drawings, run for the scenario's duration (paper Sec. VI).

:func:`build_closed_loop` wires it, :func:`run_closed_loop` runs it (recording Meshcat if asked)
and :func:`simulate` returns the :class:`RunLog`; :mod:`vfi_drake.runs.referee` scores a log
independently of what the controller enforced.
"""

from __future__ import annotations

import dataclasses
import gc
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

from vfi_drake.control.diagnostics import VfiDiagnostics
from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.robot.scenario import Scenario
from vfi_drake.robot.scene import make_controller, make_controller_plant
from vfi_drake.robot.station import MakePoppyStation
from vfi_drake.runs.drawing import ConstraintDrawer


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
        # A vector port's Eval returns a fresh array (a copy of the value); an abstract port's
        # EvalAbstract().get_value() is the object Eval returns, without Eval's type dispatch
        # (~1.5 µs a port a step).
        diag: VfiDiagnostics = self.diagnostics.EvalAbstract(context).get_value()
        self.rows.append((
            context.get_time(),
            self.state.Eval(context),
            self.command.Eval(context),
            list(self.collisions.EvalAbstract(context).get_value()),
            diag,
        ))


@dataclass
class RowLog:
    """The controller's rows over a run in long format: one entry per (step, row)."""

    step: np.ndarray
    name: list[str]
    measure: np.ndarray
    limit: np.ndarray
    slack: np.ndarray

    def of(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """The steps at which row ``name`` existed and its measure there."""
        sel = np.array([n == name for n in self.name], dtype=bool)
        return self.step[sel], self.measure[sel]

    @property
    def names(self) -> list[str]:
        """Every row name that occurred, in order of first appearance."""
        return list(dict.fromkeys(self.name))


@dataclass
class RunLog:
    """Per-step arrays of one run (N steps); ``rows`` holds every row of every step."""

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
    rows: RowLog
    wall_time_s: float
    lemma1: dict[str, bool] = field(default_factory=dict)
    #: The process's CPU time over the same window as ``wall_time_s`` (NaN if not measured).
    cpu_time_s: float = float("nan")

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
    #: The process's CPU time of the last :func:`run_closed_loop` window (its wall time's peer).
    cpu_time_s: float = float("nan")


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
        drawer = builder.AddSystem(ConstraintDrawer(meshcat, station.visualizer, scenario))
        builder.Connect(station.GetOutputPort("state"), drawer.get_input_port(0))
        builder.Connect(controller.GetOutputPort("diagnostics"), drawer.GetInputPort("diagnostics"))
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
    # Every object alive now (models, contexts, the caller's own) moved out of the collector's
    # reach for the run: a full collection then walks only what the run creates (the logged
    # steps), not the whole heap, ~0.1 s each inside a long run. A caller that froze its own
    # heap (the campaign's workers) keeps it frozen.
    own_freeze = gc.get_freeze_count() == 0
    if own_freeze:
        gc.collect()
        gc.freeze()
    start, cpu = time.perf_counter(), time.process_time()
    chunks = 20
    try:
        for i in range(1, chunks + 1):
            simulator.AdvanceTo(scenario.duration * i / chunks)
            if progress is not None:
                progress(i / chunks)
    finally:
        if own_freeze:
            gc.unfreeze()
        if loop.station.hardware_interface is not None:
            loop.station.hardware_interface.shutdown()
    wall = time.perf_counter() - start
    loop.cpu_time_s = time.process_time() - cpu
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
    return to_log(scenario, loop.logger.rows, wall, loop.controller, cpu=loop.cpu_time_s)


def to_log(scenario: Scenario, rows: list[tuple], wall: float, controller, cpu: float = float("nan")) -> RunLog:
    n = len(POPPY_JOINTS)
    t = np.array([r[0] for r in rows])
    x = np.array([r[1] for r in rows])
    diags: list[VfiDiagnostics] = [r[4] for r in rows]
    steps, names, measure, limit, slack = [], [], [], [], []
    for i, d in enumerate(diags):
        k = len(d.row_names)
        if k and len(d.row_measure) == k:
            steps.append(np.full(k, i))
            names += list(d.row_names)
            measure.append(np.asarray(d.row_measure, float))
            limit.append(np.asarray(d.row_limit, float) if len(d.row_limit) == k else np.full(k, np.nan))
            slack.append(np.asarray(d.row_slack, float) if len(d.row_slack) == k else np.full(k, np.nan))
    cat = (lambda xs, dtype=float: np.concatenate(xs).astype(dtype) if xs else np.zeros(0, dtype))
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
        rows=RowLog(cat(steps, int), names, cat(measure), cat(limit), cat(slack)),
        wall_time_s=wall,
        lemma1=dict(controller.lemma1_at_start or {}),
        cpu_time_s=cpu,
    )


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
    "RowLog",
    "RunLog",
    "ClosedLoop",
    "build_closed_loop",
    "simulate",
    "run_closed_loop",
    "to_log",
    "progress_printer",
    "variant",
]
