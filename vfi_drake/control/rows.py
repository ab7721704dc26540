"""Row stacking: every constraint's rows for one control step, in constraint order.

The task's pairs and every constraint's pairs are evaluated in one
:class:`~vfi_drake.core.distances.DistanceBatch` pass. Consecutive constraints whose rows come from their
:meth:`~vfi_drake.constraints.base.Constraint.row_spec` alone (``spec_rows``) form one segment whose rows are built
together — their specs concatenated, one :func:`~vfi_drake.constraints.base.assemble_spec_rows`
call (one compiled loop reading the batch through the rows' pair indices, plus numpy's ``J v``) for all rows, or
:func:`~vfi_drake.constraints.base.assemble_rows` on gathered copies for layouts that loop does not take (a kind
that chooses its pairs every step, e.g. ``torso_arm``, joins them with the pairs it chose); any other constraint's
:meth:`rows` is called on its slice of the batch and ends in :func:`~vfi_drake.constraints.base.assemble_rows`.
Both give the same rows bit for bit (``tests/test_fused_spec_rows.py``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import (Constraint, PairData, RowBlock, RowSpec, StepState, assemble_rows,
                                        assemble_spec_rows)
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


def _rows_of(M, idx):
    """``M[idx]`` of a 2-D array: by ``take`` for an index array and a C-contiguous ``M`` (the
    same values and layout, ~1.7 µs less than fancy indexing for a batch's Jacobians)."""
    if isinstance(idx, slice) or type(M) is not np.ndarray or not M.flags.c_contiguous:
        return M[idx]
    return M.take(idx, axis=0)


class _SpecSegment:
    """Consecutive constraints whose rows are the plain VFI rows of their pairs: one row per pair,
    or, for a kind with :meth:`~vfi_drake.constraints.base.Constraint.choose`, of the pairs it
    picks this step."""

    def __init__(self, members: list[tuple[slice, RowSpec, Constraint | None]]) -> None:
        self.slice = slice(members[0][0].start, members[-1][0].stop)
        self.spec = RowSpec.concatenate([spec for _, spec, _ in members])
        # Per row, its pair in the batch; the rows of choosing kinds are filled in every step.
        index: list[int] = []
        self._choosers: list[tuple[int, int, Constraint, slice]] = []
        for sl, spec, chooser in members:
            if chooser is not None:
                self._choosers.append((len(index), len(spec.names), chooser, sl))
                index.extend([sl.start] * len(spec.names))
            else:
                index.extend(range(sl.start, sl.stop))
        self._index = np.array(index, dtype=np.intp)
        self._range = np.arange(self.slice.start, self.slice.stop)
        self._names = list(self.spec.names)
        self._chosen: tuple | None = None
        self._chosen_for = None
        #: (block, η, b0) of the last fused first-order rows: their b0 for the re-check (_b0_of).
        self._b0: tuple | None = None

    def pair_index(self, ev):
        """The batch index (a slice when fixed) of each row's pair, and the rows' names, at the
        evaluation ``ev`` (chosen once per evaluation: the re-check's screen reuses the choice
        of the step's rows)."""
        if not self._choosers:
            return self.slice, self._names
        if ev is self._chosen_for:
            return self._index, self._names
        biases = ev.biases
        if len(self._choosers) == 1:  # one choosing kind (the paper's torso–arm): no lists
            sl = self._choosers[0][3]
            choice = self._choosers[0][2].choose(PairData(ev.values[sl], ev.jacobians[sl],
                                                          biases[sl] if biases is not None else None, ev.xa[sl],
                                                          ev.xb[sl]))
            chosen, key = (choice,), (choice[0],)
        else:
            chosen = [c.choose(PairData(ev.values[sl], ev.jacobians[sl], biases[sl] if biases is not None else None,
                                        ev.xa[sl], ev.xb[sl])) for _, _, c, sl in self._choosers]
            key = tuple(pairs for pairs, _ in chosen)
        if key != self._chosen:
            # A new choice: new arrays (blocks of earlier steps keep theirs).
            index, names = self._index.copy(), list(self.spec.names)
            for (start, count, _, sl), (pairs, nm) in zip(self._choosers, chosen):
                index[start:start + count] = sl.start + np.asarray(pairs, dtype=np.intp)
                names[start:start + count] = nm
            self._index, self._names, self._chosen = index, names, key
        self._chosen_for = ev
        return self._index, self._names

    def rows(self, ev, step: StepState, reuse: RowBlock | None) -> RowBlock:
        idx, names = self.pair_index(ev)
        spec = self.spec
        J = _rows_of(ev.jacobians, idx)
        fused = assemble_spec_rows(ev.values, J, ev.biases, self._range if isinstance(idx, slice) else idx, step,
                                   spec, names)
        if fused is not None:
            blk, b0 = fused
            if step.order == 1:
                self._b0 = (blk, step.gains.eta, b0)
            return blk
        return assemble_rows(ev.values[idx], J, ev.biases[idx] if ev.biases is not None else None,
                             step, names=names, D_safe=spec.D_safe, keep_in=spec.keep_in, sign=spec.sign,
                             limit=spec.limit, spec=spec)

    def curvature_terms(self, ev, kappa, cmd, step: StepState, first: RowBlock):
        """``(σκ, b0)`` of these rows (A = σJ): the rows' second-order term along the command and
        their right-hand sides without the discrete-time correction (``step.dt = 0``), for the
        pairs the first pass ``first`` chose."""
        spec = self.spec
        idx, _ = self.pair_index(ev)
        return spec.sign * kappa[idx], self._b0_of(step, first)


    def screen_terms(self, ev, step: StepState, first: RowBlock):
        """``(pairs, σ, b0)``: each row's pair in the batch (an index array), its sign
        (A = σJ) and :meth:`curvature_terms`' ``b0``, for the pairs the first pass chose."""
        spec = self.spec
        idx, _ = self.pair_index(ev)
        if isinstance(idx, slice):
            idx = self._range
        return idx, spec.sign, self._b0_of(step, first)

    def _b0_of(self, step: StepState, first: RowBlock) -> np.ndarray:
        """``vfi_rhs(step.order, keep_in, first.D − D_safe, step.gains, dt=step.dt)`` without
        drifts (first order: no correction whatever ``dt``): the fused loop's ``b0`` when
        ``first`` is the block it built with the same ``η``, else computed."""
        spec = self.spec
        kept = self._b0
        if kept is not None and kept[0] is first and step.order == 1:
            eta = step.gains.eta
            if eta == kept[1] and (eta != 0.0 or math.copysign(1.0, eta) == math.copysign(1.0, kept[1])):
                return kept[2]
        return vfi_rhs(step.order, spec.keep_in, first.D - spec.D_safe, step.gains, dt=step.dt)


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
        the first pass's by ``σκ`` along ``cmd``. SceneGraph rows are the first pass's whatever
        the Jacobians (:meth:`rows` keeps them): ``s = 0``, without bending the evaluation."""
        if self.constraint.queries_scene:
            return np.zeros(len(first.b)), first.b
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
        run: list[tuple[slice, RowSpec, Constraint | None]] = []
        for c in constraints:
            start = len(pairs)
            pairs.extend(c.pairs())
            sl = slice(start, len(pairs))
            spec = c.row_spec() if (c.spec_rows or c.chooses_pairs) else None
            if spec is not None and c.chooses_pairs and not c.moving:
                run.append((sl, spec, c))
                continue
            if spec is not None and c.spec_rows and len(spec.names) == sl.stop - sl.start:
                run.append((sl, spec, None))
                continue
            if run:
                self.segments.append(_SpecSegment(run))
                run = []
            self.segments.append(_OwnSegment(c, sl))
        if run:
            self.segments.append(_SpecSegment(run))
        #: Every row a plain VFI row of one pair (screen_terms applies).
        self._all_spec = bool(self.segments) and all(isinstance(seg, _SpecSegment) for seg in self.segments)
        #: Plain VFI rows and SceneGraph rows, some of each (scene_screen_terms applies).
        self._spec_and_scene = (not self._all_spec and any(isinstance(seg, _SpecSegment) for seg in self.segments)
                                and all(isinstance(seg, _SpecSegment) or seg.constraint.queries_scene
                                        for seg in self.segments))
        #: With those: the one plain segment's position and its pairs' range when it is the only
        #: one and its pairs are fixed (scene_screen_terms without a loop), else None.
        spec_at = [i for i, seg in enumerate(self.segments) if isinstance(seg, _SpecSegment)]
        self._one_spec = None
        if self._spec_and_scene and len(spec_at) == 1 and not self.segments[spec_at[0]]._choosers:
            sl = self.segments[spec_at[0]].slice
            self._one_spec = (spec_at[0], range(sl.start, sl.stop))
        self.batch = DistanceBatch(plant, pairs)
        self.nv = plant.num_velocities()

    @property
    def kinematics(self):
        return self.batch.kinematics

    def rows(self, ev, step: StepState, reuse: list[RowBlock] | None = None) -> list[RowBlock]:
        """Every segment's rows at the evaluation ``ev``; with ``reuse`` (the blocks of a first
        pass at the same q) the rows of constraints that query SceneGraph are kept."""
        if reuse is None:
            if len(self.segments) == 1:
                return [self.segments[0].rows(ev, step, None)]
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

    def screen_terms(self, ev, step: StepState, first: list[RowBlock]):
        """Per stacked row, ``(pairs, σ, b0)`` (:meth:`_SpecSegment.screen_terms`) when every
        row is a plain VFI row of one pair (``s = σ·cmdᵀ∇²D_pair cmd``), else ``None``."""
        if not self._all_spec:
            return None
        if len(self.segments) == 1:
            return self.segments[0].screen_terms(ev, step, first[0])
        parts = [seg.screen_terms(ev, step, blk) for seg, blk in zip(self.segments, first)]
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))

    def scene_screen_terms(self, ev, step: StepState, first: list[RowBlock]):
        """``(pairs, σ, rows, b0)`` when every row is a plain VFI row of one pair or a row from
        SceneGraph queries, some of each, and the plain rows form one segment, else ``None``:
        the plain rows' pairs (a range when fixed), signs and positions in the stack (a slice),
        and every row's ``b0``. What :meth:`curvature_terms` gives without the curvature of
        pairs no row uses: a plain row's ``s`` is ``σ·cmdᵀ∇²D_pair cmd``, a SceneGraph row's
        ``0`` (:meth:`_OwnSegment.curvature_terms`), its ``b0`` the first pass's ``b``."""
        if not self._spec_and_scene:
            return None
        one = self._one_spec
        if one is not None:
            i, pairs = one
            seg = self.segments[i]
            b0 = seg._b0_of(step, first[i])
            b0s = [blk.b for blk in first]
            b0s[i] = b0
            at = 0
            for blk in first[:i]:
                at += len(blk.b)
            return pairs, seg.spec.sign, slice(at, at + len(b0)), np.concatenate(b0s)
        pairs, signs, rows, b0s = [], [], [], []
        at = 0
        for seg, blk in zip(self.segments, first):
            if isinstance(seg, _SpecSegment):
                idx, _ = seg.pair_index(ev)
                b0 = seg._b0_of(step, blk)
                n = len(b0)
                pairs.append(range(idx.start, idx.stop) if isinstance(idx, slice) else idx)
                signs.append(seg.spec.sign)
                rows.append(slice(at, at + n))
            else:
                b0 = blk.b
                n = len(b0)
            b0s.append(b0)
            at += n
        if len(pairs) != 1:  # plain rows in several segments: curvature_terms
            return None
        return pairs[0], signs[0], rows[0], np.concatenate(b0s)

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
