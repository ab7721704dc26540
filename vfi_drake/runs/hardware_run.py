"""``vfi-drake hardware``: the paper's velocity CQP on the real Poppy (Sec. VI-D), or on pypot's
dummy robot with ``--dry-run``.

The run goes through :func:`vfi_drake.runs.closed_loop.simulate` with ``hardware=True`` and real-time
pacing, so the controller, the step logger and the SceneGraph referee are exactly those of the
simulated runs; only the station's backend is the robot. Outputs in ``--out``:

- ``summary.json``: ``{scenario name: summarize(...) + {"hardware": status counters, timing}}``,
  the format of the simulated runs plus the interface's counters;
- ``<name>.csv``: the per-step log, same columns as ``vfi-drake simulate`` / ``reproduce``;
- ``<name>_hardware.csv``: what the interface saw at every update (measured q, goal written,
  status), written even when the run is interrupted;
- ``<name>.png``: task error, cup angle vs φ_safe and joint positions within their limits.

Outcomes and exit codes (:data:`EXIT_CODES`):

- ``completed``: every reading was fresh; exit 0, or 1 if a constraint was violated;
- ``degraded``: some readings went stale and the bus recovered, so the arm was held (or
  compliant) for a while and those steps are not scored; or torque-off was not confirmed on
  every servo at shutdown. Exit 3 (1 if a constraint was violated on the scored steps);
- ``bus_lost``: a joint had no good reading for ``bus_lost_after_s`` (or none became fresh at
  start-up) and the run ended early. Exit 4 (1 if a constraint was violated on the scored steps);
- ``error``: anything else went wrong (a missing servo, a refused start-up path, a config
  error); exit 2;
- ``interrupted``: Ctrl-C; exit 130.

The robot is shut down (hold, then ``on_shutdown``, torque-off retried on servos that did not
confirm it) on every path out.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import sys
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from vfi_drake.core.config import to_dict
from vfi_drake.robot.hardware.bus import BusLostError
from vfi_drake.robot.hardware.config import HardwareConfig, HardwareStatus
from vfi_drake.robot.hardware.interface import PoppyHardwareInterface
from vfi_drake.robot.hardware.startup import capture_backends
from vfi_drake.robot.model import POPPY_JOINTS, joint_limits
from vfi_drake.robot.scenario import DIAGRAMS_DIR, Scenario, load_scenario
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.runs.closed_loop import RunLog, progress_printer, simulate
from vfi_drake.runs.referee import Referee, Verdict
from vfi_drake.runs.reports import summarize, summary_table, write_csv, write_rows_csv
from vfi_drake.runs.reproduce import cup_angle

DEFAULT_SCENARIO = DIAGRAMS_DIR / "cup_on_table_hardware.yaml"
DEFAULT_OUT = Path("vfi-results/hardware")

#: Exit code of each outcome; a constraint violated on the scored steps gives 1 instead of 0, 3
#: or 4 (see the module docstring).
EXIT_CODES = {"completed": 0, "error": 2, "degraded": 3, "bus_lost": 4, "interrupted": 130}

logger = logging.getLogger(__name__)


def prepare_scenario(file: str | Path | None, dry_run: bool, duration: float | None) -> Scenario:
    """The scenario to run: ``file`` (default :data:`DEFAULT_SCENARIO`) with ``--dry-run`` and
    ``--duration`` applied; a scenario without a ``hardware`` section gets ``HardwareConfig()``."""
    scenario = load_scenario(file if file is not None else DEFAULT_SCENARIO)
    config = scenario.hardware if scenario.hardware is not None else HardwareConfig()
    if dry_run:
        config = dataclasses.replace(config, dry_run=True)
    scenario = scenario.replace(hardware=config)
    if duration is not None:
        scenario = scenario.replace(duration=duration)
    return scenario


def hardware_summary(hw: PoppyHardwareInterface | None) -> dict[str, Any]:
    """Status counters, update timing, the bus's own counters and the shutdown's torque report
    (``{"connected": False}`` when the interface was never created)."""
    if hw is None:
        return {"connected": False}
    out = {"connected": True, "dry_run": hw.config.dry_run, **dataclasses.asdict(hw.last_status),
           **hw.timing_summary(), "startup_steps": hw.startup_steps, "startup_holds": hw.startup_holds,
           "bus_lost": hw.bus_lost, "bus": hw.bus.stats()}
    if hw.bus_lost:
        out["bus_lost_reason"] = hw.bus_lost_reason
    if hw.shutdown_report is not None:
        out["shutdown"] = hw.shutdown_report.as_dict()
    return out


def phase_times(hw: PoppyHardwareInterface | None) -> dict[str, float | None]:
    """Wall time (s) of start-up (connect and start-up move), control (first to last control
    update) and shutdown."""
    t = {} if hw is None else hw.phase_times

    def span(a: str, b: str) -> float | None:
        return float(t[b] - t[a]) if a in t and b in t else None

    return {"startup_s": span("connect_start", "startup_done"), "control_s": span("control_start", "control_end"),
            "shutdown_s": span("shutdown_start", "shutdown_end")}


def stale_mask(log: RunLog, hw: PoppyHardwareInterface | None) -> np.ndarray:
    """Per logged step: whether its state came from a stale reading (the referee skips those)."""
    return hw.stale_at(log.t) if hw is not None else np.zeros(len(log.t), dtype=bool)


def write_hardware_csv(path: Path, hw: PoppyHardwareInterface) -> None:
    """One row per interface update: sim time, wall time, status counters, whether a reading was
    stale and the oldest reading's age, measured q and goal."""
    data = hw.update_log()
    names = [f.name for f in dataclasses.fields(HardwareStatus)]
    wall0 = data["wall"][0] if data["wall"].size else 0.0
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "wall_s"] + names + ["stale", "max_age_ms"] + [f"q_{j}" for j in hw.joint_names]
                   + [f"goal_{j}" for j in hw.joint_names])
        for i in range(data["t"].size):
            w.writerow([f"{data['t'][i]:.4f}", f"{data['wall'][i] - wall0:.4f}"]
                       + [int(x) for x in data["status"][i]] + [int(data["stale"][i]), f"{1e3 * data['max_age_s'][i]:.1f}"]
                       + [f"{x:.6e}" for x in data["q"][i]] + [f"{x:.6e}" for x in data["goal"][i]])


