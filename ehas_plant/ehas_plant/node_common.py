"""Shared shell code of the ehas nodes (imports rclpy; the core modules never import this).

* Topic names, QoS profiles and the *named-channel* message convention: every
  rig topic is a ``sensor_msgs/JointState`` whose ``name[i]`` labels a channel
  (``<actuator>/<quantity>``) and ``position[i]`` carries its value in SI units;
  ``header.stamp`` is the tick's time t_k = k * tick (see README, Topics).
* Rig parameters: the rig description travels as ROS parameters (dotted names,
  from ``--params-file``); :func:`rig_from_node` rebuilds and validates it, so a
  bad or missing value stops the node naming the parameter.
* :func:`run_node`: Jazzy-safe ``main`` (explicit init, shutdown guarded).
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from .errors import ConfigError, RigError
from .rig import Rig, rig_from_dict
from .topics import *  # noqa: F403 - re-exported for the nodes
from .topics import parameters_to_raw

__all__ = ['LOCKSTEP_QOS', 'REALTIME_QOS', 'stamp_of', 'ns_of', 'channels_msg', 'channel_values',
           'rig_from_node', 'run_node', 'safe_publish', 'tick_of', 'wait_until', 'FastSpin', 'spin_forever',
           'enter_realtime', 'param_or', 'node_mode', 'diagnostic_array', 'enter_loop', 'Deadlines', 'spin_by_mode',
           'RigNode']

# Lockstep: nothing may be lost, so reliable, a writer history deep enough (about 1 s of ticks) that a
# reader running behind the chain, such as the recorder, still gets every sample, and transient-local
# durability: discovery is pairwise, so a reader whose match with a writer completes just after tick 0
# was published still receives it (a volatile tick 0 was seen lost, stalling the chain at start).
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Realtime: reliable too, so the recorder (reliable, deep queue) misses nothing; the nodes act on the
# newest sample they have taken, like the cRIO's registers. The depth (0.2 s at 1 kHz) keeps a reliable
# writer from blocking (Fast DDS: up to 100 ms) when a reader such as the recorder lags for a moment.
REALTIME_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


def ns_of(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_of(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def tick_of(stamp: Time, tick_ns: int) -> int:
    """Tick index k of a stamp t_k = k * tick."""
    return ns_of(stamp) // tick_ns


def channels_msg(names: list[str], values: Sequence[float], stamp_ns: int) -> JointState:
    """A JointState carrying named channel values in ``position``."""
    msg = JointState()
    msg.header.stamp = stamp_of(stamp_ns)
    msg.name = names
    msg.position = [float(v) for v in values]
    return msg


def channel_values(msg: JointState, expected: list[str], topic: str) -> list[float]:
    """Values of ``msg`` in the order ``expected``; RigError if the channels do not match."""
    if list(msg.name) != expected:
        raise RigError(f'{topic}: channels {list(msg.name)} do not match the expected {expected}')
    if len(msg.position) != len(expected):
        raise RigError(f'{topic}: {len(msg.position)} values for {len(expected)} channels')
    return list(msg.position)


def rig_from_node(node: Node) -> Rig:
    """Rebuild the validated rig from the node's ``rig.*`` parameters (declared from overrides)."""
    flat = {}
    for name, param in node.get_parameters_by_prefix('rig').items():
        flat['rig.' + name] = param.value
    if not flat:
        raise ConfigError("missing parameters 'rig.*' (start the node with --params-file from the bringup)")
    for k, v in flat.items():
        if isinstance(v, (list, tuple)) and not isinstance(v, str):
            flat[k] = list(v)
    return rig_from_dict(parameters_to_raw(flat), source=f'parameters of {node.get_fully_qualified_name()}')


def safe_publish(pub: Any, msg: Any) -> bool:
    """Publish unless the context is already shutting down (no 'publisher's context is invalid')."""
    try:
        if not rclpy.ok():
            return False
        pub.publish(msg)
        return True
    except Exception as exc:  # rclpy raises RCLError / InvalidHandle while shutting down
        if rclpy.ok():
            raise
        del exc
        return False


