"""The I/O module's window of sample-to-command latencies and its summary (p50, p99, max) for the 1 Hz timing
diagnostics. No rclpy.

A ring of floats written once a command: the summary copies the filled part once and partitions it in place
at the nearest ranks, one numpy call and no Python objects, because it runs inside the cRIO loop's 1 ms period.
The deque of ints and ``np.percentile`` it replaces cost 0.5-1.5 ms of that period once a second (now 0.11-0.26
ms; docs/timing.md, "Session 20")."""
from __future__ import annotations

import numpy as np

__all__ = ['LatencyWindow']


class LatencyWindow:
    """The newest ``size`` latencies [s]."""

    def __init__(self, size: int) -> None:
        self.size = int(size)
        self.ring = np.zeros(self.size)
        self.count = 0                       # latencies added since the start
        self._scratch = np.empty(self.size)
        # numpy sets a function up at its first call (np.percentile's took ~14 ms inside the loop): the first
        # partition is made here, before the loop
        np.zeros(3).partition((0, 1, 2))

    def add(self, latency: float) -> None:
        self.ring[self.count % self.size] = latency
        self.count += 1

    def summary(self) -> tuple[float, float, float] | None:
        """(p50, p99, max) [s] of the window at the nearest ranks round((n - 1) q); None while empty."""
        n = min(self.count, self.size)
        if not n:
            return None
        lat = self._scratch[:n]
        lat[:] = self.ring[:n]
        ranks = (int(0.50 * (n - 1) + 0.5), int(0.99 * (n - 1) + 0.5), n - 1)
        lat.partition(ranks)
        return float(lat[ranks[0]]), float(lat[ranks[1]]), float(lat[ranks[2]])
