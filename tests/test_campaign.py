"""The randomized safety campaign (vfi_drake.campaign): seeds, sampling, referee, report, replay."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from vfi_drake import campaign
from vfi_drake.campaign import (
    Referee,
    episode_mode,
    episode_seed,
    make_episode,
    run_campaign,
    run_episode,
    segment_line_distance,
)
from vfi_drake.station import make_controller_plant


def test_episode_seeds_are_stable_and_distinct():
    seeds = [episode_seed(7, i) for i in range(50)]
    assert seeds == [episode_seed(7, i) for i in range(50)]
    assert len(set(seeds)) == 50 and seeds != [episode_seed(8, i) for i in range(50)]
    modes = [episode_mode(s, "both") for s in seeds]
    assert {"velocity", "torque"} == set(modes)
    assert all(episode_mode(s, "torque") == "torque" for s in seeds)


def test_segment_line_distance():
    o, d = np.zeros(3), np.array([0.0, 0.0, 1.0])
    assert segment_line_distance(np.array([1.0, 0, 0]), np.array([2.0, 0, 0]), o, d) == pytest.approx(1.0)
    # Segment crossing the line's neighbourhood: interior closest point.
    assert segment_line_distance(np.array([-1.0, 0.5, 3]), np.array([1.0, 0.5, -3]), o, d) == pytest.approx(0.5)
    # Parallel segment.
    assert segment_line_distance(np.array([0.3, 0.4, 0]), np.array([0.3, 0.4, 1]), o, d) == pytest.approx(0.5)


def test_episode_is_reproducible_and_starts_safe():
    seed = episode_seed(0, 3)
    s1, e1 = make_episode(seed, "velocity")
    s2, e2 = make_episode(seed, "velocity")
    np.testing.assert_array_equal(s1.initial_q(), s2.initial_q())
    assert s1.controller == s2.controller
    # Every constraint starts on its admissible side (independent referee), and the gains are valid.
    ref = Referee(make_controller_plant(s1), s1.controller.constraints, s1.controlled_joints)
    assert np.all(ref.margins(s1.initial_q()) > 0)
    assert s1.controller.vfi.eta1**2 > 4 * s1.controller.vfi.eta2
    kinds = {c.kind for c in s1.controller.constraints}
    assert {"joint_limits", "torso_arm", "plane", "cylinder", "sphere"} <= kinds
    assert e1["info"]["seed"] == seed


def test_torque_episode_uses_campaign_time_step():
    scenario, _ = make_episode(episode_seed(1, 0), "torque")
    assert scenario.mode == "torque" and scenario.time_step == campaign.TORQUE_TIME_STEP_S
    assert scenario.duration == campaign.TORQUE_DURATION_S


def test_run_episode_scores_with_referees():
    r = run_episode(episode_seed(0, 0), "velocity", duration=1.0)
    assert "crash" not in r, r.get("crash")
    assert r["steps"] == 51 and r["mode"] == "velocity"
    assert set(r["margin_by_kind"]) >= {"joint_limits", "torso_arm", "plane"}
    assert r["violations"] == [] and r["penetrations"] == 0


def test_exception_in_episode_is_reported_as_crash(monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(campaign, "make_episode", boom)
    r = run_episode(123, "velocity")
    assert r["seed"] == 123 and "injected failure" in r["crash"] and "Traceback" in r["crash"]


def test_small_campaign_report(tmp_path):
    report = run_campaign(3, "velocity", seed=5, workers=1, out_dir=tmp_path, progress=False, duration=0.6)
    on_disk = json.loads((tmp_path / "campaign.json").read_text())
    assert on_disk["episodes"] == report["episodes"] == 3
    assert report["crashes"] == 0
    for key in ("violations", "min_margin_by_constraint_kind", "qp_failures", "crash_reports",
                "lemma1_premise_violated_at_start", "episode_details"):
        assert key in report
    assert report["qp_failures"]["what_the_fallback_does"]["velocity"].startswith("zero joint velocity")
    assert sorted(r["seed"] for r in report["episode_details"]) == sorted(episode_seed(5, i) for i in range(3))


def test_parallel_workers_match_serial(tmp_path):
    a = run_campaign(2, "velocity", seed=9, workers=2, out_dir=tmp_path / "a", progress=False, duration=0.4)
    b = run_campaign(2, "velocity", seed=9, workers=1, out_dir=tmp_path / "b", progress=False, duration=0.4)
    assert a["crashes"] == 0
    assert a["min_margin_by_constraint_kind"] == pytest.approx(b["min_margin_by_constraint_kind"])


def test_bad_campaign_arguments(tmp_path):
    with pytest.raises(ValueError, match="mode = 'position'"):
        run_campaign(1, "position", 0, 1, tmp_path)
    with pytest.raises(ValueError, match="episodes = 0"):
        run_campaign(0, "velocity", 0, 1, tmp_path)
    with pytest.raises(ValueError, match="workers = 0"):
        run_campaign(1, "velocity", 0, 0, tmp_path)


def test_replay_writes_html(tmp_path):
    seed = episode_seed(0, 0)
    args = argparse.Namespace(episodes=1, mode="velocity", seed=0, workers=1, duration=0.4, out=str(tmp_path),
                              replay=seed)
    assert campaign.main(args) == 0
    html = (tmp_path / f"episode_{seed}.html").read_text()
    assert len(html) > 10000 and "<html" in html.lower()
    assert json.loads((tmp_path / f"episode_{seed}.json").read_text())["seed"] == seed
