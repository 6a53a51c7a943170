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

import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from .channel_codec import ChannelCodec
from .exit_codes import TEARDOWN_BACKSTOP, TEARDOWN_TIMEOUT
from ..errors import ConfigError, RigError
from ..rig.description import Rig, rig_from_dict
from .topics import *  
from .topics import parameters_to_raw

__all__ = ['LOCKSTEP_QOS', 'REALTIME_QOS', 'stamp_of', 'ns_of', 'channels_msg', 'channel_values',
           'rig_from_node', 'run_node', 'safe_publish', 'tick_of', 'wait_until', 'FastSpin', 'spin_forever',
           'enter_realtime', 'param_or', 'node_mode', 'diagnostic_array', 'enter_loop', 'Deadlines', 'spin_by_mode',
           'RigNode', 'running', 'request_stop', 'stop_reason', 'Host', 'TICK', 'FLUSH', 'run_hosted', 'run_nodes',
           'READY_QOS', 'announce_ready', 'ChannelPublisher', 'received_ns']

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
# /ehas/ready: one message per node, kept for a reader that matches later (the plant waiting for the graph)
READY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def ns_of(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def received_ns(info: object) -> int:
    """The reader's reception timestamp [ns] from rclpy's message info (dict or object), 0 if absent."""
    if isinstance(info, dict):
        return int(info.get('received_timestamp', 0) or 0)
    return int(getattr(info, 'received_timestamp', 0) or 0)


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


def rig_from_node(node: Node, values: dict[str, Any] | None = None) -> Rig:
    """Rebuild the validated rig from the node's ``rig.*`` parameters (or the given ``values``: name ->
    value, e.g. the overrides before they are declared). A bad value stops the node naming the ROS
    parameter and the rig key, e.g. ``ROS parameter 'rig.known.bulk_modulus' (rig key 'known.bulk_modulus')``."""
    if values is None:
        values = {'rig.' + name: param.value for name, param in node.get_parameters_by_prefix('rig').items()}
    flat = {k: v for k, v in values.items() if k.startswith('rig.')}
    if not flat:
        raise ConfigError("missing parameters 'rig.*' (start the node with --params-file from the bringup)")
    for k, v in flat.items():
        if isinstance(v, (list, tuple)) and not isinstance(v, str):
            flat[k] = list(v)
    try:
        return rig_from_dict(parameters_to_raw(flat), source=f'parameters of {node.get_fully_qualified_name()}')
    except ConfigError as exc:
        raise ConfigError(_name_ros_parameter(str(exc))) from None


def _name_ros_parameter(message: str) -> str:
    """Prefix a rig error with the ROS parameter of the key it names first (``'known.x'`` -> ``rig.known.x``)."""
    import re
    m = re.search(r"'([A-Za-z_][\w]*(?:\.[\w\[\]]+)+)'", message)
    if m is None:
        return message
    key = m.group(1)
    return f"ROS parameter 'rig.{key}' (rig key '{key}'): {message}"


#: [the default context watched, whether its shutdown was seen] (:func:`context_ok`)
_WATCHED: list[Any] = [None, True]


def _seen_shutdown() -> None:
    _WATCHED[1] = True


def context_ok() -> bool:
    """``rclpy.ok()`` of the default context without its cost on every call (4.0 us measured here: a lock and
    the handle's context manager; a loop and each publish asked it ~20 times a 1 ms tick). Once it answered
    True, the context's own shutdown callback says when it is no longer; before that, and after it, this is
    ``rclpy.ok()`` itself."""
    ctx = rclpy.get_default_context()
    w = _WATCHED
    if w[0] is not ctx:
        w[0], w[1] = ctx, True
    if w[1]:
        ok = rclpy.ok()
        if ok:                       # (re-)initialised: watch its next shutdown (its callbacks run once)
            ctx.on_shutdown(_seen_shutdown)
            w[1] = False
        return ok
    return True


def safe_publish(pub: Any, msg: Any) -> bool:
    """Publish unless the context is already shutting down (no 'publisher's context is invalid')."""
    try:
        if not context_ok():
            return False
        pub.publish(msg)
        return True
    except Exception as exc:  # rclpy raises RCLError / InvalidHandle while shutting down
        if rclpy.ok():
            raise
        del exc
        return False


# --- stopping -------------------------------------------------------------------------------------
# A signal only sets this flag; the loops poll :func:`running`. Raising from the signal handler (as this
# module did before) lands the exception wherever the main thread happens to be executing Python code,
# and that includes the message conversion inside rclpy's ``take_message``: the C++ side then reports
# "Unable to convert call argument '0' to Python object" (a RuntimeError), which killed the io_module at
# the end of realtime runs (issue 11). Every wait in the loops is bounded (<= 0.5 s), so the flag is seen.
_STOP: list[str] = []
STOP_SIGNALS = ('SIGINT', 'SIGTERM', 'SIGHUP')


def request_stop(reason: str) -> None:
    """Ask every loop of this process to end at its next check (signal handlers, watchdogs)."""
    if not _STOP:
        _STOP.append(reason)


def stop_reason() -> str | None:
    """Why the process is stopping (a signal's name, or a reason given to :func:`request_stop`), else None."""
    return _STOP[0] if _STOP else None


_POLLING: list[bool] = []   # set by the first running(): from then on a loop polls the stop flag


def running() -> bool:
    """True while the context is valid and no stop was requested: the condition of every node loop."""
    if not _POLLING:
        _POLLING.append(True)
    return not _STOP and context_ok()


def _install_stop_handlers() -> None:
    """SIGINT/SIGTERM/SIGHUP set the stop flag; the parent's death sends SIGTERM (Linux PR_SET_PDEATHSIG).

    With ``ros2 run`` between the bringup and the node, the bringup's own death signal reaches the
    ``ros2 run`` wrapper, and the wrapper's death now reaches the node, so no node outlives its bringup.
    """
    import os
    import signal

    def _handler(signum: int, _frame: object) -> None:
        request_stop(signal.Signals(signum).name)
        if not _POLLING:
            # still constructing (imports, parameters, a numba compile that takes a minute on a loaded
            # machine): no loop would see the flag for a while, and no message is being taken yet, so
            # end right here (run_node: exit 0). A stopped bringup then leaves no node starting up.
            raise KeyboardInterrupt

    for name in STOP_SIGNALS:
        signal.signal(getattr(signal, name), _handler)
    if sys.platform.startswith('linux'):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            parent = os.getppid()
            libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
            if os.getppid() != parent:     # the parent died before the request took effect
                request_stop('parent exited')
            elif _bringup_gone():          # under ros2 run: the bringup died before the wrapper's child got here
                request_stop('bringup exited')
        except (OSError, AttributeError):  # pragma: no cover - no prctl
            pass


def _bringup_gone() -> bool:
    """True when the bringup that started this node (``EHAS_BRINGUP`` = 'pid:start time', set by
    ehas_bringup.bringup) is no longer running. Closes the window PR_SET_PDEATHSIG leaves under ``ros2 run``:
    a bringup killed while the node was still importing takes its wrapper (whose death signal is the
    bringup's) but not the node, which had not asked for its own yet."""
    import os
    from pathlib import Path
    tag = os.environ.get('EHAS_BRINGUP', '')
    pid, _, start = tag.partition(':')
    if not pid.isdigit():
        return False
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return True
    return fields[0] in ('Z', 'X') or bool(start and fields[19] != start)


def _safe_state(node: Node | None, reason: str) -> None:
    """On a fatal error: the node's outputs to their safe state (``node.safe_state()``), said on /diagnostics."""
    if node is None:
        return
    hook = getattr(node, 'safe_state', None)
    try:
        if hook is not None:
            hook(reason)
        pub = getattr(node, 'pub_diag', None)
        if pub is not None:
            safe_publish(pub, diagnostic_array(node, 2, node.get_name(), f'fatal: {reason}; outputs safe'))
    except Exception as exc:  # noqa: BLE001 - already failing; report and go on shutting down
        sys.stderr.write(f'[error] while putting {node.get_name()} in its safe state: {exc}\n')


# The middleware's teardown (``destroy_node``, ``rclpy.try_shutdown``) may take TEARDOWN_TIMEOUT before the
# process exits without it (:func:`_teardown_guard`; the values in :mod:`.exit_codes`, which the bringup reads
# too). Fast DDS 2.14 was seen to spin for good in the participant's destruction
# (``DomainParticipant::set_listener`` waiting for a discovery callback that never returned: one core at 100 %
# for 20 minutes after its run, outliving the run under ``ros2 run``); a clean teardown takes well under a
# second, a few seconds on a loaded machine, and the bringup's SIGINT grace is 10 s.


def _teardown_guard(code: int, what: str) -> Any:
    """A started daemon timer that ends the process with ``code`` (``os._exit``) if the teardown is not done
    within :data:`TEARDOWN_TIMEOUT`; ``cancel()`` it when the teardown returned. Everything the node owns
    (its outputs' safe state, the recorder's file) is finished before the teardown starts."""
    import os
    import threading

    def give_up() -> None:
        sys.stderr.write(f'[error] {what}: the middleware teardown did not finish within {TEARDOWN_TIMEOUT:g} s '
                         f'(rmw participant destruction); exiting without it\n')
        sys.stderr.flush()
        os._exit(code)
    t = threading.Timer(TEARDOWN_TIMEOUT, give_up)
    t.daemon = True
    t.start()
    # the timer is a Python thread: it cannot run while a hung rmw call holds the GIL (seen in CI: the io_module
    # inside destroy_node for 7 s after a complete run). faulthandler's watchdog is a C thread that needs none:
    # just before TEARDOWN_BACKSTOP it writes every thread's Python stack to stderr (the node's log). Then, after
    # a clean run (code 0), the kernel's SIGALRM with its default action ends the process (no handler, no GIL:
    # the bringup reads the signal as "its work was done, the teardown hung"); after an error, faulthandler
    # exits 1 itself. Both still inside the bringup's SIGINT grace (10 s)
    import faulthandler
    import signal
    if code == 0 and hasattr(signal, 'alarm'):
        faulthandler.dump_traceback_later(TEARDOWN_BACKSTOP - 0.5, exit=False)
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        signal.alarm(int(math.ceil(TEARDOWN_BACKSTOP)))
    else:
        faulthandler.dump_traceback_later(TEARDOWN_BACKSTOP, exit=True)
    return _Guard(t)


class _Guard:
    """:func:`_teardown_guard`'s timers; ``cancel()`` both."""

    def __init__(self, timer: Any) -> None:
        self.timer = timer

    def cancel(self) -> None:
        import faulthandler
        import signal
        self.timer.cancel()
        faulthandler.cancel_dump_traceback_later()
        if hasattr(signal, 'alarm'):
            signal.alarm(0)


def share_clock(nodes: Sequence[Node]) -> int:
    """With ``use_sim_time``, one /clock reader for every hosted node's ROS clock: the first such node's time
    source drives the others' clocks and theirs stop taking /clock (each took the same message as a typed
    ``rosgraph_msgs/Clock`` every tick: ~10 us a node). Every node's clock reads the same time at the same
    moment as before (the time sources' readers were adjacent in a pass: /clock has one rank,
    ``ehas_bringup.rig_container.chain_rank``). ``use_sim_time`` is read-only on the rig's nodes, so the
    sharing holds for the process's life. Returns the readers removed.

    The hosted nodes then share the first one's ROS clock object as well (``get_clock()`` returns it): one
    ``set_ros_time_override`` per /clock message instead of one per node (~2.5 us each, 17 a tick on the
    quadruped). The rig's nodes make no timers on their ROS clock (the recorder's run on the steady clock),
    so no timer is left on a clock that no longer moves. Uses rclpy's private time source and clock
    (:func:`ehas_plant.runtime.rclpy_private.share_clock_of`); a node without them keeps its own."""
    from .rclpy_private import ros_time_active, share_clock_of
    sim = [n for n in nodes if ros_time_active(n)]
    if len(sim) < 2:
        return 0
    return sum(share_clock_of(n, sim[0]) for n in sim[1:])


def _teardown(nodes: Sequence[Node], code: int, what: str) -> None:
    """The middleware's part of a process's end, all of it under :func:`_teardown_guard`: destroy the nodes,
    shut the context down and destroy it. The last step destroys the DDS participant here rather than at the
    interpreter's exit, where no guard runs: left to the exit, it was measured to add 0-2.3 s to a quiet
    process's end (``python`` with one node and one publisher: 1.3-3.9 s in all against 1.4-1.5 s with it)."""
    guard = _teardown_guard(code, what)
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown()
    rclpy.get_default_context().destroy()
    guard.cancel()


def _start_process(argv: list[str]) -> int | None:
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


def run_node(factory: Callable[[], Node], args: list[str] | None = None, *,
             spin: Callable[[Node], None] | None = None) -> int:
    """Jazzy-safe main: init, build, spin (or a custom loop), destroy, shut down. Returns the exit code.

    0 after a normal end or a stop signal; 2 for a rig/configuration error; 1 for any other exception,
    after the node's outputs were put in their safe state and the error was logged and put on /diagnostics.
    """
    import traceback

    argv = args if args is not None else sys.argv
    early = _start_process(argv)
    if early is not None:
        return early
    node = None
    code = 0
    try:
        node = factory()
        if spin is None:
            spin_forever(node)
        else:
            spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RigError as exc:
        sys.stderr.write(f'[fatal] {exc}\n')
        if node is not None:
            _safe_state(node, str(exc))
        code = 2
    except Exception as exc:  # noqa: BLE001 - the node's last line of defence
        sys.stderr.write(f'[fatal] unhandled {type(exc).__name__}: {exc}\n{traceback.format_exc()}')
        _safe_state(node, f'unhandled {type(exc).__name__}: {exc}')
        code = 1
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                try:
                    close()
                except Exception as exc:  # noqa: BLE001 - report and keep shutting down
                    sys.stderr.write(f'[error] while closing: {exc}\n')
                    code = code or 1
        _teardown([node] if node is not None else [], code, node.get_name() if node is not None else 'node')
    return code


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None, *,
              order: Callable[[Any], int] | None = None, in_process: bool = False) -> int:
    """:func:`run_node` for several nodes in one process (a container): init once, build every node, check
    their names once for the longest ``duplicate_check_window`` of them, take the process's scheduling once
    (the highest ``rt_priority`` asked, every thread if one asks ``rt_threads: all``), serve them all with one
    :class:`Host`, then each node's ``finish()``, every publisher's last samples acknowledged (2 s at most),
    destroy, shut down.

    The same exit codes and stop behaviour as :func:`run_node`: 0 after a normal end (the first node whose
    loop returns, e.g. the plant after its ticks) or a stop signal; on a fatal error in any hosted node
    (construction, a callback, a loop) *every* hosted node's outputs go to their safe state (the failing node
    first), each says so on /diagnostics, and the process exits 2 (rig/configuration error) or 1.
    ``in_process``: messages between the hosted nodes are handed over without DDS (:class:`InProcessRoute`)."""
    import traceback

    from rclpy.duration import Duration

    from .node_parameters import refuse_duplicate_names

    argv = args if args is not None else sys.argv
    early = _start_process(argv)
    if early is not None:
        return early
    nodes: list[Node] = []
    host: Host | None = None
    code = 0
    _HOSTED_INPUTS[:] = [{}]                # every hosted node's channel topics through one reader each
    try:
        for make in factories:
            nodes.append(make())
            nodes[-1].hosted = True         # enter_loop: the process's scheduling is the container's
        window = max((float(param_or(n, 'duplicate_check_window', 2.0)) for n in nodes), default=0.0)
        refuse_duplicate_names(nodes, window, running)
        prio = max((int(param_or(n, 'rt_priority', 0)) for n in nodes), default=0)
        every = any(param_or(n, 'rt_threads', 'main') == 'all' for n in nodes)
        cpus = {int(param_or(n, 'cpu', -1)) for n in nodes} - {-1}
        if nodes:
            nodes[0].get_logger().info(
                f'container of {len(nodes)} nodes ({", ".join(n.get_name() for n in nodes)}): '
                + enter_realtime(nodes[0], prio, cpus.pop() if len(cpus) == 1 else -1, every_thread=every))
        share_clock(nodes)
        host = Host(nodes, order=order, in_process=in_process)
        for n in nodes:                     # built and served from here on, loop or none
            announce_ready(n)
        host.run()
        nodes[0].get_logger().info(f'container {host.profile()}')
        if host.ended is not None:
            nodes[0].get_logger().info(f'{host.ended.get_name()} ended; ending the container')
        for n in nodes:
            finish = getattr(n, 'finish', None)
            if finish is not None:
                finish()
        end = time.monotonic() + 2.0
        for n in nodes:
            for pub in list(n.publishers):
                left = end - time.monotonic()
                if left <= 0:
                    break
                try:
                    pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
                except Exception:  # noqa: BLE001 - a best-effort wait at the end
                    pass
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - the container's last line of defence
        culprit = getattr(exc, 'ehas_node', None)
        who = culprit.get_name() if culprit is not None else 'a hosted node'
        if isinstance(exc, RigError):
            reason = f'{who}: {exc}'
            sys.stderr.write(f'[fatal] {reason}\n')
            code = 2
        else:
            reason = f'{who}: unhandled {type(exc).__name__}: {exc}'
            sys.stderr.write(f'[fatal] {reason}\n{traceback.format_exc()}')
            code = 1
        for n in sorted(nodes, key=lambda n: n is not culprit):
            _safe_state(n, reason if n is culprit else f'{reason} (in the same container)')
    finally:
        if host is not None:
            host.close()
        for n in nodes:
            close = getattr(n, 'close', None)
            if close is not None:
                try:
                    close()
                except Exception as exc:  # noqa: BLE001 - report and keep shutting down
                    sys.stderr.write(f'[error] while closing {n.get_name()}: {exc}\n')
                    code = code or 1
        _teardown(nodes, code, 'container')
        _HOSTED_INPUTS.clear()
    return code


