"""Issue 16's whole-body goal: our velocity CQP step against mink's on the same 15-DOF scene, in
the same run, both scored by our SceneGraph referee.

The scenario is ``diagrams/whole_body.yaml`` (``vfi-drake whole-body``'s velocity run: 15 joints,
the cup to 2 cm above the table with the left hand, the right hand across the body, every
collision-geometry pair protected, 50 Hz, 12 s). Both sides start from its initial state and are
integrated the way its station integrates (``q ← q + Δt·q̇``, the velocity state = the last
command), step by step, **interleaved** (ours one step, mink one step, …), so that both see the
same machine load:

* **ours**: the scenario's velocity controller (eq. 1, first-order VFIs with every safety feature
  of the closed loop) evaluated through its ports, exactly as the simulator does (``state`` fixed,
  ``command`` evaluated), per QP backend (daqp, the fastest; osqp, the default);
* **mink** on an MJCF of the same scene written from our model at run time (``mjcf_export.py``:
  the same joint tree, limits and convex collision hulls, the table as a box), with tasks and
  limits matched to ours as far as mink can express them: :data:`MODEL_DIFFERENCES` says where
  it cannot (it goes into the JSON). Its gains: mink's defaults (``mink/*``) and, with
  ``--matched``, ours (``mink_matched/*``).

A mink step is ``Configuration.update(q)`` + the target update + ``solve_ik``; ours is the
controller's cache evaluation from the state. Both trajectories are then replayed through our
plant: the referee's minimum signed distance over the protected pairs and SceneGraph's
penetrating steps, plus MuJoCo's ``mj_geomDistance`` over the same pairs as a cross-check.

    python benchmarks/whole_body.py [--duration 12] [--solvers daqp osqp] [--mink-solvers daqp quadprog osqp]
                                    [--matched] [--json out.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import git_commit, machine, stats_us, with_solver, write_json  # noqa: E402
from mjcf_export import MjcfScene, scenario_mjcf  # noqa: E402

from vfi_drake.robot.scenario import Scenario, load_scenario  # noqa: E402
from vfi_drake.robot.scene import SceneModel, make_controller, make_controller_plant  # noqa: E402
from vfi_drake.robot.station import CollisionPair  # noqa: E402
from vfi_drake.runs.referee import Referee  # noqa: E402
from vfi_drake.runs.whole_body import scene_constraint  # noqa: E402

SCENARIO = "whole_body"
#: mink's documented default gains (CollisionAvoidanceLimit, ConfigurationLimit).
MINK_DEFAULT_GAINS = {"collision": 0.85, "configuration": 0.95}
GOAL = "whole body, 15 DOF, every pair protected: median step ≤ mink's, zero penetrations where mink penetrates"


@dataclass
class Trajectory:
    """One run's logged states (t_k, q_k before the step at t_k), its step times and failures."""

    t: list = field(default_factory=list)
    q: list = field(default_factory=list)
    step_s: list = field(default_factory=list)
    cpu_s: list = field(default_factory=list)
    inner_step_s: list = field(default_factory=list)
    breakdown_s: list = field(default_factory=list)
    failures: int = 0


class OursRun:
    """Our velocity controller on its own controller plant, stepped through its ports."""

    def __init__(self, scenario: Scenario, solver: str) -> None:
        self.name = f"ours/{solver}"
        self.scenario = s = with_solver(scenario, solver)
        plant = make_controller_plant(s)
        self.controller = make_controller(s.mode, plant, s.controller, s.controlled_joints, s)
        self.context = self.controller.CreateDefaultContext()
        self._state = self.controller.GetInputPort("state")
        self._command = self.controller.GetOutputPort("command")
        self._diagnostics = self.controller.GetOutputPort("diagnostics")
        self.q = s.initial_q().astype(float)
        self.v = np.zeros(plant.num_velocities())
        self.dt = s.time_step
        self.log = Trajectory()

    def step(self, t: float) -> np.ndarray:
        self.context.SetTime(t)
        self._state.FixValue(self.context, np.concatenate([self.q, self.v]))
        return np.array(self._command.Eval(self.context))

    def record(self, t: float, cmd: np.ndarray, elapsed: float, cpu: float) -> None:
        diag = self._diagnostics.Eval(self.context)
        self.log.t.append(t)
        self.log.q.append(self.q.copy())
        self.log.step_s.append(elapsed)
        self.log.cpu_s.append(cpu)
        self.log.inner_step_s.append(diag.step_time_s)
        self.log.breakdown_s.append(dict(diag.timings_s))
        self.log.failures += int(diag.fallback)
        self.q = self.q + self.dt * cmd
        self.v = cmd


