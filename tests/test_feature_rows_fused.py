"""FeatureRows.terms' fused path (vfi_drake/constraints/scene_features.py: the visited pairs'
geometry poses in one stacked matmul, FeatureCache.candidates + one feature-kernel call per pair,
the selection and the shifted match in vfi_drake/core/feature_select_kernel.py) against the
per-pair path it replaced, written out here: FeatureRows.features with the shifted poses (one
FeatureCache.pair_features per pair, Features objects, list sorts), the rows gathered per
attribute, SceneKinematics.feature_rows and feature_drift. Two FeatureRows with caches of their
own follow the same random walks: the same d, J, drift, labels and slots bit for bit, and the
same cache hits and misses. The kernels against numpy on random inputs with ties."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.constraints.scene_features import FeatureRows
from vfi_drake.core.feature_select_kernel import body_stack_kernel, select_kernel
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import build_context, make_controller_plant


@pytest.fixture(scope="module")
def evaluator():
    scenario = load_scenario("whole_body")
    plant = make_controller_plant(scenario)
    cfg = SceneCollisionConstraintConfig(influence_distance=0.08, d_safe=0.01, feature_zone=0.07,
                                         tunnelling_check="off")
    return cfg.build(plant, build_context(scenario)), scenario


def _twin(fr: FeatureRows) -> FeatureRows:
    return FeatureRows(fr.kinematics, fr.featured, fr.bodies, fr.cores, fr.X_BG, fr.set_state)


def _gather(picks: list, names: tuple) -> list:
    """The per-pair path's gathering (one fancy index per attribute on the picks' evaluations)."""
    if not picks:
        return [np.zeros((0, 3)) for _ in names]
    offset, stack, total = {}, [], 0
    for f, _ in picks:
        if id(f) not in offset:
            offset[id(f)] = total
            total += len(f)
            stack.append(f)
    idx = np.array([offset[id(f)] + j for f, j in picks], dtype=np.intp)
    return [np.concatenate([getattr(f, name) for f in stack])[idx] for name in names]


def _per_pair_terms(fr, q, v, slots, count, with_drift, zone, fd_step, pair_distance):
    """FeatureRows.terms as it was before the fused path (same calls, same order)."""
    kin = fr.kinematics
    fr.set_state(q, v)
    speed = math.sqrt(float(np.dot(v, v)))
    shift = with_drift and speed > 0.0
    pose1 = None
    if shift:
        h = fd_step / speed
        bodies = {}
        for i in slots:
            for g in fr.featured[i]:
                bodies.setdefault(int(fr.bodies[g].index()), fr.bodies[g])
        pose1, O1, V1 = kin.body_states_at(bodies, q + h * v, v)
    feats = fr.features(slots, zone, count, pair_distance, shifted_poses=pose1)
    k = len(feats)
    d = np.array([e[0] for e in feats])
    fslots = [e[6][0] for e in feats]
    sA = np.array([e[9] for e in feats], dtype=np.intp)
    sB = np.array([e[10] for e in feats], dtype=np.intp)
    n, pA, pB = _gather([(e[7], e[8]) for e in feats], ("n", "p_A", "p_B"))
    J = kin.feature_rows(sA, sB, pA, pB, n)
    drift = np.zeros(k)
    if shift and k:
        moved, g1 = [], []
        where = {i: dict(zip(f1.ids.tolist(), range(len(f1)))) for i, f1 in fr.last_shifted.items()}
        for j, e in enumerate(feats):
            m = where[e[6][0]].get(e[6][1])
            if m is not None:
                moved.append(j)
                g1.append((fr.last_shifted[e[6][0]], m))
        if moved:
            row = {b: r for r, b in enumerate(bodies)}
            jA = np.array([row[int(e[4].index())] for e in feats], dtype=np.intp)
            jB = np.array([row[int(e[5].index())] for e in feats], dtype=np.intp)
            p1A, p1B, n1 = _gather(g1, ("p_A", "p_B", "n"))
            drift = kin.feature_drift(bodies, O1, V1, jA, jB, pA, pB, n, np.array(moved, dtype=np.intp),
                                      p1A, p1B, n1, h)
    labels = [f"{e[4].name()}|{e[5].name()}: {e[7].label(e[8])}" for e in feats]
    return d, J, drift, labels, fslots


def _same(got, ref, where):
    for a, b in zip(got[:3], ref[:3]):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), where
    assert got[3] == ref[3] and got[4] == ref[4], where


def test_fused_terms_are_the_per_pair_path_along_random_walks(evaluator):
    c, scenario = evaluator
    cfg = c.config
    zone = cfg.d_safe + cfg.feature_zone
    new, old = _twin(c.features), _twin(c.features)
    rng = np.random.default_rng(11)
    q0 = scenario.initial_q()
    seen = {"single": 0, "multi": 0, "break": 0, "no_shift": 0, "hit": 0}
    for walk in range(25):
        q, v = q0 + rng.normal(0, 0.1, 15), rng.normal(0, 1, 15)
        for step in range(6):
            live = c._live_terms(q, v)
            slots = [i for i in live if i in new.featured and live[i][0] < zone]
            if slots:
                pd = {i: live[i][0] for i in slots}
                for count, with_drift, vv in ((3, True, v), (40, True, v), (5, False, v), (5, True, 0 * v)):
                    hits = old.cache.hits
                    ref = _per_pair_terms(old, q, vv, slots, count, with_drift, zone, cfg.fd_step, pd)
                    got = new.terms(q, vv, slots, count, with_drift, zone, cfg.fd_step, pd)
                    _same(got, ref, (walk, step, count, with_drift))
                    assert (new.cache.hits, new.cache.misses) == (old.cache.hits, old.cache.misses)
                    seen["hit"] += old.cache.hits > hits
                    seen["multi" if len(set(ref[4])) > 1 else "single"] += bool(ref[4])
                    seen["break"] += len(set(ref[4])) < len(slots)
                    seen["no_shift"] += not with_drift or not vv.any()
            q = q + 0.004 * rng.normal(size=15)  # a control period's motion: the caches hit
    assert all(x > 5 for x in seen.values()), seen


def test_stacked_geometry_poses_are_the_per_pair_products(evaluator):
    c, scenario = evaluator
    fr = c.features
    kin = fr.kinematics
    rng = np.random.default_rng(3)
    slots = list(fr.featured)
    for trial in range(10):
        q, v = scenario.initial_q() + rng.normal(0, 0.3, 15), rng.normal(0, 1, 15)
        fr.set_state(q, v)
        order = [slots[j] for j in rng.choice(len(slots), size=int(rng.integers(1, 6)), replace=False)]
        bodies = {}
        for i in order:
            for g in fr.featured[i]:
                bodies.setdefault(int(fr.bodies[g].index()), fr.bodies[g])
        pose1 = kin.body_states_at(bodies, q + 0.01 * v, v)[0]
        for shifted in (None, pose1):
            W = fr._geometry_poses(order, shifted)
            assert W.shape == (len(order), 2, 1 if shifted is None else 2, 4, 4)
            for r, i in enumerate(order):
                for side, g in enumerate(fr.featured[i]):
                    s = kin.slot(fr.bodies[g])
                    assert np.array_equal(W[r, side, 0], kin.slot_pose(s) @ fr.X_BG[g])
                    if shifted is not None:
                        assert np.array_equal(W[r, side, 1], shifted[int(fr.bodies[g].index())] @ fr.X_BG[g])


def test_body_stack_kernel_copies_the_poses():
    rng = np.random.default_rng(0)
    R, p = rng.normal(size=(5, 3, 3)), rng.normal(size=(5, 3))
    ks = np.array([4, 0, 2, 2], dtype=np.int64)
    S = rng.normal(size=(4, 4, 4))
    for P in (1, 2):
        out = body_stack_kernel(R, p, ks, S if P == 2 else np.zeros((0, 4, 4)), P)
        for a, b in enumerate(ks):
            X = np.eye(4)
            X[:3, :3], X[:3, 3] = R[b], p[b]
            assert np.array_equal(out[a // 2, a % 2, 0], X)
            if P == 2:
                assert np.array_equal(out[a // 2, a % 2, 1], S[a])


def test_select_kernel_is_a_stable_sort_and_an_id_match():
    rng = np.random.default_rng(1)
    for trial in range(200):
        S = int(rng.integers(1, 4))
        widths = rng.integers(0, 8, size=S)
        M = int(widths.sum())
        d = rng.integers(0, 4, size=(2, M)).astype(float) * 0.01  # ties
        n, pA, pB = (rng.normal(size=(2, M, 3)) for _ in range(3))
        ids = np.zeros((2, M), dtype=np.int64)
        cnt = np.zeros((S, 2), dtype=np.int64)
        start = np.cumsum([0] + list(widths[:-1])).astype(np.int64)
        for s in range(S):
            for k in range(2):
                m = int(rng.integers(0, widths[s] + 1))
                ids[k, start[s]:start[s] + m] = np.sort(rng.choice(12, size=m, replace=False))
                cnt[s, k] = m
        per = [rng.integers(0, 9, size=S).astype(np.int64) for _ in range(4)]
        count = int(rng.integers(1, 12))
        dd, F, I, Sl, moved_k, F1 = select_kernel(d, n, pA, pB, ids, cnt, start, count, *per, True)
        out = [dd, *F, *I, *Sl, moved_k, *F1]
        cols = [start[s] + j for s in range(S) for j in range(cnt[s, 0])]
        pair = [s for s in range(S) for _ in range(cnt[s, 0])]
        entries = sorted(range(len(cols)), key=lambda e: d[0, cols[e]])[:count]  # list.sort: stable
        c = np.array([cols[e] for e in entries], dtype=np.intp)
        r = np.array([pair[e] for e in entries], dtype=np.intp)
        ref = [d[0, c], n[0, c], pA[0, c], pB[0, c], ids[0, c], r] + [x[r] for x in per]
        assert len(ref) == 10
        for a, b in zip(out[:10], ref):
            assert a.shape == b.shape and np.array_equal(a, b), trial
        moved, g = [], []
        for t, (cc, rr) in enumerate(zip(c, r)):
            seg = ids[1, start[rr]:start[rr] + cnt[rr, 1]].tolist()
            if ids[0, cc] in seg:
                moved.append(t)
                g.append(start[rr] + seg.index(ids[0, cc]))
        g = np.array(g, dtype=np.intp)
        assert np.array_equal(out[10], np.array(moved, dtype=np.intp))
        for a, b in zip(out[11:], (pA[1, g].reshape(-1, 3), pB[1, g].reshape(-1, 3), n[1, g].reshape(-1, 3))):
            assert a.shape == b.shape and np.array_equal(a, b), trial
