"""The take loop and hosting of the ehas nodes: :class:`FastSpin` takes every subscription's messages directly
(shared inputs, in-process routes), :class:`Host` runs one or several nodes' loops in one thread on its deadlines."""
from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.node import Node

from .loop_gc import slack_collector
from .stop import running

__all__ = ['wait_until', 'FastSpin', 'spin_forever', 'Deadlines', 'Host', 'TICK', 'FLUSH', 'run_hosted']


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

#: [s] the longest a node with nothing to do blocks in its wait set before it looks at the stop flag again: a
#: stop signal's Python handler runs only once the wait returns, so this bounds how late a node begins its end
#: (at 0.1 s the end of a lockstep run's nodes came 65-90 ms after their SIGINT; docs/timing.md, "Session 19").
#: A node with no messages at all then wakes 50 times a second instead of 10: 2.0 % of a core against 1.0 %
#: here, its services included (a node of a running rig is woken by its messages anyway)
STOP_POLL_S = 0.02

#: yielded by a node's loop (:meth:`RigNode.loop`): wait for the next period deadline; the loop is resumed
#: after it (and a pass over every subscription) with True, or False when the deadline was already missed
TICK = object()
#: yielded by a node's loop: deliver what the nodes of this process published to each other, then resume
#: (alone in its process: nothing to deliver, resumed at once)
FLUSH = object()


#: environment variable: a container's loop logs each period whose work took longer than this many ms (0: off)
SLOW_PERIOD_ENV = 'EHAS_SLOW_PERIOD_MS'


def _faults_and_switches() -> tuple[int, ...]:
    """The process's (minor, major) page faults and (voluntary, involuntary) context switches so far."""
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_minflt, r.ru_majflt, r.ru_nvcsw, r.ru_nivcsw