def _mink_point_to_plane_task(mink, mujoco):
    class MinkPointToPlaneTask(mink.Task):
        """``e = nᵀ(p − o) − target`` of a site's origin ``p``, ``J = nᵀ J_p`` (our point_to_plane)."""

        def __init__(self, model, site: str, normal, origin, target: float, cost: float, gain: float) -> None:
            super().__init__(cost=np.array([cost], float), gain=gain)
            self.model = model
            self.site_id = model.site(site).id
            n = np.asarray(normal, float)
            self.normal = n / np.linalg.norm(n)
            self.origin = np.asarray(origin, float)
            self.target = float(target)
            self._jac = np.zeros((3, model.nv))

        def compute_error(self, configuration):
            p = configuration.data.site_xpos[self.site_id]
            return np.array([self.normal @ (p - self.origin) - self.target])

        def compute_jacobian(self, configuration):
            mujoco.mj_jacSite(self.model, configuration.data, self._jac, None, self.site_id)
            return (self.normal @ self._jac)[None, :]

    return MinkPointToPlaneTask


def _mink_exact_pairs_limit(mink):
    class ExactPairsCollisionAvoidanceLimit(mink.CollisionAvoidanceLimit):
        """mink's collision limit over exactly the given geom pairs (our protected set): mink's
        weld/parent heuristics would otherwise drop pairs our referee scores."""

        def _construct_geom_id_pairs(self, geom_pairs):
            ids = {tuple(sorted((self.model.geom(a).id, self.model.geom(b).id)))
                   for ga, gb in geom_pairs for a in ga for b in gb}
            return sorted(ids)

    return ExactPairsCollisionAvoidanceLimit


def protected_pairs(scenario: Scenario, mjcf: MjcfScene) -> list[tuple[str, str]]:
    """Our scene-collision constraint's pairs as MJCF geom names (one geometry per body here)."""
    cfg = scene_constraint(scenario)
    referee = Referee(scenario)
    con = referee.constraints[referee.names.index(cfg.name)]
    by_body: dict[str, list[str]] = {}
    for g, b in mjcf.geom_body.items():
        by_body.setdefault(b, []).append(g)
    out = []
    for a, b in con.body_pairs:
        if len(by_body[a]) != 1 or len(by_body[b]) != 1:
            raise NotImplementedError(f"pair {a}|{b}: bodies with several collision geometries")
        out.append((by_body[a][0], by_body[b][0]))
    return out


