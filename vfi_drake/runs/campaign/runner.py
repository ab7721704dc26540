"""Running a campaign: the process pool, the progress line, the ``vfi-drake campaign`` entry
point and ``--replay``."""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing as mp
import sys
import time
from pathlib import Path

from vfi_drake.runs.campaign.report import build_report, summary_lines
from vfi_drake.runs.campaign.sampling import episode_seed
from vfi_drake.runs.campaign.scoring import run_episode


def _run_spec(spec: tuple[int, str, float | None]) -> dict:
    return run_episode(*spec)


def _quiet_drake() -> None:
    """Drake's INFO lines (e.g. a Clarabel retry reporting a numerical error before the
    controller falls back) would break the progress line; the report counts those steps."""
    logging.getLogger("drake").setLevel(logging.WARNING)


def run_campaign(episodes: int, mode: str, seed: int, workers: int, out_dir: str | Path,
                 progress: bool = True, duration: float | None = None) -> dict:
    """Run ``episodes`` randomized episodes (``mode`` velocity | torque | both — both draws each
    episode's mode from its seed) on ``workers`` processes; write and return the JSON report."""
    if mode not in ("velocity", "torque", "both"):
        raise ValueError(f"mode = {mode!r}: must be 'velocity', 'torque' or 'both'")
    if episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: must be >= 1")
    if workers < 1:
        raise ValueError(f"workers = {workers!r}: must be >= 1")
    if duration is not None and not duration > 0:
        raise ValueError(f"duration = {duration!r}: must be > 0")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    specs = [(episode_seed(seed, i), mode, duration) for i in range(episodes)]
    start = time.perf_counter()
    results: list[dict] = []
    if workers == 1:
        _quiet_drake()
        iterator = map(_run_spec, specs)
        pool = None
    else:
        # spawn: every worker imports Drake afresh and builds its own plants and diagrams.
        pool = mp.get_context("spawn").Pool(workers, initializer=_quiet_drake)
        iterator = pool.imap_unordered(_run_spec, specs)
    try:
        for r in iterator:
            results.append(r)
            if progress:
                _show(results, episodes, time.perf_counter() - start)
    except BaseException:
        if pool is not None:  # Ctrl-C: stop the workers now rather than finish the queue
            pool.terminate()
            pool.join()
        raise
    if pool is not None:
        pool.close()
        pool.join()
    if progress:
        sys.stderr.write("\n")
    report = build_report(results, dict(episodes=episodes, mode=mode, seed=seed, workers=workers, duration=duration),
                          time.perf_counter() - start)
    (out / "campaign.json").write_text(json.dumps(report, indent=2, ensure_ascii=False))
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
    replay = getattr(args, "replay", None)
    if replay is not None:
        out.mkdir(parents=True, exist_ok=True)
        html = out / f"episode_{replay}.html"
        result = run_episode(int(replay), mode, duration, html=html)
        (out / f"episode_{replay}.json").write_text(json.dumps(result, indent=2, ensure_ascii=False))
        if "crash" in result:
            print(result["crash"], file=sys.stderr)
            return 1
        print(f"episode {replay} ({result['mode']}, {'within' if result['within_guarantee'] else 'outside'} the "
              f"guarantee): violations {result['violations'] or 'none'}, penetrations {result['penetrations']}, "
              f"fallback steps {result['fallback_steps']}; wrote {html}")
        return 0 if not result["violations"] and not result["penetrations"] else 1
    report = run_campaign(int(args.episodes), mode, int(args.seed), int(args.workers), out,
                          progress=True, duration=duration)
    for line in summary_lines(report):
        print(line)
    print(f"report: {out / 'campaign.json'}")
    bad = report["episodes_with_violations"] or report["episodes_with_penetrations"] or report["crashes"]
    return 1 if bad else 0


__all__ = ["main", "run_campaign"]