class SlowPeriods:
    """A diagnostic trace of :class:`Host`'s periods (``EHAS_SLOW_PERIOD_MS`` = threshold in ms, unset: off):
    each period whose work (from the deadline's wake-up to the end of its steps and services) exceeded the
    threshold, with the four nodes that took most of it and the process's page faults and context switches in
    it, and each garbage collection over 0.2 ms. Read with
    :meth:`lines` after the run (the container logs them). It found the quadruped plant's 5 ms stall every
    1024 ticks (the twelve sensor banks' noise refills in one tick; docs/timing.md)."""

    def __init__(self, threshold_ms: float) -> None:
        import gc
        self.threshold_ns = threshold_ms * 1e6
        self.periods: list[tuple[int, int, int, list[tuple[int, str]]]] = []
        self.collections: list[tuple[int, int, int]] = []
        self._gc_start = 0
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict) -> None:
        now = time.perf_counter_ns()
        if phase == 'start':
            self._gc_start = now
        elif now - self._gc_start > 200_000:
            self.collections.append((self._gc_start, now - self._gc_start, int(info['generation'])))

    def begin(self, host: 'Host') -> tuple[list[int], int, tuple[int, ...]]:
        return host.node_ns(), host.spinner.service_ns, _faults_and_switches()

    def end(self, host: 'Host', woke_ns: int, before: tuple[list[int], int, tuple[int, ...]]) -> None:
        took = time.perf_counter_ns() - woke_ns
        if took > self.threshold_ns:
            per = sorted(((now - then, n.get_name()) for n, now, then
                          in zip(host.nodes, host.node_ns(), before[0])), reverse=True)[:4]
            counts = tuple(a - b for a, b in zip(_faults_and_switches(), before[2]))
            self.periods.append((woke_ns, took, host.spinner.service_ns - before[1], per, counts))

    def lines(self, started_ns: int) -> list[str]:
        """The trace as log lines (times from ``started_ns``); stops the collection watch."""
        import gc
        gc.callbacks[:] = [c for c in gc.callbacks if getattr(c, '__self__', None) is not self]
        out = [f'slow period at {(t - started_ns) / 1e9:.3f} s: {took / 1e6:.2f} ms (services {svc / 1e6:.2f}); '
               + ', '.join(f'{name} {ns / 1e6:.2f}' for ns, name in per)
               + '; page faults {} minor, {} major; context switches {} voluntary, {} involuntary'.format(*counts)
               for t, took, svc, per, counts in self.periods]
        out += [f'garbage collection (generation {gen}) at {(t - started_ns) / 1e9:.3f} s: {took / 1e6:.2f} ms'
                for t, took, gen in self.collections]
        return out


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
        self.slow: SlowPeriods | None = None    # the EHAS_SLOW_PERIOD_MS trace of the last run, if asked for
        self.collector: Any = None              # the last run's SlackCollector (None: EHAS_LOOP_GC=auto)

    def run(self, period: float | None = None) -> None:
        tasks: list[tuple[int, Any]] = []
        try:
            self._run(tasks, period)
        finally:
            if self.collector is not None:
                self.collector.release()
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
        threshold = float(os.environ.get(SLOW_PERIOD_ENV, '0') or 0)
        self.slow = trace = SlowPeriods(threshold) if threshold > 0 else None
        self.collector = collector = slack_collector()   # garbage collection in the periods' slack (loop_gc)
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
                sp.spin_once(STOP_POLL_S)
            return
        while running():
            ticking = [(t, g) for t, g in tasks if state[t] is TICK]
            polls = [(t, g) for t, g in tasks if state[t] is not TICK]
            if ticking:
                if deadlines is None:
                    deadlines = Deadlines(period)
                    if collector is not None:
                        collector.start()
                t0 = time.perf_counter_ns()
                ok = deadlines.wait()
                woke = time.perf_counter_ns()
                self.wait_ns += woke - t0
                self.periods += 1
                self.missed += not ok
                before = trace.begin(self) if trace is not None else None
                sp.spin_once(0.0, serve=False)
                for t, g in ticking:
                    if not step(t, g, ok):
                        return
                    sp.flush()
                # services and timers (~0.3 ms an executor call) in the period's slack, so that they do not
                # push the next tick past its deadline; without slack for SERVICE_OVERDUE_S, anyway
                if sp.serve_due() and (deadlines.slack() > SERVICE_SLACK_S or sp.serve_overdue()):
                    sp.serve()
                if trace is not None:
                    trace.end(self, woke, before)
                if collector is not None:
                    collector.after_period(deadlines.slack())
                if not running():
                    return
            else:
                deadlines = None           # no loop ticking: the next TICK starts a fresh schedule
                if collector is not None:
                    collector.release()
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

    def node_ns(self) -> list[int]:
        """Each hosted node's time so far [ns]: its callbacks (taken messages, flushed deliveries) and its loop."""
        return [a + b for a, b in zip(self.spinner.busy_ns, self.step_ns)]

    def profile(self) -> str:
        """Where the loop's time went since :meth:`run` started (perf_counter_ns counters), one line."""
        sp = self.spinner
        wall = max(1, time.perf_counter_ns() - self.started_ns)
        node_ns = self.node_ns()
        per = [f'{n.get_name()} {1e-6 * t:.1f}' for n, t in zip(self.nodes, node_ns)]
        used = sum(node_ns)
        return (f'loop time over {1e-9 * wall:.2f} s [ms]: ' + ', '.join(per)
                + f'; empty takes {1e-6 * sp.empty_take_ns:.1f} ({sp.empty_takes}, '
                f'{sp.empty_take_ns / max(1, sp.empty_takes) / 1e3:.2f} us each); executors (services) '
                f'{1e-6 * sp.service_ns:.1f}; waiting {1e-6 * self.wait_ns:.1f}; the rest '
                f'{1e-6 * (wall - used - sp.empty_take_ns - sp.service_ns - self.wait_ns):.1f}; '
                f'{self.periods} periods, {self.missed} missed'
                + (f'; {self.collector.collections} young collections in the slack ({self.collector.overdue} '
                   f'without)' if self.collector is not None else '; automatic garbage collection'))

    def close(self) -> None:
        self.spinner.close()


def run_hosted(node: Node) -> None:
    """``main``'s loop of a node alone in its process: its ``loop()`` through a one-node :class:`Host`."""
    host = Host([node])
    try:
        host.run()
        if host.slow is not None:           # the EHAS_SLOW_PERIOD_MS trace, as a container logs it
            for line in host.slow.lines(host.started_ns):
                node.get_logger().info(line)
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
            if spinner.spin_once(STOP_POLL_S) and pause > 0.0:
                time.sleep(pause)
    finally:
        spinner.close()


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


def wait_until(predicate: Callable[[], bool], node: Node, timeout: float, period: float = 0.02) -> bool:
    """Spin ``node`` until ``predicate()`` or ``timeout`` seconds (wall) pass."""
    end = time.monotonic() + timeout
    while running() and time.monotonic() < end:
        if predicate():
            return True
        rclpy.spin_once(node, timeout_sec=period)
    return predicate()
