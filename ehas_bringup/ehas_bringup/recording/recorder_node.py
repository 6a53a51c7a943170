"""``recorder``: record ROS 2 topics, raw (no deserialisation), into one rosbag2-compatible MCAP file.

Parameters
----------
``output`` (string, required)
    The ``.mcap`` file (``.mcap`` appended if missing). An existing file is an
    error unless ``overwrite`` is true.
``topics`` (string array, optional)
    Topics to record. Omitted or empty: every topic under ``/ehas`` plus
    ``/clock`` and ``/diagnostics``, discovered by polling the graph every
    ``discovery_period`` seconds (steady clock) until the node stops. A topic
    is subscribed at the first poll that sees it with at least one publisher
    (its type comes from the graph), so messages published before that poll
    (at most ``discovery_period`` plus DDS discovery) are not recorded.
``qos_depth`` (int, default 1000)
    Keep-last depth of every subscription.
``compression`` ('none' | 'zstd' | 'lz4', default 'none'), ``chunk_size``
(bytes, default 65536), ``flush_interval`` (s, default 0.5),
``discovery_period`` (s, default 0.5), ``overwrite`` (bool, default false),
``rig_description`` (string, default ''): the run's resolved rig YAML (the
bringup passes it). When given, the recorder (a) attaches it to the MCAP as
``rig_description.yaml``, (b) writes it as the first message of the latched
topic ``/ehas/rig_description`` (std_msgs/String; reliable, keep-last 1,
transient local, like ``/robot_description``) and flushes that chunk at once,
and (c) publishes it on the graph with that QoS, so ``ros2 topic echo
/ehas/rig_description`` shows it during the run. It does not subscribe to its
own publication; without the parameter, a ``/ehas/rig_description`` another
node publishes is recorded like any topic (transient local when offered).
``run_info`` (string, default ''): a YAML mapping of the run information
(software version, command line; the bringup passes its own); empty: the
recorder's own (:func:`ehas_bringup.recording.mcap_writer.run_info` of its command
line). Always attached as ``run_info.yaml``; version and command line also go
into the rosbag2 metadata's ``custom_data``.
``bag_metadata`` (bool, default true): at close, write the rosbag2
``metadata.yaml`` beside the file (the folder is then a rosbag2 bag).
``rt_priority`` (int 0-99, default 0, read-only): SCHED_FIFO priority of every
thread of the recorder, its DDS receive threads included (0: the normal
scheduler; root only). In a realtime run the bringup gives it the second
place, below the plant and above the controllers, the io_module and the planner,
so that nothing recorded is lost: with the loops at real-time priority and the
recorder on the normal scheduler or below them, a machine that could not hold
the loops starved the recorder for seconds and its reader queues overflowed
(docs/timing.md, "Recorder starvation", "The plant on top").
``rt_threads`` ('all' | 'main', default 'all', read-only): which threads get it.
``drain`` (int, default 64): after a message, take up to this many more
already queued on the same subscription in the same callback (0: one
message per executor wake-up). rclpy's executor costs far more per wake-up
than a take: at 6 topics x 3 kHz (18k messages/s) on this 2-core machine the
recorder lost about half the messages without draining and none with it.
``batch_period`` (s, default 0.005, read-only): on the system clock (no
``use_sim_time``), after a pass that took messages the recorder sleeps this
long before the next, so one wake-up takes a batch of every topic (at 6
topics x 1 kHz about 30 messages) instead of one message: a wake-up (the
wait) costs far more than a take and a write (docs/timing.md, "Serialized
CDR on the rig topics, a batching recorder"). The reader queues
(``qos_depth``) hold the batch; 0: take each message as it comes. With
``use_sim_time`` it is not used (a log time is then the /clock time at the
take, which batching would smear).

Times. The log time of a message (MCAP ``log_time``, rosbag2's
``recv_timestamp``), in integer ns: on the system clock, the DDS reception
time of the sample (``received_timestamp`` of its message info, system
clock; the time the callback ran where the middleware gives none), so a
batch's messages keep their own arrival times; with ``use_sim_time``,
``self.get_clock().now()`` taken in the subscription callback: the
simulation time from ``/clock`` (0 until the first ``/clock`` arrives);
hosted in a container that serves ``/clock`` to its time sources before the
recorder (the recorder is its last node), the same time is read from the
recorder's own ``/clock`` messages instead (a clock read per message, ~6 us,
was a tenth of a twelve-valve lockstep tick).
Within a batch the messages are written topic by topic, so log times in
the file are not in write order; readers order them by the chunk indexes.
The publish time (MCAP ``publish_time``, rosbag2's ``send_timestamp``) is
the DDS source timestamp of the sample (publisher's system clock), as
rosbag2 Jazzy records it.

QoS. Each subscription is keep-last(``qos_depth``), volatile, and reliable
unless some publisher of the topic offers only best effort (then best effort,
as rosbag2 adapts, else it would receive nothing). A reliable keep-last
reader loses a sample only if more than ``qos_depth`` samples of one topic
queue up while the recorder is busy (the publisher's own history depth must
cover such a backlog too). The channel's ``offered_qos_profiles``
are the publishers' profiles seen at subscription time.

Diagnostics: a ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` once a
second, status name ``recorder``, with the messages written in total and per
topic (level ERROR after a write error).

Stopping: SIGINT or SIGTERM (rclpy's handlers shut the context down, spin
raises ExternalShutdownException) or KeyboardInterrupt: the writer is closed,
so the file is complete and indexed. If the process is killed outright, the
file still holds every complete chunk (see :mod:`ehas_bringup.recording.mcap_writer`), the
attachments and the rig description; ``ehas repair`` rebuilds its summary, index and
``metadata.yaml`` (:mod:`ehas_bringup.recording.mcap_repair`).
"""
from __future__ import annotations

