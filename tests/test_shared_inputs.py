"""A container's shared inputs (issue 9): a named-channel topic that several hosted nodes read as serialized
CDR has one DDS reader in the process; :class:`~ehas_plant.runtime.spin.FastSpin` takes each message once and
hands the same bytes (and the message info, to a callback that takes it) to every reader's callback in node
order, each node's time counted to it; a node may join later (the hosted recorder); outside a container
nothing is shared."""
from __future__ import annotations

import os
import struct
import time

import pytest

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')


@pytest.fixture()
def ros(ros_context):
    return ros_context[0]


def _nodes(ctx, n):
    from rclpy.node import Node
    from ehas_plant.runtime.node_common import REALTIME_QOS
    out = []
    for i in range(n):
        node = Node(f'shared_probe_{i}', context=ctx)
        node.raw, node.qos = True, REALTIME_QOS
        out.append(node)
    return out


def _subscribe(node, topic, callback):
    from ehas_plant.runtime.node_common import RigNode
    return RigNode.channel_subscription(node, topic, callback)


def _spin_until(spinner, cond, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        spinner.spin_once(0.05)
    return cond()


def test_one_reader_per_topic_in_a_container_and_every_callback_served(ros):
    from sensor_msgs.msg import JointState
    from ehas_plant.runtime import spin
    from ehas_plant.runtime.channel_codec import shared_codec
    from ehas_plant.runtime.node_common import REALTIME_QOS
    from ehas_plant.runtime.spin import FastSpin
    spin._HOSTED_INPUTS[:] = [{}]
    try:
        a, b, c, src = _nodes(ros, 4)
        got = {'a': [], 'b': [], 'c': []}
        codec = shared_codec(['x/y'], '/shared/probe')
        sub_a = _subscribe(a, '/shared/probe', lambda m: got['a'].append(codec.decode(m)))
        sub_b = _subscribe(b, '/shared/probe', lambda m: got['b'].append(codec.decode(m)))
        sub_c = _subscribe(c, '/shared/probe', lambda m, info: got['c'].append(info['received_timestamp']))
    finally:
        spin._HOSTED_INPUTS.clear()
    assert sub_a is sub_b is sub_c
    assert len(list(b.subscriptions)) == len(list(c.subscriptions)) == 0 and len(list(a.subscriptions)) == 1
    pub = src.create_publisher(JointState, '/shared/probe', REALTIME_QOS)
    spinner = FastSpin([a, b, c, src])
    spinner.refresh()
    assert _spin_until(spinner, lambda: pub.get_subscription_count() == 1)   # the container's one reader
    late = []                                                                # a reader that joins later
    assert spin.join_shared_input(src, '/shared/probe', lambda m, info: late.append(m)) is None
    spin._HOSTED_INPUTS[:] = [{'/shared/probe': sub_a.callback.__self__}]
    try:
        assert spin.join_shared_input(src, '/shared/probe', lambda m, info: late.append(m)) is sub_a
    finally:
        spin._HOSTED_INPUTS.clear()
    for k in range(5):
        pub.publish(codec.encode(k * 1000, [float(k)]))
    assert _spin_until(spinner, lambda: len(got['a']) == 5 and len(got['c']) == 5 and len(late) == 5)
    assert got['a'] == got['b'] == [(k * 1000, (float(k),)) for k in range(5)]
    assert all(t > 0 for t in got['c'])           # the info-taking reader gets each message's info
    # each message counted to both readers (a node's executor, serving its services, may take one too)
    assert spinner.taken[0] == spinner.taken[1] >= 1 and spinner.busy_ns[1] > 0


def test_nothing_is_shared_outside_a_container(ros):
    from ehas_plant.runtime import spin
    assert not spin._HOSTED_INPUTS
    a, b = _nodes(ros, 2)
    sub_a = _subscribe(a, '/shared/alone', lambda m: None)
    sub_b = _subscribe(b, '/shared/alone', lambda m: None)
    assert sub_a is not sub_b and len(list(b.subscriptions)) == 1


def test_decode_keeps_its_newest_result_for_the_same_bytes_only():
    from ehas_plant.runtime.channel_codec import ChannelCodec, shared_codec
    codec = shared_codec(['a/y', 'b/y'], '/t')
    assert shared_codec(('a/y', 'b/y'), '/t') is codec and ChannelCodec(['a/y', 'b/y'], '/t') is not codec
    one = codec.encode(5, [1.0, 2.0])
    assert codec.decode(one) == (5, (1.0, 2.0))
    assert codec.decode(one) is codec.decode(one)
    two = codec.encode(6, [3.0, 4.0])
    assert codec.decode(two) == (6, (3.0, 4.0))
    mutable = bytearray(two)
    assert codec.decode(mutable) == (6, (3.0, 4.0))
    mutable[-16:-8] = struct.pack('<d', 9.0)    # b/y, in place (the values, then two empty sequences)
    assert codec.decode(mutable) == (6, (3.0, 9.0))


def test_context_ok_follows_the_default_context_through_init_and_shutdown():
    """stop.context_ok (the loops' and publishes' cheap rclpy.ok): the same answer as rclpy.ok()."""
    import rclpy
    from ehas_plant.runtime.stop import context_ok, running
    from run_processes import fresh_domain
    assert context_ok() is rclpy.ok()
    if rclpy.ok():
        pytest.skip('another test of this process holds the default context')
    for _ in range(2):
        rclpy.init(domain_id=fresh_domain())
        assert context_ok() and context_ok() and running()
        rclpy.try_shutdown()
        assert not context_ok() and not running() and not rclpy.ok()


def test_one_clock_reader_drives_every_hosted_nodes_ros_clock(ros):
    """process.share_clock: with use_sim_time, the first node's time source drives the others' clocks."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from ehas_plant.runtime.process import share_clock
    from ehas_plant.runtime.spin import FastSpin
    sim = [Parameter('use_sim_time', value=True)]
    a, b, c = (Node(f'clock_probe_{i}', context=ros, parameter_overrides=sim) for i in range(3))
    plain = Node('clock_probe_wall', context=ros)
    before = [len(list(n.subscriptions)) for n in (a, b, c)]
    assert share_clock([a, b, c, plain]) == 2
    assert [len(list(n.subscriptions)) for n in (a, b, c)] == [before[0], before[1] - 1, before[2] - 1]
    pub = plain.create_publisher(Clock, '/clock', 10)
    spinner = FastSpin([a, b, c, plain])
    spinner.refresh()
    assert _spin_until(spinner, lambda: pub.get_subscription_count() == 1)
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = 12, 345
    pub.publish(msg)
    want = 12 * 10**9 + 345
    assert _spin_until(spinner, lambda: all(n.get_clock().now().nanoseconds == want for n in (a, b, c)))
    assert plain.get_clock().now().nanoseconds != want