class SharedInput:
    """One subscription of a named-channel topic for every node of a container that reads it as serialized CDR
    (:meth:`RigNode.channel_subscription` inside :func:`run_nodes`; the hosted recorder joins through
    :func:`join_shared_input`): the message is taken once and handed to each node's callback in turn, the
    message info too to a callback that takes it, as a controller manager reads the hardware state once for
    all its controllers. The first node to subscribe owns the DDS reader; the others have none (``ros2 node
    info`` lists the topic under that node only, ``ros2 topic info`` counts one reader for the container).

    Why (issue 9; docs/timing.md "Shared inputs, the recorder in the container"; ``./ehas bench
    --message-costs``): a raw publish to 12 readers in one process that are each taken costs about 3x the
    publish and take of one reader; 12 readers kept but never taken cost more than either."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        #: (callback, node, whether it takes the message info), in the order the nodes subscribed
        self.members: list[tuple[Callable[..., None], Node, bool]] = []
        self.subscription: Any = None

    def add(self, callback: Callable[..., None], node: Node) -> None:
        self.members.append((callback, node, _takes_message_info(callback)))

    def dispatch(self, msg: Any, info: Any) -> None:
        for callback, _node, with_info in self.members:
            if with_info:
                callback(msg, info)
            else:
                callback(msg)


def _takes_message_info(callback: Callable[..., None]) -> bool:
    """True for a callback of (message, message info): not callable with the message alone (rclpy's test)."""
    import inspect
    try:
        inspect.signature(callback).bind(object())
    except TypeError:
        return True
    return False


def join_shared_input(node: Node, topic: str, callback: Callable[..., None], msg_type: Any = None,
                      qos: Any = None) -> Any:
    """In a running container: ``callback`` joins the shared reader of ``topic`` if a hosted node made one that
    serves it as its own would (``msg_type`` that reader's type, ``qos`` its reliability and durability; the
    depth is the rig nodes', ample where every pass takes it); returns that subscription, not to be destroyed,
    else None (the caller subscribes itself)."""
    entry = _HOSTED_INPUTS[0].get(topic) if _HOSTED_INPUTS else None
    if entry is None or (msg_type is not None and entry.subscription.msg_type is not msg_type):
        return None
    own = entry.subscription.qos_profile
    if qos is not None and (own.reliability != qos.reliability or own.durability != qos.durability):
        return None
    entry.add(callback, node)
    return entry.subscription


#: ``[inputs by topic]`` while :func:`run_nodes` runs a container (:class:`SharedInput`); empty otherwise
_HOSTED_INPUTS: list[dict[str, SharedInput]] = []


class InProcessRoute:
    """A topic's messages between the nodes of one container handed over in process, without DDS (issue 9):
    rclcpp's intra-process communication, for the rig's serialized channel topics.

    A container's hosted nodes publish and read the same topics; Fast DDS hands a message to a reader of the
    same process inside ``publish`` but still costs the publish and the take (~30-45 us a message at the rig's
    1 kHz rhythm, docs/timing.md). On a route that is *local*, :class:`FastSpin`'s wrapped ``publish`` queues
    the serialized bytes with a message info (source and reception time = the publish time, as the synchronous
    delivery gives) and :meth:`FastSpin.flush` hands them to every hosted reader of the topic in the chain
    order, each node's time counted to it. The DDS entities stay: ``ros2 topic list/info`` and ``ros2 node
    info`` show the same graph, and a message from another process (a tool's ``ros2 topic pub``, a fault test)
    is taken from DDS as before.

    A route is local when the container asks for it (``rig_container --intra-process``; the bringup does for
    ``composed-all``, where every reader of the rig is hosted), every hosted reader of the topic takes
    serialized CDR (a typed reader, e.g. the time sources' /clock, keeps DDS), the publisher is reliable or
    every reader best effort, and no reader outside the process has matched (each publisher's matched count
    is at most the hosted readers'). It is re-decided every ``FastSpin.route_period`` (0.1 s), so a ``ros2 topic echo``
    that joins gets the topic through DDS from then on; it misses the history a transient-local writer would
    have kept for it before (lockstep's QoS), which the rig's own readers never need: they are all hosted.
    A message that is not ``bytes`` (typed message path) always goes via DDS."""

    __slots__ = ('topic', 'send', 'publishers', 'readers', 'local', 'queue', 'dds')

    def __init__(self, topic: str, send: Callable[[Any], None]) -> None:
        self.topic = topic
        self.send = send                 # the first publisher's own (DDS) publish
        self.publishers: list[Any] = []
        self.readers: list[Any] = []     # the hosted subscriptions of the topic
        self.local = False
        self.queue: list[tuple[bytes, dict]] = []
        self.dds = False                 # something went to DDS since the last flush of the topic

    def pending(self) -> tuple[list[tuple[bytes, dict]], bool]:
        """(the queued in-process messages, whether something went to DDS) since the last call; both reset."""
        batch, self.queue = self.queue, []
        dds, self.dds = self.dds, False
        return batch, dds

    def decide(self, enabled: bool) -> bool:
        """Set and return :attr:`local` from the conditions above (``enabled``: the container asks for it)."""
        from rclpy.qos import ReliabilityPolicy
        ok = enabled and bool(self.readers) and all(getattr(s, 'raw', False) for s in self.readers)
        if ok:
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in self.publishers)
            ok = reliable or all(s.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for s in self.readers)
        if ok:
            hosted = len(self.readers)
            ok = all(p.get_subscription_count() <= hosted for p in self.publishers)
        self.local = ok
        return ok


