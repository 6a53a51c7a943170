"""A node process's life: its start (rclpy without its signal handlers), its scheduling and main loop
(:func:`run_node`, a container's :func:`run_nodes`), its outputs' safe state on a fatal error, its guarded teardown."""
from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from .exit_codes import TEARDOWN_BACKSTOP, TEARDOWN_TIMEOUT
from .node_common import announce_ready, diagnostic_array, param_or
from .spin import _HOSTED_INPUTS, Host, run_hosted, spin_forever
from .start import early_participant, start_process as _start_process
from .stop import running, safe_publish
from ..errors import RigError

__all__ = ['run_node', 'early_participant', 'enter_realtime', 'enter_loop', 'spin_by_mode', 'run_nodes',
           'acknowledge_last_samples', 'LAST_SAMPLES_WAIT']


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
# for 20 minutes after its run, outliving the run under ``ros2 run``): its cause and its avoidance are in
# :mod:`.fastdds_teardown`, which :func:`_teardown` calls first; the guard stays for whatever else may hang. A
# clean teardown takes well under a second, a few seconds on a loaded machine; the bringup's SIGINT grace is 10 s.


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
    from .fastdds_teardown import release_listener
    guard = _teardown_guard(code, what)
    if nodes:    # Fast DDS 2.14's participant destruction can deadlock on a running discovery callback
        reason = release_listener(nodes[0])
        if reason is not None:
            sys.stderr.write(f'[warn] {what}: the DDS discovery listener was not released before the teardown '
                             f'({reason})\n')
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown()
    rclpy.get_default_context().destroy()
    guard.cancel()


def run_node(factory: Callable[[], Node], args: list[str] | None = None, *,
             spin: Callable[[Node], None] | None = None, started: tuple[Node, float] | None = None) -> int:
    """Jazzy-safe main: init, build, spin (or a custom loop), destroy, shut down. Returns the exit code.

    ``started``: the process was started and its participant made already (:func:`ehas_plant.runtime.launch
    .launch`: the hidden node and its time), so the twin check's window counts from there.

    0 after a normal end or a stop signal; 2 for a rig/configuration error; 1 for any other exception,
    after the node's outputs were put in their safe state and the error was logged and put on /diagnostics.
    """
    import traceback

    argv = args if args is not None else sys.argv
    if started is None:
        early = _start_process(argv)
        if early is not None:
            return early
    probe, since = started if started is not None else (None, None)
    from .node_common import DEFER_DUPLICATE_CHECK, check_twins
    node = None
    code = 0
    try:
        DEFER_DUPLICATE_CHECK[0] = True      # a rig node's twin check after its whole construction (below)
        try:
            node = factory()
        finally:
            DEFER_DUPLICATE_CHECK[0] = False
        check_twins([node], since)
        if probe is not None:                # the node's participant is the process's now
            probe.destroy_node()
            probe = None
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
        code = _close([node] if node is not None else [], code)    # the recorder's file first
        if node is not None:
            acknowledge_last_samples([node])      # its last samples and safe state reach the recorder
        _teardown(([node] if node is not None else []) + ([probe] if probe is not None else []), code,
                  node.get_name() if node is not None else 'node')
    return code


#: [s] how long a process's end waits in all for its readers to acknowledge its publishers' last samples
LAST_SAMPLES_WAIT = 2.0


def acknowledge_last_samples(nodes: Sequence[Node], timeout: float = LAST_SAMPLES_WAIT) -> bool:
    """Wait, ``timeout`` in all, until every matched reliable reader (the recorder above all) has acknowledged
    the last samples of every publisher of ``nodes``; True when all were. A process ends only after this, so
    the bringup, which stops the recorder after every other process has ended, loses none of them (a sample
    lost on the way is repaired after the writer's next heartbeat, 0.1 s under the loopback profile)."""
    from rclpy.duration import Duration
    end = time.monotonic() + timeout
    acked = True
    for n in nodes:
        for pub in list(n.publishers):
            left = end - time.monotonic()
            if left <= 0:
                return False
            try:
                acked = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and acked
            except Exception:  # noqa: BLE001 - a best-effort wait at the end (a publisher already destroyed)
                acked = False
    return acked