def run_node(factory: Callable[[], Node], args: list[str] | None = None, *,
             spin: Callable[[Node], None] | None = None) -> int:
    """Jazzy-safe main: init, build, spin (or a custom loop), destroy, shut down. Returns the exit code."""
    # Our own signal handling: SIGINT (and SIGTERM) raise KeyboardInterrupt in the main thread between
    # bytecodes, so a loop never calls into a subscription that rclpy's handler already shut down
    # (which segfaults), and the node's close() still runs.
    import signal
    from rclpy.signals import SignalHandlerOptions

    def _interrupt(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(f'signal {signum}')

    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    node = None
    code = 0
    try:
        node = factory()
        if spin is None:
            rclpy.spin(node)
        else:
            spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RigError as exc:
        sys.stderr.write(f'[fatal] {exc}\n')
        code = 2
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                try:
                    close()
                except Exception as exc:  # noqa: BLE001 - report and keep shutting down
                    sys.stderr.write(f'[error] while closing: {exc}\n')
                    code = code or 1
            node.destroy_node()
        rclpy.try_shutdown()
    return code


class FastSpin:
    """Serve a node's subscriptions by taking messages directly; timers and services via the executor.

    Measured on this machine (rmw_fastrtps, rclpy 7.1): rclpy's executor
    ``spin_once`` costs ~0.14-0.3 ms per call, and even a bare ``rcl_wait`` on a
    prepared wait set ~80 us of CPU, while taking from an empty subscription costs
    ~1.6 us. So :meth:`spin_once` first takes every queued message of every
    subscription and calls its callback; only if nothing was queued and a timeout
    is given does it block in ``rcl_wait`` on one reused wait set. The realtime
    loops call it with timeout 0 (pure polling); the lockstep nodes block.
    The node's services (parameters) and timers are served by a
    SingleThreadedExecutor every ``service_period`` seconds. The wait set comes
    from rclpy's implementation module (private API of the pinned rclpy 7.1);
    without it, everything falls back to the executor.
    """

    def __init__(self, node: Node, service_period: float = 0.1) -> None:
        from rclpy.executors import SingleThreadedExecutor
        self.node = node
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.service_period = service_period
        self._next_service = 0.0
        try:
            from rclpy.impl.implementation_singleton import rclpy_implementation
            self._impl = rclpy_implementation if hasattr(rclpy_implementation, 'WaitSet') else None
        except ImportError:  # pragma: no cover - other rclpy versions
            self._impl = None
        self._subs: list[Any] = []
        self._with_info: list[bool] = []
        self._ws: Any = None

    def refresh(self) -> None:
        """Re-read the node's subscriptions (call after destroying one)."""
        if self._impl is not None:
            self._refresh()

    def _refresh(self) -> None:
        self._subs = list(self.node.subscriptions)
        self._refresh_kinds()
        self._ws = self._impl.WaitSet(len(self._subs), 0, 0, 0, 0, 0, self.node.context.handle) \
            if self._subs else None

    def _refresh_kinds(self) -> None:
        from rclpy.subscription import Subscription
        self._with_info = [getattr(s, '_callback_type', None) is Subscription.CallbackType.WithMessageInfo
                           for s in self._subs]

    def _take_all(self) -> int:
        n = 0
        for sub, with_info in zip(self._subs, self._with_info):
            handle = sub.handle
            with handle:
                while True:
                    taken = handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    if with_info:
                        sub.callback(taken[0], taken[1])
                    else:
                        sub.callback(taken[0])
                    n += 1
        return n

    def spin_once(self, timeout_sec: float) -> int:
        """Dispatch every queued message; if none and ``timeout_sec`` > 0, block for the next. Returns the count."""
        if self._impl is None:
            self.executor.spin_once(timeout_sec=timeout_sec)
            return 0
        now = time.monotonic()
        if now >= self._next_service:
            self._next_service = now + self.service_period
            self.executor.spin_once(timeout_sec=0.0)
            if self._ws is None or len(list(self.node.subscriptions)) != len(self._subs):
                self._refresh()
        n = self._take_all()
        if n or timeout_sec <= 0.0:
            return n
        if self._ws is None:
            time.sleep(timeout_sec)
            return 0
        ws = self._ws
        ws.clear_entities()
        for sub in self._subs:
            ws.add_subscription(sub.handle)
        ws.wait(int(timeout_sec * 1e9))
        return self._take_all()

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.executor.shutdown(timeout_sec=0.0)


def spin_forever(node: Node, stop: Callable[[], bool] | None = None, service_period: float = 0.1) -> None:
    """Spin ``node`` with :class:`FastSpin` until shutdown (or ``stop()``)."""
    spinner = FastSpin(node, service_period=service_period)
    try:
        while rclpy.ok() and not (stop is not None and stop()):
            spinner.spin_once(0.1)
    finally:
        spinner.close()


def enter_realtime(node: Node, priority: int, cpu: int | None = None) -> str:
    """Prepare a 1 kHz loop: freeze the GC's survivors and, if allowed, take SCHED_FIFO ``priority``.

    A real cRIO loop runs at real-time priority; here, as root on Linux, the same
    is asked of the kernel for every thread of the process, the DDS receive threads
    included (0 = leave the normal scheduler). ``gc.freeze()`` moves
    everything allocated so far out of the collector's reach, so the loop's full
    collections stay short. Returns what was done, for the log.
    """
    import gc
    import os
    gc.collect()
    gc.freeze()
    if cpu is None and node.has_parameter('cpu'):
        cpu = int(node.get_parameter('cpu').value)
    pinned = ''
    if cpu is not None and cpu >= 0 and hasattr(os, 'sched_setaffinity'):
        try:
            if cpu < (os.cpu_count() or 1):
                os.sched_setaffinity(0, {cpu})
                pinned = f', on CPU {cpu}'
        except OSError as exc:
            node.get_logger().warning(f'CPU affinity {cpu} refused ({exc})')
    if priority <= 0 or not hasattr(os, 'sched_setscheduler'):
        return 'normal scheduling' + pinned
    try:
        # rt_threads 'all': every thread, the DDS receive threads too (they deliver what the loop waits for:
        # the sample-to-command path); 'main': the loop's thread only
        every = node.has_parameter('rt_threads') and node.get_parameter('rt_threads').value == 'all'
        threads = [int(t) for t in os.listdir('/proc/self/task')] if every and os.path.isdir('/proc/self/task') \
            else [0]
        for tid in threads:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        return f'SCHED_FIFO priority {priority} ({len(threads)} threads){pinned}'
    except (PermissionError, OSError) as exc:
        node.get_logger().warning(f'real-time priority {priority} refused ({exc}); normal scheduling')
        return 'normal scheduling (refused)' + pinned


def param_or(node: Node, name: str, default: Any) -> Any:
    """A node parameter's value if it was given (declared from overrides), else ``default``."""
    return node.get_parameter(name).value if node.has_parameter(name) else default


MODES = ('lockstep', 'realtime')


def node_mode(node: Node) -> str:
    """The node's ``mode`` parameter (default lockstep), validated: ConfigError naming it otherwise."""
    mode = param_or(node, 'mode', 'lockstep')
    if mode not in MODES:
        raise ConfigError(f"parameter 'mode' = {mode!r}; valid choices are {list(MODES)}")
    return mode


class RigNode(Node):
    """Base of the rig's nodes: the rig description from the ``rig.*`` parameters, the timing ``mode``
    and its topic QoS, the run's ``ticks`` (0: unbounded), the actuator names and the tick period."""

    def __init__(self, node_name: str) -> None:
        super().__init__(node_name, automatically_declare_parameters_from_overrides=True,
                         allow_undeclared_parameters=True)
        self.rig = rig_from_node(self)
        self.mode = node_mode(self)
        self.qos = LOCKSTEP_QOS if self.mode == 'lockstep' else REALTIME_QOS
        self.ticks = int(param_or(self, 'ticks', 0))
        self.names = [a.name for a in self.rig.actuators]
        self.tick = self.rig.timing.tick
        self.tick_ns = int(round(self.tick * 1e9))


def enter_loop(node: Node, label: str) -> None:
    """Log and apply the loop's scheduling (parameter ``rt_priority``, default 0: normal)."""
    node.get_logger().info(f'{label}: {enter_realtime(node, int(param_or(node, "rt_priority", 0)))}')


def diagnostic_array(node: Node, level: int, name: str, message: str, hardware_id: str = '',
                     **values: object) -> Any:
    """One ``diagnostic_msgs/DiagnosticArray`` with a single status, stamped with the node's clock."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    st = DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id=hardware_id)
    st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


class Deadlines:
    """Absolute 1/period deadlines on ``time.perf_counter`` for a timed loop (like a cRIO timed loop).

    :meth:`wait` sleeps until the next deadline and returns True, or returns False
    when the deadline was already missed; more than one period behind, the
    schedule restarts from now (those ticks are lost, not caught up in a burst).
    """

    def __init__(self, period: float) -> None:
        self.period = period
        self.next = time.perf_counter()

    def wait(self) -> bool:
        self.next += self.period
        delay = self.next - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
            return True
        if delay < -self.period:
            self.next = time.perf_counter()
        return False


def spin_by_mode(node: Node) -> None:
    """``main``'s loop of a node with a lockstep and a realtime mode: its own timed loop, or the
    message-driven :func:`spin_forever`."""
    if node.mode == 'realtime':
        node.run_realtime()
    else:
        enter_loop(node, 'lockstep')
        spin_forever(node)


def wait_until(predicate: Callable[[], bool], node: Node, timeout: float, period: float = 0.02) -> bool:
    """Spin ``node`` until ``predicate()`` or ``timeout`` seconds (wall) pass."""
    end = time.monotonic() + timeout
    while rclpy.ok() and time.monotonic() < end:
        if predicate():
            return True
        rclpy.spin_once(node, timeout_sec=period)
    return predicate()