class FastSpin:
    """Serve one or several nodes' subscriptions by taking messages directly; services and timers via executors.

    Measured on this machine (rmw_fastrtps, rclpy 7.1): rclpy's executor
    ``spin_once`` costs ~0.14-0.3 ms per call, and even a bare ``rcl_wait`` on a
    prepared wait set ~80 us of CPU, while taking from an empty subscription costs
    ~1.6 us. So :meth:`spin_once` first takes every queued message of every
    subscription and calls its callback; only if nothing was queued and a timeout
    is given does it block in ``rcl_wait`` on one reused wait set. The realtime
    loops call it with timeout 0 (pure polling); the lockstep nodes block.
    The nodes' services (parameters) and timers are served by one
    SingleThreadedExecutor per node, one node every ``service_period / len(nodes)``
    seconds (at least 20 ms apart: one executor call costs ~0.3 ms). The wait set
    and the direct takes are private API of the pinned rclpy 7.1, gathered in
    :mod:`ehas_plant.runtime.rclpy_private` (whose test fails when rclpy changes them);
    without the wait set, everything falls back to the executors.

    Several nodes (a container, :class:`Host`): ``order(subscription) -> int`` sorts the subscriptions (the
    rig's chain order, so that one pass carries a tick through every hop), and a message one hosted node
    publishes on a topic another hosted node takes is *delivered in process*: Fast DDS hands it to the
    reader synchronously inside ``publish``, so the publisher is marked and :meth:`flush` takes exactly the
    subscriptions of the marked topics (no empty takes over the other subscriptions). A full pass over
    every subscription still runs at least every ``full_period`` seconds and before any blocking wait
    (messages from other processes). The subscriptions' handles are taken without their context manager
    (1.4 us of 4 per empty take): every subscription is destroyed in this thread, and the node calls
    :meth:`refresh` right after.
    """

    def __init__(self, node: Node | Sequence[Node], service_period: float = 0.1,
                 order: Callable[[Any], int] | None = None, full_period: float = 1e-3,
                 in_process: bool = False) -> None:
        from rclpy.executors import SingleThreadedExecutor
        self.nodes: list[Node] = [node] if isinstance(node, Node) else list(node)
        self.node = self.nodes[0]
        self.executors = []
        for n in self.nodes:
            ex = SingleThreadedExecutor(context=n.context)
            ex.add_node(n)
            self.executors.append(ex)
        self.executor = self.executors[0]
        self.service_period = max(service_period / len(self.nodes), 0.02) if len(self.nodes) > 1 else service_period
        self._next_service = 0.0
        self._service_next = 0
        self.order = order
        self.full_period = full_period
        self._next_full = 0.0
        from .rclpy_private import wait_set_class
        self._wait_set = wait_set_class()        # private rclpy (ehas_plant.runtime.rclpy_private); None: the executors
        self._subs: list[Any] = []
        self.shared: dict[int, SharedInput] = {}
        self._member_cache: dict[int, tuple[int, list[tuple[Callable[..., None], int, bool]]]] = {}
        self._index: dict[int, int] = {}
        self._with_info: list[bool] = []
        self._owner: list[int] = []
        self._by_topic: dict[str, list[int]] = {}
        self._dirty: list[str] = []
        self._wrapped: set[int] = set()
        #: deliver hosted-to-hosted messages without DDS (:class:`InProcessRoute`); off: every message via DDS
        self.in_process = in_process and len(self.nodes) > 1
        self._routes: dict[str, InProcessRoute] = {}
        self._topic_of: list[str] = []
        self._local_subs: set[int] = set()   # subscriptions of local routes
        self.route_period = 0.1              # the routes re-decided (a reader outside matched or left)
        self._next_routes = 0.0
        self.outside_period = 0.01           # local routes' DDS queues taken (messages from other processes)
        self._next_outside = 0.0
        self.taken = [0] * len(self.nodes)    # messages taken per node (its callbacks run), since creation
        # perf_counter_ns counters (docs/timing.md, what a tick costs): per node the takes that brought a message
        # and its callbacks; the empty takes that end each drain or find nothing; the executors (services)
        self.busy_ns = [0] * len(self.nodes)
        self.empty_take_ns = 0
        self.empty_takes = 0
        self.service_ns = 0
        self._ws: Any = None

    def refresh(self) -> None:
        """Re-read the nodes' subscriptions (call after destroying one)."""
        if self._wait_set is not None:
            self._refresh()

    def _n_subs(self) -> int:
        return sum(len(list(n.subscriptions)) for n in self.nodes)

    def _refresh(self) -> None:
        pairs = [(s, i) for i, n in enumerate(self.nodes) for s in n.subscriptions]
        if self.order is not None:
            pairs.sort(key=lambda p: self.order(p[0]))      # stable: node order within a rank
        self._subs = [s for s, _ in pairs]
        self._owner = [i for _, i in pairs]
        self._refresh_kinds()
        self._share()
        self._ws = self._wait_set(len(self._subs), 0, 0, 0, 0, 0, self.node.context.handle) \
            if self._subs else None
        self._by_topic = {}
        self._topic_of = [s.topic_name for s in self._subs]
        if len(self.nodes) > 1:
            for j, s in enumerate(self._subs):
                self._by_topic.setdefault(s.topic_name, []).append(j)
            for n in self.nodes:
                for pub in n.publishers:
                    if pub.topic_name in self._by_topic and id(pub) not in self._wrapped:
                        self._mark_on_publish(pub)
            for topic, route in self._routes.items():
                route.readers = [self._subs[j] for j in self._by_topic.get(topic, ())]
            self.update_routes()

    def _share(self) -> None:
        """The shared inputs among the subscriptions (:class:`SharedInput`: one serving several hosted nodes):
        ``self.shared[j]`` = the entry behind subscription j, for :meth:`_take_shared` (its members are read at
        each message: a node may join it later, as the recorder does when it finds the topic)."""
        self.shared = {}
        self._member_cache = {}
        self._index = {id(n): i for i, n in enumerate(self.nodes)}
        for j, sub in enumerate(self._subs):
            entry = getattr(sub.callback, '__self__', None)
            if isinstance(entry, SharedInput):
                self.shared[j] = entry

    def _members(self, j: int) -> list[tuple[Callable[..., None], int, bool]]:
        """Entry j's members as (callback, hosted node index, with info), rebuilt when one joined."""
        entry = self.shared[j]
        cached = self._member_cache.get(j)
        if cached is None or cached[0] != len(entry.members):
            lead = self._owner[j]
            cached = self._member_cache[j] = (len(entry.members), [
                (callback, self._index.get(id(node), lead), with_info) for callback, node, with_info in entry.members])
        return cached[1]

    def _fan_out(self, j: int, msg: Any, info: Any) -> None:
        """Entry j's message to every hosted callback that shares it, each one's time to its own node."""
        self._dispatch(self._members(j), msg, info)

    def _dispatch(self, members: Sequence[tuple[Callable[..., None], int, bool]], msg: Any, info: Any) -> None:
        """``msg`` to each (callback, hosted node index, with info) in turn, each one's time to its own node."""
        busy, taken, clock = self.busy_ns, self.taken, time.perf_counter_ns
        t = clock()
        for callback, owner, with_info in members:
            try:
                if with_info:
                    callback(msg, info)
                else:
                    callback(msg)
            except Exception as exc:
                _blame(exc, self.nodes[owner])
                raise
            t1 = clock()
            busy[owner] += t1 - t
            taken[owner] += 1
            t = t1

    def _mark_on_publish(self, pub: Any) -> None:
        """``pub.publish`` also marks its topic for :meth:`flush` (a hosted node takes it); with
        :attr:`in_process`, a serialized message goes to the topic's :class:`InProcessRoute` instead of DDS
        while its route is local."""
        publish, topic, dirty = pub.publish, pub.topic_name, self._dirty
        if not self.in_process:
            def marked(msg: Any) -> None:
                publish(msg)
                dirty.append(topic)
        else:
            route = self._routes.get(topic)
            if route is None:
                route = self._routes[topic] = InProcessRoute(topic, publish)
            route.publishers.append(pub)

            def marked(msg: Any) -> None:
                if route.local and msg.__class__ is bytes:
                    t = time.time_ns()
                    route.queue.append((msg, {'source_timestamp': t, 'received_timestamp': t}))
                else:
                    publish(msg)
                    route.dds = True
                dirty.append(topic)
        pub.publish = marked
        self._wrapped.add(id(pub))

    def update_routes(self) -> None:
        """Re-decide each :class:`InProcessRoute` (local, or via DDS while a reader outside this process has
        matched); pending messages are delivered first, so a route never changes with messages in it."""
        if not self._routes:
            return
        if self._dirty:
            self.flush()
        for route in self._routes.values():
            route.decide(self.in_process)
        self._local_subs = {j for t, r in self._routes.items() if r.local for j in self._by_topic.get(t, ())}

    def route_by_dds(self) -> None:
        """Every route via DDS from now on, and what is still queued in process published to DDS (in order):
        at a container's end or fatal error, so that the last samples and the safe-state outputs reach the
        readers' DDS queues, which the recorder drains when it closes."""
        self.in_process = False
        self._local_subs = set()
        for route in self._routes.values():
            route.local = False
            queued, route.queue = route.queue, []
            for msg, _info in queued:
                route.send(msg)

    def _refresh_kinds(self) -> None:
        from .rclpy_private import takes_message_info
        self._with_info = [takes_message_info(s) for s in self._subs]

    def _take(self, j: int) -> int:
        if j in self.shared:
            return self._take_shared(j)
        sub, with_info = self._subs[j], self._with_info[j]
        handle, msg_type, raw, callback = sub.handle, sub.msg_type, sub.raw, sub.callback
        n = 0
        t0 = time.perf_counter_ns()
        try:
            while True:
                taken = handle.take_message(msg_type, raw)
                if taken is None:
                    break
                if with_info:
                    callback(taken[0], taken[1])
                else:
                    callback(taken[0])
                n += 1
        except Exception as exc:
            _blame(exc, self.nodes[self._owner[j]])
            raise
        t1 = time.perf_counter_ns()
        if n:
            self.taken[self._owner[j]] += n
            self.busy_ns[self._owner[j]] += t1 - t0
        else:
            self.empty_take_ns += t1 - t0
            self.empty_takes += 1
        return n

    def _take_shared(self, j: int) -> int:
        """:meth:`_take` of a shared entry: each message taken once, then :meth:`_fan_out`; the take's own
        time goes to the first sharer."""
        sub = self._subs[j]
        handle, msg_type, lead = sub.handle, sub.msg_type, self._owner[j]
        n = 0
        while True:
            t0 = time.perf_counter_ns()
            try:
                taken = handle.take_message(msg_type, True)
            except Exception as exc:
                _blame(exc, self.nodes[lead])
                raise
            if taken is None:
                if not n:
                    self.empty_take_ns += time.perf_counter_ns() - t0
                    self.empty_takes += 1
                return n
            self.busy_ns[lead] += time.perf_counter_ns() - t0
            self._fan_out(j, taken[0], taken[1])
            n += 1

    def _take_all(self, outside: bool = True) -> int:
        """Take every subscription's DDS queue; ``outside`` False: not those of local in-process routes (only
        a message from another process can be there, taken every ``outside_period``)."""
        n = 0
        skip = () if outside else self._local_subs
        for j in range(len(self._subs)):
            if j not in skip:
                n += self._take(j)
        return n

    def flush(self) -> int:
        """Deliver what the hosted nodes published to the hosted subscribers (until nothing is left): a
        topic's DDS queue is taken if something went to it, then its in-process messages are handed over."""
        n = 0
        dirty, by_topic, routes, topic_of = self._dirty, self._by_topic, self._routes, self._topic_of
        while dirty:
            if len(dirty) == 1 and dirty[0] in routes:     # the common case: one topic, one route
                t = dirty.pop()
                batch, via = routes[t].pending()
                for j in by_topic.get(t, ()):
                    if via:
                        n += self._take(j)
                    if batch:
                        n += self._deliver(j, batch)
                continue
            topics = set(dirty)
            dirty.clear()
            batches: dict[str, list[tuple[bytes, dict]]] = {}
            via_dds = set()
            for t in topics:
                route = routes.get(t)
                batch, via = route.pending() if route is not None else ([], True)
                if batch:
                    batches[t] = batch
                if via:
                    via_dds.add(t)
            for j in sorted(k for t in topics for k in by_topic.get(t, ())):
                topic = topic_of[j]
                if topic in via_dds:
                    n += self._take(j)
                batch = batches.get(topic)
                if batch:
                    n += self._deliver(j, batch)
        return n

    def _deliver(self, j: int, batch: list[tuple[bytes, dict]]) -> int:
        """In-process messages of subscription j's topic to its callback(s), as :meth:`_take` would."""
        members = self._members(j) if j in self.shared else (
            (self._subs[j].callback, self._owner[j], self._with_info[j]),)
        for msg, info in batch:
            self._dispatch(members, msg, info)
        return len(batch)

    def _serve(self) -> None:
        """Services and timers of one node (round robin) through its executor."""
        i = self._service_next
        self._service_next = (i + 1) % len(self.executors)
        t0 = time.perf_counter_ns()
        try:
            self.executors[i].spin_once(timeout_sec=0.0)
        except Exception as exc:
            _blame(exc, self.nodes[i])
            raise
        self.service_ns += time.perf_counter_ns() - t0

    def full_pass_due(self) -> bool:
        """True when :meth:`spin_once` would also look at every subscription (messages from other processes)."""
        return time.monotonic() >= self._next_full or time.monotonic() >= self._next_service

    def serve_due(self) -> bool:
        """True when the next node's services and timers are due (:meth:`serve`)."""
        return time.monotonic() >= self._next_service

    def serve_overdue(self) -> bool:
        """True when they have waited :data:`SERVICE_OVERDUE_S` past due (a timed loop without slack)."""
        return time.monotonic() >= self._next_service + SERVICE_OVERDUE_S

    def serve(self) -> None:
        """One node's services and timers (round robin, through its executor); the subscriptions re-read if
        they changed, and the in-process routes re-decided every ``route_period``."""
        now = time.monotonic()
        self._next_service = now + self.service_period
        self._serve()
        if self._ws is None or self._n_subs() != len(self._subs):
            self._refresh()
        elif self._routes and now >= self._next_routes:
            self._next_routes = now + self.route_period
            self.update_routes()

    def spin_once(self, timeout_sec: float, serve: bool = True) -> int:
        """Dispatch every queued message; if none and ``timeout_sec`` > 0, block for the next. Returns the count.
        ``serve`` False: not the services and timers even when due (a timed loop calls :meth:`serve` in its
        period's slack instead)."""
        if self._wait_set is None:
            self.executors[self._service_next].spin_once(timeout_sec=timeout_sec / len(self.executors))
            self._service_next = (self._service_next + 1) % len(self.executors)
            return 0
        now = time.monotonic()
        if serve and now >= self._next_service:
            self.serve()
        n = self.flush() if self._dirty else 0
        if not n or now >= self._next_full:
            self._next_full = now + self.full_period
            outside = now >= self._next_outside
            if outside:
                self._next_outside = now + self.outside_period
            n += self._take_all(outside)
            n += self.flush()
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
        n = self._take_all()
        return n + self.flush()

    def close(self) -> None:
        for n, ex in zip(self.nodes, self.executors):
            ex.remove_node(n)
            ex.shutdown(timeout_sec=0.0)


