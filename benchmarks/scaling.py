"""Controller step time vs number of controlled DOF (9 → 15) and of VFI rows (15 → 100+).

DOF: the paper's 9 (torso + left arm) and 15 (plus head and right arm, whose joint-limit rows
come with them). Rows: the 15 of cup_on_table.yaml plus far-away sphere obstacles (point–point
rows, l_hand / r_hand / elbows against world centres) and cylinder obstacles (point–line).
Each configuration is stepped at the initial state plus small random perturbations (the rows'
count and the pair maths do not depend on where the robot is); the figure is the controller's
own step_time_s. Writes scaling.png to --out (default ./vfi-results/benchmarks); prints JSON.

    python benchmarks/scaling.py [--solver daqp] [--steps 500] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, stats_us, with_solver  # noqa: E402

from vfi_drake.robot.scene import make_controller  # noqa: E402
from vfi_drake.robot.model import POPPY_JOINTS  # noqa: E402
from vfi_drake.robot.scenario import load_scenario_data, scenario_from_dict  # noqa: E402
from vfi_drake.robot.scene import make_controller_plant  # noqa: E402

POINTS = ["l_hand", "r_hand", "l_elbow", "r_elbow"]


def obstacles(n: int) -> list:
    """``n`` obstacle constraints far from the robot (rows stay inactive, cost is the same)."""
    out = []
    for i in range(n):
        frame = POINTS[i % len(POINTS)]
        ang = 2 * np.pi * i / max(n, 1)
        c = [float(2.0 * np.cos(ang)), float(2.0 * np.sin(ang)), 0.5]
        if i % 3 == 2:
            out.append({"kind": "cylinder", "name": f"cyl{i}", "point": {"frame": frame},
                        "axis": {"frame": "world", "direction": [0, 0, 1], "p": c}, "radius": 0.05})
        else:
            out.append({"kind": "sphere", "name": f"sph{i}", "point": {"frame": frame},
                        "center": {"frame": "world", "p": c}, "radius": 0.05})
    return out


def step_times(dof: int, extra: int, solver: str, steps: int, level: str = "velocity") -> dict:
    data = load_scenario_data("cup_on_table" if level == "velocity" else "cup_on_table_torque")
    if dof == 15:
        data["controlled_joints"] = list(POPPY_JOINTS)
    data["controller"]["constraints"] = list(data["controller"]["constraints"]) + obstacles(extra)
    s = with_solver(scenario_from_dict(data), solver)
    plant = make_controller_plant(s)
    c = make_controller(s.mode, plant, s.controller, s.controlled_joints, s)
    ctx = c.CreateDefaultContext()
    rng = np.random.default_rng(0)
    q0, n = s.initial_q(), len(POPPY_JOINTS)
    port, diag_port = c.get_input_port(0), c.GetOutputPort("diagnostics")
    times, rows = [], 0
    for i in range(steps + 20):
        port.FixValue(ctx, np.concatenate([q0 + 0.01 * rng.standard_normal(n), 0.01 * rng.standard_normal(n)]))
        d = diag_port.Eval(ctx)
        rows = len(d.row_names)
        if i >= 20:
            times.append(d.step_time_s)
    return {"dof": dof, "rows": rows, "solver": solver, "step_us": stats_us(times)}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solver", default="daqp")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--out", default="vfi-results/benchmarks")
    args = ap.parse_args(argv)
    res = {"machine": machine(), "runs": []}
    for dof in (9, 15):
        for extra in (0, 20, 50, 90):
            res["runs"].append(step_times(dof, extra, args.solver, args.steps))
    print(json.dumps(res, indent=1))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for dof in (9, 15):
        runs = [r for r in res["runs"] if r["dof"] == dof]
        ax.errorbar([r["rows"] for r in runs], [r["step_us"]["median"] for r in runs],
                    yerr=[[0] * len(runs), [r["step_us"]["p90"] - r["step_us"]["median"] for r in runs]],
                    marker="o", capsize=3, label=f"{dof} DOF")
    ax.set_xlabel("VFI rows")
    ax.set_ylabel("controller step (µs, median; bar to p90)")
    ax.set_title(f"velocity controller, solver {args.solver}")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "scaling.png", dpi=120)
    (out / "scaling.json").write_text(json.dumps(res, indent=1))
    for r in res["runs"]:
        print(f"{r['dof']:3d} DOF {r['rows']:4d} rows  median {r['step_us']['median']:7.1f} µs  p90 {r['step_us']['p90']:7.1f} µs")
    return res


if __name__ == "__main__":
    main()
