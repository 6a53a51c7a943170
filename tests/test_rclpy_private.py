"""The private rclpy API the fast spin and the containers use (:mod:`ehas_plant.runtime.rclpy_private`; issue 9):
present in the pinned rclpy, and working on real nodes, so that a change of it fails here instead of only
slowing the rig (FastSpin would fall back to the executors)."""
from __future__ import annotations

import os
import time

import pytest

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')


@pytest.fixture()
def ctx(ros_context):
    return ros_context[0]


def test_every_private_part_is_there():
    from ehas_plant.runtime.rclpy_private import check
    assert check() == []


def test_the_wait_set_wakes_on_a_message_and_the_direct_take_returns_it_with_its_info(ctx):
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from ehas_plant.runtime.node_common import REALTIME_QOS
    from ehas_plant.runtime.rclpy_private import takes_message_info, wait_set_class
    from ehas_plant.runtime.spin import FastSpin
    node = Node('private_probe', context=ctx)
    plain = node.create_subscription(JointState, '/private/probe', lambda m: None, REALTIME_QOS, raw=True)
    with_info = node.create_subscription(JointState, '/private/probe', lambda m, i: None, REALTIME_QOS)
    assert (takes_message_info(plain), takes_message_info(with_info)) == (False, True)
    pub = node.create_publisher(JointState, '/private/probe', REALTIME_QOS)
    end = time.monotonic() + 10.0
    while time.monotonic() < end and pub.get_subscription_count() < 2:
        time.sleep(0.02)
    ws = wait_set_class()(1, 0, 0, 0, 0, 0, ctx.handle)
    ws.clear_entities()
    ws.add_subscription(plain.handle)
    t0 = time.monotonic()
    ws.wait(int(0.05 * 1e9))                                  # nothing queued: the timeout
    assert time.monotonic() - t0 >= 0.04
    assert plain.handle.take_message(JointState, True) is None
    data = serialize_message(JointState(name=['a/x'], position=[1.5]))
    pub.publish(data)
    ws.clear_entities()
    ws.add_subscription(plain.handle)
    ws.wait(int(5e9))
    taken = plain.handle.take_message(JointState, True)
    assert taken is not None and taken[0] == data
    assert taken[1]['received_timestamp'] > 0 and taken[1]['source_timestamp'] > 0
    typed = with_info.handle.take_message(JointState, False)
    assert typed is not None and list(typed[0].position) == [1.5]
    spinner = FastSpin(node)                                  # the fast spin uses the wait set, not executors
    assert spinner._wait_set is not None


def test_a_node_reads_the_lead_nodes_clock_after_sharing(ctx):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from ehas_plant.runtime.rclpy_private import share_clock_of
    sim = [Parameter('use_sim_time', value=True)]
    lead, other = (Node(f'private_clock_{i}', context=ctx, parameter_overrides=sim) for i in range(2))
    subs = len(list(other.subscriptions))
    assert share_clock_of(other, lead)
    assert other.get_clock() is lead.get_clock()
    assert len(list(other.subscriptions)) == subs - 1         # its /clock reader is gone
