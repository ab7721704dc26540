"""Per-step latency of the VFI controllers on the paper's workload (cup_on_table.yaml), against
DQ Robotics in the same run, with issue 16's goals.

9 controlled DOF, the task plus 15 VFI rows (cone, 4 planes, 9 joint limits, torso–arm), in a
REAL closed-loop run: the numbers are the controller's own diagnostics (``step_time_s`` and
the ``timings_s`` breakdown kinematics / rows / solve / post) over >= ``--steps`` steps, for
each available QP backend, at the velocity level (eq. 1, 50 Hz) and torque level (eqs. 2–4,
1 kHz), every safety feature on (discrete-time correction, curvature re-check at the command,
speed/acceleration bounds). With ``--dq`` the same workload is run through DQ Robotics
(dq_workload.py: the paper's way, one static Jacobian a row, and the exact variant) on the
states of our daqp velocity run, in the same process, and the goals are printed:

* velocity step ≤ 1× DQ with the default Drake OSQP, ≤ 0.5× with the fastest backend;
* torque step ≤ 1× DQ (DQ's velocity step: DQ has no torque level) with the fastest backend.

The anchor is DQ's ``paper`` variant (issue 16). ``--repeat N`` measures everything N times;
the goals are judged on the quietest repetition (the one where the fixed DQ workload ran
fastest), every repetition is kept in the JSON (``--json PATH``) with the load averages seen
before and after it. The machine is shared: compare within one repetition only.

    python benchmarks/step_latency.py [--steps 2000] [--solvers osqp daqp] [--dq] [--repeat 3] [--json out.json]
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
from _common import git_commit, machine, stats_us, with_solver, write_json  # noqa: E402

from vfi_drake.runs.closed_loop import build_closed_loop  # noqa: E402
from vfi_drake.control.qp import SOLVERS  # noqa: E402
from vfi_drake.robot.scenario import load_scenario  # noqa: E402

SCENARIOS = {"velocity": "cup_on_table", "torque": "cup_on_table_torque"}
#: The DQ variant the goals are measured against (dq_workload.py).
ANCHOR = "velocity_paper"


def available_solvers() -> list[str]:
    mods = {"osqp_persistent": "osqp", "daqp": "daqp"}
    # Clarabel (interior point) is ~10× slower than the others here; ask for it explicitly.
    return [s for s in SOLVERS if s != "clarabel" and (s not in mods or importlib.util.find_spec(mods[s]))]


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


def run_closed_loop(level: str, solver: str, steps: int, keep: dict | None = None,
                    replay: dict | None = None) -> dict:
    s, loop = _closed_loop(level, solver, steps)
    nq = loop.controller.plant.num_positions()
    if keep is not None:
        keep[level] = ([(r[1][:nq], r[2], r[4]) for r in loop.logger.rows], loop.controller)
    if replay is not None:
        replay[f"{level}/{solver}"] = ([(r[0], r[1][:nq], r[1][nq:]) for r in loop.logger.rows], loop.controller)
    diags = [r[4] for r in loop.logger.rows][1:]  # the first step includes one-off setup
    out = {"scenario": s.name, "solver": solver, "rows": len(diags[-1].row_names),
           "dof": len(s.controlled_joints), "step_us": stats_us([d.step_time_s for d in diags]),
           "qp_failures": int(sum(d.fallback for d in diags))}
    for key in diags[-1].timings_s:
        out[f"{key}_us"] = stats_us([d.timings_s.get(key, np.nan) for d in diags])
    return out


def interleaved(replay: dict, dq_states, controller, steps: int) -> dict:
    """Same-load comparison: state by state, our controllers' step (``_step`` on the states of
    their own closed-loop run: the same rows, QP and fallback stages, without the port reads)
    and DQ's two variants (on the daqp velocity run's states), one after the other in a tight
    loop, so that all of them see the same machine load and warm caches alike."""
    from dq_workload import DqWorkload  # noqa: PLC0415

    import time  # noqa: PLC0415

    work = {v: DqWorkload(controller, v) for v in ("paper", "exact")}
    qi = np.array([jt.position_start() for jt in work["paper"].joints])
    n = min([steps + 1, len(dq_states)] + [len(st) for st, _ in replay.values()])
    times: dict = {key: [] for key in replay}
    times.update({f"dq/velocity_{v}": [] for v in work})
    for k in range(1, n):
        for key, (st, ctrl) in replay.items():
            t, q, v = st[k]
            t0 = time.perf_counter()
            ctrl._step(t, q, v)
            times[key].append(time.perf_counter() - t0)
        q9 = dq_states[k][0][qi]
        for v, dq in work.items():
            t0 = time.perf_counter()
            dq.step(q9)
            times[f"dq/velocity_{v}"].append(time.perf_counter() - t0)
    out = {key: {"step_us": stats_us(ts)} for key, ts in times.items()}
    anchor = out["dq/" + ANCHOR]["step_us"]["median"]
    for key in replay:
        out[key]["ratio_to_dq_paper"] = out[key]["step_us"]["median"] / anchor
        out[key]["ratio_to_dq_exact"] = out[key]["step_us"]["median"] / out["dq/velocity_exact"]["step_us"]["median"]
    return out


def measure(steps: int, solvers: list[str], dq: bool) -> dict:
    """One repetition: every level × solver in closed loop, then DQ on our states, then the
    interleaved same-load replay of both."""
    result = {"load_before": machine()["load_avg_1min"], "ours": {}}
    states: dict = {}
    replay: dict = {}
    # DQ replays the states of one of our velocity runs; its command is compared with that run's,
    # so take the exact (active-set) solver if it is there: OSQP's eps leaves ~1e-4 in u.
    ref = "daqp" if "daqp" in solvers else solvers[0]
    for level in ("velocity", "torque"):
        for solver in solvers:
            keep = states if (dq and level == "velocity" and solver == ref) else None
            result["ours"][f"{level}/{solver}"] = run_closed_loop(level, solver, steps, keep, replay if dq else None)
    if dq:
        from dq_workload import run_dq  # benchmarks-only dependency (dqrobotics, quadprog)

        result["dq"] = run_dq(steps, states)
        for variant in ("velocity_paper", "velocity_exact"):
            med = result["dq"][variant]["step_us"]["median"]
            for ours in result["ours"].values():
                ours[f"ratio_to_dq_{variant.removeprefix('velocity_')}"] = ours["step_us"]["median"] / med
        result["interleaved"] = interleaved(replay, *states["velocity"], steps)
        result["goals"] = goals(result["ours"], result["dq"][ANCHOR]["step_us"]["median"], "closed loop")
        inter = result["interleaved"]
        result["goals_interleaved"] = goals({k: v for k, v in inter.items() if not k.startswith("dq/")},
                                            inter["dq/" + ANCHOR]["step_us"]["median"], "interleaved replay")
    result["load_after"] = machine()["load_avg_1min"]
    return result


def goals(ours: dict, dq_med: float, method: str) -> list[dict]:
    """Issue 16's paper-step goals, each with its ratio (ours / DQ paper variant, medians) and
    whether it is met; ``ours``: run key → ``{"step_us": ...}``."""

    def fastest(level: str) -> str | None:
        runs = [k for k in ours if k.startswith(level + "/")]
        return min(runs, key=lambda k: ours[k]["step_us"]["median"]) if runs else None

    wanted = [("velocity step ≤ 1× DQ, default Drake OSQP", "velocity/osqp" if "velocity/osqp" in ours else None, 1.0),
              ("velocity step ≤ 0.5× DQ, fastest backend", fastest("velocity"), 0.5),
              ("torque step ≤ 1× DQ (DQ's velocity step), fastest backend", fastest("torque"), 1.0)]
    out = []
    for goal, run, target in wanted:
        if run is None:
            out.append({"goal": goal, "run": None, "status": "not measured"})
            continue
        ratio = ours[run]["step_us"]["median"] / dq_med
        out.append({"goal": goal, "method": method, "run": run, "ours_median_us": ours[run]["step_us"]["median"],
                    "dq_median_us": dq_med, "ratio": ratio, "target": target,
                    "status": "met" if ratio <= target else "not met"})
    return out


def quietest(reps: list[dict]) -> int:
    """The repetition where the fixed DQ workload ran fastest (else the lowest load)."""
    if all("dq" in r for r in reps):
        return int(np.argmin([r["dq"][ANCHOR]["step_us"]["median"] for r in reps]))
    return int(np.argmin([r["load_before"] + r["load_after"] for r in reps]))


def print_table(rep: dict) -> None:
    print(f"\nload average (1 min) {rep['load_before']:.2f} before, {rep['load_after']:.2f} after")
    print(f"{'run':28s} {'median':>8s} {'p90':>8s} {'p99':>8s}  {'kin':>6s} {'rows':>6s} {'solve':>6s} {'post':>6s}"
          "  /DQpaper /DQexact  (µs)")
    for key, r in rep["ours"].items():
        med = lambda k: r.get(f"{k}_us", {}).get("median", float("nan"))  # noqa: E731
        st = r["step_us"]
        ratios = "".join(f" {r[k]:8.2f}" for k in ("ratio_to_dq_paper", "ratio_to_dq_exact") if k in r)
        print(f"{key:28s} {st['median']:8.1f} {st['p90']:8.1f} {st['p99']:8.1f}  {med('kinematics'):6.1f} "
              f"{med('rows'):6.1f} {med('solve'):6.1f} {med('post'):6.1f} {ratios}")
    for level, r in rep.get("dq", {}).items():
        if "step_us" in r:
            st = r["step_us"]
            print(f"{'dq/' + level:28s} {st['median']:8.1f} {st['p90']:8.1f} {st['p99']:8.1f}  {r.get('note', '')}")
            print(f"{'':28s} DH pose error vs Drake {r['pose_error_vs_drake']:.1e}; max |u_DQ − u_ours| "
                  f"{r['max_command_difference']:.1e} over {r['compared_states']} states")
        else:
            print(f"{'dq/' + level:28s} {r.get('note', '')}")


def print_interleaved(rep: dict) -> None:
    inter = rep.get("interleaved")
    if not inter:
        return
    print(f"\ninterleaved replay (same load, tight loop)  {'median':>8s} {'p90':>8s}  /DQpaper /DQexact  (µs)")
    for key, r in inter.items():
        st = r["step_us"]
        ratios = "".join(f" {r[k]:8.2f}" for k in ("ratio_to_dq_paper", "ratio_to_dq_exact") if k in r)
        print(f"{key:43s} {st['median']:8.1f} {st['p90']:8.1f} {ratios}")


def print_goals(rep: dict, key: str = "goals") -> None:
    for g in rep.get(key, []):
        if g["status"] == "not measured":
            print(f"  {g['goal']:58s} not measured")
            continue
        print(f"  {g['goal']:58s} {g['run']:22s} {g['ours_median_us']:7.1f} / {g['dq_median_us']:7.1f} µs "
              f"= {g['ratio']:.2f}× (target ≤ {g['target']:g}×): {g['status']}")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--solvers", nargs="*", default=None)
    ap.add_argument("--dq", action="store_true", help="also run the DQ Robotics comparison and judge the goals")
    ap.add_argument("--repeat", type=int, default=1, help="measure everything this many times")
    ap.add_argument("--json", type=Path, default=None, help="write the result to this file")
    args = ap.parse_args(argv)
    solvers = args.solvers or available_solvers()
    reps = [measure(args.steps, solvers, args.dq) for _ in range(args.repeat)]
    best = quietest(reps)
    result = {"command": "python benchmarks/step_latency.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "commit": git_commit(), "machine": machine(), "repetitions": reps, "quietest": best,
              "goals": reps[best].get("goals", []), "goals_interleaved": reps[best].get("goals_interleaved", [])}
    for i, rep in enumerate(reps):
        print(f"\n=== repetition {i + 1}/{len(reps)}{' (quietest)' if i == best else ''}")
        print_table(rep)
        print_interleaved(rep)
    if args.dq:
        print(f"\nGoals (issue 16), quietest repetition {best + 1} (load {reps[best]['load_before']:.2f} → "
              f"{reps[best]['load_after']:.2f}), ours / DQ paper variant, medians:")
        print(" closed loop (ours in the simulator, DQ replaying its states):")
        print_goals(reps[best])
        print(" interleaved replay (same states, same load):")
        print_goals(reps[best], "goals_interleaved")
    if args.json is not None:
        write_json(args.json, result)
        print(f"\nwrote {args.json}")
    return result


if __name__ == "__main__":
    main()