class MinkRun:
    """mink on the exported MJCF (module docstring)."""

    def __init__(self, scenario: Scenario, mjcf: MjcfScene, pairs: list[tuple[str, str]], solver: str,
                 gains: str = "mink") -> None:
        import warnings

        import mink
        import mujoco
        from qpsolvers.warnings import SparseConversionWarning

        # qpsolvers converts mink's dense matrices for OSQP every step (part of mink's step).
        warnings.filterwarnings("ignore", category=SparseConversionWarning)
        self.name = f"mink/{solver}" if gains == "mink" else f"mink_{gains}/{solver}"
        self.solver = solver
        self.scenario = scenario
        ctrl = scenario.controller
        dt = self.dt = scenario.time_step
        if set(scenario.controlled_joints) != set(mjcf.joints):
            raise NotImplementedError("mink peer: every joint must be controlled")
        self.model = model = mjcf.model()
        self.qi = mjcf.qpos_index(model)
        self.configuration = mink.Configuration(model)
        alpha = ctrl.eta * dt
        self.damping = ctrl.damping**2
        self.tasks = []
        self._frame_targets = []
        tasks = ctrl.task.tasks if ctrl.task.kind == "multi" else [ctrl.task]
        PointToPlane = _mink_point_to_plane_task(mink, mujoco)
        for i, task in enumerate(tasks):
            site = f"task{i}"
            if task.kind == "point_to_plane":
                if task.plane.frame != "world":
                    raise NotImplementedError("point_to_plane: planes in the world frame only")
                self.tasks.append(PointToPlane(model, site, task.plane.normal, task.plane.p, task.target_distance,
                                               task.weight, alpha))
            elif task.kind == "point_position":
                w = np.asarray(task.weights, float)
                if task.trajectory is not None or not np.allclose(w, w[0]):
                    raise NotImplementedError("point_position: fixed targets with equal weights only")
                ft = mink.FrameTask(site, "site", position_cost=float(w[0]), orientation_cost=0.0, gain=alpha)
                self.tasks.append(ft)
                self._frame_targets.append((ft, model.site(site).id, np.asarray(task.target, float)))
            else:
                raise NotImplementedError(f"task kind {task.kind!r} has no mink counterpart here")
        if gains == "mink":
            g_col, g_cfg = MINK_DEFAULT_GAINS["collision"], MINK_DEFAULT_GAINS["configuration"]
        elif gains == "matched":
            g_col, g_cfg = ctrl.vfi.eta * dt * dt, ctrl.vfi.eta * dt
        else:
            raise ValueError(f"gains {gains!r}: 'mink' or 'matched'")
        self.gains = {"collision": g_col, "configuration": g_cfg, "task": alpha, "damping": self.damping}
        plant = make_controller_plant(scenario)
        speed = np.asarray(plant.GetVelocityUpperLimits(), float)
        if ctrl.max_joint_speed is not None:
            speed = np.minimum(speed, ctrl.max_joint_speed)
        cfg = scene_constraint(scenario)
        Exact = _mink_exact_pairs_limit(mink)
        self.collision = Exact(model, [([a], [b]) for a, b in pairs], gain=g_col,
                               minimum_distance_from_collisions=cfg.d_safe,
                               collision_detection_distance=cfg.influence_distance)
        self.mink_filtered_pairs = len(mink.CollisionAvoidanceLimit(model, [([a], [b]) for a, b in pairs]).geom_id_pairs)
        self.limits = [mink.ConfigurationLimit(model, gain=g_cfg),
                       mink.VelocityLimit(model, {j: float(speed[k]) for k, j in enumerate(mjcf.joints)}),
                       self.collision]
        self._SE3, self._SO3, self._solve_ik, self._NoSolution = mink.SE3, mink.SO3, mink.solve_ik, mink.NoSolutionFound
        self.q = scenario.initial_q().astype(float)  # Drake order
        self.log = Trajectory()
        self._failed = False

    def step(self, t: float) -> np.ndarray:
        qm = np.zeros(self.model.nq)
        qm[self.qi] = self.q
        conf = self.configuration
        conf.update(qm)
        for ft, sid, target in self._frame_targets:
            R = self._SO3.from_matrix(conf.data.site_xmat[sid].reshape(3, 3))
            ft.set_target(self._SE3.from_rotation_and_translation(R, target))
        try:
            v = self._solve_ik(conf, self.tasks, self.dt, self.solver, damping=self.damping, limits=self.limits)
            self._failed = False
        except self._NoSolution:
            v = np.zeros(self.model.nv)
            self._failed = True
        return v[self.qi]

    def record(self, t: float, cmd: np.ndarray, elapsed: float, cpu: float) -> None:
        self.log.t.append(t)
        self.log.q.append(self.q.copy())
        self.log.step_s.append(elapsed)
        self.log.cpu_s.append(cpu)
        self.log.failures += int(self._failed)
        self.q = self.q + self.dt * cmd


def run_interleaved(runs: list, steps: int, dt: float) -> None:
    """Step every run once per control period, one after the other, timing each step: wall time
    (the goal's figure) and this process's CPU time (less sensitive to the other jobs of a shared
    machine, which preempt a long step more often than a short one)."""
    for k in range(steps):
        t = k * dt
        for r in runs:
            c0, t0 = time.process_time(), time.perf_counter()
            cmd = r.step(t)
            elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
            r.record(t, cmd, elapsed, cpu)
    for r in runs:  # the state after the last step, as the closed loop's log ends
        r.log.t.append(steps * dt)
        r.log.q.append(r.q.copy())


def penetrations(scene: SceneModel, q: np.ndarray) -> list:
    """SceneGraph's penetrating pairs at ``q`` (the station's collision referee's report)."""
    scene.set_positions(q)
    inspector = scene.scene_graph.model_inspector()
    plant = scene.plant

    def body(g):
        b = plant.GetBodyFromFrameId(inspector.GetFrameId(g))
        return b.name() if b is not None else inspector.GetName(g)

    return [CollisionPair(body(p.id_A), body(p.id_B), float(p.depth))
            for p in scene.query_object().ComputePointPairPenetration()]


