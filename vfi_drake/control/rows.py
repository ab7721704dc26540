"""Row stacking: every constraint's rows for one control step, in constraint order.

The task's pairs and every constraint's pairs are evaluated in one
:class:`~vfi_drake.core.distances.DistanceBatch` pass. Consecutive constraints whose rows come from their
:meth:`~vfi_drake.constraints.base.Constraint.row_spec` alone (``spec_rows``) form one segment whose rows are built
together — their specs concatenated, one :meth:`RowSpec.rows` call, a handful of numpy
operations for all rows; any other constraint's :meth:`rows` is called on its slice of the
batch. Both paths end in the same :func:`~vfi_drake.constraints.base.assemble_rows`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import Constraint, PairData, RowBlock, RowSpec, StepState
from vfi_drake.core.distances import DistanceBatch
from vfi_drake.core.vfi import vfi_rhs


@dataclass
class Stacked:
    """Rows of one step stacked: ``A`` (r, nv), ``b``, and per row its name, measure and limit."""

    A: np.ndarray
    b: np.ndarray
    names: list[str]
    measure: np.ndarray
    limit: np.ndarray


class _SpecSegment:
    """Consecutive constraints whose rows are the plain VFI rows of their pairs."""

    def __init__(self, members: list[tuple[slice, RowSpec]]) -> None:
        self.slice = slice(members[0][0].start, members[-1][0].stop)
        self.spec = RowSpec.concatenate([spec for _, spec in members])

    def rows(self, ev, step: StepState, reuse: RowBlock | None) -> RowBlock:
        sl = self.slice
        return self.spec.rows(ev.values[sl], ev.jacobians[sl], ev.biases[sl] if ev.biases is not None else None, step)

    def curvature_terms(self, ev, kappa, cmd, step: StepState, first: RowBlock):
        """``(σκ, b0)`` of these rows (A = σJ): the rows' second-order term along the command and
        their right-hand sides without the discrete-time correction (``step.dt = 0``)."""
        spec, sl = self.spec, self.slice
        b0 = vfi_rhs(step.order, spec.keep_in, ev.values[sl] - spec.D_safe, step.gains, dt=step.dt)
        return spec.sign * kappa[sl], b0


class _OwnSegment:
    """One constraint that builds its own rows."""

    def __init__(self, constraint: Constraint, sl: slice) -> None:
        self.constraint, self.slice = constraint, sl

    def rows(self, ev, step: StepState, reuse: RowBlock | None) -> RowBlock:
        if reuse is not None and self.constraint.queries_scene:
            # Rows from SceneGraph queries at q: another pass at the same q would repeat the
            # queries for the same answer.
            return reuse
        sl = self.slice
        data = PairData(ev.values[sl], ev.jacobians[sl], ev.biases[sl], ev.xa[sl], ev.xb[sl])
        return self.constraint.rows(data, step)

    def curvature_terms(self, ev, kappa, cmd, step: StepState, first: RowBlock):
        """``(s, b0)`` as :meth:`_SpecSegment.curvature_terms`, for rows built by the constraint:
        they are linear in their pairs' Jacobians (A = σ·J, or constant, or — SceneGraph rows —
        kept from the first pass), so the rows of the Jacobians ``J + κ·cmdᵀ/‖cmd‖²`` differ from
        the first pass's by ``σκ`` along ``cmd``."""
        bent = dataclasses.replace(ev, jacobians=ev.jacobians + np.outer(kappa, cmd / (cmd @ cmd)))
        blk = self.rows(bent, step, first)
        return blk.A @ cmd - first.A @ cmd, blk.b


class RowStack:
    """The batch of the task's and the constraints' pairs, and the segments that turn one
    evaluation into rows. Rebuild it when the constraint set changes."""

    def __init__(self, plant: MultibodyPlant, task_pairs: list, constraints: list[Constraint]) -> None:
        pairs = list(task_pairs)
        self.task_slice = slice(0, len(pairs))
        self.segments: list = []
        run: list[tuple[slice, RowSpec]] = []
        for c in constraints:
            start = len(pairs)
            pairs.extend(c.pairs())
            sl = slice(start, len(pairs))
            spec = c.row_spec() if c.spec_rows else None
            if spec is not None and len(spec.names) == sl.stop - sl.start:
                run.append((sl, spec))
                continue
            if run:
                self.segments.append(_SpecSegment(run))
                run = []
            self.segments.append(_OwnSegment(c, sl))
        if run:
            self.segments.append(_SpecSegment(run))
        self.batch = DistanceBatch(plant, pairs)
        self.nv = plant.num_velocities()

    @property
    def kinematics(self):
        return self.batch.kinematics

    def rows(self, ev, step: StepState, reuse: list[RowBlock] | None = None) -> list[RowBlock]:
        """Every segment's rows at the evaluation ``ev``; with ``reuse`` (the blocks of a first
        pass at the same q) the rows of constraints that query SceneGraph are kept."""
        if reuse is None:
            return [seg.rows(ev, step, None) for seg in self.segments]
        return [seg.rows(ev, step, blk) for seg, blk in zip(self.segments, reuse)]

    def curvature_terms(self, ev, kappa: np.ndarray, cmd: np.ndarray, step: StepState,
                        first: list[RowBlock]) -> tuple[np.ndarray, np.ndarray]:
        """Per stacked row, ``s = σ·cmdᵀ∇²D cmd`` (from ``kappa``, every pair's ``cmdᵀ∇²D cmd``)
        and ``b0``, the right-hand side at ``step`` (no discrete-time correction): what the
        curvature re-check's screen needs (:func:`vfi_drake.control.fallback.curvature_at_command`).
        ``first``: the blocks of the step's first pass at the same positions. Not for rows of
        moving obstacles (their Jacobians come from the kinematics cache)."""
        if not self.segments:
            return np.zeros(0), np.zeros(0)
        parts = [seg.curvature_terms(ev, kappa, cmd, step, blk) for seg, blk in zip(self.segments, first)]
        if len(parts) == 1:
            return parts[0]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def stack(self, blocks: list[RowBlock]) -> Stacked:
        if not blocks:
            return Stacked(np.zeros((0, self.nv)), np.zeros(0), [], np.zeros(0), np.zeros(0))
        if len(blocks) == 1:
            blk = blocks[0]
            return Stacked(blk.A, blk.b, list(blk.names), blk.measure, blk.limit)
        return Stacked(np.concatenate([b.A for b in blocks]), np.concatenate([b.b for b in blocks]),
                       [n for blk in blocks for n in blk.names], np.concatenate([blk.measure for blk in blocks]),
                       np.concatenate([blk.limit for blk in blocks]))


__all__ = ["RowStack", "Stacked"]
