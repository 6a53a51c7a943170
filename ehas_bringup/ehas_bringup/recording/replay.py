"""``ehas replay``: republish a recording on its own topics, and the open-loop check of a controller change.

Replay (:func:`replay`)
    Every message of the chosen topics is published again as the recorded
    serialised CDR bytes (``Publisher.publish(bytes)`` of rclpy 7.1 is a raw
    publish: nothing is deserialised or re-serialised), on a publisher per
    topic with the QoS the channel's ``offered_qos_profiles`` metadata records
    (rosbag2's convention; several differing offers: reliable if any offer was,
    transient local only if every offer was, the largest depth). The messages
    go out in log-time order (per topic: the order they were recorded in).

    Pacing: ``rate`` X > 0 publishes the message of log time L at wall time
    start + (L - L_0) / X on the steady clock (a late message goes out at once,
    none is skipped); ``rate`` 0 publishes as fast as the readers acknowledge:
    every publisher waits for all its readers' DDS acknowledgements after each
    window of half its history depth (a keep-last writer then never overwrites
    a sample a reader has not received; a reader whose *application* falls
    further behind than its own queue depth can still lose samples, as with
    any keep-last reader).

    ``/clock`` is always published (sim-time nodes and ``ros2 topic`` tools
    follow it): the recording's own ``/clock`` messages when it has them (a
    lockstep run's, one per tick, republished like every topic), else one
    ``rosgraph_msgs/Clock`` synthesised from the log times, before the first
    message whose log time is at least ``clock_period`` after the last one
    published (and at the end). ``topics`` selects the other topics.

    Before the first message the player waits until every publisher has at
    least ``wait_readers`` matched readers (``timeout`` s, else an error), so a
    recorder or a tool started beforehand misses nothing. At the end it waits
    (bounded) for every reader's acknowledgement. ``loops`` repeats the
    recording (None: until stopped; the clock jumps back at each restart, as
    with ``ros2 bag play --loop``). SIGINT, SIGTERM or SIGHUP end it cleanly.

Controller check (:func:`check_controller`, :func:`check_controller_offline`)
    The recorded demand (``/ehas/demand``) and measurements
    (``/ehas/measurements``) are fed into a fresh ``valve_controller`` node per
    valve, started like the bringup starts it (``ros2 run`` or the ament
    index's executable, a params file made from the recording's rig with the
    ``--set`` overrides, ``use_sim_time``, lockstep mode) in a private
    ``ROS_DOMAIN_ID`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. After
    the node's subscriptions (and its command publisher) have matched, each
    tick k gets the recorded ``/clock`` for t_k, then the demand and the
    measurement stamped t_k (reliable, transient-local, the recorded QoS); the
    node answers tick k once it has both. At most ``window`` ticks are
    outstanding (far below the topics' history depth of 1000), so nothing is
    lost or overwritten, and a node that stops answering is an error after
    ``stall_timeout`` s. Its commands are compared with the recorded
    ``/ehas/<valve>/command`` tick by tick: per valve the largest absolute
    difference of each channel (``voltage`` the headline figure). The offline
    variant feeds the same columns into
    :func:`ehas_control.laws.controllers.make_controller` directly, without ROS;
    both run the same controller code on the same float64 inputs, so they give
    the same figures.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import yaml
from ehas_plant.errors import RigError

__all__ = ['ReplayError', 'ReplayResult', 'qos_from_profiles', 'recording_topics', 'replay', 'recorded_columns',
           'check_controller', 'check_controller_offline', 'format_replay', 'format_check']

CLOCK_TOPIC = '/clock'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}


class ReplayError(RigError):
    """The recording cannot be replayed as asked (no such file or topic, no readers, a node that failed)."""


# --------------------------------------------------------------------------- the recording

def _mcap_path(path: str | os.PathLike) -> Path:
    from .mcap_reader import _path  
    from .mcap_writer import RecorderError
    try:
        return _path(path)
    except RecorderError as exc:
        raise ReplayError(str(exc)) from None


def recording_topics(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """{topic: {type, count, offered_qos_profiles}} of a recording (``mcap_reader.summary``)."""
    from .mcap_reader import summary
    return summary(_mcap_path(path))['topics']


def qos_from_profiles(profiles: Sequence[dict[str, Any]], default_depth: int = 1000):
    """An ``rclpy.qos.QoSProfile`` for republishing a topic recorded with these offered profiles.

    One profile (or several equal ones): that profile, where the graph told it: a recorder learns the offered
    profiles from DDS discovery, which carries no history or depth (rosbag2 stores ``history: unknown``,
    ``depth: 0``), so those become keep-last ``default_depth`` (the rig's writers keep 1000 in lockstep, 200 in
    realtime). Several differing: reliable if any was (a reliable
    writer serves best-effort readers too), transient local only if every one was, keep-last with the
    largest depth. None recorded: reliable, volatile, keep-last ``default_depth``."""
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy)

    def policy(enum: Any, name: Any, what: str, default: Any) -> Any:
        if str(name).lower() in ('unknown', 'system_default', 'best_available', ''):
            return default      # what the graph does not tell (DDS discovery carries no history or depth)
        try:
            return enum[str(name).upper()]
        except KeyError:
            raise ReplayError(f'recorded QoS {what} {name!r} is not one of '
                              f'{[m.name.lower() for m in enum]}') from None

    def duration(d: Any) -> Duration | None:
        if not isinstance(d, dict) or (d.get('sec'), d.get('nsec')) == (INFINITE_DURATION['sec'],
                                                                         INFINITE_DURATION['nsec']):
            return None
        return Duration(seconds=int(d.get('sec', 0)), nanoseconds=int(d.get('nsec', 0)))

    profiles = [p for p in profiles if isinstance(p, dict)]
    if not profiles:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=default_depth,
                          reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    if all(p == profiles[0] for p in profiles):
        p = profiles[0]
        history = policy(HistoryPolicy, p.get('history', ''), 'history', HistoryPolicy.KEEP_LAST)
        kwargs: dict[str, Any] = {
            'history': history,
            'depth': int(p.get('depth') or 0) or default_depth,
            'reliability': policy(ReliabilityPolicy, p.get('reliability', ''), 'reliability',
                                  ReliabilityPolicy.RELIABLE),
            'durability': policy(DurabilityPolicy, p.get('durability', ''), 'durability', DurabilityPolicy.VOLATILE),
            'liveliness': policy(LivelinessPolicy, p.get('liveliness', ''), 'liveliness', LivelinessPolicy.AUTOMATIC),
            'avoid_ros_namespace_conventions': bool(p.get('avoid_ros_namespace_conventions', False)),
        }
        for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            d = duration(p.get(key))
            if d is not None:
                kwargs[key] = d
        return QoSProfile(**kwargs)
    reliable = any(str(p.get('reliability', '')).lower() == 'reliable' for p in profiles)
    latched = all(str(p.get('durability', '')).lower() == 'transient_local' for p in profiles)
    depth = max(max(1, int(p.get('depth', 0) or 0)) for p in profiles)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _select_topics(available: dict[str, dict[str, Any]], topics: Iterable[str] | None, path: Path) -> list[str]:
    if topics is None:
        return list(available)
    chosen: list[str] = []
    for t in topics:
        name = t if t.startswith('/') else '/' + t
        if name not in available:
            raise ReplayError(f'topic {name} is not in {path} (its topics: {", ".join(available) or "none"})')
        if name not in chosen:
            chosen.append(name)
    return chosen


# --------------------------------------------------------------------------- stopping

class _Stop:
    """SIGINT/SIGTERM/SIGHUP only set a flag while a replay runs (main thread only; restored after)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.signal: str | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> '_Stop':
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum: int, _frame: object) -> None:
        self.signal = self.signal or signal.Signals(signum).name

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)

    def __bool__(self) -> bool:
        return self.signal is not None