def outcome_of(outcome: str, hw: PoppyHardwareInterface | None) -> str:
    """``completed`` becomes ``bus_lost`` or ``degraded`` when the bus says so."""
    if outcome != "completed" or hw is None:
        return outcome
    if hw.bus_lost:
        return "bus_lost"
    unconfirmed = hw.shutdown_report is not None and hw.shutdown_report.unconfirmed
    return "degraded" if hw.stale_episodes or unconfirmed else "completed"


def plot_run(path: Path, scenario: Scenario, log: RunLog, verdict: Verdict) -> None:
    """Task error, cup angle vs φ_safe, and each controlled joint's position as a fraction of its
    range (0 = lower, 1 = upper limit), so nine joints with different ranges share one panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cone = next((c for c in scenario.controller.constraints if c.kind == "cone"), None)
    lo, hi = joint_limits(make_controller_plant(scenario), scenario.controlled_joints)
    idx = [POPPY_JOINTS.index(j) for j in scenario.controlled_joints]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
    axes[0].plot(log.t, log.task_error)
    axes[0].set_title("task error ‖x̃‖ (m)", fontsize=10)
    axes[1].plot(verdict.t, cup_angle(scenario, verdict), label="cup angle φ")
    if cone is not None:
        axes[1].axhline(cone.phi_safe, color="r", ls="--", lw=1, label="φ_safe")
    axes[1].set_title("cup angle (rad)", fontsize=10)
    axes[1].legend(fontsize=8)
    frac = (log.q[:, idx] - lo) / (hi - lo)
    for k, joint in enumerate(scenario.controlled_joints):
        axes[2].plot(log.t, frac[:, k], lw=1, label=joint)
    for y in (0.0, 1.0):
        axes[2].axhline(y, color="r", ls="--", lw=1)
    axes[2].set_title("joint position within limits (0 = lower, 1 = upper)", fontsize=10)
    axes[2].legend(fontsize=6, ncol=2)
    for ax in axes:
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
    dry = scenario.hardware is not None and scenario.hardware.dry_run
    fig.suptitle(f"{scenario.name}: velocity CQP on {'pypot dummy robot' if dry else 'Poppy'} (measured positions)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(scenario: Scenario, out: Path, stream=sys.stderr) -> tuple[int, dict]:
    """Run ``scenario`` on the robot, write the outputs, return (exit code, summary)."""
    out.mkdir(parents=True, exist_ok=True)
    log: RunLog | None = None
    outcome = "completed"
    error: str | None = None
    hw_cfg = scenario.hardware or HardwareConfig()
    print(f"{scenario.name}: connecting to {'pypot dummy robot' if hw_cfg.dry_run else 'the Poppy'}"
          + (f", moving to the start pose at {hw_cfg.initial_speed_rad_s} rad/s" if hw_cfg.move_to_initial else "")
          + f", then {scenario.duration:g} s of control at {hw_cfg.control_rate_hz:g} Hz (Ctrl-C stops safely)",
          file=stream)
    with capture_backends() as made:
        try:
            log = simulate(scenario, hardware=True, realtime_rate=1.0, progress=progress_printer(scenario.name, stream))
        except KeyboardInterrupt:
            outcome = "interrupted"
        except BusLostError as e:
            outcome, error = "bus_lost", str(e)
            print(f"\n{scenario.name}: {e}", file=stream)
        except Exception as e:  # noqa: BLE001 - report any failure, after the robot is safe
            outcome, error = "error", f"{type(e).__name__}: {e}"
            logger.debug("hardware run failed", exc_info=True)
            traceback.print_exc(file=stream)
        finally:
            # simulate() shuts the interface down itself, but not when it failed before its own
            # try (station build, Initialize); shutdown() is idempotent.
            for hw in made:
                hw.shutdown()
    hw = made[-1] if made else None
    outcome = outcome_of(outcome, hw)
    if hw is not None and hw.bus_lost and error is None:
        error = hw.bus_lost_reason
    name = scenario.name
    entry: dict[str, Any] = {}
    if log is not None:
        stale = stale_mask(log, hw)
        verdict = Referee(scenario).score(log.t, log.q, log.collisions, stale)
        entry = summarize(scenario, log, verdict)
        entry["stale_steps"] = int(np.count_nonzero(stale))
        entry["scored_steps"] = int(len(verdict.t))
        write_csv(out / f"{name}.csv", log, verdict)
        write_rows_csv(out / f"{name}_rows.csv", log)
        plot_run(out / f"{name}.png", scenario, log, verdict)
    entry["outcome"] = outcome
    if error is not None:
        entry["error"] = error
    entry["hardware"] = hardware_summary(hw)
    entry["phases"] = phases = phase_times(hw)
    if log is not None:
        # The simulator's wall time includes the shutdown (pypot's close alone can take 1.4 s):
        # report the control phase's own.
        entry["wall_time_s"] = phases["control_s"]
        entry["realtime_factor"] = entry["hardware"].get("control_realtime_factor")
    entry["hardware_config"] = to_dict(scenario.hardware)
    if hw is not None:
        write_hardware_csv(out / f"{name}_hardware.csv", hw)
    summary = {name: entry}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False, default=str))
    if log is not None:
        print(summary_table({name: entry}), file=stream)
    status = entry["hardware"]
    respected = entry.get("constraints_respected", True)
    code = EXIT_CODES[outcome]
    if outcome in ("completed", "degraded", "bus_lost") and not respected:
        code = 1
    print(f"{outcome} (exit {code}); hardware: " + ", ".join(f"{k}={status[k]}" for k in
          ("nan_commands", "clamped", "watchdog_trips", "missed_deadlines", "bus_errors", "stale_updates")
          if k in status)
          + "".join(f", {k}={v:.2f}" for k, v in phases.items() if v is not None)
          + f"\nwrote {out}/summary.json" + (f", {name}.csv, {name}.png" if log is not None else "")
          + (f", {name}_hardware.csv" if hw is not None else ""), file=stream)
    return code, summary


def main(args) -> int:
    """``vfi-drake hardware [--dry-run] [--scenario FILE] [--out DIR] [--duration S]``."""
    scenario = prepare_scenario(getattr(args, "scenario", None), bool(getattr(args, "dry_run", False)),
                                getattr(args, "duration", None))
    out = Path(getattr(args, "out", None) or DEFAULT_OUT)
    code, _ = run(scenario, out)
    return code


__all__ = ["main", "run", "prepare_scenario", "plot_run", "write_hardware_csv", "hardware_summary", "phase_times",
           "stale_mask", "outcome_of", "DEFAULT_SCENARIO", "EXIT_CODES"]
