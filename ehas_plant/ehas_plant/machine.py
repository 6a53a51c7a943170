"""Facts of the machine a rig runs on that the bringup and the offline loop both size themselves by (no rclpy,
no numba)."""
from __future__ import annotations

import os

__all__ = ['usable_cores']


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity; the machine's count where that is unknown)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:   # pragma: no cover - not Linux
        return os.cpu_count() or 1