def _close(nodes: Sequence[Node], code: int) -> int:
    """Call each node's ``close`` (its files: the recorder's MCAP) if it has one; a failing close is reported
    and the exit code becomes 1 unless it already says an error."""
    for n in nodes:
        close = getattr(n, 'close', None)
        if close is not None:
            try:
                close()
            except Exception as exc:  # noqa: BLE001 - report and keep shutting down
                sys.stderr.write(f'[error] while closing {n.get_name()}: {exc}\n')
                code = code or 1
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

    from .node_common import check_twins

    argv = args if args is not None else sys.argv
    early = _start_process(argv)
    if early is not None:
        return early
    nodes: list[Node] = []
    host: Host | None = None
    code = 0
    _HOSTED_INPUTS[:] = [{}]                # every hosted node's channel topics through one reader each
    # the process's DDS participant made before the hosted nodes' modules are imported and their nodes built:
    # the discovery the twin check waits for runs meanwhile (a hidden node, gone once the check is done)
    probe: Node | None
    probe, since = early_participant()
    try:
        for make in factories:
            nodes.append(make())
            nodes[-1].hosted = True         # enter_loop: the process's scheduling is the container's
        # the longest window a hosted rig node asks for (a node without the parameter, the recorder, asks none)
        check_twins(nodes, since)
        if nodes:                           # not the process's last node: its participant stays
            probe.destroy_node()
            probe = None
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
        if host.slow is not None:
            for line in host.slow.lines(host.started_ns):
                nodes[0].get_logger().info(line)
        if host.ended is not None:
            nodes[0].get_logger().info(f'{host.ended.get_name()} ended; ending the container')
        for n in nodes:
            finish = getattr(n, 'finish', None)
            if finish is not None:
                finish()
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
        code = _close(nodes, code)              # a hosted recorder's file first
        acknowledge_last_samples(nodes)         # after a normal end, a stop or a fault's safe state alike
        _teardown(nodes + ([probe] if probe is not None else []), code, 'container')
        _HOSTED_INPUTS.clear()
    return code


#: prctl option: no transparent huge pages for this process (Linux >= 3.15)
PR_SET_THP_DISABLE = 41


def disable_transparent_hugepages() -> bool:
    """Keep the kernel's transparent huge pages out of this process (``prctl(PR_SET_THP_DISABLE)``); True if done.

    numpy advises its large arrays for huge pages (``MADV_HUGEPAGE``), and the kernel's ``khugepaged`` then
    collapses them in the background, holding the process's memory-map lock for writing meanwhile: a page fault
    of the loop's thread waits for it. Traced in the quadruped's container (``perf record -e sched:sched_switch
    -g -a``, 2026-12-25): ``khugepaged`` ran 11 ms about 9.5 s after the start, and the SCHED_FIFO loop sat
    8.6 ms in ``exc_page_fault`` -> ``lock_mm_and_find_vma`` -> ``rwsem_down_read_slowpath`` (a 9-17 ms slow
    period in most 12 s runs, in whichever node was running). A 1 kHz loop gains nothing from huge pages here."""
    if not sys.platform.startswith('linux'):
        return False
    import ctypes
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_THP_DISABLE, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def enter_realtime(node: Node, priority: int, cpu: int | None = None, every_thread: bool | None = None) -> str:
    """Prepare a 1 kHz loop: no transparent huge pages (:func:`disable_transparent_hugepages`), freeze the GC's
    survivors and, if allowed, take SCHED_FIFO ``priority``.

    A real cRIO loop runs at real-time priority; here, as root on Linux, the same
    is asked of the kernel for every thread of the process, the DDS receive threads
    included (0 = leave the normal scheduler). ``gc.freeze()`` moves
    everything allocated so far out of the collector's reach, so the loop's full
    collections stay short. Returns what was done, for the log.
    """
    import gc
    import os
    notes = '' if disable_transparent_hugepages() else ' (transparent huge pages left on)'
    gc.collect()
    gc.freeze()
    if cpu is None and node.has_parameter('cpu'):
        cpu = int(node.get_parameter('cpu').value)
    if cpu is not None and cpu >= 0 and hasattr(os, 'sched_setaffinity'):
        try:
            if cpu < (os.cpu_count() or 1):
                os.sched_setaffinity(0, {cpu})
                notes = f', on CPU {cpu}' + notes
        except OSError as exc:
            node.get_logger().warning(f'CPU affinity {cpu} refused ({exc})')
    if priority <= 0 or not hasattr(os, 'sched_setscheduler'):
        return 'normal scheduling' + notes
    try:
        # rt_threads 'all': every thread, the DDS receive threads too (they deliver what the loop waits for:
        # the sample-to-command path); 'main': the loop's thread only
        every = every_thread if every_thread is not None else \
            node.has_parameter('rt_threads') and node.get_parameter('rt_threads').value == 'all'
        threads = [int(t) for t in os.listdir('/proc/self/task')] if every and os.path.isdir('/proc/self/task') \
            else [0]
        for tid in threads:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        return f'SCHED_FIFO priority {priority} ({len(threads)} threads){notes}'
    except (PermissionError, OSError) as exc:
        node.get_logger().warning(f'real-time priority {priority} refused ({exc}); normal scheduling')
        return 'normal scheduling (refused)' + notes


def enter_loop(node: Node, label: str) -> None:
    """Log and apply the loop's scheduling (parameter ``rt_priority``, default 0: normal), then
    :func:`announce_ready`; a node hosted in a container (:func:`run_nodes`) only logs: its process's
    scheduling was set once for all its nodes."""
    if getattr(node, 'hosted', False):
        node.get_logger().info(f'{label}: in the container\'s loop')
    else:
        node.get_logger().info(f'{label}: {enter_realtime(node, int(param_or(node, "rt_priority", 0)))}')
    announce_ready(node)


def spin_by_mode(node: Node) -> None:
    """``main``'s loop of a node with a lockstep and a realtime mode: its own timed loop, or the
    message-driven :func:`spin_forever`."""
    if node.mode == 'realtime':
        run_hosted(node)
    else:
        enter_loop(node, 'lockstep')
        spin_forever(node)