def task_errors(scenario: Scenario, scene: SceneModel, q: np.ndarray) -> np.ndarray:
    """‖x̃‖ of each task of the scenario at ``q`` (point_to_plane, point_position), on our plant."""
    ctrl = scenario.controller
    tasks = ctrl.task.tasks if ctrl.task.kind == "multi" else [ctrl.task]
    plant, ctx = scene.plant, scene.plant_context
    scene.set_positions(q)
    out = []
    for task in tasks:
        p = plant.GetFrameByName(task.point.frame).CalcPoseInWorld(ctx).multiply(np.asarray(task.point.p, float))
        if task.kind == "point_to_plane":
            X = plant.GetFrameByName(task.plane.frame).CalcPoseInWorld(ctx)
            n = X.rotation().multiply(np.asarray(task.plane.normal, float))
            n = n / np.linalg.norm(n)
            out.append(abs(float(n @ (p - X.multiply(np.asarray(task.plane.p, float)))) - task.target_distance))
        else:
            out.append(float(np.linalg.norm(p - np.asarray(task.target, float))))
    return np.array(out)


def score(run, scenario: Scenario, referee: Referee, scene: SceneModel, model, mjcf, pairs) -> dict:
    """The referee's verdict of one run's trajectory (replayed through our plant) and its timings."""
    t = np.array(run.log.t)
    q = np.array(run.log.q)
    collisions = [penetrations(scene, qk) for qk in q]
    verdict = referee.score(t, q, collisions)
    cfg = scene_constraint(scenario)
    worst = verdict.worst
    errors = task_errors(scenario, scene, run.q)
    out = {"step_us": stats_us(run.log.step_s[1:]),  # the first step includes one-off setup
           "step_cpu_us": stats_us(run.log.cpu_s[1:]),
           "steps": len(t), "qp_failures": run.log.failures,
           "min_distance_mm": 1e3 * (worst[cfg.name] + cfg.d_safe),
           "min_distance_pair": verdict.closest.get(cfg.name, ""),
           "penetration_steps": verdict.penetration_steps,
           "penetrating_bodies": verdict.penetrating_bodies,
           "max_penetration_mm": 1e3 * verdict.max_penetration_m,
           "worst_margins": worst, "violated": verdict.violated,
           "mujoco_min_distance_mm": 1e3 * mjcf.min_distance(model, pairs, q),
           "final_task_errors_m": errors.tolist()}
    if run.log.inner_step_s:
        out["controller_step_us"] = stats_us(run.log.inner_step_s[1:])
        for key in run.log.breakdown_s[-1]:
            out[f"{key}_us"] = stats_us([b.get(key, np.nan) for b in run.log.breakdown_s[1:]])
    if isinstance(run, MinkRun):
        out["gains"] = run.gains
        out["pairs"] = len(run.collision.geom_id_pairs)
        out["pairs_mink_filters_keep"] = run.mink_filtered_pairs
    return out


def available(solvers: list[str], mink_side: bool) -> list[str]:
    if mink_side:
        import qpsolvers

        return [s for s in solvers if s in qpsolvers.available_solvers]
    mods = {"daqp": "daqp", "osqp_persistent": "osqp"}
    return [s for s in solvers if s not in mods or importlib.util.find_spec(mods[s])]


def goals(runs: dict, ours: list[str], peers: list[str]) -> list[dict]:
    """Issue 16's whole-body goal, per our backend against each of ``peers``: ratio of wall-time
    medians ≤ 1 and no penetration of ours (with the peer's penetrations next to it); the CPU-time
    ratio and each side's violated constraints (the referee's) alongside."""
    out = []
    for peer in peers:
        p = runs.get(peer)
        for key in ours:
            o = runs[key]
            if p is None:
                out.append({"goal": GOAL, "run": f"{key} vs {peer}", "status": "not measured"})
                continue
            ratio = o["step_us"]["median"] / p["step_us"]["median"]
            ok = ratio <= 1.0 and o["penetration_steps"] == 0 and o["min_distance_mm"] >= 0.0
            out.append({"goal": GOAL, "run": f"{key} vs {peer}", "ours_median_us": o["step_us"]["median"],
                        "peer_median_us": p["step_us"]["median"], "ratio": ratio, "target": 1.0,
                        "status": "met" if ok else "not met",
                        "ours_min_distance_mm": o["min_distance_mm"], "peer_min_distance_mm": p["min_distance_mm"],
                        "ours_penetrations": o["penetration_steps"], "peer_penetrations": p["penetration_steps"],
                        "cpu_ratio": o["step_cpu_us"]["median"] / p["step_cpu_us"]["median"],
                        "ours_violated": ", ".join(o["violated"]) or "none",
                        "peer_violated": ", ".join(p["violated"]) or "none"})
    return out


