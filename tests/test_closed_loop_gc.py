"""run_closed_loop moves the heap it starts with out of the garbage collector's reach for the
run (gc.freeze) and gives it back afterwards; a caller's own frozen heap stays as it was."""

from __future__ import annotations

import gc

from vfi_drake.robot.scenario import load_scenario
from vfi_drake.runs.closed_loop import run_closed_loop


def _short():
    return load_scenario("cup_on_table").replace(duration=0.2)


def test_the_heap_is_frozen_during_the_run_and_unfrozen_after() -> None:
    gc.unfreeze()
    seen = []
    loop, _ = run_closed_loop(_short(), progress=lambda fraction: seen.append(gc.get_freeze_count()))
    assert len(seen) == 20 and min(seen) > 0  # frozen inside the timed window
    assert gc.get_freeze_count() == 0
    assert len(loop.logger.rows) > 5


def test_a_callers_frozen_heap_is_left_frozen() -> None:
    gc.collect()
    gc.freeze()
    try:
        before = gc.get_freeze_count()
        run_closed_loop(_short())
        # Still frozen (frozen objects freed meanwhile leave the count, nothing was unfrozen).
        assert 0.9 * before < gc.get_freeze_count() <= before
    finally:
        gc.unfreeze()
