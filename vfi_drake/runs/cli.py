"""The ``vfi-drake`` command line: ``vfi-drake --help`` lists the subcommands."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path


def _run(module: str):
    def handler(args: argparse.Namespace) -> int:
        return int(importlib.import_module(module).main(args) or 0)

    return handler


def _simulate(args: argparse.Namespace) -> int:
    import json

    from vfi_drake.robot.scenario import load_scenario
    from vfi_drake.runs.closed_loop import progress_printer, simulate, variant
    from vfi_drake.runs.referee import referee_log
    from vfi_drake.runs.reports import margins_table, summarize, summary_table, write_csv, write_rows_csv

    scenario = load_scenario(args.scenario)
    if args.qp:
        scenario = variant(scenario, False)
    if args.duration is not None:
        scenario = scenario.replace(duration=args.duration)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = simulate(scenario, html=None if args.no_html else out / f"{scenario.name}.html",
                   progress=progress_printer(scenario.name))
    verdict = referee_log(log)
    summary = {scenario.name: summarize(scenario, log, verdict)}
    write_csv(out / f"{scenario.name}.csv", log, verdict)
    write_rows_csv(out / f"{scenario.name}_rows.csv", log)
    (out / f"{scenario.name}_summary.json").write_text(json.dumps(summary, indent=2, ensure_ascii=False))
    print(summary_table(summary))
    print()
    print(margins_table(verdict))
    if verdict.penetration_steps:
        print(f"SceneGraph penetrations on {verdict.penetration_steps} steps: {', '.join(verdict.penetrating_bodies)}")
    return 0 if summary[scenario.name]["constraints_respected"] else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vfi-drake", description="VFI whole-body QP control on Drake "
                                     "(Quiroz-Omaña & Adorno, RA-L 2019).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("reproduce", help="the paper's cup-on-table experiment, QP vs CQP (figures, summary, Meshcat)")
    p.add_argument("--out", default="vfi-results", help="output directory (default: ./vfi-results)")
    p.add_argument("--mode", choices=["velocity", "torque", "both"], default="both")
    p.add_argument("--meshcat", action="store_true", help="(default) write standalone Meshcat recordings")
    p.add_argument("--no-html", action="store_true", help="skip the Meshcat recordings")
    p.add_argument("--duration-scale", type=float, default=1.0, help="scale every run's duration (e.g. 0.2 for a quick look)")
    p.set_defaults(handler=_run("vfi_drake.runs.reproduce"))

    p = sub.add_parser("simulate", help="run any scenario file (CQP unless --qp) and score it")
    p.add_argument("scenario", help="a YAML file, or a name in diagrams/")
    p.add_argument("--out", default="vfi-results")
    p.add_argument("--qp", action="store_true", help="drop every constraint (the paper's QP baseline)")
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--no-html", action="store_true")
    p.set_defaults(handler=_simulate)

    p = sub.add_parser("hardware", help="run the velocity CQP on the real Poppy (or pypot's dummy robot)")
    p.add_argument("--dry-run", action="store_true", help="use pypot's dummy robot instead of the serial bus")
    p.add_argument("--scenario", default=None, help="scenario file (default: diagrams/cup_on_table_hardware.yaml)")
    p.add_argument("--out", default="vfi-results/hardware")
    p.add_argument("--duration", type=float, default=None)
    p.set_defaults(handler=_run("vfi_drake.runs.hardware_run"))

    p = sub.add_parser("campaign", help="randomized safety campaign with SceneGraph as the referee")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--mode", choices=["velocity", "torque", "both"], default="both")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--duration", type=float, default=None, help="seconds per episode")
    p.add_argument("--out", default="vfi-results/campaign")
    p.add_argument("--replay", type=int, default=None, metavar="SEED",
                   help="rerun one episode with Meshcat (and compare its trajectory with --out's stream)")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="where episodes run: a local process pool (default) or Ray (pip install -e '.[cluster]')")
    p.add_argument("--address", default=None, help="with --executor ray: join this running Ray cluster "
                   "(default: start a local instance with --workers CPUs)")
    p.add_argument("--resume", action="store_true", help="skip the episodes already in --out's episodes.jsonl")
    p.add_argument("--solver", choices=["osqp", "clarabel", "osqp_persistent", "daqp"], default=None,
                   help="QP solver of every episode (default: the scenarios', Drake's OSQP)")
    p.add_argument("--report-html", nargs="?", const="", default=None, metavar="PATH",
                   help="also write the HTML report (default path: --out/campaign.html)")
    p.add_argument("--recordings", type=int, default=0, metavar="N",
                   help="with --report-html: replay the N tightest episodes with Meshcat and link the recordings")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: rebuild campaign.json (and with --report-html the page) from --out's "
                   "episodes.jsonl, e.g. of a stopped campaign")
    p.set_defaults(handler=_run("vfi_drake.runs.campaign"))

    p = sub.add_parser("whole-body", help="15-DOF upper body, both arms, scene-driven self-collision avoidance")
    p.add_argument("--mode", choices=["velocity", "torque", "both"], default="both")
    p.add_argument("--out", default="vfi-results/whole-body")
    p.add_argument("--duration", type=float, default=None, help="seconds per run (default: the scenario's)")
    p.set_defaults(handler=_run("vfi_drake.runs.whole_body"))

    p = sub.add_parser("live", help="run a scenario at real time in Meshcat: target sliders, stop/reset/QP-CQP/pause, margins")
    p.add_argument("scenario", help="a YAML file, or a name in diagrams/")
    p.add_argument("--mode", choices=["velocity", "torque"], default=None, help="control level (default: the scenario's)")
    p.add_argument("--record", default=None, metavar="FILE.html", help="save what was seen as a standalone recording")
    p.add_argument("--until", type=float, default=None, metavar="SECONDS", help="stop at this simulated time")
    p.set_defaults(handler=_run("vfi_drake.runs.live"))
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        return args.handler(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, ImportError) as e:
        # Bad input: a clear message, not a traceback from deep inside Drake.
        print(f"vfi-drake {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
