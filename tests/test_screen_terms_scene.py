"""The curvature screen on a scene with SceneGraph rows (the whole-body scenario): its per-row
terms from the plain rows' pairs alone (``RowStack.scene_screen_terms``) equal, bit for bit, the
terms from every pair's curvature (``DistanceBatch.curvature_at`` over the whole batch, then
``RowStack.curvature_terms``), at the step's own command and at random ones."""

from __future__ import annotations

import numpy as np
import pytest

from vfi_drake.constraints.base import StepState
from vfi_drake.control import velocity
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller, make_controller_plant


@pytest.fixture(scope="module")
def screens():
    """``(controller, calls)``: the whole-body velocity controller run 40 steps from its initial
    state (its own command integrated), and each step's screen call — its arguments, its
    answer and the former terms at the same call."""
    s = load_scenario("whole_body")
    plant = make_controller_plant(s)
    ctrl = make_controller(s.mode, plant, s.controller, s.controlled_joints, s)
    calls = []
    orig = velocity.VfiVelocityController._curvature_screen

    def record(self, ev, t, q, blocks, u1, A, A_u1=None):
        out = orig(self, ev, t, q, blocks, u1, A, A_u1)
        # The former terms now, while the batch's last evaluation is this step's.
        calls.append(((ev, t, q.copy(), blocks, u1.copy()), out, _old_terms(self, ev, t, q, blocks, u1)))
        return out

    mp = pytest.MonkeyPatch()
    mp.setattr(velocity.VfiVelocityController, "_curvature_screen", record)
    try:
        context = ctrl.CreateDefaultContext()
        port, command = ctrl.GetInputPort("state"), ctrl.GetOutputPort("command")
        q = s.initial_q().astype(float)
        v = np.zeros(plant.num_velocities())
        for i in range(40):
            context.SetTime(i * s.time_step)
            port.FixValue(context, np.concatenate([q, v]))
            v = np.array(command.Eval(context))
            q = q + s.time_step * v
    finally:
        mp.undo()
    return ctrl, calls


def _old_terms(ctrl, ev, t, q, blocks, u1):
    """The terms as the screen computed them before: every pair's curvature, then every
    segment's ``curvature_terms`` concatenated."""
    cmd = np.zeros(ctrl._nv)
    cmd[ctrl._cols] = u1
    step = StepState(t, q, cmd, ctrl.order, ctrl.config.vfi, ctrl._batch.kinematics, 0.0)
    kappa = ctrl._batch.curvature_at(ctrl._plant_context, cmd, range(ctrl._batch.num_pairs))
    return ctrl._row_stack.curvature_terms(ev, kappa, cmd, step, blocks)


def _bytes_equal(x, y) -> bool:
    x, y = np.asarray(x), np.asarray(y)
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


def test_the_whole_body_scene_has_plain_and_scene_rows_and_takes_the_new_terms(screens):
    ctrl, calls = screens
    assert len(calls) == 40
    ev, t, q, blocks, u1 = calls[-1][0]
    step = StepState(t, q, np.zeros(ctrl._nv), ctrl.order, ctrl.config.vfi, ctrl._batch.kinematics, 0.0)
    assert ctrl._row_stack.screen_terms(ev, step, blocks) is None
    terms = ctrl._row_stack.scene_screen_terms(ev, step, blocks)
    assert terms is not None
    pairs, sign, rows, b0 = terms
    # Fewer pairs than the batch's: the task's pairs have no row.
    assert 0 < len(pairs) < ctrl._batch.num_pairs
    assert len(sign) == len(pairs)


def test_screen_terms_equal_the_full_batch_terms_at_each_steps_command(screens):
    ctrl, calls = screens
    for _, out, (s, b0) in calls:
        assert out is not None and out.A_u1 is None
        assert _bytes_equal(out.s, s)
        assert _bytes_equal(out.b0, b0)


@pytest.mark.parametrize("loop", [False, True], ids=["one_plain_segment", "segment_loop"])
def test_screen_terms_equal_the_full_batch_terms_at_random_commands(screens, loop, monkeypatch):
    ctrl, calls = screens
    if loop:  # the general path through the segments (as for a kind that chooses its pairs)
        monkeypatch.setattr(ctrl._row_stack, "_one_spec", None)
    rng = np.random.default_rng(16)
    checked = 0
    for (ev, t, q, blocks, u1), _, _ in calls[::4]:
        # curvature_at reads the batch's last evaluation: evaluate at this step's q again.
        ctrl._plant.SetPositions(ctrl._plant_context, q)
        ev = ctrl._batch.evaluate(ctrl._plant_context, bias=False)
        first = ctrl._rows(ev, t, q, np.zeros(ctrl._nv))
        for scale in (1e-3, 0.3, 3.0):
            u = scale * rng.standard_normal(len(u1))
            A = ctrl._stack(first)[0][:, ctrl._cols]
            new = ctrl._curvature_screen(ev, t, q, first, u, A)
            s, b0 = _old_terms(ctrl, ev, t, q, first, u)
            assert _bytes_equal(new.s, s)
            assert _bytes_equal(new.b0, b0)
            assert np.any(new.s != 0.0)
            checked += 1
    assert checked == 30
