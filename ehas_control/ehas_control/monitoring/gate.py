"""The condition monitor fed only with ticks of a running plant (realtime graph; no rclpy).

In lockstep the controller answers tick k only once the plant has published it, so every tick it
scores is a plant tick. In realtime the io_module's loop keeps converting the newest sensor sample
and the controller keeps answering it after the plant has stopped (or while it stalls): the same
sample, again and again, against a demand that goes on; scored, those cycles read as a fault (issue 11:
WARN/ERROR at the end of healthy realtime runs).

Criterion: the plant is running while the io_module's measurement changes. Each measurement is the
whole vector (every stroke, the pump pressure and flow, each after the 16-bit A/D of a freshly sampled
sensor voltage, with the sensors' noise on the shipped rigs); a plant that advances changes it from
one tick to the next, with at most a few repeats where the io loop took the same sample twice. A run
of ``stale_ticks`` identical vectors in a row means no new plant tick: the gate closes. The monitor's
updates are held back ``stale_ticks`` ticks, so when the gate closes the held ones (the stale run) are
dropped and none of them is scored; when the measurement changes again the gate reopens and the
monitor drops the cycle the gap cut (:meth:`ConditionMonitor.discard_cycle`).
"""
from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

from .monitor import ConditionMonitor, ConditionStatus

__all__ = ['GatedMonitor', 'DEFAULT_STALE_TICKS']

#: identical measurements in a row that mean "no plant tick" (50 ms at 1 kHz)
DEFAULT_STALE_TICKS = 50


class GatedMonitor:
    """A :class:`ConditionMonitor` fed through a freshness gate: call :meth:`sample` with every measurement
    vector, then :meth:`update` (as the monitor's) with the tick that answered it."""

    def __init__(self, monitor: ConditionMonitor, stale_ticks: int = DEFAULT_STALE_TICKS) -> None:
        if stale_ticks < 1:
            raise ValueError(f'GatedMonitor: stale_ticks must be >= 1, got {stale_ticks}')
        self.monitor = monitor
        self.stale_ticks = int(stale_ticks)
        self.open = True
        self.closures = 0                 # how often the gate closed (the plant stopped or stalled)
        self._last: tuple[float, ...] | None = None
        self._repeats = 0
        self._held: deque[tuple[float, float, Any]] = deque()

    def sample(self, values: Sequence[float]) -> None:
        """One measurement as the controller received it (all channels)."""
        v = tuple(values)
        if v == self._last:
            self._repeats += 1
        else:
            self._last = v
            self._repeats = 0
        stale = self._repeats + 1 >= self.stale_ticks
        if stale and self.open:
            self.open = False
            self.closures += 1
            self._held.clear()
        elif not stale and not self.open:
            self.open = True
            self.monitor.discard_cycle()

    def update(self, t: float, phase: float, cmd: Any) -> ConditionStatus | None:
        """The monitor's update, ``stale_ticks`` ticks late; nothing while the gate is closed."""
        if not self.open:
            return None
        self._held.append((t, phase, cmd))
        status = None
        while len(self._held) > self.stale_ticks:
            st = self.monitor.update(*self._held.popleft())
            status = st if st is not None else status
        return status

    def __getattr__(self, name: str) -> Any:     # level, cycle, history, ... of the monitor
        return getattr(self.monitor, name)
