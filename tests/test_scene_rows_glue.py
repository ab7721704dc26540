"""The scene-collision rows' per-step glue (:mod:`vfi_drake.constraints.scene_rows` and
:meth:`SceneCollisionConstraint.rows`): the block is the one the former per-row Python path
built (every field, bit for bit, names included) on random states of two scenes, both VFI orders
and the drift estimates, and the witness answer's arrays are its lists."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vfi_drake.constraints.base import StepState, assemble_rows
from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.constraints.scene_rows import INACTIVE_RHS, feature_row_names
from vfi_drake.core.vfi import VfiGains
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import build_context, make_controller_plant


def _reference_rows(c, step: StepState):
    """The rows as the former glue built them: live mask, per-slot dictionary, a names loop, σ
    from ``keep_in`` and the dead rows zeroed after assembly."""
    k, nv = c.num_rows, c.plant.num_velocities()
    cfg = c.config
    D, J, bias = np.full(k, cfg.influence_distance), np.zeros((k, nv)), np.zeros(k)
    live, measure = np.zeros(k, bool), np.full(k, np.nan)
    want_witness = cfg.drift == "hybrid" and step.order == 2 or c.covers_moving
    terms = c._live(step.q, step.v, witness=want_witness, t=step.t, shared=step.kinematics)
    witness = terms.witness if want_witness else {}
    slots, dist, drift = terms.slots, terms.d, terms.drift
    if step.order == 2 and cfg.drift != "fixed_normal" and slots and not c.covers_moving:
        fd = c.drift_finite_difference(step.q, step.v, terms.as_dict(), witness if cfg.drift == "hybrid" else None)
        drift = [fd[i] for i in slots]
        c.set_state(step.q, step.v, shared=step.kinematics)
    if slots:
        at, da = np.array(slots, dtype=np.intp), np.array(dist, dtype=float)
        D[at], J[at], bias[at], live[at], measure[at] = da, terms.J, drift, True, da
    zeta, zeta_dot = 0.0, 0.0
    if c.covers_moving:
        zeta, zeta_dot = np.zeros(k), np.zeros(k)
        for i, (z, zd) in c.obstacle_terms(witness, step.t).items():
            zeta[i], zeta_dot[i] = z, zd
    names = list(c.row_names)
    n_feat, zone = k - c._n_pair_rows, cfg.d_safe + cfg.feature_zone
    featured = [i for i, d in zip(slots, dist) if i in c.features.featured and d < zone]
    if n_feat and featured:
        d_of = dict(zip(slots, dist))
        fd, fJ, fdrift, labels, fslots = c.features.terms(step.q, step.v, featured, n_feat,
                                                          step.order == 2 or step.dt > 0.0, zone, cfg.fd_step,
                                                          {i: d_of[i] for i in featured}, state_is_set=True)
        sl = slice(c._n_pair_rows, c._n_pair_rows + len(fd))
        D[sl], J[sl], bias[sl], live[sl], measure[sl] = fd, fJ, fdrift, True, fd
        for i in set(fslots):
            if d_of[i] > 0.0:
                live[i], measure[i] = False, np.nan
        for j, lab in enumerate(labels):
            names[c._n_pair_rows + j] = f"{c.name}[{lab}]"
    D_safe = np.full(k, cfg.d_safe)
    gains = None
    if cfg.eta1 is not None:
        gains = VfiGains(eta=step.gains.eta, eta1=cfg.eta1, eta2=cfg.eta2, braking=step.gains.braking)
    block = assemble_rows(D, J, bias, step, names=names, D_safe=D_safe, keep_in=np.zeros(k, bool),
                          limit=D_safe.copy(), measure=measure, gains=gains, zeta=zeta, zeta_dot=zeta_dot,
                          moving=c.moving)
    block.A[~live] = 0.0
    block.b[~live] = INACTIVE_RHS
    return block


def _assert_same(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert np.array_equal(x, y, equal_nan=True), f.name
            assert np.array_equal(np.signbit(x), np.signbit(y)), f.name  # the sign of every zero too
        else:
            assert x == y and type(x) is type(y), f.name


def _build(scenario_name, **kw):
    scenario = load_scenario(scenario_name)
    cfg = SceneCollisionConstraintConfig(tunnelling_check="off", **kw)
    return cfg.build(make_controller_plant(scenario), build_context(scenario)), scenario


def _states(scenario, n, seed, spread):
    rng = np.random.default_rng(seed)
    q0 = scenario.initial_q().astype(float)
    return [(q0 + rng.uniform(-spread, spread, q0.shape), rng.uniform(-1.0, 1.0, q0.shape)) for _ in range(n)]


@pytest.mark.parametrize("scene, kw", [
    ("whole_body", dict(influence_distance=0.08, d_safe=0.01, feature_zone=0.03)),
    ("whole_body", dict(influence_distance=0.05, d_safe=0.01, drift="fixed_normal", eta1=2.0, eta2=0.5)),
    ("whole_body", dict(influence_distance=0.012, d_safe=0.01, feature_rows=0)),
    ("obstacles", dict(influence_distance=0.06, d_safe=0.005, feature_zone=0.02)),
])
@pytest.mark.parametrize("order, dt", [(1, 0.02), (1, 0.0), (2, 0.0)])
def test_rows_are_the_former_glue_bit_for_bit(scene, kw, order, dt):
    c, scenario = _build(scene, **kw)
    live_rows = feature_named = padded = 0
    for j, (q, v) in enumerate(_states(scenario, 8, 3 + order, 0.4)):
        step = StepState(t=0.02 * j, q=q, v=v, order=order, gains=VfiGains(), dt=dt)
        new = c.rows(None, step)
        ref = _reference_rows(c, step)
        _assert_same(new, ref)
        assert new.names is not c.row_names and new.names is not ref.names
        live_rows += int(np.count_nonzero(np.isfinite(new.measure)))
        feature_named += sum("feature#" not in n for n in new.names[c._n_pair_rows:])
        pair = slice(0, c._n_pair_rows)  # a pair row padded out for its features: NaN measure, its own distance
        padded += int(np.count_nonzero(np.isnan(new.measure[pair]) & (new.D[pair] != kw["influence_distance"])))
    assert live_rows > 0
    if scene == "whole_body" and kw.get("feature_rows", 16) and kw.get("drift") is None:
        assert feature_named > 0 and padded > 0  # the states reach the feature rows and their padding


def test_witness_arrays_are_its_lists():
    c, scenario = _build("whole_body", influence_distance=0.08, d_safe=0.01)
    seen = 0
    for q, v in _states(scenario, 6, 7, 0.3):
        c.set_state(q, v)
        qo = c.plant.get_geometry_query_input_port().Eval(c._plant_context)
        for slots in (None, [0, 3, 5, 40]):
            terms = c._witness.query(qo, 0.08, slots)
            assert terms.at.dtype == np.intp and terms.d_array.dtype == np.float64
            assert terms.at.tolist() == terms.slots and terms.d_array.tolist() == terms.d
            assert terms.drift_array.tolist() == terms.drift and terms.drift_array.dtype == np.float64
            assert all(type(d) is float for d in terms.d) and all(type(i) is int for i in terms.slots)
            seen += len(terms.slots)
        terms = c._witness.query(qo, 1e-9, [0])  # a slot out of range: nothing
        assert terms.slots == [] and len(terms.at) == len(terms.d_array) == 0 and terms.J.shape == (0, 15)
        assert len(terms.drift_array) == 0
    assert seen > 0


def test_feature_row_names_copy_and_cache():
    base = ["c[a|b]", "c[a|c]", "c[feature#0]", "c[feature#1]", "c[feature#2]"]
    cache: dict = {}
    names = feature_row_names(base, 2, ["v1", "e2"], cache, "c")
    assert names == ["c[a|b]", "c[a|c]", "c[v1]", "c[e2]", "c[feature#2]"] and names is not base
    assert cache == {"v1": "c[v1]", "e2": "c[e2]"}
    again = feature_row_names(base, 2, ["e2"], cache, "c")
    assert again == ["c[a|b]", "c[a|c]", "c[e2]", "c[feature#1]", "c[feature#2]"] and again[2] is cache["e2"]
    assert base[2:] == ["c[feature#0]", "c[feature#1]", "c[feature#2]"]