def _sleep_until(deadline: float, stop: _Stop) -> None:
    while not stop:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        time.sleep(min(left, 0.05))


class _NullPublisher:
    """Stands in for a node's own ``/parameter_events`` publisher: publishes nothing."""

    def publish(self, _msg: Any) -> None:
        pass

    def destroy(self) -> None:
        pass


def _quiet_node(name: str, context: Any):
    """An rclpy node that publishes no parameter events of its own: a recorded ``/parameter_events`` then
    replays as recorded, not mixed with the player's (its ``use_sim_time``, ... at construction)."""
    from rclpy.node import Node

    class _QuietNode(Node):
        def __init__(self) -> None:
            self._ehas_constructing = True
            super().__init__(name, context=context)
            self._ehas_constructing = False

        def create_publisher(self, msg_type, topic, *args, **kwargs):
            if getattr(self, '_ehas_constructing', False) and topic == '/parameter_events':
                return _NullPublisher()
            return super().create_publisher(msg_type, topic, *args, **kwargs)

    return _QuietNode()


class _Ros:
    """One rclpy context and node of our own (its own domain if given), shut down on exit."""

    def __init__(self, name: str, domain_id: int | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.signals import SignalHandlerOptions
        self.context = Context()
        kwargs: dict[str, Any] = {'context': self.context, 'signal_handler_options': SignalHandlerOptions.NO}
        if domain_id is not None:
            kwargs['domain_id'] = int(domain_id)
        rclpy.init(args=[], **kwargs)
        from rclpy.executors import SingleThreadedExecutor
        self.node = _quiet_node(name, self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_once(self, timeout: float) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def close(self) -> None:
        from ehas_plant.runtime.fastdds_teardown import release_listener
        try:
            self.executor.remove_node(self.node)
            self.executor.shutdown(timeout_sec=0.0)
            release_listener(self.node)     # Fast DDS 2.14's teardown deadlock (docs/timing.md)
            self.node.destroy_node()
        finally:
            self.context.try_shutdown()


def _wait_matched(ros: _Ros, pubs: dict[str, Any], need: dict[str, int], timeout: float, stop: _Stop,
                  what: str, extra: Any = None) -> None:
    """Until each publisher has its readers (and ``extra()`` is None), or ReplayError naming the missing."""
    end = time.monotonic() + timeout
    while not stop:
        missing = {t: (pubs[t].get_subscription_count(), n) for t, n in need.items()
                   if pubs[t].get_subscription_count() < n}
        more = extra() if extra is not None else None
        if not missing and more is None:
            return
        if time.monotonic() > end:
            said = ', '.join(f'{t} has {have} of {n}' for t, (have, n) in missing.items())
            raise ReplayError(f'{what}: not matched within {timeout:g} s: {"; ".join(x for x in (said, more) if x)}')
        ros.spin_once(0.05)


# --------------------------------------------------------------------------- replay

@dataclass
class ReplayResult:
    path: str
    topics: dict[str, int]                 # messages published per topic (synthesised /clock included)
    clock: str                             # 'recorded' or 'synthesised'
    loops: int                             # complete passes
    rate: float
    wall_s: float
    stopped_by: str | None = None
    qos: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {'path': self.path, 'messages': sum(self.topics.values()), 'topics': dict(self.topics),
                'clock': self.clock, 'loops': self.loops, 'rate': self.rate, 'wall_s': round(self.wall_s, 3),
                'stopped_by': self.stopped_by, 'qos': self.qos}


def replay(path: str | os.PathLike, *, rate: float = 1.0, topics: Iterable[str] | None = None,
           loops: int | None = 1, wait_readers: int = 0, timeout: float = 30.0, clock_period: float = 1e-3,
           domain_id: int | None = None, progress: bool = False) -> ReplayResult:
    """Republish a recording (see the module docstring). ``loops`` None: until stopped."""
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    from .mcap_reader import get_message_class, read_raw_messages
    from .mcap_writer import RecorderError, qos_profile_to_dict

    p = _mcap_path(path)
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate >= 0):
        raise ReplayError(f'--rate {rate!r}: must be a number >= 0 (0: as fast as the readers take it)')
    if loops is not None and loops < 1:
        raise ReplayError(f'loops {loops!r}: must be >= 1 (or None: until stopped)')
    if wait_readers < 0:
        raise ReplayError(f'--wait-readers {wait_readers!r}: must be >= 0')
    available = recording_topics(p)
    chosen = _select_topics(available, topics, p)
    recorded_clock = CLOCK_TOPIC in available
    if recorded_clock and CLOCK_TOPIC not in chosen:
        chosen.append(CLOCK_TOPIC)
    if not any(available[t]['count'] for t in chosen):
        raise ReplayError(f'{p}: no messages on {", ".join(chosen)}')
    classes = {}
    for t in chosen:
        try:
            classes[t] = get_message_class(available[t]['type'])
        except RecorderError as exc:
            raise ReplayError(f'{t}: {exc}') from None
    tick_clock_ns = max(1, int(round(clock_period * 1e9)))

    with _Stop() as stop:
        ros = _Ros('replay', domain_id)
        try:
            pubs: dict[str, Any] = {}
            qos_used: dict[str, dict[str, Any]] = {}
            for t in chosen:
                qos = qos_from_profiles(available[t]['offered_qos_profiles'])
                pubs[t] = ros.node.create_publisher(classes[t], t, qos)
                qos_used[t] = qos_profile_to_dict(qos)
            if not recorded_clock:
                from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
                qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
                pubs[CLOCK_TOPIC] = ros.node.create_publisher(Clock, CLOCK_TOPIC, qos)
                qos_used[CLOCK_TOPIC] = qos_profile_to_dict(qos)
            windows = {t: (max(1, pub.qos_profile.depth // 2) if pub.qos_profile.history == HistoryPolicy.KEEP_LAST
                           else 100) for t, pub in pubs.items()}
            if wait_readers:
                _wait_matched(ros, pubs, {t: wait_readers for t in pubs}, timeout, stop, 'replay')
            if progress:
                sys.stderr.write(f'replay: {p} on {len(pubs)} topics, rate {rate:g}'
                                 f'{" (as fast as the readers take it)" if rate == 0 else ""}, /clock '
                                 f'{"recorded" if recorded_clock else "synthesised from the log times"}\n')
            counts = {t: 0 for t in pubs}
            pending = {t: 0 for t in pubs}
            started = time.monotonic()
            done = 0

            def publish(topic: str, data: bytes) -> None:
                pubs[topic].publish(data)
                counts[topic] += 1
                pending[topic] += 1
                if rate == 0 and pending[topic] >= windows[topic]:
                    pubs[topic].wait_for_all_acked(Duration(seconds=timeout))
                    pending[topic] = 0

            while not stop and (loops is None or done < loops):
                t0_wall = time.monotonic()
                t0_log = last_log = last_clock = None
                for raw in read_raw_messages(p, topics=chosen):
                    if stop:
                        break
                    if t0_log is None:
                        t0_log = raw.log_time_ns
                    if rate > 0:
                        _sleep_until(t0_wall + (raw.log_time_ns - t0_log) / 1e9 / rate, stop)
                        if stop:
                            break
                    if not recorded_clock and (last_clock is None or raw.log_time_ns >= last_clock + tick_clock_ns):
                        last_clock = raw.log_time_ns
                        publish(CLOCK_TOPIC, serialize_message(Clock(clock=_time_msg(last_clock))))
                    publish(raw.topic, raw.data if isinstance(raw.data, bytes) else bytes(raw.data))
                    last_log = raw.log_time_ns
                if stop:
                    break
                if not recorded_clock and last_log is not None and last_log != last_clock:
                    publish(CLOCK_TOPIC, serialize_message(Clock(clock=_time_msg(last_log))))
                done += 1
            # every reader acknowledged before we go (bounded): the tail is not lost at shutdown
            for pub in pubs.values():
                pub.wait_for_all_acked(Duration(seconds=min(timeout, 10.0)))
            wall = time.monotonic() - started
        finally:
            ros.close()
    return ReplayResult(str(p), counts, 'recorded' if recorded_clock else 'synthesised', done, float(rate), wall,
                        stop.signal, qos_used)


def _time_msg(ns: int):
    from builtin_interfaces.msg import Time
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def format_replay(res: ReplayResult) -> str:
    lines = [f'replayed {sum(res.topics.values())} messages of {res.path} in {res.wall_s:.2f} s '
             f'({res.loops} pass{"es" if res.loops != 1 else ""}, rate {res.rate:g}, /clock {res.clock})'
             + (f'; stopped by {res.stopped_by}' if res.stopped_by else '')]
    lines += [f'  {t}: {n}' for t, n in res.topics.items()]
    return '\n'.join(lines)


# --------------------------------------------------------------------------- the controller check

@dataclass
class RecordedColumns:
    """Per tick of a recording: the stamps, the demand and measurement messages (raw), and per valve the
    demand tuple, the measured position and the recorded command channels."""

    stamps: list[int]                                    # t_k [ns], ticks that have both demand and measurement
    demand_raw: dict[int, bytes]
    meas_raw: dict[int, bytes]
    clock_raw: dict[int, bytes]
    demand: dict[str, dict[int, tuple[float, float, float, float]]]
    y: dict[str, dict[int, float]]
    command: dict[str, dict[int, list[float]]]
    command_channels: dict[str, list[str]]


def recorded_columns(path: str | os.PathLike, rig) -> RecordedColumns:
    """Read the demand, measurements, /clock and commands of a recording, checked against the rig's channels."""
    from ehas_plant.runtime.topics import (TOPIC_DEMAND, TOPIC_MEASUREMENTS, command_channels, command_topic,
                                           demand_channels, measurement_channels)
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from .mcap_reader import read_raw_messages

    from .mcap_reader import run_info

    p = _mcap_path(path)
    mode = (run_info(p) or {}).get('mode')
    if mode == 'realtime':
        raise ReplayError(f'{p} is a realtime recording: there each controller answered a measurement with the '
                          f'newest demand it had, a pairing the recording does not keep; the controller check '
                          f'needs a lockstep recording (./ehas run --mode lockstep)')
    names = [a.name for a in rig.actuators]
    available = recording_topics(p)
    cmd_topics = {command_topic(n): n for n in names}
    missing = [t for t in (TOPIC_DEMAND, TOPIC_MEASUREMENTS, *cmd_topics) if not available.get(t, {}).get('count')]
    if missing:
        raise ReplayError(f'{p}: no messages on {", ".join(missing)}: cannot check a controller against it')
    ch_meas, ch_dem = measurement_channels(names), demand_channels(names)
    demand_raw: dict[int, bytes] = {}
    meas_raw: dict[int, bytes] = {}
    clock_raw: dict[int, bytes] = {}
    demand = {n: {} for n in names}
    y = {n: {} for n in names}
    command = {n: {} for n in names}
    wanted = [TOPIC_DEMAND, TOPIC_MEASUREMENTS, *cmd_topics] + ([CLOCK_TOPIC] if CLOCK_TOPIC in available else [])
    for raw in read_raw_messages(p, topics=wanted):
        data = raw.data if isinstance(raw.data, bytes) else bytes(raw.data)
        if raw.topic == CLOCK_TOPIC:
            c = deserialize_message(data, Clock).clock
            clock_raw.setdefault(int(c.sec) * 1_000_000_000 + int(c.nanosec), data)
            continue
        msg = deserialize_message(data, JointState)
        k = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        expected = ch_dem if raw.topic == TOPIC_DEMAND else ch_meas if raw.topic == TOPIC_MEASUREMENTS else \
            command_channels(cmd_topics[raw.topic])
        if list(msg.name) != expected or len(msg.position) != len(expected):
            raise ReplayError(f'{p}: {raw.topic} at t = {k / 1e9:.6f} s has channels {list(msg.name)} '
                              f'({len(msg.position)} values); the rig expects {expected}')
        v = list(msg.position)
        if raw.topic == TOPIC_DEMAND:
            demand_raw[k] = data
            for i, n in enumerate(names):
                demand[n][k] = (v[4 * i], v[4 * i + 1], v[4 * i + 2], v[4 * i + 3])
        elif raw.topic == TOPIC_MEASUREMENTS:
            meas_raw[k] = data
            for i, n in enumerate(names):
                y[n][k] = v[i]
        else:
            command[cmd_topics[raw.topic]][k] = v
    stamps = sorted(set(demand_raw) & set(meas_raw))
    if not stamps:
        raise ReplayError(f'{p}: no tick has both a demand and a measurement')
    unpaired = [n for n in names if not set(command[n]) <= set(stamps)]
    if unpaired:
        raise ReplayError(f'{p}: commands of {unpaired} answer samples without a demand and a measurement of '
                          f'the same stamp (not a lockstep recording?): the controller check cannot pair them')
    return RecordedColumns(stamps, demand_raw, meas_raw, clock_raw, demand, y, command,
                           {n: command_channels(n) for n in names})


def _compare(cols: RecordedColumns, valve: str, got: dict[int, list[float]]) -> dict[str, Any]:
    """Largest |new - recorded| per command channel over the ticks both have."""
    rec = cols.command[valve]
    ticks = sorted(set(rec) & set(got))
    fields = [c.split('/', 1)[1] for c in cols.command_channels[valve]]
    diff = {f: 0.0 for f in fields}
    worst_tick = None
    for k in ticks:
        for j, f in enumerate(fields):
            d = abs(got[k][j] - rec[k][j])
            if not d <= diff[f]:     # NaN counts as a difference
                diff[f] = d if not math.isnan(d) else math.inf
                if f == 'voltage':
                    worst_tick = k
    return {'ticks_compared': len(ticks), 'ticks_recorded': len(rec), 'max_abs_diff_v': diff['voltage'],
            'worst_time_s': None if worst_tick is None else worst_tick / 1e9, 'max_abs_diff': diff}


def _check_rig(path: str | os.PathLike, overrides: dict[str, Any] | None):
    from ..analysis.run import _rig_of_run  
    from ..analysis.run import AnalysisError
    p = _mcap_path(path)
    try:
        rig = _rig_of_run(p)
    except AnalysisError as exc:
        raise ReplayError(str(exc)) from None
    return p, rig.with_overrides(overrides or {})


def check_controller_offline(path: str | os.PathLike, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The controller check without ROS: the recorded columns into ``make_controller``'s controller per valve."""
    from ehas_control.laws.controllers import make_controller

    p, rig = _check_rig(path, overrides)
    cols = recorded_columns(p, rig)
    valves = {}
    for act in rig.actuators:
        ctl = make_controller(rig.controller_for(act), rig.controller_model(act), rig.timing.tick)
        got: dict[int, list[float]] = {}
        n_fields = len(cols.command_channels[act.name])
        for k in cols.stamps:
            try:
                got[k] = [float(v) for v in ctl.update(cols.demand[act.name][k], cols.y[act.name][k])]
            except RigError:          # a NaN input: the node commands 0 V (controller_node._answer)
                got[k] = [0.0] * n_fields
        valves[act.name] = _compare(cols, act.name, got)
    return _check_result(p, rig, overrides, 'offline', valves)


def _check_result(p: Path, rig, overrides, how: str, valves: dict[str, Any]) -> dict[str, Any]:
    return {'path': str(p), 'how': how, 'controller': rig.controller.type,
            'gains': {'kp': rig.controller.gains.kp, 'ki': rig.controller.gains.ki, 'kd': rig.controller.gains.kd},
            'overrides': dict(overrides or {}), 'valves': valves,
            'max_abs_diff_v': max(v['max_abs_diff_v'] for v in valves.values())}


def _write_node_params(path: Path, raw: dict[str, Any], per_node: dict[str, dict[str, Any]]) -> None:
    """A params file as the bringup writes it (``bringup._write_params``): one section per node with the rig
    as ``rig.*`` and the node's own values, no ``/**`` (so a ``-p`` after the file wins)."""
    import copy

    from ehas_plant.rig.schema import unflatten
    from ehas_plant.runtime.topics import rig_to_parameters
    rig = unflatten(rig_to_parameters(raw))
    doc = {f'/{name}': {'ros__parameters': {**copy.deepcopy(rig), **params}} for name, params in per_node.items()}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))   # deep copies: no YAML aliases (rcl refuses them)


def _child_setup() -> None:
    """The node's own process group, and SIGTERM to it when we die (Linux), as the bringup does."""
    os.setsid()
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _stop_processes(procs: dict[str, subprocess.Popen]) -> None:
    for sig, wait in ((signal.SIGINT, 5.0), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        alive = [p for p in procs.values() if p.poll() is None]
        if not alive:
            return
        for proc in alive:
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + wait
        while time.monotonic() < end and any(p.poll() is None for p in alive):
            time.sleep(0.02)


def check_controller(path: str | os.PathLike, overrides: dict[str, Any] | None = None, *, window: int = 50,
                     timeout: float = 120.0, stall_timeout: float = 30.0, progress: bool = False,
                     keep_logs: bool = False) -> dict[str, Any]:
    """The recorded demand and measurements replayed, lockstep, into a fresh valve_controller node per valve."""
    from ehas_plant.runtime.topics import TOPIC_DEMAND, TOPIC_MEASUREMENTS, command_topic
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from ..bringup import effective_raw, find_executable, private_domain_id

    if window < 1:
        raise ReplayError(f'window {window!r}: must be >= 1')
    p, rig = _check_rig(path, overrides)
    cols = recorded_columns(p, rig)
    available = recording_topics(p)
    raw = effective_raw(rig)
    names = [a.name for a in rig.actuators]
    node_names = {n: 'valve_controller' if len(names) == 1 else f'valve_controller_{n}' for n in names}
    domain = private_domain_id()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    work = Path(tempfile.mkdtemp(prefix='ehas-check-controller-'))
    params = work / 'params.yaml'
    _write_node_params(params, raw, {nm: {'mode': 'lockstep', 'actuator': n} for n, nm in node_names.items()})
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, Any] = {}
    ok = False
    got: dict[str, dict[int, list[float]]] = {n: {} for n in names}
    with _Stop() as stop:
        try:
            for n, nm in node_names.items():
                cmd = find_executable('ehas_control', 'valve_controller') + [
                    '--ros-args', '--params-file', str(params), '-p', 'use_sim_time:=true', '-r', f'__node:={nm}']
                logs[nm] = open(work / f'{nm}.log', 'wb')
                procs[nm] = subprocess.Popen(cmd, stdout=logs[nm], stderr=subprocess.STDOUT, env=env,
                                             preexec_fn=_child_setup, cwd=work)
            if progress:
                sys.stderr.write(f'check-controller: {len(procs)} valve_controller node(s) started '
                                 f'(ROS_DOMAIN_ID={domain}, {rig.controller.type}, kp {rig.controller.gains.kp:g}, '
                                 f'ki {rig.controller.gains.ki:g}); {len(cols.stamps)} ticks to replay; logs in {work}\n')
            ros = _Ros('replay_check_controller', domain)
            try:
                def dead() -> str | None:
                    gone = [f'{nm} exited with code {pr.returncode} (log {work / (nm + ".log")}):\n'
                            + _tail(work / f'{nm}.log') for nm, pr in procs.items() if pr.poll() is not None]
                    return '; '.join(gone) or None

                pubs = {
                    CLOCK_TOPIC: ros.node.create_publisher(Clock, CLOCK_TOPIC, qos_from_profiles(
                        available.get(CLOCK_TOPIC, {}).get('offered_qos_profiles', []))),
                    TOPIC_DEMAND: ros.node.create_publisher(JointState, TOPIC_DEMAND, qos_from_profiles(
                        available[TOPIC_DEMAND]['offered_qos_profiles'])),
                    TOPIC_MEASUREMENTS: ros.node.create_publisher(JointState, TOPIC_MEASUREMENTS, qos_from_profiles(
                        available[TOPIC_MEASUREMENTS]['offered_qos_profiles'])),
                }
                for t, pub in pubs.items():
                    q = pub.qos_profile
                    if q.reliability != ReliabilityPolicy.RELIABLE or (q.history == HistoryPolicy.KEEP_LAST
                                                                       and q.depth < 2 * window + 2):
                        raise ReplayError(f'{t}: recorded QoS {q.reliability.name.lower()}, depth {q.depth}: a '
                                          f'lockstep replay needs reliable with depth >= {2 * window + 2}')
                sub_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                     reliability=ReliabilityPolicy.RELIABLE,
                                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

                def on_command(valve: str):
                    def cb(msg: JointState) -> None:
                        k = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
                        got[valve][k] = list(msg.position)
                    return cb
                subs = {n: ros.node.create_subscription(JointState, command_topic(n), on_command(n), sub_qos)
                        for n in names}

                def not_ready() -> str | None:
                    gone = dead()
                    if gone:
                        raise ReplayError(f'check-controller: {gone}')
                    lacking = [command_topic(n) for n in subs
                               if ros.node.count_publishers(command_topic(n)) < 1]
                    return f'no publisher yet on {", ".join(lacking)}' if lacking else None

                _wait_matched(ros, pubs, {t: len(names) for t in pubs}, timeout, stop, 'check-controller',
                              extra=not_ready)
                # lockstep: at most `window` ticks outstanding; tick k answered once every valve sent t_k
                sent = answered = 0
                n = len(cols.stamps)
                last_progress = time.monotonic()
                while answered < n and not stop:
                    while sent < n and sent - answered < window:
                        k = cols.stamps[sent]
                        clock = cols.clock_raw.get(k)
                        pubs[CLOCK_TOPIC].publish(clock if clock is not None
                                                  else serialize_message(Clock(clock=_time_msg(k))))
                        pubs[TOPIC_DEMAND].publish(cols.demand_raw[k])
                        pubs[TOPIC_MEASUREMENTS].publish(cols.meas_raw[k])
                        sent += 1
                    ros.spin_once(0.05)
                    before = answered
                    while answered < sent and all(cols.stamps[answered] in got[v] for v in names):
                        answered += 1
                    now = time.monotonic()
                    if answered > before:
                        last_progress = now
                    elif now - last_progress > stall_timeout:
                        gone = dead()
                        k = cols.stamps[answered]
                        raise ReplayError(f'check-controller: tick {k / 1e9:.6f} s not answered by '
                                          f'{[node_names[v] for v in names if k not in got[v]]} within '
                                          f'{stall_timeout:g} s' + (f'; {gone}' if gone else f' (logs in {work})'))
                    if progress and answered and answered % 1000 == 0 and answered > before:
                        sys.stderr.write(f'check-controller: {answered}/{n} ticks\r')
                if progress:
                    sys.stderr.write(f'check-controller: {answered}/{n} ticks answered\n')
                if stop:
                    sys.stderr.write(f'check-controller: stopped by {stop.signal} after {answered} of {n} ticks\n')
                    raise KeyboardInterrupt   # the CLI's 'interrupted', exit 130; the node is stopped below
            finally:
                ros.close()
            ok = True
        except KeyboardInterrupt:
            ok = True            # stopped on request: nothing to look into in the logs
            raise
        finally:
            _stop_processes(procs)
            for f in logs.values():
                f.close()
            if ok and not keep_logs:
                for f in work.iterdir():
                    f.unlink()
                work.rmdir()
    valves = {n: _compare(cols, n, got[n]) for n in names}
    out = _check_result(p, rig, overrides, 'ros', valves)
    out['ros_domain_id'] = domain
    out['nodes'] = {n: node_names[n] for n in names}
    out['node_exit_codes'] = {nm: pr.returncode for nm, pr in procs.items()}
    return out


def _tail(path: Path, lines: int = 8) -> str:
    try:
        return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])
    except OSError:
        return ''


def format_check(res: dict[str, Any]) -> str:
    lines = [f"check-controller ({res['how']}) of {res['path']}: {res['controller']} kp {res['gains']['kp']:g} "
             f"ki {res['gains']['ki']:g} kd {res['gains']['kd']:g}"
             + (f"; overrides {res['overrides']}" if res['overrides'] else '')]
    for n, v in res['valves'].items():
        others = ', '.join(f'{f} {d:.4g}' for f, d in v['max_abs_diff'].items() if f != 'voltage')
        where = f" at t = {v['worst_time_s']:.3f} s" if v['worst_time_s'] is not None else ''
        lines.append(f"  {n}: max |command - recorded| {v['max_abs_diff_v']:.6g} V{where} over "
                     f"{v['ticks_compared']} of {v['ticks_recorded']} recorded ticks ({others})")
    return '\n'.join(lines)
