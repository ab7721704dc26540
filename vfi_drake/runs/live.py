"""The live session: a scenario's closed loop served in Meshcat, steered while it runs.

``vfi-drake live SCENARIO [--mode velocity|torque] [--record FILE.html]`` runs the one closed
loop (:func:`~vfi_drake.runs.closed_loop.build_closed_loop`) at real time until stopped, and
adds to its Meshcat page

- sliders for the task target (:func:`target_sliders`): the target distance of a
  ``point_to_plane`` task (the paper's cup-to-table distance, Sec. VI-B), x/y/z of a
  ``point_position`` task, one group per subtask of a ``multi`` task (both hands in the
  whole-body scene), with keyboard shortcuts;
- buttons with shortcuts (:data:`BUTTONS`): stop, reset to the start pose, QP ↔ CQP (the
  paper's comparison, Sec. VI, made live) and pause;
- a read-out fixed to the camera (:class:`Readout`): task error, the worst margin and its
  constraint, step time, solver status and fallbacks;

while the :class:`~vfi_drake.runs.drawing.ConstraintDrawer` colours every constraint by its
margin and the station paints penetrating bodies red.

From Python (a notebook), :func:`start_live` returns a :class:`LiveSession` holding the
initialised ``simulator`` and ``meshcat``: :meth:`LiveSession.advance` steps it by a bounded
time, :meth:`LiveSession.set_target` moves the target from code and :meth:`LiveSession.run`
serves it at real time until the page's Stop. Everything runs on the thread that made the
Meshcat instance: Drake's Meshcat may only be called from there.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.analysis import Simulator

from vfi_drake.robot.scenario import DIAGRAMS_DIR, Scenario, load_scenario
from vfi_drake.runs.closed_loop import build_closed_loop
from vfi_drake.runs.drawing import STATE_RGB, Readout

#: Button label → keyboard shortcut (JavaScript ``KeyboardEvent.code``).
STOP, RESET, TOGGLE, PAUSE = "Stop (Q)", "Reset pose (R)", "QP <-> CQP (C)", "Pause (Space)"
BUTTONS = {STOP: "KeyQ", RESET: "KeyR", TOGGLE: "KeyC", PAUSE: "Space"}
#: Slider shortcuts (decrement, increment): target distances, then point positions' x, y, z
#: (−y is the robot's forward).
DISTANCE_KEYS = [("ArrowDown", "ArrowUp"), ("PageDown", "PageUp")]
POSITION_KEYS = [[("KeyA", "KeyD"), ("KeyW", "KeyS"), ("KeyF", "KeyE")],
                 [("KeyJ", "KeyL"), ("KeyI", "KeyK"), ("KeyH", "KeyY")]]
#: How far a slider reaches beyond the start value and the target (m).
SLIDER_REACH = 0.12
#: The torque level's control period where a scenario written for velocities is run with
#: torques (the torque scenario files' 1 kHz, Sec. VI-C).
TORQUE_TIME_STEP = 0.001
#: The view of the robot and the table (world frame, m).
CAMERA_POSITION, CAMERA_TARGET = [0.55, -0.78, 0.42], [0.04, -0.18, 0.12]


@dataclass
class TargetSlider:
    """One Meshcat slider driving entry ``index`` of the task target ``x_d``."""

    name: str
    index: int
    lo: float
    hi: float
    step: float
    value: float
    keys: tuple[str, str] = ("", "")


def _subtasks(task_config) -> list:
    """The single tasks of ``task_config`` in the order of its stacked target (``multi``
    stacks its ``tasks``, ``priorities`` its ``levels``)."""
    kind = getattr(task_config, "kind", "")
    if kind in ("multi", "priorities"):
        parts = task_config.tasks if kind == "multi" else task_config.levels
        return [t for part in parts for t in _subtasks(part)]
    return [task_config]


def target_sliders(task_config, x_d: np.ndarray, x0: np.ndarray) -> list[TargetSlider]:
    """Sliders for every entry of the target ``x_d`` of the task written as ``task_config``
    (``x0``: the task's value at the start, so that the range covers both): a distance per
    ``point_to_plane``, x/y/z per ``point_position``, through ``multi`` and ``priorities``
    stacks; a task holding other kinds gets one plain slider per entry."""
    x_d, x0 = np.asarray(x_d, float).reshape(-1), np.asarray(x0, float).reshape(-1)
    sizes = {"point_to_plane": 1, "point_position": 3}
    subtasks = _subtasks(task_config)
    known = all(getattr(t, "kind", None) in sizes for t in subtasks)
    if not known or sum(sizes[t.kind] for t in subtasks) != x_d.size:
        return [_slider(f"target[{i}]", i, x_d[i], x0[i], 0.001) for i in range(x_d.size)]
    out, i, n_dist, n_pos = [], 0, 0, 0
    for t in subtasks:
        label = t.point.frame
        if t.kind == "point_to_plane":
            keys = DISTANCE_KEYS[n_dist] if n_dist < len(DISTANCE_KEYS) else ("", "")
            out.append(_slider(f"{label} distance (m)", i, x_d[i], x0[i], 0.001, keys))
            n_dist += 1
        else:
            keys = POSITION_KEYS[n_pos] if n_pos < len(POSITION_KEYS) else [("", "")] * 3
            out += [_slider(f"{label} {axis} (m)", i + k, x_d[i + k], x0[i + k], 0.005, keys[k])
                    for k, axis in enumerate("xyz")]
            n_pos += 1
        i += sizes[t.kind]
    return out


def _slider(name, index, target, start, step, keys=("", "")) -> TargetSlider:
    lo = np.floor((min(target, start) - SLIDER_REACH) / step) * step
    hi = np.ceil((max(target, start) + SLIDER_REACH) / step) * step
    return TargetSlider(name, index, float(lo), float(hi), step, float(target), tuple(keys))


def with_mode(scenario: Scenario, mode: str | None, source: str | Path | None = None) -> Scenario:
    """``scenario`` at the level ``mode`` (``None``: its own). A file ``<name>_torque.yaml`` next
    to ``source`` (the project's convention: ``cup_on_table_torque.yaml``) is the scenario's
    torque form, ``<name>.yaml`` that of ``<name>_torque.yaml``; without one the scenario is
    switched in place, at :data:`TORQUE_TIME_STEP` for torques."""
    if mode is None or mode == scenario.mode:
        return scenario
    if mode not in ("velocity", "torque"):
        raise ValueError(f"mode = {mode!r}: expected 'velocity' or 'torque'")
    if source is not None and Path(source).suffix in (".yaml", ".yml"):
        path = Path(source)
        stem = path.stem.removesuffix("_torque") if mode == "velocity" else f"{path.stem}_torque"
        sibling = path.with_name(stem + path.suffix)
        if sibling.exists() and sibling != path:
            other = load_scenario(sibling)
            if other.mode == mode:
                return other
    if mode == "torque":
        return scenario.replace(mode="torque", time_step=min(scenario.time_step, TORQUE_TIME_STEP),
                                plant_joint_limits=False)
    return scenario.replace(mode="velocity")


class LiveSession:
    """A scenario's closed loop in Meshcat with sliders, buttons and a read-out (module
    docstring). Build it with :func:`start_live`."""

    def __init__(self, scenario: Scenario, meshcat: Meshcat | None = None, *, record: Path | None = None,
                 readout: bool = True) -> None:
        scenario = scenario.replace(visualization=dataclasses.replace(scenario.visualization, draw_primitives=True))
        self.scenario = scenario
        if meshcat is None:
            meshcat = Meshcat(MeshcatParams(host="localhost"))
        self.meshcat = meshcat
        meshcat.SetCameraPose(CAMERA_POSITION, CAMERA_TARGET)
        meshcat.SetProperty("/Axes", "visible", False)
        self.loop = build_closed_loop(scenario, meshcat)
        self.controller, self.drawer = self.loop.controller, self.loop.drawer
        self.simulator = Simulator(self.loop.diagram)
        self.record = Path(record) if record is not None else None
        if self.record is not None:
            self.loop.station.visualizer.StartRecording()
            for system in (self.loop.station.painter, self.drawer):
                if system is not None:
                    system.set_recording(True)
        self.simulator.Initialize()
        self.paused = self.stopped = False
        self.fallbacks = 0
        self._step_times: list[float] = []
        self._latest = None
        self._consume_log()
        x0 = np.asarray(self.controller.task_target) + (np.asarray(self._latest.task_error)
                                                        if self._latest is not None else 0.0)
        self.sliders = target_sliders(scenario.controller.task, self.controller.task_target, x0)
        self._slider_seen = {}
        for s in self.sliders:
            self._slider_seen[s.name] = meshcat.AddSlider(s.name, s.lo, s.hi, s.step, s.value, *s.keys)
        # Known task kinds are distances and positions (m); others are shown without a unit.
        self._task_in_metres = not any(s.name.startswith("target[") for s in self.sliders)
        self._clicks = {}
        for name, key in BUTTONS.items():
            meshcat.AddButton(name, key)
            self._clicks[name] = 0
        self.readout = Readout(meshcat) if readout else None
        self._readout_time = -np.inf
        self._refresh_readout()

    # ------------------------------------------------------------------ what it shows

    @property
    def url(self) -> str:
        return self.meshcat.web_url()

    @property
    def time(self) -> float:
        return self.simulator.get_context().get_time()

    @property
    def constrained(self) -> bool:
        return bool(self.controller.constrained)

    def positions(self) -> np.ndarray:
        """The robot's joint positions now (POPPY_JOINTS order)."""
        station = self.loop.station
        x = station.GetOutputPort("state").Eval(station.GetMyContextFromRoot(self.simulator.get_context()))
        return np.array(x[: len(x) // 2])

    def readings(self) -> dict:
        """The read-out's values: time, QP/CQP, pause, ``‖x̃‖``, the worst margin (the drawer's
        :class:`~vfi_drake.runs.drawing.MarginReading`), the mean step time over the latest
        stretch, solver status and the fallback steps so far."""
        d = self._latest
        return {
            "t": self.time,
            "controller": "CQP" if self.constrained else "QP",
            "paused": self.paused,
            "task_error": float(np.linalg.norm(d.task_error)) if d is not None and len(d.task_error) else float("nan"),
            "worst": self.drawer.worst(),
            "step_time_s": float(np.mean(self._step_times)) if self._step_times else float("nan"),
            "solver_status": d.solver_status if d is not None else "",
            "fallbacks": self.fallbacks,
        }

    def readout_lines(self) -> list[tuple[str, tuple[float, float, float]]]:
        r = self.readings()
        white, grey = (0.94, 0.94, 0.96), (0.65, 0.67, 0.72)
        state = ("  PAUSED" if r["paused"] else "") + ("  STOPPED" if self.stopped else "")
        lines = [(f"{self.scenario.name} · {self.scenario.mode} · {r['controller']}  t = {r['t']:6.2f} s{state}", white),
                 (f"task error  {1e3 * r['task_error']:7.1f} mm" if self._task_in_metres
                  else f"task error  {r['task_error']:.4g}", white)]
        w = r["worst"]
        if w is not None:
            unit = "mm" if w.unit == "m" else "mrad"
            where = f"  ({w.closest})" if w.closest else (f"  ({w.entry})" if w.entry != w.constraint else "")
            lines.append((f"worst margin  {w.constraint} {1e3 * w.value:7.1f} {unit}{where}", STATE_RGB[w.state]))
        lines.append((f"step {1e3 * r['step_time_s']:5.2f} ms   solver {r['solver_status'] or '-'}   "
                      f"fallbacks {r['fallbacks']}", white))
        lines.append(("Q stop  R reset  C QP/CQP  Space pause  arrows/WASD/EF: target", grey))
        return lines

    #: Simulated time between read-out redraws while running (a redraw sends a new texture).
    READOUT_PERIOD = 0.2

    def _refresh_readout(self, force: bool = True) -> None:
        if self.readout is None or (not force and self.time - self._readout_time < self.READOUT_PERIOD):
            return
        self._readout_time = self.time
        self.readout.show(self.readout_lines())

    def _consume_log(self) -> None:
        """Count fallbacks and step times of the steps logged since the last call; keep only
        the latest steps (a live session runs for as long as it is left open)."""
        rows = self.loop.logger.rows
        if not rows:
            return
        diags = [r[4] for r in rows]
        self.fallbacks += sum(1 for d in diags if d.fallback)
        self._step_times = [d.step_time_s for d in diags]
        self._latest = diags[-1]
        rows.clear()

    # ------------------------------------------------------------------ what it does

    def set_target(self, target) -> None:
        """Move the task target (``controller.task_target``'s layout) and its sliders."""
        self._apply("target", np.asarray(target, float).reshape(-1).copy())

    def set_constrained(self, constrained: bool) -> None:
        """CQP (True) or the paper's QP baseline (False)."""
        self._apply("constrained", bool(constrained))

    def reset(self) -> None:
        """Put the robot back at the scenario's start pose, at rest (time runs on)."""
        self._apply("reset", None)

    def pause(self, paused: bool = True) -> None:
        self._apply("pause", bool(paused))

    def stop(self) -> None:
        """End the session: stepping stops and the recording, if any, is written."""
        self._apply("stop", None)
        self.close()

    def _apply(self, what: str, value) -> None:
        if what == "target":
            self.controller.set_task_target(value)
            for s in self.sliders:
                self.meshcat.SetSliderValue(s.name, float(value[s.index]))
                self._slider_seen[s.name] = self.meshcat.GetSliderValue(s.name)
        elif what == "constrained":
            self.controller.set_constrained(value)
        elif what == "reset":
            context = self.simulator.get_mutable_context()
            self.loop.diagram.SetDefaultContext(context)
            self.simulator.Initialize()
            self._consume_log()
        elif what == "pause":
            self.paused = value
        elif what == "stop":
            self.stopped = True
        self._refresh_readout()

    def poll(self) -> None:
        """Apply what the page asked since the last poll: button clicks (and their shortcuts)
        and moved sliders."""
        for name in BUTTONS:
            clicks = self.meshcat.GetButtonClicks(name)
            for _ in range(clicks - self._clicks[name]):
                if name == STOP:
                    self._apply("stop", None)
                elif name == RESET:
                    self._apply("reset", None)
                elif name == TOGGLE:
                    self._apply("constrained", not self.constrained)
                elif name == PAUSE:
                    self._apply("pause", not self.paused)
            self._clicks[name] = clicks
        moved = False
        target = np.array(self.controller.task_target, float)
        for s in self.sliders:
            value = self.meshcat.GetSliderValue(s.name)
            if value != self._slider_seen[s.name]:
                target[s.index] = value
                self._slider_seen[s.name] = value
                moved = True
        if moved:
            self.controller.set_task_target(target)

    @property
    def chunk(self) -> float:
        """Simulated time between polls: a control period, or the publish period if longer."""
        return max(self.scenario.time_step, self.scenario.visualization.publish_period)

    def advance(self, seconds: float, realtime_rate: float = 0.0) -> float:
        """Run for ``seconds`` of simulated time (less if paused or stopped on the way),
        polling the page every :attr:`chunk`; ``realtime_rate`` 0 runs as fast as it can.
        Returns the simulated time advanced."""
        if not np.isfinite(seconds) or seconds < 0:
            raise ValueError(f"seconds = {seconds!r}: must be finite and >= 0")
        # Set only on a change: setting it restarts the simulator's pacing from the current time.
        if self.simulator.get_target_realtime_rate() != realtime_rate:
            self.simulator.set_target_realtime_rate(realtime_rate)
        start = self.time
        end = start + seconds
        while not self.stopped:
            self.poll()
            if self.stopped or self.paused or self.time >= end - 1e-12:
                break
            self.simulator.AdvanceTo(min(self.time + self.chunk, end))
            self._consume_log()
            self._refresh_readout(force=False)
        self._refresh_readout()
        return self.time - start

    def run(self, until: float | None = None, realtime_rate: float = 1.0, idle_period: float = 0.05) -> None:
        """Run at ``realtime_rate`` until stopped (or until simulated time ``until``); while
        paused, keep serving the page and polling it every ``idle_period`` wall seconds."""
        while not self.stopped and (until is None or self.time < until - 1e-12):
            if self.paused:
                self.poll()
                time.sleep(idle_period)
                continue
            self.advance(self.chunk if until is None else min(self.chunk, until - self.time), realtime_rate)

    def close(self) -> None:
        """Write the recording (``record``), once."""
        if self.record is None:
            return
        visualizer = self.loop.station.visualizer
        visualizer.StopRecording()
        visualizer.PublishRecording()
        self.record.parent.mkdir(parents=True, exist_ok=True)
        self.record.write_text(self.meshcat.StaticHtml())
        self.record = None


def start_live(scenario: Scenario | str | Path, meshcat: Meshcat | None = None, *, mode: str | None = None,
               record: Path | str | None = None, readout: bool = True) -> LiveSession:
    """The live session of ``scenario`` (a :class:`Scenario`, a YAML file or a name in
    ``diagrams/``) at ``mode`` (``velocity``/``torque``; default the scenario's), initialised
    and ready to step; ``record`` names a standalone HTML file written at :meth:`LiveSession.stop`."""
    source = None
    if not isinstance(scenario, Scenario):
        source = Path(scenario)
        if not source.exists() and not source.suffix:
            source = DIAGRAMS_DIR / f"{scenario}.yaml"
        scenario = load_scenario(scenario)
    return LiveSession(with_mode(scenario, mode, source), meshcat, record=Path(record) if record else None,
                       readout=readout)


def main(args) -> int:
    """``vfi-drake live``: serve the session at real time until Stop (Q), Ctrl-C or the
    simulated time ``--until``."""
    session = start_live(args.scenario, mode=args.mode, record=args.record)
    print(f"vfi-drake live: {session.scenario.name} ({session.scenario.mode}) at {session.url}", file=sys.stderr)
    print("  sliders: " + ", ".join(s.name for s in session.sliders), file=sys.stderr)
    print("  keys: Q stop, R reset pose, C QP <-> CQP, Space pause", file=sys.stderr)
    try:
        session.run(until=getattr(args, "until", None))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
    finally:
        record = session.record
        session.close()
        if record is not None:
            print(f"wrote {record}", file=sys.stderr)
    return 0


__all__ = ["LiveSession", "TargetSlider", "start_live", "target_sliders", "with_mode", "main",
           "BUTTONS", "STOP", "RESET", "TOGGLE", "PAUSE"]
