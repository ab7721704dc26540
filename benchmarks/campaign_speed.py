"""Campaign throughput (episodes per minute) of this tree against a baseline tree, with issue 16's
campaign goal (≥ 3× the baseline's episodes per minute), and the whole-body step median of both.

Two long-lived worker processes, one importing ``vfi_drake`` from the baseline tree
(``--baseline``, put first on ``PYTHONPATH``) and one from this tree, run the same campaign
episodes (``vfi_drake.runs.campaign.run_episode``, ``mode both``: each seed draws velocity or
torque) alternately, in ABBA order so that a drift in the machine's load falls on both sides.
Each worker builds its per-process campaign world and runs three warm-up episodes (seeds 1 and 2
velocity, seed 1 torque: pydrake's lazy ``scipy.sparse`` import, numba kernels compiled or loaded
from their cache at the first step that needs them — 14 s for the scene-feature kernel with an
empty cache —, first calls) before the first timed episode: a campaign worker's one-time costs. An episode's wall time is its ``run_episode`` call (scenario, controller, scene
models, the closed loop and the referee's scoring). Per seed the two verdicts (mode, crash,
violations, penetrations, moving-obstacle violations, Lemma 1's premise, within the guarantee)
must match. ``--whole-body N`` also runs ``vfi-drake whole-body``'s velocity CQP N times per side,
alternating, and reports each side's median step, QP solve, minimum protected distance,
penetrations and QP failures.

    python benchmarks/campaign_speed.py [--baseline /tmp/base_b2] [--episodes 8] [--whole-body 2]
                                        [--json docs/results/campaign_speed.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, write_json  # noqa: E402

CAMPAIGN_GOAL = 3.0
HERE = Path(__file__).resolve().parents[1]

#: The worker: reads commands on stdin, answers one JSON line each.
WORKER = r"""
import json, sys, time
import numpy as np
import vfi_drake
from vfi_drake.runs.campaign import get_world, run_episode, episode_seed

VERDICT = ("mode", "violations", "penetrations", "moving_obstacle_violations", "lemma1_premise", "within_guarantee")

def whole_body():
    from vfi_drake.robot.scenario import load_scenario
    from vfi_drake.runs.closed_loop import simulate
    from vfi_drake.runs.referee import referee_log
    from vfi_drake.runs.reports import summarize
    s = load_scenario("whole_body").with_controller(constrained=True)
    log = simulate(s)
    sm = summarize(s, log, referee_log(log))
    return {"step_us_median": sm["step_time_us_median"], "solve_us_median": sm["solve_time_us_median"],
            "min_protected_distance_m": sm["min_protected_distance_m"], "penetrations": sm["scenegraph_collisions"],
            "qp_failures": sm["qp_failures"], "steps": len(log.t), "constraints_respected": sm["constraints_respected"]}

print(json.dumps({"ready": vfi_drake.__file__}), flush=True)
for line in sys.stdin:
    cmd = line.split()
    if not cmd or cmd[0] == "quit":
        break
    t = time.perf_counter()
    if cmd[0] == "world":
        get_world()
        # A worker's one-time costs, paid before the timed episodes on both sides like the world:
        # pydrake's import of scipy.sparse at a program's first constraint, numba kernels compiled
        # (or loaded from their cache) at the first step that needs them, first calls. Episodes of
        # seeds outside the campaign's; seed 2's velocity episode reaches the scene-feature kernel.
        warm = [run_episode(s, m) for s, m in ((1, "velocity"), (2, "velocity"), (1, "torque"))]
        out = {"warm_up_crashes": sum("crash" in r for r in warm)}
    elif cmd[0] == "episode":
        r = run_episode(int(cmd[1]), "both")
        out = {"seed": int(cmd[1]), "crash": "crash" in r, "steps": r.get("steps"),
               "trajectory_sha256": r.get("trajectory_sha256"),
               "verdict": {k: r.get(k) for k in VERDICT}}
    else:
        out = whole_body()
    out["wall_s"] = time.perf_counter() - t
    print(json.dumps(out), flush=True)
"""


def tree_commit(root: Path) -> str:
    """HEAD of the git tree ``root``, ``+dirty`` if ``vfi_drake/`` has uncommitted changes."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "vfi_drake"],
                               cwd=root, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


