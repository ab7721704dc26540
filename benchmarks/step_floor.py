"""What the paper's velocity step cannot go below from Python on Drake, against DQ Robotics.

On the states of a closed-loop daqp velocity run (cup_on_table.yaml), interleaved state by
state with DQ's step (dq_workload.py, paper variant), three timings:

* ``drake``: the Drake calls the step makes — ``SetPositions``/``SetVelocities``, one
  ``EvalBodyPoseInWorld`` per body, one ``CalcJacobianSpatialVelocity`` per branch, and
  ``CalcSpatialAccelerationsFromVdot`` twice (the bias terms at the last command and at the new
  one, for the curvature re-check) — with no numpy at all;
* ``qp``: daqp on the step's QP (``VfiQp.solve``: update, solve, residual check);
* ``step``: the whole controller step (``_step``).

``floor = drake + qp`` is what a step costs even if every line of numpy in it took no time (a
compiled geometric core could approach it, numpy cannot: its per-call overhead is what the
rest is); ``floor / DQ`` against the goal of 0.5 × DQ tells whether a goal is reachable at all
with Drake's Python bindings.

    python benchmarks/step_floor.py [--steps 1000] [--json out.json]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import git_commit, machine, stats_us, write_json  # noqa: E402
from step_latency import _closed_loop  # noqa: E402


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    from dq_workload import DqWorkload  # noqa: PLC0415

    load_before = machine()["load_avg_1min"]
    _, loop = _closed_loop("velocity", "daqp", args.steps)
    ctrl = loop.controller
    plant, ctx = ctrl.plant, ctrl.plant.CreateDefaultContext()
    nq = plant.num_positions()
    rows = loop.logger.rows[1:]
    kin = ctrl._batch.kinematics
    bodies = list(kin.bodies)
    W = plant.world_frame()
    from pydrake.multibody.tree import JacobianWrtVariable  # noqa: PLC0415

    jw = JacobianWrtVariable.kV
    sources = [kin.bodies[i].body_frame() for i in getattr(kin, "_sources", range(len(bodies)))]
    vdot0 = np.zeros(plant.num_velocities())
    dq = DqWorkload(ctrl, "paper")
    qi = np.array([jt.position_start() for jt in dq.joints])
    # The QP of each step, as the controller built it (H, f from the task; A, b from its rows).
    qp = ctrl._solvers.main
    times = {"drake": [], "qp": [], "step": [], "dq": []}
    p0 = np.zeros(3)
    for r in rows:
        t, x = r[0], r[1]
        q, v = x[:nq], x[nq:]
        t0 = time.perf_counter()
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        for b in bodies:
            plant.EvalBodyPoseInWorld(ctx, b)
        for f in sources:
            plant.CalcJacobianSpatialVelocity(ctx, jw, f, p0, W, W)
        plant.CalcSpatialAccelerationsFromVdot(ctx, vdot0)
        plant.SetVelocities(ctx, v)
        plant.CalcSpatialAccelerationsFromVdot(ctx, vdot0)
        times["drake"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ctrl._step(t, q, v)
        times["step"].append(time.perf_counter() - t0)
        last = qp._last if getattr(qp, "_last", None) is not None else None
        if last is not None:
            H, f, A, b, lb, ub = last
            t0 = time.perf_counter()
            qp.solve(H, f, A, b, lb, ub)
            times["qp"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        dq.step(q[qi])
        times["dq"].append(time.perf_counter() - t0)
    out = {k: stats_us(v) for k, v in times.items() if v}
    med = {k: v["median"] for k, v in out.items()}
    floor = med["drake"] + med.get("qp", 0.0)
    result = {"command": "python benchmarks/step_floor.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "commit": git_commit(), "machine": machine(), "load_before": load_before,
              "load_after": machine()["load_avg_1min"], "timings": out, "floor_us": floor,
              "floor_to_dq": floor / med["dq"], "step_to_dq": med["step"] / med["dq"],
              "numpy_and_python_us": med["step"] - floor}
    print(f"load average {load_before:.2f} → {result['load_after']:.2f}")
    for k, v in out.items():
        print(f"{k:6s} median {v['median']:8.1f} µs  p90 {v['p90']:8.1f}")
    print(f"floor (Drake calls + daqp) {floor:.1f} µs = {result['floor_to_dq']:.2f}× DQ; whole step "
          f"{result['step_to_dq']:.2f}× DQ; numpy and Python glue {result['numpy_and_python_us']:.1f} µs")
    if args.json is not None:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    return result


if __name__ == "__main__":
    main()
