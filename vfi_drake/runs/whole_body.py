"""``vfi-drake whole-body``: the 15-DOF two-hand scenario with SceneGraph-driven collision VFIs.

Runs ``diagrams/whole_body.yaml`` (velocity, 50 Hz) and/or ``whole_body_torque.yaml`` (torque,
1 kHz), each constrained (CQP) and unconstrained (the paper's QP baseline), and writes

- ``summary.json``: per run, the referee's summary (:func:`vfi_drake.runs.reports.summarize`):
  the minimum signed distance over all protected pairs (``min_protected_distance_m``, recomputed
  by SceneGraph from the logged positions, whatever the controller enforced) and its pair,
  SceneGraph's penetration count and the colliding bodies, the cup angle, every constraint's
  worst margin, the task error, QP failures and timings;
- ``<run>.csv`` and ``<run>_rows.csv``: the per-step logs of every run;
- ``whole_body.png``: minimum protected distance and task error over time, QP vs CQP;
- ``run.json``: the command, commit and machine of the run
  (:func:`vfi_drake.runs.reports.provenance`).
"""

from __future__ import annotations

import json
from pathlib import Path

from vfi_drake.robot.scenario import Scenario, load_scenario
from vfi_drake.runs.closed_loop import RunLog, simulate
from vfi_drake.runs.referee import Verdict, referee_log
from vfi_drake.runs.reports import provenance, summarize, write_csv, write_rows_csv

SCENARIOS = {"velocity": "whole_body", "torque": "whole_body_torque"}


def scene_constraint(scenario: Scenario):
    """The scenario's scene-collision constraint config (``None`` if it has none)."""
    return next((c for c in scenario.controller.constraints if c.kind == "scene_collision"), None)


def plot(path: Path, runs: dict[str, tuple[Scenario, RunLog, Verdict]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=False)
    d_safe = 0.0
    for key, (scenario, log, verdict) in runs.items():
        style = "--" if key.endswith("qp") and not key.endswith("cqp") else "-"
        cfg = scene_constraint(scenario)
        if cfg is not None:
            d_safe = cfg.d_safe
            ax1.plot(verdict.t, 1e3 * (verdict.margins_of(cfg.name) + cfg.d_safe), style, label=key)
        ax2.plot(log.t, log.task_error, style, label=key)
    ax1.axhline(1e3 * d_safe, color="r", ls=":", label="d_safe")
    ax1.axhline(0.0, color="k", lw=0.5)
    ax1.set_ylabel("min protected distance [mm]")
    ax2.set_ylabel("task error ‖x̃‖ [m]")
    ax2.set_xlabel("t [s]")
    ax1.legend(fontsize=7)
    ax1.set_title("Whole upper body, 15 DOF: SceneGraph-driven collision VFIs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def command_line(modes: list[str], out: Path, duration: float | None = None) -> str:
    """The ``vfi-drake whole-body`` command of a run."""
    mode = "both" if modes == ["velocity", "torque"] else modes[0]
    return f"vfi-drake whole-body --mode {mode} --out {out}" + ("" if duration is None else f" --duration {duration:g}")


def run(out: Path, modes: list[str], duration: float | None = None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    started = provenance(command_line(modes, out, duration))
    summary: dict = {}
    runs: dict = {}
    for mode in modes:
        base = load_scenario(SCENARIOS[mode])
        if duration is not None:
            base = base.replace(duration=duration)
        for label, constrained in (("qp", False), ("cqp", True)):
            scenario = base.with_controller(constrained=constrained)
            key = f"{mode}_{label}"
            log = simulate(scenario)
            verdict = referee_log(log)
            summary[key] = summarize(scenario, log, verdict)
            write_csv(out / f"{key}.csv", log, verdict)
            write_rows_csv(out / f"{key}_rows.csv", log)
            runs[key] = (scenario, log, verdict)
    plot(out / "whole_body.png", runs)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False))
    (out / "run.json").write_text(json.dumps(started, indent=2, ensure_ascii=False))
    return summary


def main(args) -> int:
    """``vfi-drake whole-body [--mode velocity|torque|both] [--out DIR]``; 0 iff every CQP run
    respected its constraints."""
    mode = getattr(args, "mode", "both") or "both"
    modes = ["velocity", "torque"] if mode == "both" else [mode]
    out = Path(getattr(args, "out", None) or "vfi-results/whole_body")
    summary = run(out, modes, getattr(args, "duration", None))
    for key, s in summary.items():
        print(f"{key:16s} min d = {1e3 * s['min_protected_distance_m']:7.2f} mm ({s['min_protected_pair']}), "
              f"penetrating steps {s['scenegraph_collisions']}, task error {s['final_task_error_m']:.4f} m")
    print(f"wrote {out}/summary.json, *.csv, whole_body.png")
    return 0 if all(s["constraints_respected"] for k, s in summary.items() if k.endswith("cqp")) else 1


__all__ = ["main", "run", "plot", "scene_constraint", "command_line", "SCENARIOS"]
