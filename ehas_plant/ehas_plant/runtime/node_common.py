"""Shared shell code of the ehas nodes (imports rclpy; the core modules never import this).

* Topic names, QoS profiles and the *named-channel* message convention: every
  rig topic is a ``sensor_msgs/JointState`` whose ``name[i]`` labels a channel
  (``<actuator>/<quantity>``) and ``position[i]`` carries its value in SI units;
  ``header.stamp`` is the tick's time t_k = k * tick (see README, Topics).
* Rig parameters: the rig description travels as ROS parameters (dotted names,
  from ``--params-file``); :func:`rig_from_node` rebuilds and validates it, so a
  bad or missing value stops the node naming the parameter.
* :class:`RigNode`, the base of the rig's nodes, its :class:`ChannelPublisher`, ``/ehas/ready`` and /diagnostics.

The stop flag is in :mod:`.stop`, the take loop and hosting in :mod:`.spin`, a process's main in :mod:`.process`.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from .channel_codec import ChannelCodec
from .spin import _HOSTED_INPUTS, SharedInput
from .stop import running, safe_publish
from ..errors import ConfigError, RigError
from ..rig.description import Rig, rig_from_dict
from .topics import *  
from .topics import parameters_to_raw

__all__ = ['LOCKSTEP_QOS', 'REALTIME_QOS', 'stamp_of', 'ns_of', 'channels_msg', 'channel_values',
           'rig_from_node', 'tick_of', 'SampleTicks', 'param_or', 'node_mode', 'diagnostic_array', 'RigNode',
           'READY_QOS', 'announce_ready', 'ChannelPublisher', 'received_ns', 'DEFER_DUPLICATE_CHECK', 'check_twins']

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


class SampleTicks:
    """Tick index k (t_k = k * tick, the simulator's k) of a sample's stamp [ns], in either mode.

    Lockstep stamps are t_k themselves. Realtime stamps are wall-clock times, and there tick 0 is the rig's
    first measurement, the sample the motion planner's demand starts with and the plant's own tick 0: k is
    the nearest whole number of ticks since the first stamp this reader saw (its first call)."""

    __slots__ = ('tick_ns', 'wall_clock', 'origin_ns')

    def __init__(self, mode: str, tick_ns: int) -> None:
        self.tick_ns = tick_ns
        self.wall_clock = mode != 'lockstep'
        self.origin_ns: int | None = None       # realtime: the first stamp seen

    def of(self, stamp_ns: int) -> int:
        if not self.wall_clock:
            return stamp_ns // self.tick_ns
        if self.origin_ns is None:
            self.origin_ns = stamp_ns
        return max(0, (stamp_ns - self.origin_ns + self.tick_ns // 2) // self.tick_ns)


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


#: set by :func:`ehas_plant.runtime.process.run_node` while it builds its node: the duplicate-name check then
#: runs after the whole construction (:func:`check_twins`), its window counted from the node's creation, so that
#: the subclass's own start (the plant's kernels, the controller's tables) overlaps the discovery it waits for.
#: Nothing a rig node builds publishes before it is served.
DEFER_DUPLICATE_CHECK = [False]


def check_twins(nodes: Sequence[Any], since: float | None = None) -> None:
    """The duplicate-name check of built rig nodes (one process's), for the longest ``duplicate_check_window``
    they ask, counted from ``since`` (default: the earliest node's ``discovery_since``); nodes without the
    parameter (the recorder) ask none."""
    from .node_parameters import refuse_duplicate_names
    window = max((float(w) for w in (param_or(n, 'duplicate_check_window', None) for n in nodes)
                  if w is not None), default=0.0)
    if since is None:
        since = min((n.discovery_since for n in nodes if hasattr(n, 'discovery_since')), default=None)
    refuse_duplicate_names(nodes, window, running, since=since)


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
        self.discovery_since = time.monotonic()   # the process's participant discovers from here on at the latest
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
        if check_duplicate and not DEFER_DUPLICATE_CHECK[0]:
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
    by a :class:`~ehas_plant.runtime.channel_codec.ChannelCodec` (rclpy's publisher sends ``bytes`` as they are), or as
    a ``sensor_msgs/JointState`` object with ``typed`` (the baseline). ``publisher``: the rclpy publisher."""

    def __init__(self, node: Node, topic: str, channels: Sequence[str], qos: Any, typed: bool = False) -> None:
        self.publisher = node.create_publisher(JointState, topic, qos)
        self.codec = ChannelCodec(channels, topic)
        self.typed = typed

    def publish(self, values: Sequence[float], stamp_ns: int) -> bool:
        if self.typed:
            return safe_publish(self.publisher, channels_msg(self.codec.names, values, stamp_ns))
        return safe_publish(self.publisher, self.codec.encode(stamp_ns, values))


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
