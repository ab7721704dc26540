"""Per-step row glue of the scene-collision kind (:mod:`vfi_drake.constraints.scene_collision`):
its constant row templates, the witness answer's slots, distances and drifts as arrays, the feature
rows' names and the padding of dead rows, each without a pass over the whole block in Python.

Padded rows read ``0·u ≤ 1`` (always satisfied, never active). The block is assembled with
``σ = −1`` (keep out) on its live rows and ``σ = +1`` on the padded ones, whose Jacobian is zero
but for the witness rows of pairs a feature row replaces: ``σ·0`` is then ``+0.0``, the value a
padded row's ``A`` is given, so only those few rows are zeroed (:func:`pad_rows`).
"""

from __future__ import annotations

import numpy as np

from vfi_drake.constraints.base import RowBlock

#: The right-hand side of a padded row.
INACTIVE_RHS = 1.0


def row_templates(k: int, influence_distance: float, d_safe: float, key) -> tuple:
    """Constant rows the block copies each step: ``D`` (padded rows' distance), ``measure``
    (NaN), ``D_safe``, the ``key`` they were made for and ``σ`` (+1: padded)."""
    return np.full(k, influence_distance), np.full(k, np.nan), np.full(k, d_safe), key, np.ones(k)


def witness_arrays(terms) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(slots, d, drift)`` of a :class:`~vfi_drake.constraints.scene_witness.WitnessTerms` as
    arrays (intp, float, float): its own if it has them, else converted from its lists."""
    if terms.at is not None and terms.d_array is not None and terms.drift_array is not None:
        return terms.at, terms.d_array, terms.drift_array
    return np.array(terms.slots, dtype=np.intp), np.array(terms.d, dtype=float), np.array(terms.drift, dtype=float)


def feature_row_names(row_names: list[str], start: int, labels: list, cache: dict, prefix: str) -> list[str]:
    """A fresh copy of ``row_names`` whose rows from ``start`` on are named by the feature
    ``labels`` (``prefix[label]``, kept in ``cache`` by label), the rest as they are."""
    names = list(map(cache.get, labels))
    if None in names:
        for j, lab in enumerate(labels):
            if names[j] is None:
                names[j] = cache[lab] = f"{prefix}[{lab}]"
    return row_names[:start] + names + row_names[start + len(names):]


def pad_rows(block: RowBlock, sign: np.ndarray, padded) -> None:
    """Make the block's padded rows (``sign > 0``) read ``0·u ≤ 1``: the right-hand sides and,
    of the rows in ``padded`` (their Jacobian is not zero), ``A``."""
    A = block.A
    for i in padded:  # one or two rows: a row each costs less than a fancy index
        A[i] = 0.0
    block.b[sign > 0.0] = INACTIVE_RHS


__all__ = ["INACTIVE_RHS", "row_templates", "witness_arrays", "feature_row_names", "pad_rows"]