def _blame(exc: BaseException, node: Node) -> None:
    """Remember which hosted node an exception came from (the first one to see it)."""
    if getattr(exc, 'ehas_node', None) is None:
        try:
            exc.ehas_node = node       # type: ignore[attr-defined]
        except AttributeError:         # pragma: no cover - an exception type without a __dict__
            pass


#: a timed loop serves the nodes' services and timers when this much of its period is left (an executor call
#: costs ~0.3 ms here, docs/timing.md) ...
SERVICE_SLACK_S = 0.4e-3
#: ... or when they are this late (a loop with no slack still answers ``ros2 param`` within about a second)
SERVICE_OVERDUE_S = 0.25

#: yielded by a node's loop (:meth:`RigNode.loop`): wait for the next period deadline; the loop is resumed
#: after it (and a pass over every subscription) with True, or False when the deadline was already missed
TICK = object()
#: yielded by a node's loop: deliver what the nodes of this process published to each other, then resume
#: (alone in its process: nothing to deliver, resumed at once)
FLUSH = object()


class Host:
    """One thread serving several nodes (or one): their subscriptions through one :class:`FastSpin`, and
    their loops (generators from ``node.loop()``) cooperatively.

    A loop yields where its own ``while`` used to wait:

    * a float ``t``: take queued messages, and if this node took none, wait up to ``t`` s for them
      (``spinner.spin_once(t)`` of a node alone);
    * :data:`TICK`: sleep to the next absolute deadline of the shared period (one :class:`Deadlines` for
      every loop of the process, like one cRIO timed loop); resumed with whether the deadline was met;
    * :data:`FLUSH`: let the nodes of this process answer what this one just published.

    Per period the loops waiting for :data:`TICK` run in node order, each followed by :meth:`FastSpin.flush`,
    so that in one process a tick runs plant -> io_module -> controllers -> io_module within the period.
    :meth:`run` returns when the first loop returns (a node that ends by itself ends its process, as the
    plant ends a run) or a stop is requested; with no loops, on a stop.
    """

    def __init__(self, nodes: Sequence[Node], order: Callable[[Any], int] | None = None,
                 service_period: float = 0.1, in_process: bool = False) -> None:
        self.nodes = list(nodes)
        self.spinner = FastSpin(self.nodes, service_period=service_period, order=order, in_process=in_process)
        self.spinner.refresh()
        for n in self.nodes:
            n.spinner = self.spinner       # a loop that destroys a subscription calls node.spinner.refresh()
        self.ended: Node | None = None     # the node whose loop ended the run
        self.periods = 0
        self.missed = 0
        self.step_ns = [0] * len(self.nodes)   # time in each node's loop (perf_counter_ns)
        self.wait_ns = 0                       # sleeping to deadlines and blocking for messages
        self.started_ns = 0

    def run(self, period: float | None = None) -> None:
        tasks: list[tuple[int, Any]] = []
        try:
            self._run(tasks, period)
        finally:
            self._end(tasks)
            # what the last pass left in process, and everything from now on (safe states, finish), via DDS
            self.spinner.route_by_dds()

    def _end(self, tasks: list[tuple[int, Any]]) -> None:
        """After a stop, resume each loop that is still there so that it sees ``running()`` False and ends as
        alone (its code after the ``while``); a loop still running (another ended the process) is closed."""
        for _t, gen in tasks:
            try:
                for _ in range(10):
                    if running():
                        break
                    gen.send(False)
            except StopIteration:
                continue
            gen.close()

    def _run(self, tasks: list[tuple[int, Any]], period: float | None) -> None:
        import types
        for i, n in enumerate(self.nodes):
            make = getattr(n, 'loop', None)
            gen = make() if make is not None else None
            if isinstance(gen, types.GeneratorType):
                tasks.append((i, gen))
        if period is None:
            period = min((float(getattr(self.nodes[i], 'tick', 1e-3)) for i, _ in tasks), default=1e-3)
        state: dict[int, Any] = {}         # task -> what it waits for (a float deadline of a poll, or TICK/FLUSH)
        seen: dict[int, int] = {}          # task -> its node's taken count when it yielded
        sp = self.spinner
        deadlines: Deadlines | None = None

        def step(t: int, gen: Any, value: Any) -> bool:
            """Resume one loop until it waits; False when it ended."""
            node = self.nodes[t]
            t0 = time.perf_counter_ns()
            try:
                while True:
                    y = gen.send(value)
                    if y is FLUSH:
                        f0 = time.perf_counter_ns()
                        sp.flush()
                        t0 += time.perf_counter_ns() - f0   # the flushed callbacks count for their own nodes
                        value = None
                        continue
                    if y is TICK:
                        state[t] = TICK
                    else:
                        state[t] = time.monotonic() + float(y)
                        seen[t] = sp.taken[t]
                    self.step_ns[t] += time.perf_counter_ns() - t0
                    return True
            except StopIteration:
                self.ended = node
                return False
            except Exception as exc:
                _blame(exc, node)
                raise

        self.started_ns = time.perf_counter_ns()
        for t, gen in tasks:
            if not step(t, gen, None):
                return
        if not tasks:
            while running():
                sp.spin_once(0.1)
            return
        while running():
            ticking = [(t, g) for t, g in tasks if state[t] is TICK]
            polls = [(t, g) for t, g in tasks if state[t] is not TICK]
            if ticking:
                if deadlines is None:
                    deadlines = Deadlines(period)
                t0 = time.perf_counter_ns()
                ok = deadlines.wait()
                self.wait_ns += time.perf_counter_ns() - t0
                self.periods += 1
                self.missed += not ok
                sp.spin_once(0.0, serve=False)
                for t, g in ticking:
                    if not step(t, g, ok):
                        return
                    sp.flush()
                # services and timers (~0.3 ms an executor call) in the period's slack, so that they do not
                # push the next tick past its deadline; without slack for SERVICE_OVERDUE_S, anyway
                if sp.serve_due() and (deadlines.slack() > SERVICE_SLACK_S or sp.serve_overdue()):
                    sp.serve()
                if not running():
                    return
            else:
                deadlines = None           # no loop ticking: the next TICK starts a fresh schedule
                now = time.monotonic()
                if any(sp.taken[t] != seen[t] or now >= state[t] for t, _ in polls):
                    if sp.full_pass_due():  # a loop can go on at once (a flush brought its message)
                        sp.spin_once(0.0)
                else:
                    t0 = time.perf_counter_ns()
                    work = sum(sp.busy_ns) + sp.empty_take_ns + sp.service_ns
                    sp.spin_once(max(0.0, min(state[t] for t, _ in polls) - now))
                    self.wait_ns += time.perf_counter_ns() - t0 - (sum(sp.busy_ns) + sp.empty_take_ns
                                                                    + sp.service_ns - work)
            now = time.monotonic()
            for t, g in polls:
                if sp.taken[t] != seen[t] or now >= state[t]:
                    if not step(t, g, None):
                        return
                    sp.flush()

    def profile(self) -> str:
        """Where the loop's time went since :meth:`run` started (perf_counter_ns counters), one line."""
        sp = self.spinner
        wall = max(1, time.perf_counter_ns() - self.started_ns)
        per = [f'{n.get_name()} {1e-6 * (a + b):.1f}' for n, a, b in zip(self.nodes, sp.busy_ns, self.step_ns)]
        used = sum(sp.busy_ns) + sum(self.step_ns)
        return (f'loop time over {1e-9 * wall:.2f} s [ms]: ' + ', '.join(per)
                + f'; empty takes {1e-6 * sp.empty_take_ns:.1f} ({sp.empty_takes}, '
                f'{sp.empty_take_ns / max(1, sp.empty_takes) / 1e3:.2f} us each); executors (services) '
                f'{1e-6 * sp.service_ns:.1f}; waiting {1e-6 * self.wait_ns:.1f}; the rest '
                f'{1e-6 * (wall - used - sp.empty_take_ns - sp.service_ns - self.wait_ns):.1f}; '
                f'{self.periods} periods, {self.missed} missed')

    def close(self) -> None:
        self.spinner.close()