def measure(duration: float | None, solvers: list[str], mink_solvers: list[str], matched: bool) -> dict:
    scenario = load_scenario(SCENARIO)
    if duration is not None:
        scenario = scenario.replace(duration=duration)
    cfg = scene_constraint(scenario)
    mjcf, scene = scenario_mjcf(scenario, task_points(scenario))
    pairs = protected_pairs(scenario, mjcf)
    runs: list = []
    kernel = kernel_first_call()
    ours = [OursRun(scenario, s) for s in available(solvers, False)]
    peers = [MinkRun(scenario, mjcf, pairs, s) for s in available(mink_solvers, True)]
    if matched and peers:
        peers.append(MinkRun(scenario, mjcf, pairs, peers[0].solver, gains="matched"))
    # Alternate ours and mink in the step order.
    for i in range(max(len(ours), len(peers))):
        runs += ours[i:i + 1] + peers[i:i + 1]
    start = time.perf_counter()
    run_interleaved(runs, scenario.num_steps, scenario.time_step)
    wall = time.perf_counter() - start
    referee = Referee(scenario)
    model = mjcf.model()
    scored = {r.name: score(r, scenario, referee, scene, model, mjcf, pairs) for r in runs}
    # The goal's peer: mink with daqp (its fastest here) and its own gains; then with ours.
    first = next((r.name for r in peers if r.name == "mink/daqp"), peers[0].name if peers else "mink/daqp")
    compared = [first] + [r.name for r in peers if r.name.startswith("mink_matched/")]
    return {"scenario": scenario.name, "dof": len(scenario.controlled_joints), "protected_pairs": len(pairs),
            "d_safe_m": cfg.d_safe, "influence_distance_m": cfg.influence_distance,
            "duration_s": scenario.duration, "time_step_s": scenario.time_step,
            "wall_s": wall, "feature_kernel": kernel,
            "runs": scored, "goals": goals(scored, [r.name for r in ours], compared)}


def kernel_first_call() -> dict:
    """The first calls of the compiled kernels of the scene-collision rows
    (``vfi_drake.core.shape_kernel``, ``vfi_drake.core.row_kernel``), timed before any run
    starts: numba compiles them (``compiled``) unless its cache beside the modules holds the
    machine code already, which it then loads."""
    from vfi_drake.core import row_kernel
    from vfi_drake.core.shape_batch import warm_up
    from vfi_drake.core.shape_kernel import feature_kernel

    features_s, rows_s = warm_up(), row_kernel.warm_up()
    misses = sum(feature_kernel.stats.cache_misses.values()) + sum(row_kernel.normal_rows_kernel.stats.cache_misses.values())
    return {"first_call_s": features_s + rows_s, "features_s": features_s, "rows_s": rows_s, "compiled": bool(misses)}


def task_points(scenario: Scenario) -> dict:
    ctrl = scenario.controller
    tasks = ctrl.task.tasks if ctrl.task.kind == "multi" else [ctrl.task]
    return {f"task{i}": (t.point.frame, tuple(t.point.p)) for i, t in enumerate(tasks)}


#: How the mink side differs from ours, beyond what the MJCF export carries over unchanged (the
#: joint tree, axes and limits, FK pinned to 1e-9 by tests/test_benchmark_whole_body.py; the
#: convex hulls of the collision meshes, the cup cylinder, the table box; the protected pairs).
MODEL_DIFFERENCES = [
    "cup task: a mink.Task subclass (1-D point-to-plane distance, e = n^T(p - o) - target, J = n^T J_p) with our "
    "weight, gain eta*dt and damping lambda^2 (mink's objective in dq is ours in qdot times dt^2); mink's "
    "FrameTask is 3-D/6-D and cannot express a 1-D plane task",
    "right-hand task: mink.FrameTask, position cost = our weight, orientation cost 0, target rotation reset to the "
    "current one each step (its error is then our position error)",
    "cup cone (phi_safe 0.1 rad): ours only, mink has no cone limit; the referee scores it for both",
    "collision: mink's CollisionAvoidanceLimit (first-order, G dq <= gain*(d - d_min)/dt, MuJoCo mj_geomDistance "
    "witness normals) over our protected pairs (mink's own weld/parent filters would drop some), d_min = our d_safe, "
    "detection distance = our influence distance; its gain is mink's default 0.85 (run 'mink/*') or, in "
    "'mink_matched/*', eta*dt^2 (the same approach rate as our VFI); ours are the scenario's scene_collision VFIs as "
    "'vfi-drake whole-body' runs them (every safety feature of its controller on)",
    "joint limits: mink ConfigurationLimit (gain 0.95, or eta*dt matched) vs our joint_limits VFI; velocity limits "
    "the same numbers (mink VelocityLimit)",
    "distances: MuJoCo's convex CCD (ccd_tolerance 1e-9) on mink's side, SceneGraph on ours; the referee replays "
    "both trajectories through SceneGraph",
    "on QP failure mink commands zero velocity (counted in qp_failures); ours runs its fallback",
]


