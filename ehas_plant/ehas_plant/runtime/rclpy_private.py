"""The private parts of rclpy (7.1.6, Jazzy) that the fast spin and the containers use, in one place (issue 9).

Public rclpy serves a node through its executors, which cost ~0.14-0.3 ms a call here (docs/timing.md); the
rig's loops instead take each subscription's queue directly and block on one reused wait set. That needs:

* :func:`wait_set_class`: ``rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet`` (the C
  extension's wait set: ``WaitSet(n_subscriptions, 0, 0, 0, 0, 0, context.handle)``, ``clear_entities()``,
  ``add_subscription(handle)``, ``wait(timeout_ns)``);
* ``Subscription.handle.take_message(msg_type, raw)`` -> ``(message, info dict)`` or None, called without
  the handle's context manager (the subscriptions are destroyed in the same thread);
* :func:`takes_message_info`: ``Subscription._callback_type`` against ``Subscription.CallbackType``;
* :func:`ros_time_active`, :func:`share_clock_of`: ``Node._time_source`` (``detach_node()``,
  ``ros_time_is_active``) and ``Node._clock``.

Without them :class:`~ehas_plant.runtime.spin.FastSpin` falls back to the executors (slower, same messages).
:func:`check` says what is missing; ``tests/test_rclpy_private.py`` calls it and exercises each on real
nodes, so a change of rclpy's private API fails the suite loudly instead of only slowing the rig.
"""
from __future__ import annotations

from typing import Any

__all__ = ['wait_set_class', 'takes_message_info', 'ros_time_active', 'share_clock_of', 'check']


def wait_set_class() -> Any:
    """rclpy's C wait set class, or None where this rclpy has none."""
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation
    except ImportError:  # pragma: no cover - another rclpy
        return None
    return getattr(rclpy_implementation, 'WaitSet', None)


def takes_message_info(subscription: Any) -> bool:
    """True when the subscription's callback takes (message, message info)."""
    from rclpy.subscription import Subscription
    kinds = getattr(Subscription, 'CallbackType', None)
    return kinds is not None and getattr(subscription, '_callback_type', None) is kinds.WithMessageInfo


def ros_time_active(node: Any) -> bool:
    """True when the node's ROS clock follows /clock (``use_sim_time``), read from its time source."""
    return bool(getattr(getattr(node, '_time_source', None), 'ros_time_is_active', False))


def share_clock_of(node: Any, lead: Any) -> bool:
    """``node`` stops reading /clock itself and reads ``lead``'s ROS clock object (with ``use_sim_time``);
    False (nothing changed) where either lacks rclpy's time source or clock attribute."""
    source = getattr(node, '_time_source', None)
    if source is None or not hasattr(node, '_clock') or not hasattr(source, 'detach_node'):
        return False
    source.detach_node()                 # destroys its /clock subscription
    node._clock = lead.get_clock()
    return True


def check() -> list[str]:
    """What of the above this rclpy lacks (an empty list: all there)."""
    from rclpy.node import Node
    from rclpy.subscription import Subscription
    from rclpy.time_source import TimeSource
    missing = []
    ws = wait_set_class()
    if ws is None:
        missing.append('rclpy_implementation.WaitSet')
    else:
        missing += [f'WaitSet.{m}' for m in ('clear_entities', 'add_subscription', 'wait') if not hasattr(ws, m)]
    if not hasattr(getattr(Subscription, 'CallbackType', None), 'WithMessageInfo'):
        missing.append('Subscription.CallbackType.WithMessageInfo')
    missing += [f'TimeSource.{m}' for m in ('detach_node', 'attach_clock', 'ros_time_is_active')
                if not hasattr(TimeSource, m)]
    if not hasattr(Node, 'get_clock'):
        missing.append('Node.get_clock')
    return missing