def run_hosted(node: Node) -> None:
    """``main``'s loop of a node alone in its process: its ``loop()`` through a one-node :class:`Host`."""
    host = Host([node])
    try:
        host.run()
    finally:
        host.close()


def spin_forever(node: Node, stop: Callable[[], bool] | None = None, service_period: float = 0.1,
                 pause: float = 0.0) -> None:
    """Spin ``node`` with :class:`FastSpin` until shutdown (or ``stop()``); ``pause`` > 0: sleep that long
    after every pass that took messages (a node that needs no low latency then takes its messages in batches,
    one wake-up for many)."""
    spinner = FastSpin(node, service_period=service_period)
    try:
        while running() and not (stop is not None and stop()):
            if spinner.spin_once(0.1) and pause > 0.0:
                time.sleep(pause)
    finally:
        spinner.close()


def enter_realtime(node: Node, priority: int, cpu: int | None = None, every_thread: bool | None = None) -> str:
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
        every = every_thread if every_thread is not None else \
            node.has_parameter('rt_threads') and node.get_parameter('rt_threads').value == 'all'
        threads = [int(t) for t in os.listdir('/proc/self/task')] if every and os.path.isdir('/proc/self/task') \
            else [0]
        for tid in threads:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        return f'SCHED_FIFO priority {priority} ({len(threads)} threads){pinned}'
    except (PermissionError, OSError) as exc:
        node.get_logger().warning(f'real-time priority {priority} refused ({exc}); normal scheduling')
        return 'normal scheduling (refused)' + pinned


