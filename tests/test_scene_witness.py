"""The scene-collision rows' witness terms (:mod:`vfi_drake.constraints.scene_witness`): per slot
the closest reported pair, ``J_d = n̂ᵀ(J_A − J_B)`` against Drake's point Jacobians, the
fixed-normal drift against Drake's bias accelerations, the ``slots`` filter and a slot reported
twice."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import SignedDistancePair
from pydrake.multibody.tree import JacobianWrtVariable

from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import build_context, make_controller_plant


@pytest.fixture(scope="module")
def constraint():
    scenario = load_scenario("whole_body")
    cfg = SceneCollisionConstraintConfig(influence_distance=0.08, d_safe=0.01, tunnelling_check="off")
    return cfg.build(make_controller_plant(scenario), build_context(scenario)), scenario


def _query(c, q, v, distance=0.08):
    c.set_state(q, v)
    return c.plant.get_geometry_query_input_port().Eval(c._plant_context).ComputeSignedDistancePairwiseClosestPoints(distance)


def _states(scenario, n):
    rng = np.random.default_rng(11)
    q0 = scenario.initial_q().astype(float)
    return [(q0 + rng.uniform(-0.3, 0.3, q0.shape), rng.uniform(-1.0, 1.0, q0.shape)) for _ in range(n)]


def _point_terms(c, gid, p_G, n):
    """``n̂ᵀ J_p`` and ``n̂ᵀ a_p`` of the point ``p_G`` (geometry frame) fixed in its body, from Drake."""
    plant, ctx, W = c.plant, c._plant_context, c.plant.world_frame()
    body = c._gid_body[gid]
    p_B = c.scene_graph.model_inspector().GetPoseInFrame(gid).multiply(p_G)
    J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV, body.body_frame(), p_B, W, W)
    a = plant.CalcBiasTranslationalAcceleration(ctx, JacobianWrtVariable.kV, body.body_frame(), p_B, W, W)
    return n @ J, float(n @ a[:, 0])


def test_terms_match_drake_point_jacobians(constraint):
    c, scenario = constraint
    checked = 0
    for q, v in _states(scenario, 4):
        results = _query(c, q, v)
        terms = c._witness.terms(results, witness=True)
        assert len(terms.slots) == len(set(terms.slots)) == terms.J.shape[0] == len(terms.d) == len(terms.drift)
        by_slot = {}
        for p in results:
            ga, gb = p.id_A, p.id_B
            by_slot[c._slot[frozenset((ga, gb))]] = p
        assert terms.slots == list(by_slot)  # the query's order, every reported pair of a slot
        for j, i in enumerate(terms.slots):
            p = by_slot[i]
            n = np.asarray(p.nhat_BA_W)
            J_A, a_A = _point_terms(c, p.id_A, p.p_ACa, n)
            J_B, a_B = _point_terms(c, p.id_B, p.p_BCb, n)
            assert terms.d[j] == p.distance
            np.testing.assert_allclose(terms.J[j], J_A - J_B, rtol=0.0, atol=1e-12)
            assert terms.drift[j] == pytest.approx(a_A - a_B, rel=1e-9, abs=1e-12)
            id_A, pa, pb, nw = terms.witness[i]
            assert id_A == p.id_A
            np.testing.assert_array_equal(pa, p.p_ACa)
            np.testing.assert_array_equal(pb, p.p_BCb)
            np.testing.assert_array_equal(nw, n)
            checked += 1
    assert checked > 10
    # The dict form is the same terms by slot.
    as_dict = terms.as_dict()
    assert list(as_dict) == terms.slots
    for j, i in enumerate(terms.slots):
        d, J, drift = as_dict[i]
        assert d == terms.d[j] and drift == terms.drift[j]
        np.testing.assert_array_equal(J, terms.J[j])


def test_slots_filter_and_no_bias(constraint):
    c, scenario = constraint
    q, v = _states(scenario, 1)[0]
    results = _query(c, q, v)
    full = c._witness.terms(results)
    keep = set(full.slots[::2])
    part = c._witness.terms(results, slots=keep, with_bias=False)
    assert part.slots == [i for i in full.slots if i in keep]
    assert part.witness is None and all(x == 0.0 for x in part.drift)
    for j, i in enumerate(part.slots):
        np.testing.assert_array_equal(part.J[j], full.J[full.slots.index(i)])
    empty = c._witness.terms([])
    assert empty.slots == [] and empty.J.shape == (0, c.plant.num_velocities())


def _copy(p, distance):
    return SignedDistancePair(id_A=p.id_A, id_B=p.id_B, p_ACa=np.asarray(p.p_ACa), p_BCb=np.asarray(p.p_BCb),
                              distance=distance, nhat_BA_W=np.asarray(p.nhat_BA_W))


def test_a_slot_reported_twice_keeps_its_closest_pair_at_its_first_place(constraint):
    c, scenario = constraint
    q, v = _states(scenario, 1)[0]
    results = list(_query(c, q, v))
    assert len(results) >= 2
    base = c._witness.terms(results)
    first = results[0]
    closer = _copy(first, first.distance - 1e-3)
    farther = _copy(results[1], results[1].distance + 1e-3)
    twice = c._witness.terms(results + [closer, farther])
    assert twice.slots == base.slots
    assert twice.d[0] == closer.distance and twice.d[1] == base.d[1]
    np.testing.assert_array_equal(twice.J, base.J)


def _by_slot(terms):
    return {i: (terms.d[j], terms.J[j], terms.drift[j]) for j, i in enumerate(terms.slots)}


def test_query_pair_by_pair_is_the_all_pairs_answer(constraint):
    """WitnessQuery.query (per-pair queries, culled by the motion bound) reports the pairs of the
    all-pairs query with the same distance, J_d, drift and witness geometry bit for bit, along a
    smooth motion (where the cull leaves pairs out) and across jumps; with ``slots``, those only."""
    c, scenario = constraint
    rng = np.random.default_rng(4)
    q = scenario.initial_q().astype(float)
    v = rng.uniform(-0.5, 0.5, q.shape)
    c._witness.forget()
    asked = total = 0
    for step in range(60):
        q = q + 0.02 * v if step % 20 else q + rng.uniform(-0.3, 0.3, q.shape)
        results = _query(c, q, v)
        ref = c._witness.terms(results, witness=True)
        qo = c.plant.get_geometry_query_input_port().Eval(c._plant_context)
        got = c._witness.query(qo, 0.08, witness=True)
        assert got.slots == sorted(ref.slots)
        a, b = _by_slot(ref), _by_slot(got)
        for i in ref.slots:
            assert a[i][0] == b[i][0] and a[i][2] == b[i][2]
            np.testing.assert_array_equal(a[i][1], b[i][1])
            (ia, pa, pb, n), (ja, qa, qb, m) = ref.witness[i], got.witness[i]
            assert ia == ja
            for x, y in ((pa, qa), (pb, qb), (n, m)):
                np.testing.assert_array_equal(x, y)
        asked += c._witness.last_asked
        total += len(c._slot_gids)
        some = set(ref.slots[::2])
        part = c._witness.query(qo, 0.08, slots=some, with_bias=False)
        assert part.slots == sorted(some) and c._witness.last_asked == len(some)
        assert all(x == 0.0 for x in part.drift)
    assert asked < 0.7 * total  # the cull left pairs out


def test_one_overstated_answer_does_not_hide_a_pair(constraint):
    """A GJK answer that overstates a pair's distance (SceneGraph did by 6.6 mm once in the 1 kHz
    whole-body torque run) must not let the cull skip the pair at the next query: the other of
    its last two answers still rules it in."""
    c, scenario = constraint
    q, v = _states(scenario, 1)[0]
    c._witness.forget()
    for _ in range(2):
        _query(c, q, v)
        qo = c.plant.get_geometry_query_input_port().Eval(c._plant_context)
        first = c._witness.query(qo, 0.08)
    assert first.slots
    c._witness._d0[first.slots, 0] = 1.0  # the latest answers, as if each had come out 1 m
    again = c._witness.query(qo, 0.08)
    assert again.slots == first.slots
    c._witness._d0[first.slots, :] = 1.0  # both answers overstated: only then is a pair skipped
    assert c._witness.query(qo, 0.08).slots == []
