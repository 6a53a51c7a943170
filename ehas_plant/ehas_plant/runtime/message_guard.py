"""Checks on every message a rig node takes in: reject the bad ones, count them by kind (issue 12).

A rig node acts only on a message that passes all of:

* ``malformed``: serialized bytes that are no ``sensor_msgs/JointState`` (:mod:`ehas_plant.runtime.channel_codec`);
* ``channels``: its channel names are the ones the rig expects on that topic (named-channel convention);
* ``length``: one value per channel;
* ``non_finite``: every value finite (NaN and +-inf are refused, never clamped into a voltage);
* ``stamp_past`` / ``stamp_future``: its stamp inside the window the timing mode allows. Lockstep: tick
  stamps, not older than what the node has already acted on and not more than ``future_ticks`` ahead of the
  newest tick the node knows; realtime: wall-clock stamps no older than ``max_age`` and no newer than
  ``max_lead`` against the node's clock;
* ``duplicate``: lockstep, a second message for a tick already taken (the first valid one wins);
* ``unknown_sample``: a command that answers no sample the I/O module published (a flood of made-up
  commands cannot drive the valves).

The windows are named, documented parameters of each node ([A]: not in the thesis; the cRIO's own checks
are not described). :class:`MessageGuard` keeps the counts; the node publishes them on ``/diagnostics``
(:meth:`MessageGuard.report`), so a user sees what was refused and why, and the node goes on with its last
valid input (its safe output where it has none).
"""
from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Sequence
from typing import Any

__all__ = ['REJECTION_KINDS', 'MessageGuard', 'Rejected']

REJECTION_KINDS = ('malformed', 'channels', 'length', 'non_finite', 'stamp_past', 'stamp_future', 'duplicate', 'unknown_sample')


class Rejected(Exception):
    """A message refused by a guard; ``kind`` is one of :data:`REJECTION_KINDS`."""

    def __init__(self, kind: str, text: str) -> None:
        super().__init__(text)
        self.kind = kind


class MessageGuard:
    """The checks of one node: counts per (topic, kind), and a throttled report for ``/diagnostics``.

    ``report_period`` [s]: the first rejection of a new kind is reported at once, later ones at most this
    often (a 10 kHz flood must not turn into a 10 kHz diagnostics flood).
    """

    def __init__(self, report_period: float = 1.0) -> None:
        self.counts: Counter[tuple[str, str]] = Counter()
        self.report_period = report_period
        self._last_report = -math.inf
        self._reported: set[tuple[str, str]] = set()
        self.last_text = ''

    # -- the checks ---------------------------------------------------------------------------
    def values(self, msg: Any, expected: Sequence[str], topic: str) -> list[float]:
        """The values of a named-channel message (``sensor_msgs/JointState``: names and positions), in the
        expected order, or :class:`Rejected` (``channels``, ``length``, ``non_finite``)."""
        names = list(msg.name)
        if names != list(expected):
            raise Rejected('channels', f'{topic}: channels {names} do not match the expected {list(expected)}')
        vals = list(msg.position)
        if len(vals) != len(names):
            raise Rejected('length', f'{topic}: {len(vals)} values for {len(names)} channels')
        self.finite(vals, names, topic)
        return vals

    def sample(self, codec: Any, data: Any, topic: str) -> tuple[int, Sequence[float]]:
        """(stamp [ns], values in channel order) of one message a node took: serialized bytes (read by ``codec``,
        a :class:`~ehas_plant.runtime.channel_codec.ChannelCodec`) or a message object (``message_path`` typed), or
        :class:`Rejected` (``malformed``, ``channels``, ``length``, ``non_finite``)."""
        if isinstance(data, (bytes, bytearray, memoryview)):
            stamp, vals = codec.decode(data)
            self.finite(vals, codec.names, topic)
            return stamp, vals
        stamp = data.header.stamp
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec), self.values(data, codec.names, topic)

    @staticmethod
    def finite(values: Sequence[float], names: Sequence[str], topic: str) -> None:
        """``non_finite`` unless every value is finite (one sum decides the common case)."""
        if math.isfinite(sum(values)):
            return
        for n, v in zip(names, values):
            if not math.isfinite(v):
                raise Rejected('non_finite', f'{topic}: channel {n!r} = {v!r}')

    @staticmethod
    def tick_window(topic: str, k: int, oldest: int, newest_known: int, future_ticks: int) -> None:
        """Lockstep: tick ``k`` must be >= ``oldest`` and <= ``newest_known + future_ticks``."""
        if k < oldest:
            raise Rejected('stamp_past', f'{topic}: tick {k} is older than tick {oldest}, already acted on')
        if k > newest_known + future_ticks:
            raise Rejected('stamp_future', f'{topic}: tick {k} is more than {future_ticks} ticks ahead of the '
                                           f'newest known tick {newest_known}')

    @staticmethod
    def wall_window(topic: str, stamp_ns: int, now_ns: int, max_age: float, max_lead: float) -> None:
        """Realtime: a wall-clock stamp within [now - max_age, now + max_lead]."""
        age = (now_ns - stamp_ns) * 1e-9
        if age > max_age:
            raise Rejected('stamp_past', f'{topic}: stamp {age:.3f} s old (limit {max_age:g} s)')
        if -age > max_lead:
            raise Rejected('stamp_future', f'{topic}: stamp {-age:.3f} s in the future (limit {max_lead:g} s)')

    # -- counting and reporting -----------------------------------------------------------------
    def reject(self, topic: str, exc: Rejected) -> bool:
        """Count a rejection; True when a report is due now (a new kind, or ``report_period`` passed)."""
        key = (topic, exc.kind)
        self.counts[key] += 1
        self.last_text = str(exc)
        now = time.monotonic()
        if key not in self._reported or now - self._last_report >= self.report_period:
            self._reported.add(key)
            self._last_report = now
            return True
        return False

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def report(self) -> tuple[str, dict[str, object]]:
        """(message, key-values) for a ``/diagnostics`` status: the count of each (topic, kind) and the
        last reason."""
        values: dict[str, object] = {f'rejected {topic} {kind}': n for (topic, kind), n in sorted(self.counts.items())}
        values['rejected total'] = self.total
        return f'{self.total} message(s) rejected; last: {self.last_text}', values