def param_or(node: Node, name: str, default: Any) -> Any:
    """A node parameter's value if it was given (declared, and set by the params file, ``-p`` or its
    default), else ``default``."""
    if not node.has_parameter(name):
        return default
    try:
        value = node.get_parameter(name).value
    except ParameterUninitializedException:     # declared with a type only: not given
        return default
    return default if value is None else value


MODES = ('lockstep', 'realtime')


def node_mode(node: Node) -> str:
    """The node's ``mode`` parameter (default lockstep), validated: ConfigError naming it otherwise."""
    mode = param_or(node, 'mode', 'lockstep')
    if mode not in MODES:
        raise ConfigError(f"parameter 'mode' = {mode!r}; valid choices are {list(MODES)}")
    return mode


class RigNode(Node):
    """Base of the rig's nodes: the rig description from the ``rig.*`` parameters, the timing ``mode``
    and its topic QoS, the run's ``ticks`` (0: unbounded), the actuator names and the tick period.

    Parameters (:mod:`ehas_plant.runtime.node_parameters`): every one declared with a descriptor (the ``rig.*``
    ones from the schema, :data:`~ehas_plant.runtime.node_parameters.COMMON_PARAMETERS`, the class's
    ``NODE_PARAMETERS``); any other one given stops the node naming it; the class's ``LIVE_PARAMETERS``
    (LiveGains, LiveDemand) may be set while it runs, everything else is read-only. A second node of the
    same fully qualified name in the domain stops this one at start (``duplicate_check_window``)."""

    NODE_PARAMETERS: tuple = ()
    LIVE_PARAMETERS: Any = None

    def __init__(self, node_name: str, *, cli_args: list[str] | None = None,
                 parameter_overrides: list[Any] | None = None, check_duplicate: bool = True) -> None:
        """``cli_args`` / ``parameter_overrides``: rclpy's, for this node only (a container gives each hosted
        node its own ``-r __node:=NAME``); ``check_duplicate`` False: the container checks every hosted
        node's name at once (:func:`run_nodes`) instead of each constructor waiting its own window."""
        from .node_parameters import (COMMON_PARAMETERS, declare_node_parameters, on_set_callback,
                                      post_set_callback, refuse_duplicate_name, refuse_undeclared)
        super().__init__(node_name, cli_args=cli_args, parameter_overrides=parameter_overrides)
        self.spinner: Any = None          # set by the Host that serves this node (Host.__init__)
        overrides = dict(self._parameter_overrides)    # rclpy 7.1: params files and -p, for this node
        self.rig = rig_from_node(self, {k: p.value for k, p in overrides.items()})
        live = self.LIVE_PARAMETERS
        live_names = live.names(self, overrides) if live is not None else frozenset()
        declare_node_parameters(self, COMMON_PARAMETERS + tuple(self.NODE_PARAMETERS), overrides,
                                rig_live=frozenset(n for n in live_names if n in overrides))
        refuse_undeclared(self, overrides)
        self.add_on_set_parameters_callback(on_set_callback(self, live, live_names))
        self.add_post_set_parameters_callback(post_set_callback(self, live, live_names))
        self.mode = node_mode(self)
        self.qos = LOCKSTEP_QOS if self.mode == 'lockstep' else REALTIME_QOS
        self.raw = param_or(self, 'message_path', 'cdr') == 'cdr'   # take the channel topics as bytes
        self.ticks = int(param_or(self, 'ticks', 0))
        self.names = [a.name for a in self.rig.actuators]
        self.tick = self.rig.timing.tick
        self.tick_ns = int(round(self.tick * 1e9))
        if check_duplicate:
            refuse_duplicate_name(self, float(param_or(self, 'duplicate_check_window', 2.0)), running)


    def channel_publisher(self, topic: str, channels: Sequence[str]) -> 'ChannelPublisher':
        """A publisher of one named-channel topic at the node's QoS and ``message_path``."""
        return ChannelPublisher(self, topic, channels, self.qos, typed=not self.raw)

    def channel_subscription(self, topic: str, callback: Callable[..., None]) -> Any:
        """A subscription of one named-channel topic at the node's QoS: ``callback`` gets the serialized bytes
        (``message_path`` cdr) or the message object (typed), for ``self.guard.sample(codec, data, topic)``.
        In a container (:func:`run_nodes`) the bytes come from the container's one reader of the topic
        (:class:`SharedInput`); the subscription returned then serves every hosted reader: not to be destroyed."""
        if not (_HOSTED_INPUTS and self.raw):
            return self.create_subscription(JointState, topic, callback, self.qos, raw=self.raw)
        inputs = _HOSTED_INPUTS[0]           # in a container: one reader of the topic for all hosted nodes
        entry = inputs.get(topic)
        if entry is None:
            entry = inputs[topic] = SharedInput(topic)
            entry.subscription = self.create_subscription(JointState, topic, entry.dispatch, self.qos, raw=True)
        entry.add(callback, self)
        return entry.subscription