class Worker:
    """A worker process importing vfi_drake from ``tree`` (None: this tree, as installed)."""

    def __init__(self, tree: Path | None) -> None:
        env = dict(os.environ)
        if tree is not None:
            env["PYTHONPATH"] = str(tree) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        else:
            env["PYTHONPATH"] = str(HERE) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.proc = subprocess.Popen([sys.executable, "-c", WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True, env=env, cwd=str(tree or HERE))
        self.module = self._read()["ready"]

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("worker died")
        return json.loads(line)

    def ask(self, command: str) -> dict:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        try:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            pass
        self.proc.wait(timeout=60)


def abba(n: int) -> list[tuple[int, tuple[str, str]]]:
    """Item i with the side order AB for even i, BA for odd."""
    return [(i, ("baseline", "ours") if i % 2 == 0 else ("ours", "baseline")) for i in range(n)]


def measure(baseline: Path, episodes: int, master_seed: int, whole_body: int) -> dict:
    sys.path.insert(0, str(HERE))
    from vfi_drake.runs.campaign.sampling import episode_seed

    seeds = [episode_seed(master_seed, i) for i in range(episodes)]
    workers = {"baseline": Worker(baseline), "ours": Worker(None)}
    loads = [os.getloadavg()[0]]
    try:
        warm_up = {k: w.ask("world") for k, w in workers.items()}
        runs: dict = {"baseline": [], "ours": []}
        for i, order in abba(len(seeds)):
            for side in order:
                runs[side].append(workers[side].ask(f"episode {seeds[i]}"))
                print(f"  episode {seeds[i]} {side:8s} {runs[side][-1]['verdict']['mode']:8s} "
                      f"{runs[side][-1]['wall_s']:6.2f} s", file=sys.stderr, flush=True)
            loads.append(os.getloadavg()[0])
        wb: dict = {"baseline": [], "ours": []}
        for i, order in abba(whole_body):
            for side in order:
                wb[side].append(workers[side].ask("whole_body"))
                print(f"  whole-body {side:8s} step {wb[side][-1]['step_us_median']:8.0f} µs", file=sys.stderr, flush=True)
            loads.append(os.getloadavg()[0])
        modules = {k: w.module for k, w in workers.items()}
    finally:
        for w in workers.values():
            w.close()
    per_min = {k: 60.0 * len(v) / sum(r["wall_s"] for r in v) for k, v in runs.items()}
    ratio = per_min["ours"] / per_min["baseline"]
    matches = [{"seed": b["seed"], "mode": b["verdict"]["mode"], "verdicts_match": b["verdict"] == o["verdict"]
                and b["crash"] == o["crash"], "trajectory_identical": b["trajectory_sha256"] == o["trajectory_sha256"],
                "baseline_wall_s": b["wall_s"], "ours_wall_s": o["wall_s"], "baseline": b["verdict"], "ours": o["verdict"]}
               for b, o in zip(runs["baseline"], runs["ours"])]
    all_match = all(m["verdicts_match"] for m in matches)
    goals = [{"goal": f"campaign episodes per minute ≥ {CAMPAIGN_GOAL:g}× the baseline's, same verdicts",
              "run": f"{episodes} episodes (mode both, master seed {master_seed}), one worker per side, ABBA",
              "baseline_episodes_per_min": per_min["baseline"], "ours_episodes_per_min": per_min["ours"],
              "ratio": ratio, "target": CAMPAIGN_GOAL,
              "status": "met" if ratio >= CAMPAIGN_GOAL and all_match else "not met",
              "verdicts_match": all_match}]
    out = {"goals": goals, "episodes": matches, "modules": modules, "load_avg_1min": loads, "world_and_warm_up": warm_up}
    if whole_body:
        import numpy as np

        med = {k: float(np.median([r["step_us_median"] for r in v])) for k, v in wb.items()}
        out["whole_body_step"] = {"runs": wb, "baseline_step_us_median": med["baseline"],
                                  "ours_step_us_median": med["ours"], "speed_up": med["baseline"] / med["ours"]}
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, default=Path("/tmp/base_b2"), help="tree of the baseline vfi_drake")
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0, help="the campaign's master seed")
    ap.add_argument("--whole-body", type=int, default=2, help="whole-body runs per side (0: none)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    start = time.perf_counter()
    rep = measure(args.baseline.resolve(), args.episodes, args.seed, args.whole_body)
    rep["wall_s"] = time.perf_counter() - start
    rep["command"] = "python benchmarks/campaign_speed.py " + " ".join(argv if argv is not None else sys.argv[1:])
    rep["commit"] = {"ours": tree_commit(HERE), "baseline": tree_commit(args.baseline.resolve())}
    rep["machine"] = machine()
    rep["machine"]["uptime"] = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    for g in rep["goals"]:
        print(f"{g['goal']}: baseline {g['baseline_episodes_per_min']:.2f}/min, ours {g['ours_episodes_per_min']:.2f}/min, "
              f"ratio {g['ratio']:.2f}× (target {g['target']:g}×), verdicts match: {g['verdicts_match']} → {g['status']}")
    if "whole_body_step" in rep:
        w = rep["whole_body_step"]
        print(f"whole-body step median: baseline {w['baseline_step_us_median']:.0f} µs, ours {w['ours_step_us_median']:.0f} µs "
              f"({w['speed_up']:.2f}× faster)")
    print(f"load {rep['machine']['uptime']}")
    if args.json:
        write_json(args.json, rep)
    return rep


if __name__ == "__main__":
    main()
