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
           'rig_from_node', 'run_node', 'safe_publish', 'tick_of', 'wait_until']

# Lockstep: nothing may be lost, so reliable, keep-last deep enough for one tick's burst.
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# Realtime: the newest sample wins, like the cRIO's registers.
REALTIME_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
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
    rclpy.init(args=args if args is not None else sys.argv)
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


def wait_until(predicate: Callable[[], bool], node: Node, timeout: float, period: float = 0.02) -> bool:
    """Spin ``node`` until ``predicate()`` or ``timeout`` seconds (wall) pass."""
    end = time.monotonic() + timeout
    while rclpy.ok() and time.monotonic() < end:
        if predicate():
            return True
        rclpy.spin_once(node, timeout_sec=period)
    return predicate()
