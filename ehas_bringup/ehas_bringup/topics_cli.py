"""``ehas topics list|echo TOPIC|hz TOPIC``: what ``ros2 topic`` answers, on rclpy's graph API alone.

For machines without the ROS 2 command line (this project's environment has rclpy and the message
packages from PyPI, not ros2cli). The answers follow ros2cli 0.32.2 (Jazzy):

* ``list [-t] [-c] [--include-hidden-topics]``: the topic names, sorted, one per line (``-t``: with
  ``[type]``), after ``--spin-time`` seconds of discovery (default 2: without the daemon the first
  answers take 2-3 s here).
* ``echo TOPIC [--once] [--count N] [--timeout S] [--field a.b] [--no-arr] [--no-str] [-l N | -f]
  [--flow-style] [--no-lost-messages]``: each message as YAML followed by ``---``, with ros2's defaults
  (strings and arrays truncated after 128 elements with ``...``) and its QoS choice: reliable and/or
  transient local when every publisher offers it, so a latched topic's message arrives too.
* ``hz TOPIC [-w N] [--duration S]``: every second of messages ``average rate``, then min, max and
  standard deviation of the arrival intervals over the last N (default 10000) and the window size, in
  ros2's format. Messages are taken raw (not deserialised): it costs the rig as little as it can.

Our node is hidden (``_ehas_topics_<pid>``), without parameter services, like ros2cli's.
Nothing here imports rclpy before a verb runs (the CLI's start stays quick).
"""
from __future__ import annotations

import argparse
import importlib
import math
import os
import sys
import time
from collections import OrderedDict, deque
from typing import Any

__all__ = ['add_arguments', 'run', 'message_to_yaml', 'message_to_ordereddict', 'main']

DEFAULT_TRUNCATE_LENGTH = 128     # ros2 topic echo's
DEFAULT_WINDOW_SIZE = 10000       # ros2 topic hz's


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``topics`` verb's sub-commands (``ehas topics ...`` and ``python -m ehas_bringup.topics_cli``)."""
    sub = p.add_subparsers(dest='topics_verb', required=True, metavar='list|echo|hz')
    q = sub.add_parser('list', help='the topics of the graph (ros2 topic list)')
    q.add_argument('-t', '--show-types', action='store_true', help='add each topic\'s type')
    q.add_argument('-c', '--count-topics', action='store_true', help='print only the number of topics')
    q.add_argument('--include-hidden-topics', action='store_true')
    q.add_argument('--spin-time', type=float, default=2.0, help='seconds of discovery before answering (2)')
    q = sub.add_parser('echo', help='print the messages of a topic as YAML (ros2 topic echo)')
    q.add_argument('topic')
    q.add_argument('--once', action='store_true', help='print the first message, then exit')
    q.add_argument('--count', type=int, metavar='N', help='print N messages, then exit')
    q.add_argument('--timeout', type=float, metavar='S', help='exit after S seconds however many came')
    q.add_argument('--field', help="print one field of each message ('.' selects sub-fields)")
    q.add_argument('--full-length', '-f', action='store_true', help='do not truncate strings and arrays')
    q.add_argument('--truncate-length', '-l', type=int, default=DEFAULT_TRUNCATE_LENGTH,
                   help=f'truncate strings and arrays after this many elements ({DEFAULT_TRUNCATE_LENGTH})')
    q.add_argument('--no-arr', action='store_true', help="don't print array fields")
    q.add_argument('--no-str', action='store_true', help="don't print string fields")
    q.add_argument('--flow-style', action='store_true', help='YAML flow style')
    q.add_argument('--no-lost-messages', action='store_true', help="don't report lost messages")
    q.add_argument('--spin-time', type=float, default=5.0,
                   help='seconds to wait for the topic to appear in the graph (5)')
    q = sub.add_parser('hz', help='the rate of a topic (ros2 topic hz)')
    q.add_argument('topic')
    q.add_argument('--window', '-w', type=int, default=DEFAULT_WINDOW_SIZE,
                   help=f'intervals the statistics are taken over ({DEFAULT_WINDOW_SIZE})')
    q.add_argument('--duration', type=float, metavar='S', help='exit after S seconds (default: until Ctrl-C)')
    q.add_argument('--spin-time', type=float, default=5.0,
                   help='seconds to wait for the topic to appear in the graph (5)')


# --- messages as YAML (the conventions of rosidl_runtime_py.convert, ros2 topic echo's printer) ----------

def _type_name(t: Any) -> str:
    from rosidl_parser import definition as d
    if isinstance(t, d.BasicType):
        return t.typename
    if isinstance(t, d.AbstractString):
        return 'string'
    if isinstance(t, d.AbstractWString):
        return 'wstring'
    if isinstance(t, d.NamedType):
        return t.name
    if isinstance(t, d.NamespacedType):
        return '/'.join(t.namespaced_name())
    return 'unknown'


