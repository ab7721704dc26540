"""The campaign's executors, episode stream, resume, replay and HTML report
(vfi_drake.runs.campaign.executors / stream / runner / html_report).

One uninterrupted 4-episode campaign in this process is the reference; a Ray campaign on a local
instance with 2 workers is killed once its stream holds one episode, then resumed, and must give
the same episodes bit for bit and the same report. Episodes are 0.2 s long. (The local process
pool with 2 workers against a serial run: tests/test_campaign.py.)
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vfi_drake.runs import campaign
from vfi_drake.runs.campaign import read_stream, run_campaign, run_episode, write_html_report
from vfi_drake.runs.campaign.executors import make_executor
from vfi_drake.runs.campaign.report import EPISODE_TIMING_KEYS, TIMING_KEYS
from vfi_drake.runs.campaign.runner import rebuild_report
from vfi_drake.runs.campaign.sampling import episode_seed
from vfi_drake.runs.campaign.stream import STREAM_NAME, EpisodeStream, verdict_of

REPO = Path(__file__).resolve().parents[1]
ARGS = dict(episodes=4, mode="both", seed=3, duration=0.2)  # seed 3: 2 velocity and 2 torque episodes


def _canonical(records: list[dict]) -> dict[int, str]:
    """Per seed, the record without what measures time (JSON text, so NaN equals NaN)."""
    return {r["seed"]: json.dumps({k: v for k, v in r.items() if k not in EPISODE_TIMING_KEYS}, sort_keys=True)
            for r in records}


def _report_body(report: dict) -> str:
    return json.dumps({k: v for k, v in report.items() if k not in TIMING_KEYS and k != "episode_details"},
                      sort_keys=True)


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    report = run_campaign(ARGS["episodes"], ARGS["mode"], ARGS["seed"], 1, out, progress=False,
                          duration=ARGS["duration"], executor="local")
    return out, report


def test_stream_lines_hold_each_episode_and_the_report_comes_from_them(local_run):
    out, report = local_run
    records = read_stream(out / STREAM_NAME)
    seeds = [episode_seed(ARGS["seed"], i) for i in range(ARGS["episodes"])]
    assert sorted(r["seed"] for r in records) == sorted(seeds)
    assert {r["mode"] for r in records} == {"velocity", "torque"}
    for r in records:
        assert "crash" not in r, r.get("crash")
        assert r["campaign"] == {"seed": 3, "mode": "both", "duration": 0.2, "solver": None}
        assert r["verdict"] == verdict_of(r) == "pass"
        assert isinstance(r["wall_s"], float) and r["fallback_steps"] >= 0 and len(r["trajectory_sha256"]) == 64
        assert {"joint_limits", "plane", "scene_collision"} <= set(r["margin_by_kind"])
        assert {"approach_speed", "obstacle_speed_m_s", "eta1", "eta2", "initial_speed_rad_s"} <= set(r["difficulty"])
    on_disk = json.loads((out / "campaign.json").read_text())
    assert on_disk["verdicts"]["all"]["pass"] == 4 == report["episodes"]
    assert on_disk["episode_details"] == f"one line per episode in {STREAM_NAME}"
    assert _canonical(report["episode_details"]) == _canonical(records)


def test_stream_drops_an_interrupted_line_and_refuses_another_campaign(tmp_path):
    key = {"seed": 0, "mode": "velocity", "duration": 1.0, "solver": None}
    path = tmp_path / STREAM_NAME
    with EpisodeStream(path, key, resume=False) as s:
        s.append({"campaign": key, "seed": 11, "verdict": "pass"})
        s.append({"campaign": key, "seed": 12, "verdict": "pass"})
    with path.open("a") as f:
        f.write('{"campaign": {"seed": 0}, "seed": 13, "ver')  # a kill in the middle of a write
    assert [r["seed"] for r in read_stream(path)] == [11, 12]
    with EpisodeStream(path, key, resume=True) as s:
        assert sorted(s.done) == [11, 12]
        s.append({"campaign": key, "seed": 13, "verdict": "pass"})
    assert [r["seed"] for r in read_stream(path)] == [11, 12, 13]
    with pytest.raises(ValueError, match=r"another campaign \(seed = 0; this one has seed = 1\)"):
        EpisodeStream(path, dict(key, seed=1), resume=True)
    with EpisodeStream(path, key, resume=False):  # a fresh campaign starts a new stream
        pass
    assert read_stream(path) == []
    path.write_text('{"seed": 1}\nnot json\n')
    with pytest.raises(ValueError, match="line 2 is not JSON"):
        read_stream(path)


def test_bad_executor_arguments(tmp_path):
    with pytest.raises(ValueError, match="executor = 'spark'"):
        make_executor("spark", 2)
    with pytest.raises(ValueError, match="address = 'ray://x:10001': only the 'ray' executor"):
        make_executor("local", 2, "ray://x:10001")
    with pytest.raises(ValueError, match="workers = 0"):
        make_executor("local", 0)
    with pytest.raises(ValueError, match="solver = 'gurobi'"):
        run_campaign(1, "velocity", 0, 1, tmp_path, solver="gurobi")
    with pytest.raises(ValueError, match="executor = 'spark'"):
        run_campaign(1, "velocity", 0, 1, tmp_path, executor="spark")


def test_solver_choice_reaches_the_episode_and_its_record(local_run):
    pytest.importorskip("daqp")
    r = run_episode(episode_seed(ARGS["seed"], 2), "both", 0.1, solver="daqp")
    assert "crash" not in r, r.get("crash")
    assert r["solver"] == "daqp" and r["mode"] == "torque"
    assert all(x["solver"] == "osqp" for x in local_run[1]["episode_details"])  # the scenarios' default


def _complete_lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def test_ray_run_killed_then_resumed_equals_the_uninterrupted_run(local_run, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    cmd = [sys.executable, "-m", "vfi_drake.runs.cli", "campaign", "--episodes", str(ARGS["episodes"]),
           "--mode", ARGS["mode"], "--seed", str(ARGS["seed"]), "--duration", str(ARGS["duration"]),
           "--workers", "2", "--executor", "ray", "--out", str(out)]
    log = (tmp_path / "killed.log").open("w")
    # Its own session: the kill takes the driver and the local Ray instance it started.
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        while _complete_lines(out / STREAM_NAME) < 1:  # kill on the stream's state, not on a timer
            assert proc.poll() is None, f"campaign exited ({proc.returncode}) before its stream had an episode: " \
                                        f"{(tmp_path / 'killed.log').read_text()[-2000:]}"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    kept = read_stream(out / STREAM_NAME)
    # One episode done, one in flight on each worker's queue: the kill leaves at least two to resume.
    assert 1 <= len(kept) <= ARGS["episodes"] - 2
    resumed = run_campaign(ARGS["episodes"], ARGS["mode"], ARGS["seed"], 2, out, progress=False,
                           duration=ARGS["duration"], executor="ray", resume=True)
    assert resumed["stream"]["episodes_from_earlier_sessions"] == len(kept)
    assert resumed["stream"]["episodes_this_session"] == ARGS["episodes"] - len(kept)
    records = read_stream(out / STREAM_NAME)
    assert len(records) == ARGS["episodes"]  # nothing run twice
    _, reference = local_run
    # The same episodes bit for bit (trajectory digests included) on both engines, and the same report.
    assert _canonical(records) == _canonical(reference["episode_details"])
    assert _report_body(resumed) == _report_body(reference)


def test_replay_is_bit_identical_to_the_streamed_episode(local_run, capsys):
    out, report = local_run
    record = next(r for r in report["episode_details"] if r["mode"] == "torque")
    args = argparse.Namespace(mode=ARGS["mode"], duration=ARGS["duration"], out=str(out), replay=record["seed"])
    assert campaign.main(args) == 0
    printed = capsys.readouterr().out
    assert f"trajectory sha256 {record['trajectory_sha256'][:16]}" in printed and "bit-identical" in printed
    assert (out / f"episode_{record['seed']}.html").stat().st_size > 10000


def test_html_report_has_the_table_the_plots_and_the_worst_episodes(local_run, tmp_path):
    out, report = local_run
    page = write_html_report(report, report["episode_details"], tmp_path / "campaign.html").read_text()
    assert "<h2>Verdicts</h2>" in page and "<th>pass</th>" in page
    assert page.count("data:image/png;base64,") == 2  # histograms; margin against difficulty
    assert "Margin against difficulty" in page and "Worst margin per constraint kind" in page
    for r in report["episode_details"]:  # 4 episodes: all are among the 10 tightest
        assert f"--duration 0.2 --replay {r['seed']}</code>" in page
    # --report-only: the same report and page again from the stream, nothing run, timing kept.
    args = argparse.Namespace(out=str(out), report_only=True, report_html=str(tmp_path / "again.html"), workers=1,
                              **ARGS)
    assert campaign.main(args) == 0
    again = (tmp_path / "again.html").read_text()
    assert again.count("data:image/png;base64,") == 2 and f"{report['episodes']} episodes</h1>" in again
    assert json.loads((out / "campaign.json").read_text())["wall_time_s"] == report["wall_time_s"]


def test_report_of_a_stopped_campaign_is_rebuilt_from_its_stream(local_run, tmp_path):
    out, report = local_run
    lines = (out / STREAM_NAME).read_text().splitlines(keepends=True)
    (tmp_path / STREAM_NAME).write_text("".join(lines[:2]))  # stopped after two episodes
    partial = rebuild_report(tmp_path, ARGS["episodes"], ARGS["mode"], ARGS["seed"], ARGS["duration"])
    assert partial["episodes"] == 2 and partial["wall_time_s"] is None
    assert partial["stream"]["episodes_missing"] == 2
    assert _canonical(partial["episode_details"]) == {s: v for s, v in _canonical(report["episode_details"]).items()
                                                      if s in {r["seed"] for r in partial["episode_details"]}}
    page = write_html_report(partial, partial["episode_details"], tmp_path / "p.html").read_text()
    assert "2 of the 4 planned episodes not run" in page and "wall time not recorded" in page
