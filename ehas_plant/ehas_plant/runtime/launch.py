"""The console entry point of a rig node's own process (``ros2 run PKG EXE``): rclpy and the process's DDS
participant first (:mod:`ehas_plant.runtime.start`), then the node's module, whose ``main`` gets them.

Measured (docs/timing.md, "Session 18"): a process per node's first tick came after each node's 1 s twin
window, counted from a participant made only once the node's module was imported and the node built.

The process ends by :func:`end_process` once the node's ``main`` returned (docs/timing.md, "Session 19").
"""
from __future__ import annotations

import importlib
import os
import sys
from typing import NoReturn

__all__ = ['launch', 'end_process']


def launch(module: str, args: list[str] | None = None) -> NoReturn:
    """Start the process (exit code if it must not start), make its participant, import ``module``, run its
    ``main(args, started=(probe, since))`` and end the process with its code (:func:`end_process`)."""
    from .start import early_participant, start_process, without_code_generator
    without_code_generator()
    argv = list(args if args is not None else sys.argv)
    code = start_process(argv)
    if code is None:
        code = importlib.import_module(module).main(argv, started=early_participant())
    end_process(code)


def end_process(code: int) -> NoReturn:
    """End a node's process with ``code`` once its ``main`` has returned: the node's outputs are safe, its
    files closed and its middleware torn down (``process._teardown``: nodes destroyed, context shut down, the
    DDS participant destroyed, rcl's logging finished), so the atexit callbacks run, stdio is flushed, and the
    process exits without the interpreter's finalization and the middleware libraries' static destructors,
    which have nothing left to do but took 0.12-0.25 s per process at the end of every run (measured: a
    process that made and destroyed one node and publisher ended 0.18-0.20 s after its last line, 0.12 s
    with ``gc.freeze()``, 0.013 s this way; docs/timing.md, "Session 19"). A process that ends by an
    exception does not come here: Python prints it and exits as usual."""
    import atexit
    atexit._run_exitfuncs()    # noqa: SLF001 - what the interpreter's exit would run first (logging's flush)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):   # a closed or broken pipe: nothing more can be said there
            pass
    os._exit(code)