def uptime() -> dict:
    """``uptime``'s numbers: seconds since boot and the 1/5/15-minute load averages."""
    try:
        up_s = float(Path("/proc/uptime").read_text().split()[0])
    except OSError:
        up_s = float("nan")
    return {"up_s": up_s, "loadavg": list(os.getloadavg())}


def versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("drake", "mink", "mujoco", "qpsolvers", "daqp", "quadprog", "osqp", "numpy", "numba"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def print_result(rep: dict) -> None:
    print(f"\n{rep['scenario']}: {rep['dof']} DOF, {rep['protected_pairs']} protected pairs, d_safe "
          f"{1e3 * rep['d_safe_m']:.0f} mm, {rep['duration_s']:g} s at {1 / rep['time_step_s']:.0f} Hz; "
          f"load average (1 min) {rep['machine']['loadavg_before'][0]:.2f} before, "
          f"{rep['machine']['loadavg_after'][0]:.2f} after")
    k = rep["feature_kernel"]
    print(f"feature kernel's first call: {k['first_call_s']:.2f} s "
          f"({'compiled' if k['compiled'] else 'loaded from numba cache'})")
    print(f"{'run':22s} {'median':>8s} {'p90':>8s} {'p99':>8s} µs  {'min d':>8s} mm {'(MuJoCo)':>9s}  "
          f"{'pen. steps':>10s} {'max pen':>8s}  fails  task errors [m]")
    for key, r in rep["runs"].items():
        st = r["step_us"]
        print(f"{key:22s} {st['median']:8.1f} {st['p90']:8.1f} {st['p99']:8.1f}     {r['min_distance_mm']:8.2f}    "
              f"{r['mujoco_min_distance_mm']:9.2f}  {r['penetration_steps']:10d} {r['max_penetration_mm']:8.2f}  "
              f"{r['qp_failures']:5d}  {' '.join(f'{e:.4f}' for e in r['final_task_errors_m'])}")
    print("goals:")
    for g in rep["goals"]:
        if g["status"] == "not measured":
            print(f"  {g['run']}: not measured")
            continue
        print(f"  {g['run']}: {g['ours_median_us']:.0f} / {g['peer_median_us']:.0f} µs = {g['ratio']:.2f}× "
              f"(target ≤ {g['target']:g}×); min distance {g['ours_min_distance_mm']:.2f} / "
              f"{g['peer_min_distance_mm']:.2f} mm; penetrating steps {g['ours_penetrations']} / "
              f"{g['peer_penetrations']}: {g['status']}  (CPU time {g['cpu_ratio']:.2f}×)")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: the scenario's)")
    ap.add_argument("--solvers", nargs="*", default=["daqp", "osqp"], help="our QP backends")
    ap.add_argument("--mink-solvers", nargs="*", default=["daqp", "quadprog", "osqp"], help="qpsolvers names")
    ap.add_argument("--matched", action="store_true", help="also run mink with our gains (module docstring)")
    ap.add_argument("--json", type=Path, default=None, help="write the result to this file")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    m0, up0 = machine(), uptime()
    rep = measure(args.duration, args.solvers, args.mink_solvers, args.matched)
    up1 = uptime()
    argv_used = argv if argv is not None else sys.argv[1:]
    result = {"command": " ".join(["python benchmarks/whole_body.py", *argv_used]), "commit": git_commit(),
              "machine": {"cpu": m0["cpu"], "nproc": m0["nproc"], "python": m0["python"],
                          "load_avg_1min": m0["load_avg_1min"],
                          "uptime_before": up0, "uptime_after": up1,
                          "loadavg_before": up0["loadavg"],
                          "loadavg_after": up1["loadavg"]},
              "versions": versions(), "model_differences": MODEL_DIFFERENCES,
              **rep}
    if not args.quiet:
        print_result(result)
    if args.json is not None:
        write_json(args.json, result)
        if not args.quiet:
            print(f"\nwrote {args.json}")
    sys.stdout.flush()
    return result


if __name__ == "__main__":
    main()
