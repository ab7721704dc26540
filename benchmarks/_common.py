"""Shared helpers for the benchmarks: machine description, percentiles, closed-loop timing."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
from pathlib import Path

import numpy as np

from vfi_drake.runs.closed_loop import simulate
from vfi_drake.robot.scenario import Scenario


def machine() -> dict:
    """CPU model and core count, to go next to every figure."""
    model = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model, "nproc": os.cpu_count(), "python": platform.python_version(),
            "load_avg_1min": os.getloadavg()[0]}


def git_commit() -> str:
    """The commit of the vfi_drake being measured (the work tree ``vfi_drake`` is imported from;
    ``+dirty`` if it has changes to tracked files in ``vfi_drake/`` or ``benchmarks/``), and the
    benchmarks' own when they come from another tree, for the JSON."""
    import vfi_drake

    lib = Path(vfi_drake.__file__).resolve().parents[1]
    here = Path(__file__).resolve().parents[1]
    out = _commit_of(lib)
    return out if lib == here else f"{out} (benchmarks/ from {_commit_of(here)})"


def _commit_of(root: Path) -> str:
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "vfi_drake", "benchmarks"],
                               cwd=root, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def write_json(path, data) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1) + "\n")


def stats_us(samples_s) -> dict:
    """median / p90 / p99 in microseconds."""
    x = np.asarray(samples_s, float) * 1e6
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "p99": float(np.percentile(x, 99)), "n": int(len(x))}


def with_solver(scenario: Scenario, solver: str) -> Scenario:
    ctrl = scenario.controller
    return dataclasses.replace(scenario, controller=dataclasses.replace(ctrl, qp=dataclasses.replace(ctrl.qp, solver=solver)))


def closed_loop_timings(scenario: Scenario, min_steps: int) -> tuple[dict, object]:
    """Run ``scenario`` in closed loop long enough for ``min_steps`` control steps and return the
    controller's own per-step timings (diagnostics ``step_time_s`` and ``timings_s``)."""
    steps = scenario.num_steps
    if steps < min_steps:
        scenario = scenario.replace(duration=min_steps * scenario.time_step)
    log = simulate(scenario)
    return log, scenario
