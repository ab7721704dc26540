"""The referee: every run's safety verdict, independent of what the controller computed.

It builds each constraint of the scenario afresh on a plant of its own (whether or not the
controller enforced it, as in the paper's unconstrained QP baseline) and scores it by its
:meth:`~vfi_drake.constraints.base.Constraint.margin` — the true distance to its boundary,
recomputed from the logged joint positions and time with the constraint's own geometry — plus
SceneGraph's penetration of every collision-geometry pair, logged at every step by the
station's ``collisions`` port. One referee serves ``simulate``, ``reproduce``, ``whole-body``,
``campaign`` and ``hardware``.

A constraint is *violated* when its worst margin is below minus the tolerance of its unit
(1 mm, 1 mrad). Moving obstacles are beyond Lemma 1 (a static-obstacle result), so their
violations are reported apart (``moving_violated``); the verdict ``respected`` counts them.
Steps flagged stale (hardware readings older than their bound) are not scored.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vfi_drake.constraints.base import Constraint
from vfi_drake.robot.scenario import Scenario
from vfi_drake.robot.scene import build_context, make_controller_plant

TOLERANCE = {"m": 1e-3, "rad": 1e-3}


@dataclass
class Verdict:
    """The referee's scores of one run (N scored steps, C constraints, E margin entries).

    ``margins`` (N, E): every entry's margin at every step (the unit of its constraint);
    ``entry_names``/``entry_constraint``: each entry's name and the index of its constraint.
    ``worst`` maps each constraint name to its worst margin over the run; ``closest`` names what
    was closest for constraints that know (e.g. the body pair of a scene-collision margin).
    """

    t: np.ndarray
    names: list[str]
    kinds: list[str]
    units: list[str]
    moving: list[bool]
    entry_names: list[str]
    entry_constraint: np.ndarray
    margins: np.ndarray
    penetrations: np.ndarray
    penetrating_bodies: list[str]
    max_penetration_m: float
    closest: dict[str, str] = field(default_factory=dict)

    @property
    def tolerance(self) -> np.ndarray:
        """Per constraint: the tolerance of its unit."""
        return np.array([TOLERANCE[u] for u in self.units])

    def constraint_margins(self) -> np.ndarray:
        """(N, C): per step, each constraint's worst entry."""
        out = np.full((len(self.t), len(self.names)), np.inf)
        for e, c in enumerate(self.entry_constraint):
            out[:, c] = np.minimum(out[:, c], self.margins[:, e])
        return out

    @property
    def worst(self) -> dict[str, float]:
        m = self.constraint_margins()
        return {n: float(np.min(m[:, i])) if len(m) else float("nan") for i, n in enumerate(self.names)}

    def worst_by_kind(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for kind, value in zip(self.kinds, self.worst.values()):
            out[kind] = min(out.get(kind, np.inf), value)
        return out

    def _violated(self, moving: bool) -> list[str]:
        tol = self.tolerance
        return [n for i, (n, w) in enumerate(self.worst.items())
                if self.moving[i] == moving and w < -tol[i]]

    @property
    def violated(self) -> list[str]:
        """Constraints Lemma 1 covers whose worst margin is below −tolerance."""
        return self._violated(False)

    @property
    def moving_violated(self) -> list[str]:
        """Moving-obstacle constraints (beyond Lemma 1) whose worst margin is below −tolerance."""
        return self._violated(True)

    def first_violation_s(self) -> dict[str, float]:
        m, tol = self.constraint_margins(), self.tolerance
        return {n: float(self.t[int(np.argmax(m[:, i] < -tol[i]))]) for i, n in enumerate(self.names)
                if len(m) and np.min(m[:, i]) < -tol[i]}

    @property
    def penetration_steps(self) -> int:
        return int(np.count_nonzero(self.penetrations))

    @property
    def respected(self) -> bool:
        """No constraint violated (moving obstacles included) and no SceneGraph penetration."""
        return not self.violated and not self.moving_violated and self.penetration_steps == 0

    def margins_of(self, name: str) -> np.ndarray:
        """(N,) worst margin of constraint ``name`` per step."""
        return self.constraint_margins()[:, self.names.index(name)]

    def summary(self) -> dict:
        """The JSON-ready verdict: per constraint its kind, unit and worst margin, and the counts."""
        worst = self.worst
        return {
            "constraints": {n: {"kind": k, "unit": u, "worst_margin": worst[n], "moving": mv,
                                **({"closest": self.closest[n]} if self.closest.get(n) else {})}
                            for n, k, u, mv in zip(self.names, self.kinds, self.units, self.moving)},
            "violated": self.violated,
            "moving_violated": self.moving_violated,
            "penetration_steps": self.penetration_steps,
            "penetrating_bodies": self.penetrating_bodies,
            "max_penetration_m": self.max_penetration_m,
            "respected": self.respected,
        }


class Referee:
    """Scores the constraints of ``scenario`` (module docstring) on a plant of its own."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.plant = make_controller_plant(scenario)
        self.context = self.plant.CreateDefaultContext()
        context = build_context(scenario)
        self.constraints: list[Constraint] = [c.build(self.plant, context) for c in scenario.controller.constraints]
        self.names = [c.name for c in self.constraints]
        self.kinds = [c.kind for c in self.constraints]
        self.units = [c.margin_unit for c in self.constraints]
        self.moving = [c.moving for c in self.constraints]
        self.entry_names: list[str] = []
        entry_constraint = []
        for i, c in enumerate(self.constraints):
            names = c.margin_names()
            self.entry_names += names
            entry_constraint += [i] * len(names)
        self.entry_constraint = np.array(entry_constraint, dtype=int)

    def margins(self, q: np.ndarray, t: float = 0.0) -> np.ndarray:
        """(E,) every margin entry at positions ``q`` and time ``t``."""
        self.plant.SetPositions(self.context, np.asarray(q, float))
        self.context.SetTime(float(t))
        if not self.constraints:
            return np.zeros(0)
        return np.concatenate([np.atleast_1d(c.margin(self.plant, self.context)) for c in self.constraints])

    def constraint_margins(self, q: np.ndarray, t: float = 0.0) -> np.ndarray:
        """(C,) each constraint's worst margin entry at positions ``q`` and time ``t``."""
        m = self.margins(q, t)
        out = np.full(len(self.constraints), np.inf)
        np.minimum.at(out, self.entry_constraint, m)
        return out

    def score(self, t: np.ndarray, q: np.ndarray, collisions: list[list] | None = None,
              stale: np.ndarray | None = None) -> Verdict:
        """The verdict of a run logged at times ``t`` (N,) with positions ``q`` (N, nq) and, per
        step, the penetrating pairs SceneGraph reported (``CollisionPair`` lists); steps where
        ``stale`` is true are left out."""
        t = np.asarray(t, float)
        q = np.asarray(q, float)
        collisions = collisions if collisions is not None else [[] for _ in t]
        keep = np.ones(len(t), bool) if stale is None else ~np.asarray(stale, bool)
        idx = np.flatnonzero(keep)
        margins = np.zeros((len(idx), len(self.entry_names)))
        closest: dict[str, tuple[float, str]] = {}
        for row, i in enumerate(idx):
            margins[row] = self.margins(q[i], t[i])
            for c in self.constraints:
                where = c.closest()
                if where:
                    m = float(np.min(margins[row, self.entry_constraint == self.names.index(c.name)]))
                    if c.name not in closest or m < closest[c.name][0]:
                        closest[c.name] = (m, where)
        pens = [collisions[i] for i in idx]
        bodies = sorted({f"{p.body_a}–{p.body_b}" for c in pens for p in c})
        depth = max((p.depth for c in pens for p in c), default=0.0)
        return Verdict(t[idx], list(self.names), list(self.kinds), list(self.units), list(self.moving),
                       list(self.entry_names), self.entry_constraint.copy(), margins,
                       np.array([len(c) for c in pens], dtype=int), bodies, float(depth),
                       {n: w for n, (_, w) in closest.items()})


def referee_log(log) -> Verdict:
    """The verdict of a :class:`~vfi_drake.runs.closed_loop.RunLog`."""
    return Referee(log.scenario).score(log.t, log.q, log.collisions, getattr(log, "stale", None))


__all__ = ["Referee", "Verdict", "TOLERANCE", "referee_log"]
