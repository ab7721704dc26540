"""The interface's record of its control updates: one row per update, kept in this process (a
run's caller can still read it after the simulator is gone), and what the run report takes
from it: which logged steps were stale, and the timing of the control phase."""

from __future__ import annotations

from collections import deque

import numpy as np

from vfi_drake.robot.hardware.config import HardwareStatus


class UpdateLog:
    """Rows of ``[sim t, wall t, q (n), goal (n), status (7), stale, oldest reading age (s)]``,
    bounded (2 h at 50 Hz)."""

    def __init__(self, n: int, maxlen: int = 360_000) -> None:
        self.n = n
        self.rows: deque[np.ndarray] = deque(maxlen=maxlen)

    def append(self, t: float, wall: float, q: np.ndarray, goal: np.ndarray, status: HardwareStatus,
               stale: bool, max_age_s: float) -> None:
        self.rows.append(np.concatenate([[t, wall], q[:self.n], goal, status.to_vector(), [float(stale), max_age_s]]))

    def arrays(self) -> dict[str, np.ndarray]:
        """``t`` (sim s), ``wall`` (s), measured ``q`` and written ``goal`` (N×n, model rad),
        ``status`` (N×7, :class:`HardwareStatus` vectors), ``stale`` (N, bool: a reading was
        stale, so nothing was commanded) and ``max_age_s`` (N: the oldest reading's age)."""
        n, k = self.n, 2 + 2 * self.n + HardwareStatus.SIZE
        rows = np.array(self.rows) if self.rows else np.zeros((0, k + 2))
        return {"t": rows[:, 0], "wall": rows[:, 1], "q": rows[:, 2:2 + n], "goal": rows[:, 2 + n:2 + 2 * n],
                "status": rows[:, 2 + 2 * n:k], "stale": rows[:, k].astype(bool), "max_age_s": rows[:, k + 1]}

    def stale_at(self, t: np.ndarray) -> np.ndarray:
        """For each sim time in ``t`` (a run log's steps): whether the state logged there came from
        a stale reading (the update at that time was stale). Times before the first update are
        fresh: the initialization waits for a fresh reading."""
        log = self.arrays()
        t = np.asarray(t, dtype=float)
        if not log["t"].size:
            return np.zeros(t.shape, dtype=bool)
        idx = np.searchsorted(log["t"], t + 1e-9, side="right") - 1
        return np.where(idx >= 0, log["stale"][np.clip(idx, 0, None)], False)

    def timing(self, period_s: float) -> dict[str, float | int | None]:
        """Wall-clock update intervals (ms), the oldest reading, and the real-time factor of the
        control phase: simulated time over wall time between the first and the last update."""
        log = self.arrays()
        dt = np.diff(log["wall"]) * 1e3
        wall = log["wall"][-1] - log["wall"][0] if log["wall"].size > 1 else 0.0
        return {
            "period_ms": 1e3 * period_s,
            "update_interval_ms_median": float(np.median(dt)) if dt.size else None,
            "update_interval_ms_max": float(np.max(dt)) if dt.size else None,
            "update_interval_ms_min": float(np.min(dt)) if dt.size else None,
            "updates": int(log["wall"].size),
            "stale_updates": int(np.count_nonzero(log["stale"])),
            "max_reading_age_ms": float(1e3 * np.max(log["max_age_s"])) if log["wall"].size else None,
            "control_realtime_factor": float((log["t"][-1] - log["t"][0]) / wall) if wall > 0 else None,
        }


__all__ = ["UpdateLog"]
