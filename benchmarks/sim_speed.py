"""Real-time factor (simulated seconds / wall seconds) of the paper's experiments.

Torque mode (cup_on_table_torque.yaml, 1 kHz control, discrete MultibodyPlant) and velocity
mode (cup_on_table.yaml, 50 Hz, kinematic), both through vfi_drake.runs.closed_loop.simulate, for
each requested QP backend.

    python benchmarks/sim_speed.py [--solvers osqp daqp] [--torque-duration 5]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, with_solver  # noqa: E402
from step_latency import available_solvers  # noqa: E402

from vfi_drake.runs.closed_loop import simulate  # noqa: E402
from vfi_drake.robot.scenario import load_scenario  # noqa: E402


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", nargs="*", default=None)
    ap.add_argument("--torque-duration", type=float, default=None,
                    help="simulate only this many seconds of the torque run (default: full 30 s)")
    args = ap.parse_args(argv)
    out = {"machine": machine(), "runs": {}}
    for solver in args.solvers or available_solvers():
        for name in ("cup_on_table", "cup_on_table_torque"):
            s = with_solver(load_scenario(name), solver)
            if name.endswith("torque") and args.torque_duration:
                s = s.replace(duration=args.torque_duration)
            log = simulate(s)
            out["runs"][f"{name}/{solver}"] = {"sim_s": s.duration, "wall_s": log.wall_time_s,
                                               "realtime_factor": s.duration / log.wall_time_s,
                                               "steps": len(log.t)}
    print(json.dumps(out, indent=1))
    for key, r in out["runs"].items():
        print(f"{key:36s} {r['sim_s']:6.1f} s sim / {r['wall_s']:6.2f} s wall = {r['realtime_factor']:6.2f}× real time")
    return out


if __name__ == "__main__":
    main()
