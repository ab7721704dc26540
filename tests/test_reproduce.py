"""`vfi-drake reproduce`: every output is written with the documented keys, and the full run gives the committed summary."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from vfi_drake.robot.scenario import DIAGRAMS_DIR
from vfi_drake.runs.reports import summary_table
from vfi_drake.runs.reproduce import reproduce

KEYS = {"final_task_error_m", "max_cup_angle_rad", "min_plane_distance_m", "min_torso_arm_distance_m",
        "max_joint_limit_violation_rad", "scenegraph_collisions", "qp_failures", "steps", "control_period_s",
        "step_time_us_median", "constraints_respected"}


def test_reproduce_writes_everything(tmp_path):
    summary, _ = reproduce(tmp_path, ["velocity", "torque"], meshcat_html=True, duration_scale=0.08)
    assert set(summary) == {"velocity/qp", "velocity/cqp", "torque/qp", "torque/cqp"}
    for run in summary.values():
        assert KEYS <= set(run)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summary))
    for mode in ("velocity", "torque"):
        for key in ("qp", "cqp"):
            assert (tmp_path / f"{mode}_{key}.csv").stat().st_size > 1000
            assert (tmp_path / f"{mode}_{key}.html").stat().st_size > 100_000
        assert (tmp_path / f"{mode}_signals.png").exists() and (tmp_path / f"{mode}_joints.png").exists()
    # Even the shortened CQP runs respect every constraint; the QP ones already tilt the cup.
    assert summary["velocity/cqp"]["constraints_respected"] and summary["torque/cqp"]["constraints_respected"]
    assert summary["velocity/qp"]["max_cup_angle_rad"] > 0.1
    assert "velocity/cqp" in summary_table(summary)


def test_cli_help_lists_subcommands():
    out = subprocess.run([sys.executable, "-m", "vfi_drake", "--help"], capture_output=True, text=True, check=True).stdout
    for cmd in ("reproduce", "simulate", "hardware", "campaign", "whole-body"):
        assert cmd in out


def test_cli_bad_scenario_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: cup_on_table.yaml\ncontroller: {eta: -1}\n")
    (tmp_path / "cup_on_table.yaml").write_text((DIAGRAMS_DIR / "cup_on_table.yaml").read_text())
    res = subprocess.run([sys.executable, "-m", "vfi_drake", "simulate", str(bad), "--no-html", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert "controller.eta = -1" in res.stderr and "Traceback" not in res.stderr


#: The unconstrained torque baseline drives the tilted cup into the table for thousands of
#: 1 kHz contact steps: chaotic, so a change at rounding level (a different summation order, one
#: joint starting 1e-15 rad away) moves its figures by tens of percent. Only its verdict is
#: reproducible, and that is what is pinned for it; every other run is pinned to rounding.
CHAOTIC_RUNS = {"torque/qp"}
VERDICT_KEYS = {"constraints_respected", "task_reached", "violated", "colliding_bodies", "qp_failures", "steps",
                "control_period_s", "lemma1_holds_at_start"}


def test_reproduce_gives_the_committed_summary(tmp_path):
    """The README's results table is rendered from docs/figures/summary.json: the full-length
    experiment must give those numbers (timings excepted), so the table cannot drift."""
    from pathlib import Path

    committed = json.loads((Path(__file__).resolve().parents[1] / "docs" / "figures" / "summary.json").read_text())
    summary, ok = reproduce(tmp_path, ["velocity", "torque"], meshcat_html=False)
    assert ok
    timing = {"step_time_us_median", "solve_time_us_median", "wall_time_s", "realtime_factor"}
    for run, expected in committed.items():
        for key, value in expected.items():
            if key in timing or (run in CHAOTIC_RUNS and key not in VERDICT_KEYS):
                continue
            got = summary[run][key]
            if isinstance(value, float) or (isinstance(value, dict) and all(isinstance(v, float) for v in value.values())):
                # Per-constraint margins are floats too: pinned to rounding like the scalars.
                assert got == pytest.approx(value, rel=1e-9, abs=1e-12), (run, key)
            else:
                assert got == value, (run, key)
    qp = summary["torque/qp"]
    assert qp["scenegraph_collisions"] > 0 and qp["max_cup_angle_rad"] > 0.1  # the baseline's failure, every time
