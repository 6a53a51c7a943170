"""Garbage collection in a timed loop's spare time (issue 12).

CPython collects its youngest generation when the count of new container objects passes the first threshold
(700), wherever in the program that happens, and every tenth time the two young generations together. In a
container hosting a recorder, controllers and an io_module, that older collection took 1.9-4.4 ms about every
180 s, inside a 1 ms period (docs/timing.md, "The same soak in one container"): a gap over the 3 ms bound.

:class:`SlackCollector` moves the collection to where the loop has time for it. While a loop ticks, automatic
collection is off; after a period's work, once the young count has passed the threshold and the period has
:data:`GC_SLACK_S` left, the youngest generation alone is collected (or anyway, once the count is
:data:`GC_OVERDUE_FACTOR` times the threshold). Its survivors join the older generation, which is not collected
while the loop ticks: what survives a young collection is the loop's long-lived state (the recorder's batches
and indexes, the nodes' buffers), so no collection ever scans it. Garbage that is not in a reference cycle is
freed by reference counting as always; a cycle among those survivors waits for the loop to end, when automatic
collection is back on (the soak's memory check would show such a growth). ``EHAS_LOOP_GC=auto`` keeps CPython's
own collection (the baseline).
"""
from __future__ import annotations

import gc
import os
from typing import Any

__all__ = ['SlackCollector', 'LOOP_GC_ENV', 'GC_SLACK_S', 'GC_OVERDUE_FACTOR', 'slack_collector']

#: environment variable: ``slack`` (default) collects in the loop's spare time, ``auto`` leaves CPython's
LOOP_GC_ENV = 'EHAS_LOOP_GC'
#: the period's time left that a young collection asks for [s] (measured 0.2-0.5 ms in a container's trace)
GC_SLACK_S = 0.5e-3
#: a young count this many times the threshold is collected without slack (a loop that never has any)
GC_OVERDUE_FACTOR = 4


class SlackCollector:
    """Young collections after a period's work, in its slack; automatic collection off while it is active."""

    def __init__(self) -> None:
        self.threshold = max(1, gc.get_threshold()[0])
        self.active = False
        self._was_enabled = False
        self.collections = 0       # young collections made
        self.overdue = 0           # of those, made without the slack

    def start(self) -> None:
        """The loop ticks: automatic collection off (idempotent)."""
        if not self.active:
            self._was_enabled = gc.isenabled()
            gc.disable()
            self.active = True

    def release(self) -> None:
        """The loop no longer ticks (or ends): automatic collection as before (idempotent)."""
        if self.active:
            if self._was_enabled:
                gc.enable()
            self.active = False

    def after_period(self, slack_s: float) -> bool:
        """After a period's work with ``slack_s`` seconds left: collect the youngest generation if it is due
        and there is time (or it is overdue). True if it collected."""
        young = gc.get_count()[0]
        if young < self.threshold:
            return False
        late = young >= GC_OVERDUE_FACTOR * self.threshold
        if slack_s < GC_SLACK_S and not late:
            return False
        gc.collect(0)
        self.collections += 1
        self.overdue += late and slack_s < GC_SLACK_S
        return True


def slack_collector(env: Any = None) -> SlackCollector | None:
    """The loop's collector, or None where ``EHAS_LOOP_GC=auto`` asks for CPython's own collection."""
    mode = (env if env is not None else os.environ).get(LOOP_GC_ENV, 'slack') or 'slack'
    if mode == 'auto':
        return None
    if mode != 'slack':
        raise ValueError(f"{LOOP_GC_ENV}={mode!r}: valid choices are 'slack', 'auto'")
    return SlackCollector()
