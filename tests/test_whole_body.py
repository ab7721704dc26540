"""15 DOF, both hands with tasks, every collision pair protected by SceneGraph-driven VFIs:
SceneGraph reports no penetration and the minimum protected distance stays ≥ d_safe − 1 mm in
velocity and torque mode, while the unconstrained QP drives the arms into each other and the
torso."""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import json
import os
import platform
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from vfi_drake.runs.closed_loop import simulate
from vfi_drake.robot.model import POPPY_JOINTS
from vfi_drake.control.tasks.multi import MultiTaskConfig
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.runs.referee import referee_log
from vfi_drake.runs.reports import summarize
from vfi_drake.runs.whole_body import main

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-3
TORSO = {"pelvis", "abs_motors", "abdomen", "spine", "bust_motors", "chest", "neck", "head"}


def _scene_name(scenario) -> str:
    return next(c.name for c in scenario.controller.constraints if isinstance(c, SceneCollisionConstraintConfig))


def _d_safe(scenario) -> float:
    return next(c.d_safe for c in scenario.controller.constraints if isinstance(c, SceneCollisionConstraintConfig))


@pytest.fixture(scope="module")
def velocity_runs():
    scenario = load_scenario("whole_body")
    out = {}
    for constrained in (True, False):
        s = scenario.with_controller(constrained=constrained)
        log = simulate(s)
        out[constrained] = (s, log, referee_log(log))
    return out


def test_scenario_controls_all_joints_with_a_two_hand_task():
    scenario = load_scenario("whole_body")
    assert sorted(scenario.controlled_joints) == sorted(POPPY_JOINTS)
    task = scenario.controller.task
    assert isinstance(task, MultiTaskConfig)
    built = task.build(make_controller_plant(scenario))
    assert built.size == 4 and [s.stop - s.start for s in built.slices] == [1, 3]
    kinds = {c.kind for c in scenario.controller.constraints}
    assert {"scene_collision", "joint_limits", "cone"} <= kinds
    torque = load_scenario("whole_body_torque")
    assert torque.mode == "torque" and torque.controlled_joints == scenario.controlled_joints


def test_velocity_cqp_keeps_every_pair_at_d_safe(velocity_runs):
    scenario, log, verdict = velocity_runs[True]
    d_safe = _d_safe(scenario)
    assert verdict.penetration_steps == 0
    assert verdict.worst[_scene_name(scenario)] >= -TOL
    assert not log.fallback.any()
    s = summarize(scenario, log, verdict)
    assert s["min_protected_distance_m"] >= d_safe - TOL
    assert s["constraints_respected"] and s["max_cup_angle_rad"] <= 0.1 + TOL
    # Both hands get (close to) their targets despite the detour.
    assert log.task_error[-1] < 0.02


def test_without_the_rows_the_arms_hit_each_other_and_the_torso(velocity_runs):
    _, log, verdict = velocity_runs[False]
    pairs = {frozenset((p.body_a, p.body_b)) for c in log.collisions for p in c}
    assert verdict.penetration_steps > 0
    assert "collision" in verdict.violated
    assert any(all(b.startswith(("l_", "cup")) or b.startswith("r_") for b in p) and
               any(b.startswith("l_") for b in p) and any(b.startswith("r_") for b in p) for p in pairs)
    assert any(p & TORSO and any(b.startswith("r_") for b in p) for p in pairs)


def test_torque_cqp_keeps_every_pair_at_d_safe():
    # 0–6 s at 1 kHz: the arms sweep along the chest and shoulders from ~1.5 s to ~5.5 s; there
    # the pure finite-difference drift made the QP infeasible (t ≈ 1.85 s) and the fixed-normal
    # drift with the controller's gains let chest|r_upper_arm reach 8.5 mm (t ≈ 6 s).
    scenario = load_scenario("whole_body_torque").replace(duration=6.0)
    cfg = next(c for c in scenario.controller.constraints if isinstance(c, SceneCollisionConstraintConfig))
    assert cfg.drift == "hybrid"
    log = simulate(scenario)
    verdict = referee_log(log)
    assert not log.fallback.any()
    assert verdict.penetration_steps == 0
    assert all(len(c) == 0 for c in log.collisions)
    assert verdict.worst[_scene_name(scenario)] >= -TOL
    assert verdict.respected
    assert np.isfinite(log.q).all()


def test_main_writes_summary_csv_and_figure(tmp_path):
    rc = main(argparse.Namespace(mode="velocity", out=str(tmp_path), duration=1.0))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) == {"velocity_qp", "velocity_cqp"}
    assert summary["velocity_cqp"]["scenegraph_collisions"] == 0
    assert summary["velocity_cqp"]["min_protected_distance_m"] >= _d_safe(load_scenario("whole_body")) - TOL
    assert rc == 0
    header = (tmp_path / "velocity_cqp.csv").read_text().splitlines()[0]
    assert "margin_collision_m" in header
    assert (tmp_path / "whole_body.png").stat().st_size > 10_000
    # run.json (runs.reports.provenance): the command this call stands for, and where it ran.
    run = json.loads((tmp_path / "run.json").read_text())
    assert set(run) == {"command", "commit", "git_modified", "started_utc", "machine"}
    assert run["command"] == f"vfi-drake whole-body --mode velocity --out {tmp_path} --duration 1"
    datetime.datetime.strptime(run["started_utc"], "%Y-%m-%dT%H:%M:%SZ")  # raises if not UTC ISO 8601
    assert isinstance(run["git_modified"], list) and all(isinstance(f, str) and f for f in run["git_modified"])
    if (ROOT / ".git").exists():  # a checkout: the commit is one of its commits (not HEAD: others may commit meanwhile)
        assert re.fullmatch(r"[0-9a-f]{7,40}", run["commit"]), run["commit"]
        kind = subprocess.run(["git", "cat-file", "-t", run["commit"]], cwd=ROOT, capture_output=True, text=True)
        assert kind.stdout.strip() == "commit", run["commit"]
    machine = run["machine"]
    assert set(machine) == {"cpu", "cpus", "python", "drake", "load_avg_1min"}
    assert (machine["cpus"], machine["python"]) == (os.cpu_count(), platform.python_version())
    assert machine["drake"] == importlib.metadata.version("drake") and machine["load_avg_1min"] >= 0.0