class ChannelPublisher:
    """Publishes one named-channel topic: ``publish(values, stamp_ns)`` sends the sample as serialized CDR built
    by a :class:`~ehas_plant.runtime.channel_codec.ChannelCodec` (rclpy's publisher sends ``bytes`` as they are), or as a
    ``sensor_msgs/JointState`` object with ``typed`` (the baseline). ``publisher``: the rclpy publisher."""

    def __init__(self, node: Node, topic: str, channels: Sequence[str], qos: Any, typed: bool = False) -> None:
        self.publisher = node.create_publisher(JointState, topic, qos)
        self.codec = ChannelCodec(channels, topic)
        self.typed = typed

    def publish(self, values: Sequence[float], stamp_ns: int) -> bool:
        if self.typed:
            return safe_publish(self.publisher, channels_msg(self.codec.names, values, stamp_ns))
        return safe_publish(self.publisher, self.codec.encode(stamp_ns, values))


def enter_loop(node: Node, label: str) -> None:
    """Log and apply the loop's scheduling (parameter ``rt_priority``, default 0: normal), then
    :func:`announce_ready`; a node hosted in a container (:func:`run_nodes`) only logs: its process's
    scheduling was set once for all its nodes."""
    if getattr(node, 'hosted', False):
        node.get_logger().info(f'{label}: in the container\'s loop')
    else:
        node.get_logger().info(f'{label}: {enter_realtime(node, int(param_or(node, "rt_priority", 0)))}')
    announce_ready(node)


