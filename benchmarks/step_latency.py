"""Per-step latency of the VFI controllers on the paper's workload (cup_on_table.yaml).

9 controlled DOF, the task plus 15 VFI rows (cone, 4 planes, 9 joint limits, torso–arm), in a
REAL closed-loop run: the numbers are the controller's own diagnostics (``step_time_s`` and
the ``timings_s`` breakdown kinematics / rows / solve / post) over >= ``--steps`` steps, for
each available QP backend, at the velocity level (eq. 1, 50 Hz) and torque level (eqs. 2–4,
1 kHz). With ``--dq`` the same workload is also run through DQ Robotics (see dq_workload.py)
in the same process and the ratio ours / DQ is printed.

    python benchmarks/step_latency.py [--steps 2000] [--solvers osqp daqp] [--dq]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, stats_us, with_solver  # noqa: E402

from vfi_drake.runs.closed_loop import build_closed_loop  # noqa: E402
from vfi_drake.control.qp import SOLVERS  # noqa: E402
from vfi_drake.robot.scenario import load_scenario  # noqa: E402

SCENARIOS = {"velocity": "cup_on_table", "torque": "cup_on_table_torque"}


def available_solvers() -> list[str]:
    mods = {"osqp_persistent": "osqp", "daqp": "daqp"}
    return [s for s in SOLVERS if s not in mods or importlib.util.find_spec(mods[s])]


def _closed_loop(level: str, solver: str, steps: int):
    s = with_solver(load_scenario(SCENARIOS[level]), solver)
    s = s.replace(duration=max(s.duration, (steps + 1) * s.time_step) if level == "velocity"
                  else (steps + 1) * s.time_step)
    loop = build_closed_loop(s)
    sim = Simulator(loop.diagram)
    sim.Initialize()
    sim.AdvanceTo(s.duration)
    return s, loop


def closed_loop_states(level: str, solver: str, steps: int):
    """``([(q, command, diagnostics)], controller)`` of a closed-loop run, for replaying its
    states through another implementation (dq_workload.py)."""
    s, loop = _closed_loop(level, solver, steps)
    nq = loop.controller.plant.num_positions()
    return [(r[1][:nq], r[2], r[4]) for r in loop.logger.rows], loop.controller


def run_closed_loop(level: str, solver: str, steps: int, keep: dict | None = None) -> dict:
    s, loop = _closed_loop(level, solver, steps)
    if keep is not None:
        nq = loop.controller.plant.num_positions()
        keep[level] = ([(r[1][:nq], r[2], r[4]) for r in loop.logger.rows], loop.controller)
    diags = [r[4] for r in loop.logger.rows][1:]  # the first step includes one-off setup
    out = {"scenario": s.name, "solver": solver, "rows": len(diags[-1].row_names),
           "dof": len(s.controlled_joints), "step_us": stats_us([d.step_time_s for d in diags]),
           "qp_failures": int(sum(d.fallback for d in diags))}
    for key in diags[-1].timings_s:
        out[f"{key}_us"] = stats_us([d.timings_s.get(key, np.nan) for d in diags])
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--solvers", nargs="*", default=None)
    ap.add_argument("--dq", action="store_true", help="also run the DQ Robotics comparison")
    args = ap.parse_args(argv)
    solvers = args.solvers or available_solvers()
    result = {"machine": machine(), "ours": {}}
    states: dict = {}
    # DQ replays the states of one of our velocity runs; its command is compared with that run's,
    # so take the exact (active-set) solver if it is there: OSQP's eps leaves ~1e-4 in u.
    ref = "daqp" if "daqp" in solvers else solvers[0]
    for level in ("velocity", "torque"):
        for solver in solvers:
            keep = states if (args.dq and level == "velocity" and solver == ref) else None
            result["ours"][f"{level}/{solver}"] = run_closed_loop(level, solver, args.steps, keep)
    if args.dq:
        from dq_workload import run_dq  # benchmarks-only dependency (dqrobotics, quadprog)

        # DQ's step replays the states of our first velocity run (identical inputs).
        result["dq"] = run_dq(args.steps, states)
        # DQ has a velocity-level step only (see dq_workload.py), so the torque runs are compared
        # with it too: ours does more work there (second-order rows, bounds, M and n).
        dq_med = result["dq"]["velocity"]["step_us"]["median"]
        for ours in result["ours"].values():
            ours["ratio_to_dq_median"] = ours["step_us"]["median"] / dq_med
    print(json.dumps(result, indent=1))
    print(f"\n{'run':28s} {'median':>8s} {'p90':>8s} {'p99':>8s}  {'kin':>6s} {'rows':>6s} {'solve':>6s} {'post':>6s}  ratio/DQ  (µs)")
    for key, r in result["ours"].items():
        med = lambda k: r.get(f"{k}_us", {}).get("median", float("nan"))  # noqa: E731
        st = r["step_us"]
        ratio = r.get("ratio_to_dq_median")
        print(f"{key:28s} {st['median']:8.1f} {st['p90']:8.1f} {st['p99']:8.1f}  {med('kinematics'):6.1f} "
              f"{med('rows'):6.1f} {med('solve'):6.1f} {med('post'):6.1f}  {'' if ratio is None else f'{ratio:.2f}'}")
    for level, r in result.get("dq", {}).items():
        if isinstance(r, dict) and "step_us" in r:
            st = r["step_us"]
            print(f"{'dq/' + level:28s} {st['median']:8.1f} {st['p90']:8.1f} {st['p99']:8.1f}  {r.get('note', '')}")
            print(f"{'':28s} DH pose error vs Drake {r['pose_error_vs_drake']:.1e}; max |u_DQ − u_ours| "
                  f"{r['max_command_difference']:.1e} over {r['compared_states']} states")
        elif isinstance(r, dict):
            print(f"{'dq/' + level:28s} {r.get('note', '')}")
    return result


if __name__ == "__main__":
    main()
