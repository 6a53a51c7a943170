"""The console entry point of a rig node's own process (``ros2 run PKG EXE``): rclpy and the process's DDS
participant first (:mod:`ehas_plant.runtime.start`), then the node's module, whose ``main`` gets them.

Measured (docs/timing.md, "Session 18"): a process per node's first tick came after each node's 1 s twin
window, counted from a participant made only once the node's module was imported and the node built.
"""
from __future__ import annotations

import importlib
import sys

__all__ = ['launch']


def launch(module: str, args: list[str] | None = None) -> int:
    """Start the process (exit code if it must not start), make its participant, import ``module`` and
    return its ``main(args, started=(probe, since))``."""
    from .start import early_participant, start_process
    argv = list(args if args is not None else sys.argv)
    code = start_process(argv)
    if code is not None:
        return code
    started = early_participant()
    return importlib.import_module(module).main(argv, started=started)