def _array_info(value: Any, t: Any) -> str:
    from rosidl_parser import definition as d
    name = _type_name(t.value_type)
    if isinstance(t, d.Array):
        return f'<array type: {name}[{t.size}]>'
    if isinstance(t, d.BoundedSequence):
        return f'<sequence type: {name}[{t.maximum_size}], length: {len(value)}>'
    if isinstance(t, d.UnboundedSequence):
        return f'<sequence type: {name}, length: {len(value)}>'
    return 'unknown'


def _convert(value: Any, field_type: Any = None, n: int | None = None, no_arr: bool = False,
             no_str: bool = False) -> Any:
    import array

    import numpy
    if isinstance(value, bytes):
        text = ''.join(chr(c) for c in (value[:n] if n is not None else value))
        return text + '...' if n is not None and len(value) > n else text
    if isinstance(value, str):
        if no_str:
            return f'<string length: <{len(value)}>>'
        return value[:n] + '...' if n is not None and len(value) > n else value
    if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
        kind = tuple if isinstance(value, tuple) else list
        if no_arr and field_type is not None:
            return _array_info(value, field_type)
        items = [_convert(v, None, n, no_arr, no_str) for v in (value[:n] if n is not None else value)]
        if n is not None and len(value) > n:
            items.append('...')
        return kind(items)
    if isinstance(value, dict):
        return type(value)((_convert(k), _convert(v, None, n, no_arr, no_str)) for k, v in value.items())
    if isinstance(value, numpy.number):
        return value.item()
    if isinstance(value, (bool, float, int)):
        return value
    return message_to_ordereddict(value, truncate_length=n, no_arr=no_arr, no_str=no_str)


def message_to_ordereddict(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                           no_str: bool = False) -> OrderedDict:
    """A ROS message as an OrderedDict of its fields (nested messages too), strings and arrays truncated."""
    out: OrderedDict = OrderedDict()
    for name, t in zip(msg.get_fields_and_field_types().keys(), msg.SLOT_TYPES):
        out[name] = _convert(getattr(msg, name, None), t, truncate_length, no_arr, no_str)
    return out


def _ordered_dumper() -> Any:
    import yaml

    class Dumper(yaml.SafeDumper):
        pass

    def mapping(dumper: Any, data: OrderedDict) -> Any:
        return yaml.nodes.MappingNode('tag:yaml.org,2002:map',
                                      [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()])
    Dumper.add_representer(OrderedDict, mapping)
    return Dumper


_DUMPER: list[Any] = []


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False, no_str: bool = False,
                    flow_style: bool = False) -> str:
    """A ROS message as YAML, the way ``ros2 topic echo`` prints it (block style, fields in order)."""
    import yaml
    if not _DUMPER:
        _DUMPER.append(_ordered_dumper())
    return yaml.dump(message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str),
                     Dumper=_DUMPER[0], allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style)


# --- the graph -----------------------------------------------------------------------------------------

def _is_hidden(name: str) -> bool:
    return any(part.startswith('_') for part in name.split('/') if part)


def message_class(type_name: str) -> Any:
    """'sensor_msgs/msg/JointState' -> the message class (BringupError-like ValueError when unknown)."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'not a message type: {type_name!r}')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'message type {type_name!r} is not installed ({exc})') from exc


class _Graph:
    """A hidden rclpy node to look at the graph with."""

    def __init__(self) -> None:
        import rclpy
        rclpy.init(args=[])
        self.rclpy = rclpy
        self.node = rclpy.create_node(f'_ehas_topics_{os.getpid()}', start_parameter_services=False)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=min(0.1, max(0.0, end - time.monotonic())))

    def topic_types(self, topic: str, wait: float) -> list[str]:
        """The types published (or subscribed) on ``topic``, waiting up to ``wait`` s for it to appear."""
        end = time.monotonic() + wait
        while True:
            types = dict(self.node.get_topic_names_and_types()).get(topic, [])
            if types or time.monotonic() >= end:
                return list(types)
            self.spin_for(0.1)

    def close(self) -> None:
        from ehas_plant.runtime.fastdds_teardown import release_listener
        release_listener(self.node)     # Fast DDS 2.14's teardown deadlock (docs/timing.md)
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def _qos_for(node: Any, topic: str, depth: int) -> Any:
    """ros2 topic echo's choice: the sensor-data profile, reliable / transient local where every publisher
    offers it."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy, qos_profile_sensor_data
    import copy
    qos = copy.copy(qos_profile_sensor_data)
    qos.depth = depth
    pubs = node.get_publishers_info_by_topic(topic)
    if pubs:
        qos.reliability = ReliabilityPolicy.RELIABLE if all(
            p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs) else ReliabilityPolicy.BEST_EFFORT
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL if all(
            p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs) else DurabilityPolicy.VOLATILE
    return qos


def _list(g: _Graph, args: argparse.Namespace) -> int:
    g.spin_for(args.spin_time)
    topics = sorted((n, t) for n, t in g.node.get_topic_names_and_types()
                    if args.include_hidden_topics or not _is_hidden(n))
    if args.count_topics:
        print(len(topics))
        return 0
    for name, types in topics:
        print(f'{name} [{", ".join(types)}]' if args.show_types else name)
    return 0