import struct
import sys
import threading

import yaml

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from ehas_plant.errors import ConfigError
from ehas_plant.runtime.node_common import received_ns
from ehas_plant.runtime.process import enter_realtime, run_node
from ehas_plant.runtime.spin import join_shared_input, spin_forever

from .mcap_reader import get_message_class
from .mcap_writer import (RIG_DESCRIPTION_ATTACHMENT, RIG_DESCRIPTION_TOPIC, RIG_DESCRIPTION_TYPE,
                          RUN_INFO_ATTACHMENT, YAML_MEDIA_TYPE, RecorderError, Rosbag2McapWriter,
                          dump_qos_profiles, rig_description_qos, run_info)

__all__ = ['RecorderNode', 'main', 'DEFAULT_NAMESPACE', 'ALWAYS_RECORDED']

DEFAULT_NAMESPACE = '/ehas'
ALWAYS_RECORDED = ('/clock', '/diagnostics')


class RecorderNode(Node):
    """The ``recorder`` node; see the module docstring for parameters and behaviour."""

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        output = self.declare_parameter('output', '', ParameterDescriptor(
            description='MCAP file to write (required)')).value
        self.declare_parameter('topics', Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            description='topics to record; empty: /ehas/**, /clock, /diagnostics'))
        depth = self.declare_parameter('qos_depth', 1000).value
        compression = self.declare_parameter('compression', 'none').value
        chunk_size = self.declare_parameter('chunk_size', 64 * 1024).value
        flush_interval = self.declare_parameter('flush_interval', 0.5).value
        discovery_period = self.declare_parameter('discovery_period', 0.5).value
        overwrite = self.declare_parameter('overwrite', False).value
        self._drain = int(self.declare_parameter('drain', 64).value)
        self.batch_period = self.declare_parameter('batch_period', 0.005, ParameterDescriptor(
            description='system clock: sleep after a pass that took messages, so a wake-up takes a batch '
                        '(s; 0: each as it comes; not with use_sim_time)', read_only=True, dynamic_typing=True)).value
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self.rt_priority = int(self.declare_parameter('rt_priority', 0, ParameterDescriptor(
            description='SCHED_FIFO priority of every recorder thread (0: normal scheduler; root only)',
            read_only=True, integer_range=[IntegerRange(from_value=0, to_value=99, step=1)])).value)
        self.declare_parameter('rt_threads', 'all', ParameterDescriptor(
            description="threads given rt_priority: every thread (all, the DDS receive threads too) or main",
            read_only=True))
        rig_text = self.declare_parameter('rig_description', '', ParameterDescriptor(
            description='resolved rig YAML: attached, written first on /ehas/rig_description and published '
                        'latched (empty: none)', read_only=True)).value
        info_text = self.declare_parameter('run_info', '', ParameterDescriptor(
            description='YAML mapping: software version, command line (empty: the recorder\'s own)',
            read_only=True)).value
        bag_metadata = bool(self.declare_parameter('bag_metadata', True, ParameterDescriptor(
            description='write the rosbag2 metadata.yaml beside the file at close', read_only=True)).value)

        if not output:
            raise ConfigError('recorder.output: required parameter is missing (e.g. -p output:=/tmp/run.mcap)')
        if not isinstance(depth, int) or depth < 1:
            raise ConfigError(f'recorder.qos_depth: must be an integer >= 1, got {depth!r}')
        if compression not in ('none', 'zstd', 'lz4'):
            raise ConfigError(f"recorder.compression: must be 'none', 'zstd' or 'lz4', got {compression!r}")
        if not float(flush_interval) > 0:
            raise ConfigError(f'recorder.flush_interval: must be > 0, got {flush_interval!r}')
        if not int(chunk_size) > 0:
            raise ConfigError(f'recorder.chunk_size: must be > 0, got {chunk_size!r}')
        if self.get_parameter('rt_threads').value not in ('all', 'main'):
            raise ConfigError(f"recorder.rt_threads: must be 'all' or 'main', "
                              f"got {self.get_parameter('rt_threads').value!r}")
        if self._drain < 0:
            raise ConfigError(f'recorder.drain: must be >= 0, got {self._drain!r}')
        if isinstance(self.batch_period, bool) or not isinstance(self.batch_period, (int, float)) \
                or not 0.0 <= self.batch_period <= 0.1:
            raise ConfigError(f'recorder.batch_period: must be within 0-0.1 s, got {self.batch_period!r}')
        self.batch_period = float(self.batch_period)
        if not float(discovery_period) > 0:
            raise ConfigError(f'recorder.discovery_period: must be > 0, got {discovery_period!r}')
        try:
            topics = self.get_parameter('topics').value or []
        except ParameterUninitializedException:  # declared with a type only and not given
            topics = []
        self._explicit = {t if t.startswith('/') else '/' + t for t in topics if t}
        self._depth = depth
        if rig_text:
            try:
                parsed = yaml.safe_load(rig_text)
            except yaml.YAMLError as exc:
                raise ConfigError(f'recorder.rig_description: not YAML: {exc}') from exc
            if not isinstance(parsed, dict):
                raise ConfigError(f'recorder.rig_description: must be a YAML mapping (a rig description), '
                                  f'got {type(parsed).__name__}')
        if info_text:
            try:
                info = yaml.safe_load(info_text)
            except yaml.YAMLError as exc:
                raise ConfigError(f'recorder.run_info: not YAML: {exc}') from exc
            if not isinstance(info, dict):
                raise ConfigError(f'recorder.run_info: must be a YAML mapping, got {type(info).__name__}')
        else:
            info = run_info()
        custom = {f'ehas_{k}': str(info[k]) for k in ('version', 'commit', 'command_line') if info.get(k)}
        try:
            self._writer = Rosbag2McapWriter(output, compression=None if compression == 'none' else compression,
                                             chunk_size=int(chunk_size), flush_interval_s=float(flush_interval),
                                             overwrite=bool(overwrite), custom_data=custom,
                                             bag_metadata_file=bag_metadata)
        except RecorderError as exc:
            raise ConfigError(f'recorder.output: {exc}') from exc
        self._description_pub = None
        try:
            self._write_run_description(rig_text, info)
        except RecorderError as exc:
            self._writer.close()
            raise ConfigError(f'recorder.output: {exc}') from exc
        self._lock = threading.Lock()
        self.hosted = False      # run_nodes: served by a container's loop with other nodes (rig_container)
        #: hosted with use_sim_time: the newest /clock time this recorder recorded (its log times), else None
        self._sim_now: int | None = None
        self._closed = False
        self._subscriptions_by_topic: dict[str, object] = {}
        self._skipped: set[str] = set()
        self._write_errors = 0
        self._last_error = ''

        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # Timers on the steady clock: with use_sim_time a ROS-time timer would not fire before /clock moves.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(float(discovery_period), self._discover, clock=steady)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self._flush_timer = self.create_timer(max(0.05, float(flush_interval) / 2), self._writer.flush_if_due,
                                              clock=steady)
        mode = f'topics {sorted(self._explicit)}' if self._explicit else \
            f'every topic under {DEFAULT_NAMESPACE} plus {", ".join(ALWAYS_RECORDED)}'
        self.get_logger().info(f'recording {mode} to {self._writer.path}')
        self._discover()

    # -- the run's description
    def _write_run_description(self, rig_text: str, info: dict) -> None:
        """Attachments (run info, rig YAML), then the rig YAML as the first message of the latched topic
        (flushed at once, so a killed recording keeps it), then the same message published latched."""
        self._writer.add_attachment(RUN_INFO_ATTACHMENT, yaml.safe_dump(info, sort_keys=False), YAML_MEDIA_TYPE)
        if not rig_text:
            return
        self._writer.add_attachment(RIG_DESCRIPTION_ATTACHMENT, rig_text, YAML_MEDIA_TYPE)
        qos = rig_description_qos()
        self._writer.add_topic(RIG_DESCRIPTION_TOPIC, RIG_DESCRIPTION_TYPE, qos_profiles_yaml=dump_qos_profiles([qos]))
        msg = String(data=rig_text)
        now_ns = self.get_clock().now().nanoseconds
        self._writer.write(RIG_DESCRIPTION_TOPIC, serialize_message(msg), now_ns)
        self._writer.flush()
        self._description_pub = self.create_publisher(String, RIG_DESCRIPTION_TOPIC, QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=qos['depth'], reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._description_pub.publish(msg)

    # -- discovery and subscriptions
    def _wanted(self, topic: str) -> bool:
        if topic == RIG_DESCRIPTION_TOPIC and self._description_pub is not None:
            return False  # written directly, not recorded back from our own publisher
        if self._explicit:
            return topic in self._explicit
        return topic in ALWAYS_RECORDED or topic == DEFAULT_NAMESPACE or topic.startswith(DEFAULT_NAMESPACE + '/')

    def _discover(self) -> None:
        if self._closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subscriptions_by_topic or topic in self._skipped or not self._wanted(topic):
                continue
            if len(types) != 1:
                self.get_logger().warning(f'{topic} has several types {types}; recording it as {types[0]}')
            self._subscribe(topic, types[0])
        if self._explicit and self._explicit <= set(self._subscriptions_by_topic) | self._skipped | (
                {RIG_DESCRIPTION_TOPIC} if self._description_pub is not None else set()):
            self._discovery_timer.cancel()

    def _subscribe(self, topic: str, type_name: str) -> None:
        publishers = self.get_publishers_info_by_topic(topic)
        if not publishers:  # wait for a publisher: its offered QoS decides reliability (next poll)
            return
        try:
            msg_class = get_message_class(type_name)
        except RecorderError as exc:
            self.get_logger().error(f'not recording {topic}: {exc}')
            self._skipped.add(topic)
            return
        offered = [info.qos_profile for info in publishers]
        best_effort = any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered)
        # like rosbag2: ask transient-local when every publisher offers it (then nothing published before
        # the match is missed), else volatile
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self._depth,
                         reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        if best_effort:
            self.get_logger().warning(f'{topic}: a publisher offers best effort only; subscribing best effort')
        try:
            self._writer.add_topic(topic, type_name, qos_profiles_yaml=dump_qos_profiles(offered))
        except RecorderError as exc:
            self.get_logger().error(f'not recording {topic}: {exc}')
            self._skipped.add(topic)
            return

        # in a container (composed-all): the hosted rig nodes' one reader of the topic, if they made one
        shared = join_shared_input(self, topic, lambda data, info: self._on_message(topic, data, info), msg_class,
                                   qos)
        if shared is not None:
            self._subscriptions_by_topic[topic] = shared
            self.get_logger().info(f'recording {topic} [{type_name}] (the container\'s shared reader)')
            return

        subscription = None

        def callback(data: bytes, info: dict) -> None:
            self._on_message(topic, data, info)
            # Drain what else is queued on this subscription now: one executor wake-up (the expensive
            # part in rclpy) then records a backlog instead of one message. Bounded, so other topics,
            # timers and the shutdown guard condition are not starved.
            if not self._drain or self.hosted:   # in a container its loop takes every queue in turn
                return
            try:
                handle = subscription.handle
                with handle:
                    for _ in range(self._drain):
                        taken = handle.take_message(msg_class, True)
                        if taken is None:
                            break
                        self._on_message(topic, taken[0], taken[1])
            except (AttributeError, TypeError) as exc:  # rclpy internals changed: fall back to one per wake-up
                self.get_logger().warning(f'draining disabled ({exc!r})')
                self._drain = 0

        subscription = self.create_subscription(msg_class, topic, callback, qos, raw=True)
        self._subscriptions_by_topic[topic] = subscription
        self.get_logger().info(f'recording {topic} [{type_name}]')

    def _on_message(self, topic: str, data: bytes, info: dict) -> None:
        if self._closed:
            return
        if self._sim_time:
            if topic == '/clock' and self.hosted:
                self._sim_now = clock_message_ns(data)
            now_ns = self.get_clock().now().nanoseconds if self._sim_now is None else self._sim_now
        else:
            received = received_ns(info)
            now_ns = received if received > 0 else self.get_clock().now().nanoseconds
        source = info.get('source_timestamp') if info else None
        try:
            self._writer.write(topic, data, now_ns, source if source and source > 0 else now_ns)
        except RecorderError as exc:
            if self._closed:
                return
            self._write_errors += 1
            if self._write_errors == 1 or self._write_errors % 1000 == 0:
                self.get_logger().error(f'write error #{self._write_errors}: {exc}')
            self._last_error = str(exc)

    # -- diagnostics
    def _publish_diagnostics(self) -> None:
        if self._closed:
            return
        counts = self._writer.topic_counts()
        status = DiagnosticStatus(name='recorder', hardware_id=str(self._writer.path))
        if self._write_errors:
            status.level = DiagnosticStatus.ERROR
            status.message = f'{self._write_errors} write errors; last: {self._last_error}'
        else:
            status.level = DiagnosticStatus.OK
            status.message = f'{sum(counts.values())} messages on {len(counts)} topics'
        status.values = [KeyValue(key='messages', value=str(sum(counts.values()))),
                         KeyValue(key='bytes_written', value=str(self._writer.bytes_written)),
                         KeyValue(key='write_errors', value=str(self._write_errors))]
        status.values += [KeyValue(key=topic, value=str(n)) for topic, n in sorted(counts.items())]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    # -- shutdown
    @property
    def writer(self) -> Rosbag2McapWriter:
        return self._writer

    def _drain_all(self) -> int:
        """Write every message still queued on the subscriptions (at stop, so nothing received is lost)."""
        n = 0
        for topic, sub in list(self._subscriptions_by_topic.items()):
            try:
                with sub.handle:
                    while True:
                        taken = sub.handle.take_message(sub.msg_type, True)
                        if taken is None:
                            break
                        self._on_message(topic, taken[0], taken[1])
                        n += 1
            except Exception as exc:  # noqa: BLE001 - the context may already be gone; keep closing
                self.get_logger().warning(f'drain of {topic} stopped: {exc!r}')
        return n

    def close(self) -> None:
        """Stop recording and finish the file (idempotent): first drain what is queued, then close."""
        if not self._closed and self.context.ok():
            self._drain_all()
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for timer in (self._discovery_timer, self._diag_timer, self._flush_timer):
            timer.cancel()
        self._writer.close()
        counts = self._writer.topic_counts()
        text = f'wrote {sum(counts.values())} messages on {len(counts)} topics to {self._writer.path}'
        if self._writer.bag_metadata_path is not None:
            text += f' (rosbag2 metadata {self._writer.bag_metadata_path})'
        elif self._writer.bag_metadata_note:
            text += f'; no metadata.yaml: {self._writer.bag_metadata_note}'
        if self.context.ok():
            self.get_logger().info(text)
        else:  # after SIGINT the context is shut down: the logger could not reach /rosout
            print(f'[recorder] {text}', file=sys.stderr, flush=True)

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def clock_message_ns(data: bytes) -> int:
    """The time [ns] of a serialized ``rosgraph_msgs/Clock`` (CDR: the 4-byte encapsulation header, then
    ``int32 sec``, ``uint32 nanosec`` in its byte order)."""
    sec, nanosec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def main(args=None, started=None) -> int:
    """Entry point ``recorder``: SIGINT/SIGTERM close the file (``node.close``) before exit (``started``: the
    process's participant made first, :mod:`ehas_plant.runtime.launch`).

    A take-all loop over the subscriptions (rclpy's executor costs ~0.3 ms per
    wake-up here); the discovery, flush and diagnostics timers are served every 20 ms.
    """
    return run_node(RecorderNode, args, spin=_spin, started=started)


def _spin(node: RecorderNode) -> None:
    """The recorder's loop: its real-time priority first (every thread, after its subscriptions' DDS
    readers exist), then the take-all loop."""
    if node.rt_priority:
        node.get_logger().info(f'recorder: {enter_realtime(node, node.rt_priority)}')
    spin_forever(node, service_period=0.02, pause=0.0 if node._sim_time else node.batch_period)


if __name__ == '__main__':
    raise SystemExit(main())
