"""A node process's first steps, before any rig module is imported: rclpy with the rig's stop handlers, and
the process's DDS participant (light: rclpy and the stop flag only).

A rig node's twin check waits a discovery window counted from its process's participant
(:func:`ehas_plant.runtime.node_common.check_twins`). Made here, before the node's module and its imports
(numpy, the message types, numba in the plant), the discovery runs while the process imports and builds.
"""
from __future__ import annotations

import os
import sys
import time

import rclpy
from rclpy.node import Node

from .stop import _install_stop_handlers, stop_reason

__all__ = ['start_process', 'early_participant', 'without_code_generator']

#: the part of rosidl_generator_py that generates code (:func:`without_code_generator`)
CODE_GENERATOR_MODULE = 'rosidl_generator_py.generate_py_impl'


def without_code_generator() -> None:
    """In a node's own process, before its first message type: mark rosidl_generator_py's code generator
    missing. Every message type's support imports ``rosidl_generator_py``, whose ``__init__`` imports its code
    generator too, inside a ``try/except ImportError`` that makes it optional: lark, the IDL parser and their
    imports, 0.04-0.08 s of CPU in each node process (measured: import rclpy, one node, one publisher),
    which generates no code (docs/timing.md, "Session 19"). Only the entry points of the rig's processes call
    this; any other process keeps the generator."""
    if CODE_GENERATOR_MODULE not in sys.modules:
        sys.modules[CODE_GENERATOR_MODULE] = None    # type: ignore[assignment] - None: its import raises


def start_process(argv: list[str]) -> int | None:
    """A node process's start: rclpy without its signal handlers (ours set a stop flag), or the exit code
    when it must not start: 2 for a params file rcl refuses (said in a sentence), 0 when the parent or the
    bringup is already gone."""
    from rclpy.signals import SignalHandlerOptions
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl's RCLError: bad --ros-args, an unreadable params file
        from .node_parameters import rig_file_sentence
        sentence = rig_file_sentence(argv, exc)
        if sentence is None:
            raise
        sys.stderr.write(f'[fatal] {sentence}\n')
        return 2
    _install_stop_handlers()
    if stop_reason():        # the parent or the bringup was already gone
        sys.stderr.write(f'[info] not starting: {stop_reason()}\n')
        rclpy.try_shutdown()
        return 0
    return None


def early_participant() -> tuple[Node, float]:
    """The process's DDS participant made now, before its nodes are imported and built (a hidden node,
    ``_ehas_start_<pid>``; destroy it once a node of the process exists), and the time it started to discover
    (``time.monotonic()``): the twin check's window counts from there."""
    # without the process's arguments: a global ``-r __node:=NAME`` (a renamed controller) would rename it too
    probe = rclpy.create_node(f'_ehas_start_{os.getpid()}', use_global_arguments=False, enable_rosout=False,
                              start_parameter_services=False)
    return probe, time.monotonic()
