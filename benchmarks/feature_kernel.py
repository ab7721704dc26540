"""The measurement behind the compiled feature kernel (``vfi_drake/core/shape_kernel.py``): the
numpy ``features_at`` it replaced (``tests/shape_batch_reference.py``) against the kernel, on the
very calls the whole-body velocity run makes, interleaved call by call.

The calls are recorded from ``benchmarks/whole_body.py``'s ``ours/daqp`` loop (the scenario's
closed loop through the controller's ports), then each is timed with both implementations,
alternately, ``--repeats`` times (the last pass is reported); both answers are compared (ids
equal, values to rounding). The kernel's first call (compile or load from numba's cache) is
timed apart, before anything else.

    python benchmarks/feature_kernel.py [--duration 12] [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
from _common import git_commit, stats_us, write_json  # noqa: E402
from whole_body import SCENARIO, OursRun, kernel_first_call  # noqa: E402

import vfi_drake.core.shape_cache as shape_cache  # noqa: E402
from vfi_drake.core.shape_batch import features_at  # noqa: E402
from vfi_drake.robot.scenario import load_scenario  # noqa: E402


def recorded_calls(duration: float | None) -> list:
    """The ``features_at`` calls of the whole-body velocity run (daqp), in order."""
    scenario = load_scenario(SCENARIO)
    if duration is not None:
        scenario = scenario.replace(duration=duration)
    run = OursRun(scenario, "daqp")
    calls = []
    kernel = shape_cache.features_at

    def capture(*args, **kwargs):
        calls.append((args, kwargs))
        return kernel(*args, **kwargs)

    shape_cache.features_at = capture
    try:
        for k in range(scenario.num_steps):
            t = k * run.dt
            cmd = run.step(t)
            run.record(t, cmd, 0.0, 0.0)
    finally:
        shape_cache.features_at = kernel
    return calls


def compare(calls: list, repeats: int) -> dict:
    from shape_batch_reference import features_at as reference

    t_np, t_nb, worst = [], [], 0.0
    for rep in range(repeats):
        for args, kwargs in calls:
            t0 = time.perf_counter()
            a = reference(*args, **kwargs)
            t1 = time.perf_counter()
            b = features_at(*args, **kwargs)
            t2 = time.perf_counter()
            if rep == repeats - 1:
                t_np.append(t1 - t0)
                t_nb.append(t2 - t1)
                for fa, fb in zip(a, b):
                    if not np.array_equal(fa.ids, fb.ids):
                        raise AssertionError("the kernel and the numpy reference found different features")
                    for x, y in ((fa.d, fb.d), (fa.p_A, fb.p_A), (fa.p_B, fb.p_B)):
                        worst = max(worst, float(np.abs(x - y).max(initial=0.0)))
    numpy_us, kernel_us = stats_us(t_np), stats_us(t_nb)
    return {"calls": len(t_np), "numpy_us": numpy_us, "kernel_us": kernel_us,
            "ratio_median": numpy_us["median"] / kernel_us["median"], "max_abs_difference_m": worst}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="seconds of the run (default: the scenario's)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    load0 = os.getloadavg()
    first = kernel_first_call()
    calls = recorded_calls(args.duration)
    result = {"command": " ".join(["python benchmarks/feature_kernel.py", *(argv or sys.argv[1:])]),
              "commit": git_commit(), "load_avg_before": list(load0), "feature_kernel": first,
              **compare(calls, args.repeats), "load_avg_after": list(os.getloadavg())}
    print(f"feature kernel's first call: {first['first_call_s']:.2f} s "
          f"({'compiled' if first['compiled'] else 'loaded from numba cache'})")
    print(f"{result['calls']} features_at calls of the whole-body run, interleaved: numpy median "
          f"{result['numpy_us']['median']:.1f} µs (p90 {result['numpy_us']['p90']:.1f}), kernel median "
          f"{result['kernel_us']['median']:.1f} µs (p90 {result['kernel_us']['p90']:.1f}): "
          f"{result['ratio_median']:.1f}×; largest difference {result['max_abs_difference_m']:.1g} m; "
          f"1-min load {load0[0]:.2f} before, {result['load_avg_after'][0]:.2f} after")
    if args.json is not None:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
