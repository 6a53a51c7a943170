"""How a rig node process ends, as its parent reads it (no rclpy: the bringup imports this).

``run_node`` returns 0 after a normal end or a stop signal, 2 for a rig or configuration error, 1 for any other
error; a teardown that hangs in the middleware is ended by a backstop (:mod:`ehas_plant.runtime.process`).
"""
from __future__ import annotations

import signal

__all__ = ['TEARDOWN_TIMEOUT', 'TEARDOWN_BACKSTOP', 'TEARDOWN_HUNG_CODES']

#: [s] how long the middleware's part of a process's end may take before the process exits without it
TEARDOWN_TIMEOUT = 5.0
#: [s] after which a teardown still not done ends the process whatever holds the interpreter: after a clean
#: run by SIGALRM (:data:`TEARDOWN_HUNG_CODES`, the bringup's warning, not a failure), else exit 1
TEARDOWN_BACKSTOP = 7.0
#: exit statuses of a process whose clean run ended in a hung middleware teardown: the kernel's SIGALRM as
#: Popen reports it alone, and as ``ros2 run`` passes it on (Linux: ``sys.exit(-14)`` is status 242)
TEARDOWN_HUNG_CODES = (-signal.SIGALRM.value, 256 - signal.SIGALRM.value)
