"""Real-time factor (simulated seconds / wall seconds) of the paper's experiments, with issue 16's
simulation goal.

Torque mode (cup_on_table_torque.yaml, 1 kHz control, discrete MultibodyPlant) and velocity
mode (cup_on_table.yaml, 50 Hz, kinematic), both through vfi_drake.runs.closed_loop.simulate, for
each requested QP backend. Goal: the torque experiment ≥ 5× real time with the fastest backend.
``--repeat N`` measures N times and judges the goal on the quietest repetition (the fastest
velocity run, a fixed workload); ``--json PATH`` writes every repetition with its load averages.
Each scenario and solver first runs once untimed (``--no-warm-up`` skips it), so that a process's
one-time costs (numba kernels compiled at the first step that needs them) stay out of the figures.

Each torque run is also replayed without its controller (``station_replay``): the station
driven by the run's logged torques (a C++ zero-order-hold source), with the closed loop's step
logger and referee, so the floor the rest of the diagram sets is measured rather than inferred
from ``wall - controller``; ``max_abs_q_diff`` checks that the replay steps the same physics.
Every run also gives ``realtime_factor_cpu`` (sim s / the process's CPU s over the same
window), which time spent waiting for a core on a loaded machine does not inflate, and ``gc``:
the cyclic garbage collector's collections per generation and their time inside the window (a
full collection scans every tracked object of the process, ~0.1 s here, and lands in whatever
step allocates at that moment, often the QP solve). Each timed run starts after a
``gc.collect()``, so that the garbage of the runs before it does not trigger a collection in it.

    python benchmarks/sim_speed.py [--solvers osqp daqp] [--torque-duration 5] [--repeat 3] [--json out.json]
                                   [--no-warm-up]
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import git_commit, machine, with_solver, write_json  # noqa: E402
from step_latency import available_solvers  # noqa: E402

from vfi_drake.control.diagnostics import VfiDiagnostics  # noqa: E402
from vfi_drake.robot.model import POPPY_JOINTS  # noqa: E402
from vfi_drake.robot.scenario import load_scenario  # noqa: E402
from vfi_drake.robot.station import MakePoppyStation  # noqa: E402
from vfi_drake.runs.closed_loop import StepLogger, simulate  # noqa: E402

TORQUE_GOAL = 5.0


class FixedDiagnostics(LeafSystem):
    """The logger's diagnostics input for a replay: one object, handed out as the controller's
    port does (no copy)."""

    def __init__(self) -> None:
        super().__init__()
        self._value = VfiDiagnostics()
        self.DeclareAbstractOutputPort("diagnostics", lambda: AbstractValue.Make(VfiDiagnostics()),
                                       lambda context, output: output.set_value(self._value))


@contextmanager
def gc_watch():
    """Yields a dict filled on exit with the garbage collector's collections per generation and
    their total time (ms) inside the block; starts with a ``gc.collect()`` (module docstring)."""
    gc.collect()
    out = {"collections": [0, 0, 0], "ms": 0.0}
    start = [0.0]

    def callback(phase, info):
        if phase == "start":
            start[0] = time.perf_counter()
        else:
            out["collections"][info["generation"]] += 1
            out["ms"] += 1e3 * (time.perf_counter() - start[0])

    gc.callbacks.append(callback)
    try:
        yield out
    finally:
        gc.callbacks.remove(callback)


def station_replay(scenario, log) -> dict:
    """The torque run ``log`` of ``scenario`` replayed without its controller (module docstring)."""
    n = len(POPPY_JOINTS)
    builder = DiagramBuilder()
    station = builder.AddSystem(MakePoppyStation(scenario))
    source = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(log.t, log.command.T)))
    logger = builder.AddSystem(StepLogger(2 * n, n, scenario.time_step))
    diagnostics = builder.AddSystem(FixedDiagnostics())
    builder.Connect(source.get_output_port(), station.GetInputPort("command"))
    builder.Connect(station.GetOutputPort("state"), logger.state)
    builder.Connect(source.get_output_port(), logger.command)
    builder.Connect(station.GetOutputPort("collisions"), logger.collisions)
    builder.Connect(diagnostics.get_output_port(0), logger.diagnostics)
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    with gc_watch() as collected:
        start, cpu = time.perf_counter(), time.process_time()
        simulator.AdvanceTo(scenario.duration)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    q = np.array([r[1][:n] for r in logger.rows])
    m = min(len(q), len(log.q))
    return {"wall_s": wall, "realtime_factor": scenario.duration / wall, "us_per_step": 1e6 * wall / len(logger.rows),
            "cpu_s": cpu, "realtime_factor_cpu": scenario.duration / cpu,
            "max_abs_q_diff": float(np.max(np.abs(q[:m] - log.q[:m]))) if m else float("nan"), "gc": collected}


def measure(solvers: list[str], torque_duration: float | None) -> dict:
    rep = {"load_before": machine()["load_avg_1min"], "runs": {}}
    for solver in solvers:
        for name in ("cup_on_table", "cup_on_table_torque"):
            s = with_solver(load_scenario(name), solver)
            if name.endswith("torque") and torque_duration:
                s = s.replace(duration=torque_duration)
            with gc_watch() as collected:
                log = simulate(s)
            step_us = float(np.median(log.step_time_s[1:])) * 1e6
            # The controller's own share of the wall time (its diagnostics' step_time_s, every
            # step); the rest is the plant's discrete step, SceneGraph, the logger and the
            # diagram: a floor no controller speed-up goes below. The first step (warm-up included)
            # runs in Simulator.Initialize, outside the timed window, so it is left out here as
            # it is from the median.
            controller_s = float(np.sum(log.step_time_s[1:]))
            rest_s = log.wall_time_s - controller_s
            rep["runs"][f"{name}/{solver}"] = {"sim_s": s.duration, "wall_s": log.wall_time_s,
                                               "realtime_factor": s.duration / log.wall_time_s,
                                               "steps": len(log.t), "controller_step_us_median": step_us,
                                               "controller_wall_s": controller_s, "rest_wall_s": rest_s,
                                               "rest_us_per_step": 1e6 * rest_s / max(len(log.t), 1),
                                               "realtime_factor_without_controller": s.duration / rest_s,
                                               "cpu_s": log.cpu_time_s,
                                               "realtime_factor_cpu": s.duration / log.cpu_time_s,
                                               "solve_us_median": float(np.median(log.solve_time_s[1:])) * 1e6,
                                               "solve_us_mean": float(np.mean(log.solve_time_s[1:])) * 1e6,
                                               "gc": collected}
            if name.endswith("torque"):
                rep["runs"][f"{name}/{solver}"]["station_replay"] = station_replay(s, log)
    torque = {k: r for k, r in rep["runs"].items() if k.startswith("cup_on_table_torque/")}
    best = max(torque, key=lambda k: torque[k]["realtime_factor"])
    rtf = torque[best]["realtime_factor"]
    rep["goals"] = [{"goal": f"torque experiment ≥ {TORQUE_GOAL:g}× real time, fastest backend", "run": best,
                     "realtime_factor": rtf, "target": TORQUE_GOAL,
                     "status": "met" if rtf >= TORQUE_GOAL else "not met",
                     "realtime_factor_without_controller": torque[best]["realtime_factor_without_controller"]}]
    rep["load_after"] = machine()["load_avg_1min"]
    return rep


def warm_up(solvers: list[str], torque_duration: float | None) -> None:
    """One untimed run of each measured scenario and solver: a process's one-time costs (numba
    kernels compiled, or loaded from their cache, at the first step that needs them; lazy
    imports; first calls) stay out of the timed runs."""
    for solver in solvers:
        for name in ("cup_on_table", "cup_on_table_torque"):
            s = with_solver(load_scenario(name), solver)
            if name.endswith("torque") and torque_duration:
                s = s.replace(duration=torque_duration)
            simulate(s)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", nargs="*", default=None)
    ap.add_argument("--torque-duration", type=float, default=None,
                    help="simulate only this many seconds of the torque run (default: full 30 s)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None, help="write the result to this file")
    ap.add_argument("--no-warm-up", action="store_true",
                    help="skip the untimed warm-up run of each scenario and solver")
    args = ap.parse_args(argv)
    solvers = args.solvers or available_solvers()
    if not args.no_warm_up:
        warm_up(solvers, args.torque_duration)
    reps = [measure(solvers, args.torque_duration) for _ in range(args.repeat)]

    def velocity_best(rep):
        return max(r["realtime_factor"] for k, r in rep["runs"].items() if not k.startswith("cup_on_table_torque/"))

    quietest = max(range(len(reps)), key=lambda i: velocity_best(reps[i]))
    out = {"command": "python benchmarks/sim_speed.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "commit": git_commit(), "machine": machine(), "repetitions": reps, "quietest": quietest,
           "goals": reps[quietest]["goals"]}
    for i, rep in enumerate(reps):
        print(f"\n=== repetition {i + 1}/{len(reps)}{' (quietest)' if i == quietest else ''}: load average "
              f"{rep['load_before']:.2f} before, {rep['load_after']:.2f} after")
        for key, r in rep["runs"].items():
            print(f"{key:36s} {r['sim_s']:6.1f} s sim / {r['wall_s']:6.2f} s wall = {r['realtime_factor']:6.2f}× real time"
                  f"; controller {r['controller_wall_s']:6.2f} s ({r['controller_step_us_median']:.0f} µs median step),"
                  f" the rest {r['rest_wall_s']:6.2f} s ({r['rest_us_per_step']:.0f} µs a step):"
                  f" {r['realtime_factor_without_controller']:6.2f}× real time at most with a free controller"
                  f" ({r['realtime_factor_cpu']:.2f}× real time by process CPU time)")
            print(f"{'':36s} QP solve {r['solve_us_median']:.0f} µs median, {r['solve_us_mean']:.0f} µs mean;"
                  f" garbage collector {r['gc']['ms']:.0f} ms in the run (collections by generation"
                  f" {r['gc']['collections']})")
            if "station_replay" in r:
                p = r["station_replay"]
                print(f"{'':36s} replayed without the controller: {p['us_per_step']:.0f} µs a step ="
                      f" {p['realtime_factor']:6.2f}× real time ({p['realtime_factor_cpu']:.2f}× by process CPU time;"
                      f" max |q - q_run| {p['max_abs_q_diff']:.1e})")
    print(f"\nGoal (issue 16), quietest repetition {quietest + 1}:")
    for g in out["goals"]:
        print(f"  {g['goal']}: {g['run']} {g['realtime_factor']:.2f}× (target ≥ {g['target']:g}×): {g['status']}"
              f" (without the controller's time: {g['realtime_factor_without_controller']:.2f}×)")
    if args.json is not None:
        write_json(args.json, out)
        print(f"\nwrote {args.json}")
    return out


if __name__ == "__main__":
    main()
