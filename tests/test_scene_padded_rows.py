"""The scene-collision block's padded rows, byte for byte, on random states of the whole-body
scene (both VFI orders, with and without the discrete-time correction): every row that is not
live reads ``0·u ≤ INACTIVE_RHS`` with ``A = +0.0`` (no negative zero), ``rate = +0.0``, the
influence distance as ``D``, a NaN measure and ``D_safe`` as its limit; the live rows' ``A`` is
``−J`` and their ``rate`` numpy's product of the whole block (``J @ v``), of which they are rows.

This pins what any cheaper assembly of the padded rows (e.g. right-hand sides of the live rows
only) must still return: the block's rates come from the full product, whose rows are not
always those of a product of the live rows alone (OpenBLAS blocks rows), so only the work that
is elementwise may be restricted to the live rows."""

from __future__ import annotations

import numpy as np
import pytest

from vfi_drake.constraints.base import StepState
from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.constraints.scene_rows import INACTIVE_RHS
from vfi_drake.core.vfi import VfiGains
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import build_context, make_controller_plant

_INFLUENCE, _D_SAFE = 0.08, 0.01


@pytest.fixture(scope="module")
def scene():
    scenario = load_scenario("whole_body")
    cfg = SceneCollisionConstraintConfig(tunnelling_check="off", influence_distance=_INFLUENCE, d_safe=_D_SAFE,
                                         feature_zone=0.03)
    return cfg.build(make_controller_plant(scenario), build_context(scenario)), scenario


def _bytes_equal(x: np.ndarray, y: np.ndarray) -> bool:
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


@pytest.mark.parametrize("order, dt", [(1, 0.02), (1, 0.0), (2, 0.0)])
def test_padded_rows_read_zero_u_at_most_inactive_rhs(scene, order, dt):
    c, scenario = scene
    rng = np.random.default_rng(11 + order)
    q0 = scenario.initial_q().astype(float)
    k, nv = c.num_rows, c.plant.num_velocities()
    live_seen = padded_seen = 0
    for j in range(8):
        q, v = q0 + rng.uniform(-0.4, 0.4, q0.shape), rng.uniform(-1.0, 1.0, q0.shape)
        block = c.rows(None, StepState(t=0.02 * j, q=q, v=v, order=order, gains=VfiGains(), dt=dt))
        live = np.isfinite(block.measure)
        pad = ~live
        assert block.A.shape == (k, nv) and block.b.shape == block.rate.shape == (k,)
        # Padded rows: every byte of a fresh block of 0·u ≤ INACTIVE_RHS.
        assert _bytes_equal(block.A[pad], np.zeros((int(pad.sum()), nv)))
        assert _bytes_equal(block.b[pad], np.full(int(pad.sum()), INACTIVE_RHS))
        dead = pad & (block.D == _INFLUENCE)  # rows no pair reached: all zero
        assert _bytes_equal(block.rate[dead], np.zeros(int(dead.sum())))
        assert _bytes_equal(block.D_safe, np.full(k, _D_SAFE)) and _bytes_equal(block.limit, block.D_safe)
        assert block.limit is not block.D_safe and not block.keep_in.any() and block.keep_in.dtype == bool
        # A pair row padded out for its feature rows keeps its own distance; the others the influence distance.
        far = pad & (block.D != _INFLUENCE)
        assert np.all(block.D[far] < _INFLUENCE) and np.all(np.arange(k)[far] < c._n_pair_rows)
        # Live rows: A = −J and the rates are rows of the full product (A negated back; the rows
        # padded out for their features zeroed: a row's product does not depend on the others' values).
        J = -block.A
        J[pad] = 0.0
        assert _bytes_equal(block.rate[live], (J @ v)[live])
        assert np.array_equal(block.measure[live], block.D[live])
        live_seen += int(live.sum())
        padded_seen += int(far.sum())
    assert live_seen > 0 and padded_seen > 0  # the states reach live rows and rows padded out for features