def announce_ready(node: Node) -> None:
    """Say on ``/ehas/ready`` (std_msgs/String, :data:`READY_QOS`) that ``node`` serves its topics now, once.

    Subscriptions matched are not a node ready: on a loaded machine a node built on the normal scheduler was
    seen to take seconds more before its loop ran at its real-time priority, and a clock started on the
    matches alone ran those seconds without its commands. The plant starts the clock when every node of its
    ``wait_ready`` has this publisher: it reads the graph (as for its topics' readers), not the message,
    whose transient-local delivery to a reader that matched later was seen to fail now and then."""
    if getattr(node, 'ready_pub', None) is not None:
        return
    from std_msgs.msg import String
    node.ready_pub = node.create_publisher(String, TOPIC_READY, READY_QOS)
    safe_publish(node.ready_pub, String(data=node.get_name()))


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

    def slack(self) -> float:
        """Seconds left until the next deadline (after :meth:`wait`: of the period running now)."""
        return self.next + self.period - time.perf_counter()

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
        run_hosted(node)
    else:
        enter_loop(node, 'lockstep')
        spin_forever(node)


def wait_until(predicate: Callable[[], bool], node: Node, timeout: float, period: float = 0.02) -> bool:
    """Spin ``node`` until ``predicate()`` or ``timeout`` seconds (wall) pass."""
    end = time.monotonic() + timeout
    while running() and time.monotonic() < end:
        if predicate():
            return True
        rclpy.spin_once(node, timeout_sec=period)
    return predicate()
