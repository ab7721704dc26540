"""What a controller reports about each control step (its ``diagnostics`` and ``status`` ports)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: ``status`` port values: a solved step, a fallback command, a non-finite state.
STATUS_OK, STATUS_FALLBACK, STATUS_NONFINITE = 0, 1, 2


@dataclass
class VfiDiagnostics:
    """One control step, enough to redraw the paper's Figs. 3–5.

    ``row_*``/``active``: every row's name, measure, limit and slack ``b − A u`` at the command.
    ``unsatisfied``: the rows the step could not meet — after a failed QP the conflicting rows,
    after the moving-rows-softened stage (``moving_softened``) the moving rows the command does
    not meet (none when the faster static rows alone made room). ``eq3_relaxed``: the torque
    QP was solved with eq. (3)'s box widened (:mod:`vfi_drake.control.fallback`).
    """

    time: float = 0.0
    status: int = STATUS_OK
    solver_status: str = ""
    fallback: bool = False
    task_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    task_rate: np.ndarray = field(default_factory=lambda: np.zeros(0))
    command: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    row_names: list[str] = field(default_factory=list)
    row_measure: np.ndarray = field(default_factory=lambda: np.zeros(0))
    row_limit: np.ndarray = field(default_factory=lambda: np.zeros(0))
    row_slack: np.ndarray = field(default_factory=lambda: np.zeros(0))
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    unsatisfied: list[str] = field(default_factory=list)
    lemma1: dict[str, bool] = field(default_factory=dict)
    max_violation: float = 0.0
    solve_time_s: float = 0.0
    step_time_s: float = 0.0
    timings_s: dict[str, float] = field(default_factory=dict)
    eq3_relaxed: bool = False
    moving_softened: bool = False


_EMPTY = np.zeros(0)
_EMPTY_BOOL = np.zeros(0, bool)


def new_diagnostics(t: float, task_error: np.ndarray, task_rate: np.ndarray, lemma1: dict[str, bool]) -> VfiDiagnostics:
    """The diagnostics of a step about to be solved (row fields, command and u still empty)."""
    # All fields given: the dataclass's default factories (a dozen small allocations) are
    # skipped on the per-step path.
    return VfiDiagnostics(t, STATUS_OK, "", False, task_error, task_rate, _EMPTY, _EMPTY, [], _EMPTY, _EMPTY,
                          _EMPTY, _EMPTY_BOOL, [], lemma1, 0.0, 0.0, 0.0, {})


__all__ = ["VfiDiagnostics", "new_diagnostics", "STATUS_OK", "STATUS_FALLBACK", "STATUS_NONFINITE"]
