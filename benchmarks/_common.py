"""Shared helpers for the benchmarks: machine description, percentiles, closed-loop timing."""

from __future__ import annotations

import dataclasses
import os
import platform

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
