"""Strict task priorities as a sequence of QPs (a task of ``kind: priorities``).

Level k's QP is eq. (1)'s or (2)'s for its own rows, ``min ½uᵀH_k u + f_kᵀu`` with
``H_k = 2(J_kᵀJ_k + λ²I)``, ``f_k = 2J_kᵀc_k`` (``c_k = η x̃_k − ẋ_d,k`` or ``β_k``), subject to
the step's VFI rows and box — hard at every level — and to every higher level j held at its
optimum: ``J_j u = J_j u*_j``, written as the tight pair
``−δ_j ≤ J_j u − J_j u*_j ≤ δ_j``, ``δ_j = tolerance·(1 + |J_j u*_j|)`` (a two-sided row with no
width is degenerate for active-set solvers). ``u*_j`` is level j's solution, which meets every
constraint, so each level's QP is feasible whenever the first one is; a lower level moves the
command only in what the higher levels leave free, and a lower level that is not solved leaves
the last solved level's command. The damping ``λ²‖u‖²`` at every level makes each optimum unique.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vfi_drake.control.qp import QpResult, VfiQp


@dataclass(frozen=True)
class PriorityLevel:
    """One level: its objective ``½uᵀHu + fᵀu`` and its task Jacobian ``J`` (controlled columns)."""

    H: np.ndarray
    f: np.ndarray
    J: np.ndarray


def least_squares_level(J: np.ndarray, c: np.ndarray, damping: float) -> PriorityLevel:
    """The level ``min ‖J u + c‖² + λ²‖u‖²`` (up to a constant)."""
    return PriorityLevel(2.0 * (J.T @ J + damping**2 * np.eye(J.shape[1])), 2.0 * J.T @ c, J)


def solve_hierarchy(levels: tuple[PriorityLevel, ...] | list[PriorityLevel], solver_at: Callable[[int], VfiQp],
                    A: np.ndarray, b: np.ndarray, lb: np.ndarray | None, ub: np.ndarray | None,
                    description: str, tolerance: float) -> QpResult:
    """The command of ``levels`` (highest first) under ``A u ≤ b``, ``lb ≤ u ≤ ub`` (module
    docstring); ``solver_at(k)`` is level k's solver. ``success`` is the first level's: the
    step's QP proper."""
    first = levels[0]
    res = solver_at(0).solve(first.H, first.f, A, b, lb, ub, description)
    if not res.success:
        return res
    total = res.solve_time_s
    rows_A, rows_b = [A], [b]
    for k in range(1, len(levels)):
        above = levels[k - 1]
        y = above.J @ res.u
        delta = tolerance * (1.0 + np.abs(y))
        rows_A += [above.J, -above.J]
        rows_b += [y + delta, -y + delta]
        level = levels[k]
        nxt = solver_at(k).solve(level.H, level.f, np.vstack(rows_A), np.concatenate(rows_b), lb, ub,
                                 f"{description} + priority levels 1–{k} held")
        total += nxt.solve_time_s
        if not nxt.success:
            res.status = f"{res.status} (priority level {k + 1} of {len(levels)}: {nxt.status}; level {k} kept)"
            break
        # The rows of A come first: what a caller reads of the rows (violated_rows) stays valid.
        nxt.violated_rows = [i for i in nxt.violated_rows if i < A.shape[0]]
        nxt.Au = None  # its rows are A's and the levels' (a caller's A u is not a slice of it)
        res = nxt
    res.solve_time_s = total
    return res


__all__ = ["PriorityLevel", "least_squares_level", "solve_hierarchy"]
