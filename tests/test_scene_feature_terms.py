"""FeatureRows.terms (vfi_drake/constraints/scene_features.py) against the per-feature path it
replaced: FeatureRows.features' (d, n, p_A, p_B, ...) tuples stacked, SceneKinematics.feature_rows,
and the drift from the plant's body poses and twists at q and q + h v through
direct_point_rates with numpy's difference. The same d, J, drift, labels and slots bit for bit,
with one pair and with several pairs visited."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import build_context, make_controller_plant


@pytest.fixture(scope="module")
def evaluator():
    scenario = load_scenario("whole_body")
    plant = make_controller_plant(scenario)
    cfg = SceneCollisionConstraintConfig(influence_distance=0.08, d_safe=0.01, feature_zone=0.07,
                                         tunnelling_check="off")
    return cfg.build(plant, build_context(scenario)), scenario


def _reference(fr, q, v, slots, count, zone, fd_step, pair_distance):
    kin = fr.kinematics
    fr.set_state(q, v)
    h = fd_step / math.sqrt(float(np.dot(v, v)))
    bodies = fr._unique_bodies((i, side) for i in slots for side in (0, 1))
    pose1, twist1 = kin.body_motion_at(bodies, q + h * v, v)
    feats = fr.features(slots, zone, count, pair_distance, shifted_poses=pose1)
    k = len(feats)
    d = np.array([e[0] for e in feats])
    n, pA, pB = (np.array([e[c] for e in feats]).reshape(-1, 3) for c in (1, 2, 3))
    sA = np.array([e[9] for e in feats], dtype=np.intp)
    sB = np.array([e[10] for e in feats], dtype=np.intp)
    J = kin.feature_rows(sA, sB, pA, pB, n)
    pose0, twist0 = kin.body_motion(bodies)
    iA = [int(e[4].index()) for e in feats]
    iB = [int(e[5].index()) for e in feats]
    drift = np.zeros(k)
    moved, p1 = [], []
    for j, e in enumerate(feats):
        slot, fid = e[6]
        f1 = fr.last_shifted[slot]
        hit = [m for m, x in enumerate(f1.ids.tolist()) if x == fid]
        if hit:
            moved.append(j)
            p1.append((f1.p_A[hit[0]], f1.p_B[hit[0]], f1.n[hit[0]]))
    if moved:
        rate0 = kin.direct_point_rates(pose0, twist0, iA, pA, iB, pB, n)
        rate1 = kin.direct_point_rates(pose1, twist1, [iA[j] for j in moved], np.array([x[0] for x in p1]),
                                       [iB[j] for j in moved], np.array([x[1] for x in p1]),
                                       np.array([x[2] for x in p1]))
        drift[moved] = (rate1 - rate0[moved]) / h
    labels = [f"{e[4].name()}|{e[5].name()}: {e[7].label(e[8])}" for e in feats]
    return d, J, drift, labels, [e[6][0] for e in feats]


def test_terms_are_the_per_feature_path_bit_for_bit(evaluator):
    c, scenario = evaluator
    fr = c.features
    cfg = c.config
    zone = cfg.d_safe + cfg.feature_zone
    rng = np.random.default_rng(5)
    q0 = scenario.initial_q()
    single = multi = 0
    for trial in range(40):
        q, v = q0 + rng.normal(0, 0.1, 15), rng.normal(0, 1, 15)
        live = c._live_terms(q, v)
        slots = [i for i in live if i in fr.featured and live[i][0] < zone]
        if not slots:
            continue
        pd = {i: live[i][0] for i in slots}
        for count in (3, 40):
            ref = _reference(fr, q, v, slots, count, zone, cfg.fd_step, pd)
            got = fr.terms(q, v, slots, count, True, zone, cfg.fd_step, pd)
            for a, b in zip(got[:3], ref[:3]):
                assert a.shape == b.shape and np.array_equal(a, b), trial
            assert got[3] == ref[3] and got[4] == ref[4]
            if len(set(ref[4])) > 1:
                multi += 1
            elif ref[4]:
                single += 1
    assert multi > 5 and single > 5
