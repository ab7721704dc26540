"""Running a campaign: episodes on an executor, streamed to disk as they finish, the report
from the stream, the progress line, the ``vfi-drake campaign`` entry point and ``--replay``."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from vfi_drake.control.qp import SOLVERS
from vfi_drake.runs.campaign.executors import EXECUTORS, make_executor, quiet_drake, run_all
from vfi_drake.runs.campaign.html_report import write_html_report
from vfi_drake.runs.campaign.report import build_report, summary_lines
from vfi_drake.runs.campaign.sampling import episode_seed
from vfi_drake.runs.campaign.scoring import run_episode
from vfi_drake.runs.campaign.stream import STREAM_NAME, EpisodeStream, read_stream, stream_record

#: The campaign's JSON report, next to its stream.
REPORT_NAME = "campaign.json"


def campaign_key(mode: str, seed: int, duration: float | None, solver: str | None) -> dict:
    """The arguments that say which episodes a stream holds (``--resume`` checks them)."""
    return {"seed": int(seed), "mode": mode, "duration": duration, "solver": solver}


def run_campaign(episodes: int, mode: str, seed: int, workers: int, out_dir: str | Path,
                 progress: bool = True, duration: float | None = None, *, executor: str = "local",
                 address: str | None = None, resume: bool = False, solver: str | None = None) -> dict:
    """Run ``episodes`` randomized episodes (``mode`` velocity | torque | both — both draws each
    episode's mode from its seed) on ``executor`` (:data:`~vfi_drake.runs.campaign.executors.EXECUTORS`)
    with ``workers`` workers, streaming each to ``out_dir/episodes.jsonl``; with ``resume`` the
    seeds already in that stream are skipped. The report is computed from the stream and
    written to ``out_dir/campaign.json``; it is returned with every episode's record."""
    if mode not in ("velocity", "torque", "both"):
        raise ValueError(f"mode = {mode!r}: must be 'velocity', 'torque' or 'both'")
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: must be >= 1")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r}: must be >= 1")
    if duration is not None and not duration > 0:
        raise ValueError(f"duration = {duration!r}: must be > 0")
    if solver is not None and solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r}: must be one of {list(SOLVERS)}")
    if executor not in EXECUTORS:
        raise ValueError(f"executor = {executor!r}: must be one of {list(EXECUTORS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    key = campaign_key(mode, seed, duration, solver)
    seeds = [episode_seed(seed, i) for i in range(episodes)]
    start = time.perf_counter()
    with EpisodeStream(out / STREAM_NAME, key, resume) as stream:
        resumed = sum(1 for s in seeds if s in stream.done)
        todo = [(i, s, mode, duration, solver) for i, s in enumerate(seeds) if s not in stream.done]
        if workers == 1 or not todo:
            quiet_drake()
        shown = [stream.done[s] for s in seeds if s in stream.done]
        with make_executor(executor, workers, address) as engine:
            for index, result, wall in run_all(engine, todo):
                record = stream_record(result, key, index, wall)
                stream.append(record)
                shown.append(record)
                if progress:
                    _show(shown, episodes, time.perf_counter() - start)
    if progress:
        sys.stderr.write("\n")
    wall = time.perf_counter() - start
    params = dict(episodes=episodes, mode=mode, seed=seed, workers=workers, duration=duration, executor=executor,
                  solver=solver)
    report = _report_from_stream(out, key, seeds, params, wall)
    report["stream"] = {"file": STREAM_NAME, "episodes_from_earlier_sessions": resumed,
                        "episodes_this_session": report["episodes"] - resumed,
                        "episode_wall_s_total": sum(float(r.get("wall_s", 0.0)) for r in report["episode_details"])}
    _write_report(out, report)
    return report


def _report_from_stream(out: Path, key: dict, seeds: list[int], params: dict, wall: float | None) -> dict:
    """The report of the episodes ``seeds`` of campaign ``key`` that the stream in ``out`` holds:
    computed from the stream, not from a session's memory."""
    by_seed = {}
    for r in read_stream(out / STREAM_NAME):
        if r.get("campaign") == key:
            by_seed.setdefault(int(r["seed"]), r)
    return build_report([by_seed[s] for s in seeds if s in by_seed], params, wall)


def _write_report(out: Path, report: dict) -> None:
    on_disk = {k: v for k, v in report.items() if k != "episode_details"}
    on_disk["episode_details"] = f"one line per episode in {STREAM_NAME}"
    (out / REPORT_NAME).write_text(json.dumps(on_disk, indent=2, ensure_ascii=False))


def rebuild_report(out_dir: str | Path, episodes: int, mode: str, seed: int, duration: float | None = None,
                   solver: str | None = None, executor: str = "local", workers: int = 2) -> dict:
    """Run nothing: the report of the campaign's first ``episodes`` seeds from the stream in
    ``out_dir`` — e.g. of a campaign that was stopped — written to ``campaign.json``. The
    timing of the session that wrote the previous ``campaign.json`` is kept when that report
    covered the same episodes; otherwise ``wall_time_s`` is null (a stream does not know it)."""
    out = Path(out_dir)
    if not (out / STREAM_NAME).exists():
        raise FileNotFoundError(f"--report-only: no {STREAM_NAME} in {out} (run the campaign first)")
    key = campaign_key(mode, seed, duration, solver)
    seeds = [episode_seed(seed, i) for i in range(episodes)]
    params = dict(episodes=episodes, mode=mode, seed=seed, workers=workers, duration=duration, executor=executor,
                  solver=solver)
    report = _report_from_stream(out, key, seeds, params, None)
    previous = json.loads((out / REPORT_NAME).read_text()) if (out / REPORT_NAME).exists() else None
    same = (previous is not None and previous.get("episodes") == report["episodes"]
            and all(previous.get("params", {}).get(k) == params[k] for k in ("episodes", "mode", "seed", "duration")))
    if same:
        for k in ("wall_time_s", "stream", "machine", "params"):
            report[k] = previous.get(k)
    else:
        report["stream"] = {"file": STREAM_NAME, "episodes_this_session": None,
                            "episodes_missing": episodes - report["episodes"],
                            "episode_wall_s_total": sum(float(r.get("wall_s", 0.0)) for r in report["episode_details"]),
                            "note": "rebuilt from the stream (--report-only): machine is where it was rebuilt"}
    _write_report(out, report)
    return report


def _show(results: list[dict], total: int, elapsed: float) -> None:
    crashes = sum(1 for r in results if "crash" in r)
    viol = sum(1 for r in results if r.get("violations") and r.get("within_guarantee"))
    pen = sum(1 for r in results if r.get("penetrations") and r.get("within_guarantee"))
    out = sum(1 for r in results if "crash" not in r and not r.get("within_guarantee"))
    moving = sum(1 for r in results if r.get("moving_obstacle_violations"))
    bar = "#" * int(30 * len(results) / total)
    sys.stderr.write(f"\rcampaign [{bar:30s}] {len(results)}/{total}  violations {viol}  penetrations {pen}  "
                     f"outside guarantee {out}  moving-obstacle violations {moving}  crashes {crashes}  "
                     f"{elapsed:6.1f} s")
    sys.stderr.flush()


def main(args: argparse.Namespace) -> int:
    """CLI entry (``vfi-drake campaign``): returns 0 when nothing was violated and nothing crashed."""
    out = Path(getattr(args, "out", "vfi-results/campaign"))
    mode = getattr(args, "mode", "both")
    duration = getattr(args, "duration", None)
    solver = getattr(args, "solver", None)
    replay = getattr(args, "replay", None)
    if replay is not None:
        return _replay(int(replay), mode, duration, solver, out)
    if getattr(args, "report_only", False):
        report = rebuild_report(out, int(args.episodes), mode, int(args.seed), duration, solver,
                                getattr(args, "executor", "local"), int(args.workers))
    else:
        report = run_campaign(int(args.episodes), mode, int(args.seed), int(args.workers), out,
                              progress=True, duration=duration, executor=getattr(args, "executor", "local"),
                              address=getattr(args, "address", None), resume=bool(getattr(args, "resume", False)),
                              solver=solver)
    for line in summary_lines(report):
        print(line)
    print(f"report: {out / REPORT_NAME}, episodes: {out / STREAM_NAME}")
    html = getattr(args, "report_html", None)
    if html is not None:
        path = write_html_report(report, report["episode_details"], Path(html) if html else out / "campaign.html",
                                 recordings_dir=out, record=int(getattr(args, "recordings", 0) or 0))
        print(f"HTML report: {path}")
    bad = report["episodes_with_violations"] or report["episodes_with_penetrations"] or report["crashes"]
    return 1 if bad else 0


def _replay(seed: int, mode: str, duration: float | None, solver: str | None, out: Path) -> int:
    """Rerun one episode here with Meshcat; when ``out``'s stream holds that seed (same mode,
    duration and solver), say whether the trajectory is the streamed one bit for bit."""
    out.mkdir(parents=True, exist_ok=True)
    html = out / f"episode_{seed}.html"
    result = run_episode(seed, mode, duration, html=html, solver=solver)
    (out / f"episode_{seed}.json").write_text(json.dumps(result, indent=2, ensure_ascii=False))
    if "crash" in result:
        print(result["crash"], file=sys.stderr)
        return 1
    print(f"episode {seed} ({result['mode']}, {'within' if result['within_guarantee'] else 'outside'} the "
          f"guarantee): violations {result['violations'] or 'none'}, penetrations {result['penetrations']}, "
          f"fallback steps {result['fallback_steps']}; wrote {html}")
    streamed = [r for r in read_stream(out / STREAM_NAME) if int(r["seed"]) == seed
                and {k: r["campaign"].get(k) for k in ("mode", "duration", "solver")}
                == {"mode": mode, "duration": duration, "solver": solver}]
    if streamed:
        same = streamed[0].get("trajectory_sha256") == result["trajectory_sha256"]
        print(f"trajectory sha256 {result['trajectory_sha256'][:16]}…: "
              + ("bit-identical to the campaign's" if same else
                 f"DIFFERS from the campaign's ({str(streamed[0].get('trajectory_sha256'))[:16]}…)"))
        if not same:
            return 1
    return 0 if not result["violations"] and not result["penetrations"] else 1


__all__ = ["REPORT_NAME", "campaign_key", "main", "rebuild_report", "run_campaign"]