def _resolve(g: _Graph, topic: str, wait: float) -> Any:
    types = g.topic_types(topic, wait)
    if not types:
        sys.stderr.write(f'ehas topics: topic [{topic}] does not appear to be published yet '
                         f'(waited {wait:g} s; ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")})\n')
        return None
    if len(types) > 1:
        sys.stderr.write(f'ehas topics: topic [{topic}] has several types {types}; using {types[0]}\n')
    return message_class(types[0])


def _echo(g: _Graph, args: argparse.Namespace) -> int:
    from rclpy.event_handler import SubscriptionEventCallbacks
    cls = _resolve(g, args.topic, args.spin_time)
    if cls is None:
        return 1
    want = 1 if args.once else args.count
    n = None if args.full_length else args.truncate_length
    fields = [f for f in (args.field or '').split('.') if f]
    got = [0]

    def on_msg(msg: Any) -> None:
        if want is not None and got[0] >= want:
            return
        for f in fields:
            msg = getattr(msg, f)
        got[0] += 1
        if hasattr(msg, 'get_fields_and_field_types'):
            text = message_to_yaml(msg, truncate_length=n, no_arr=args.no_arr, no_str=args.no_str,
                                   flow_style=args.flow_style)
            sys.stdout.write(text + '---\n')
        else:
            sys.stdout.write(f'{msg}\n---\n')
        sys.stdout.flush()

    def on_lost(info: Any) -> None:
        sys.stdout.write(f'A message was lost!!!\n\ttotal count change:{info.total_count_change}\n'
                         f'\ttotal count: {info.total_count}\n---\n')

    events = None if args.no_lost_messages else SubscriptionEventCallbacks(message_lost=on_lost)
    g.node.create_subscription(cls, args.topic, on_msg, _qos_for(g.node, args.topic, 10), event_callbacks=events)
    end = time.monotonic() + args.timeout if args.timeout else None
    while g.rclpy.ok() and (want is None or got[0] < want) and (end is None or time.monotonic() < end):
        g.rclpy.spin_once(g.node, timeout_sec=0.1)
    return 0


class RateWindow:
    """Arrival intervals of the last ``window`` messages (ns), ros2 topic hz's statistics over them."""

    def __init__(self, window: int) -> None:
        self.times: deque[int] = deque(maxlen=window)
        self.last: int | None = None
        self.printed: int | None = None

    def add(self, t_ns: int) -> None:
        if self.last is not None and t_ns >= self.last:
            self.times.append(t_ns - self.last)
        self.last = t_ns

    def stats(self) -> tuple[float, float, float, float, int] | None:
        """(rate [Hz], min, max, std dev [s], window) or None before the second message."""
        if not self.times:
            return None
        n = len(self.times)
        mean = sum(self.times) / n
        std = math.sqrt(sum((x - mean) ** 2 for x in self.times) / n)
        return (1e9 / mean if mean > 0 else 0.0, min(self.times) * 1e-9, max(self.times) * 1e-9, std * 1e-9, n)

    def due(self) -> bool:
        """True once per second of messages (ros2's printing rule: the first report a second after the first
        interval)."""
        if not self.times or self.last is None:
            return False
        if self.printed is None:
            self.printed = self.last
            return False
        if self.last < self.printed + 1_000_000_000:
            return False
        self.printed = self.last
        return True


def format_rate(st: tuple[float, float, float, float, int]) -> str:
    rate, lo, hi, std, n = st
    return f'average rate: {rate:.3f}\n\tmin: {lo:.3f}s max: {hi:.3f}s std dev: {std:.5f}s window: {n}'


def _hz(g: _Graph, args: argparse.Namespace) -> int:
    from rclpy.qos import qos_profile_sensor_data
    cls = _resolve(g, args.topic, args.spin_time)
    if cls is None:
        return 1
    if args.window < 1:
        sys.stderr.write('ehas topics hz: --window must be at least 1\n')
        return 2
    rw = RateWindow(args.window)
    g.node.create_subscription(cls, args.topic, lambda _raw: rw.add(time.time_ns()), qos_profile_sensor_data,
                               raw=True)
    end = time.monotonic() + args.duration if args.duration else None
    while g.rclpy.ok() and (end is None or time.monotonic() < end):
        g.rclpy.spin_once(g.node, timeout_sec=0.1)
        if rw.due():
            sys.stdout.write(format_rate(rw.stats()) + '\n')
            sys.stdout.flush()
    return 0


def run(args: argparse.Namespace) -> int:
    """Run one ``topics`` sub-command; Ctrl-C ends it quietly (exit 0, like ros2)."""
    from rclpy.executors import ExternalShutdownException
    verbs = {'list': _list, 'echo': _echo, 'hz': _hz}
    g = _Graph()
    try:
        return verbs[args.topics_verb](g, args)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except ValueError as exc:
        sys.stderr.write(f'ehas topics: {exc}\n')
        return 2
    finally:
        g.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='ehas topics', description=__doc__.split('\n')[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
