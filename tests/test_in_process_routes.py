"""A container's in-process routes (issue 9, :class:`~ehas_plant.runtime.spin.InProcessRoute`): with
``in_process``, a serialized message one hosted node publishes for others is handed to them without the DDS
publish and take while no reader outside the process has matched; a reader outside turns the route to DDS;
what is queued at the end goes to DDS (the recorder drains it); a typed reader keeps DDS."""
from __future__ import annotations

import os
import time

import pytest

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

TOPIC = '/route/probe'


@pytest.fixture()
def ros(ros_context):
    return ros_context


def _node(ctx, name):
    from rclpy.node import Node
    from ehas_plant.runtime.node_common import REALTIME_QOS
    node = Node(name, context=ctx)
    node.raw, node.qos = True, REALTIME_QOS
    return node


def _container(ctx, typed_reader=False):
    """A publisher node and two hosted readers: one through the shared input (bytes), one of its own that
    takes the message info (as the recorder's); optionally a third, typed."""
    from sensor_msgs.msg import JointState
    from ehas_plant.runtime import spin
    from ehas_plant.runtime.channel_codec import ChannelCodec
    from ehas_plant.runtime.node_common import REALTIME_QOS, RigNode
    from ehas_plant.runtime.spin import FastSpin
    src, a, b = _node(ctx, 'route_src'), _node(ctx, 'route_a'), _node(ctx, 'route_b')
    got = {'a': [], 'b': [], 'typed': []}
    codec = ChannelCodec(['x/y'], TOPIC)
    spin._HOSTED_INPUTS[:] = [{}]
    try:
        sub_a = RigNode.channel_subscription(a, TOPIC, lambda m: got['a'].append(codec.decode(m)))
    finally:
        spin._HOSTED_INPUTS.clear()
    sub_b = b.create_subscription(JointState, TOPIC, lambda m, info: got['b'].append((codec.decode(m), info)),
                                  REALTIME_QOS, raw=True)
    nodes = [src, a, b]
    if typed_reader:
        t = _node(ctx, 'route_typed')
        t.create_subscription(JointState, TOPIC, lambda m: got['typed'].append(m), REALTIME_QOS)
        nodes.append(t)
    pub = src.create_publisher(JointState, TOPIC, REALTIME_QOS)
    spinner = FastSpin(nodes, in_process=True)
    spinner.refresh()
    hosted = 3 if typed_reader else 2
    end = time.monotonic() + 10.0
    while time.monotonic() < end and pub.get_subscription_count() < hosted:
        spinner.spin_once(0.05)
    assert pub.get_subscription_count() == hosted
    spinner.update_routes()
    return spinner, pub, codec, got, (sub_a, sub_b)


def _publish(pub, codec, ks):
    for k in ks:
        pub.publish(codec.encode(k * 1_000_000, [float(k)]))


def test_hosted_readers_get_each_message_in_order_without_dds(ros):
    from sensor_msgs.msg import JointState
    spinner, pub, codec, got, subs = _container(ros[0])
    route = spinner._routes[TOPIC]
    assert route.local
    t0 = time.time_ns()
    _publish(pub, codec, range(5))
    assert len(route.queue) == 5                               # queued in process, not in DDS
    for sub in subs:
        assert sub.handle.take_message(JointState, True) is None
    assert spinner.flush() == 10                               # two readers x five messages
    assert got['a'] == [(k * 1_000_000, (float(k),)) for k in range(5)]
    assert [v for v, _ in got['b']] == got['a']
    for _, info in got['b']:                                   # the synchronous delivery's times
        assert info['source_timestamp'] == info['received_timestamp'] >= t0
    assert not route.queue and spinner.flush() == 0


def test_a_reader_outside_the_process_turns_the_route_to_dds(ros):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from ehas_plant.runtime.node_common import REALTIME_QOS
    spinner, pub, codec, got, _subs = _container(ros[0])
    other = Context()
    rclpy.init(context=other, domain_id=ros[1])
    try:
        outside = _node(other, 'route_outside')
        heard = []
        outside.create_subscription(JointState, TOPIC, lambda m: heard.append(m), REALTIME_QOS, raw=True)
        end = time.monotonic() + 10.0
        while time.monotonic() < end and pub.get_subscription_count() < 3:
            time.sleep(0.05)
        spinner.update_routes()
        assert not spinner._routes[TOPIC].local
        _publish(pub, codec, range(3))
        assert not spinner._routes[TOPIC].queue
        end = time.monotonic() + 10.0
        while time.monotonic() < end and len(got['a']) < 3:
            spinner.spin_once(0.05)
        ex = SingleThreadedExecutor(context=other)
        ex.add_node(outside)
        while time.monotonic() < end and len(heard) < 3:
            ex.spin_once(timeout_sec=0.05)
        assert len(heard) == 3                                 # the tool's reader hears the topic
        assert got['a'] == [(k * 1_000_000, (float(k),)) for k in range(3)]   # and the hosted ones once each
        assert [v for v, _ in got['b']] == got['a']
        ex.shutdown(timeout_sec=0.0)
    finally:
        rclpy.try_shutdown(context=other)


def test_what_is_queued_at_the_end_goes_to_dds_in_order(ros):
    from sensor_msgs.msg import JointState
    spinner, pub, codec, got, (_sub_a, sub_b) = _container(ros[0])
    _publish(pub, codec, range(4))
    spinner.route_by_dds()                                     # a container's end: nothing left in process
    assert not spinner.in_process and not spinner._routes[TOPIC].local
    _publish(pub, codec, [4])                                  # e.g. a safe-state output after the end
    end = time.monotonic() + 5.0
    drained = []
    while time.monotonic() < end and len(drained) < 5:         # as the recorder's drain at close
        taken = sub_b.handle.take_message(JointState, True)
        if taken is None:
            time.sleep(0.01)
            continue
        drained.append(codec.decode(taken[0]))
    assert drained == [(k * 1_000_000, (float(k),)) for k in range(5)]
    assert got['a'] == got['b'] == []


def test_a_typed_hosted_reader_keeps_the_topic_on_dds(ros):
    spinner, pub, codec, got, _subs = _container(ros[0], typed_reader=True)
    assert not spinner._routes[TOPIC].local
    _publish(pub, codec, range(2))
    end = time.monotonic() + 10.0
    while time.monotonic() < end and len(got['typed']) < 2:
        spinner.spin_once(0.05)
    assert [m.position[0] for m in got['typed']] == [0.0, 1.0]
    assert len(got['a']) == len(got['b']) == 2


def test_off_without_in_process_and_only_composed_all_asks_for_it():
    from ehas_bringup.bringup import _node_specs, process_specs
    from ehas_plant.rig.description import load_rig
    rig = load_rig('single_cylinder')
    specs = _node_specs(rig, 'lockstep', 10, '/tmp/x.mcap', 0, arrangement='composed-all')
    assert process_specs(specs, 'composed-all')[-1].hosts[0] == '--intra-process'
    assert '--intra-process' not in process_specs(specs, 'composed-all', intra_process=False)[-1].hosts
    specs = _node_specs(rig, 'lockstep', 10, '/tmp/x.mcap', 0, arrangement='composed')
    assert '--intra-process' not in process_specs(specs, 'composed')[-1].hosts


def test_plant_apart_runs_the_plant_alone_after_a_container_of_every_other_node():
    """plant-apart: the container (routes on, the recorder hosted last) starts first, the plant alone after it;
    the plant waits for its own coil reader beside the container's one shared reader of each topic."""
    from ehas_bringup.bringup import _node_specs, process_specs
    from ehas_plant.rig.description import load_rig
    from ehas_plant.runtime.topics import TOPIC_COIL, TOPIC_SENSORS
    rig = load_rig('quadruped')
    specs = _node_specs(rig, 'realtime', 10, '/tmp/x.mcap', 0, arrangement='plant-apart')
    procs = process_specs(specs, 'plant-apart')
    assert [p.executable for p in procs] == ['rig_container', 'plant']
    hosted = procs[0].hosts
    assert hosted[0] == '--intra-process' and hosted[-1] == 'recorder'
    assert not any(h.split(':')[0] == 'plant' for h in hosted)
    assert len(hosted) - 1 == len(specs) - 1          # every node but the plant, once
    wait = dict(w.split('=') for w in procs[1].params['wait_topics'])
    assert wait[TOPIC_COIL] == '2' and wait[TOPIC_SENSORS] == '1'
    all_in_one = _node_specs(rig, 'realtime', 10, '/tmp/x.mcap', 0, arrangement='composed-all')
    assert dict(w.split('=') for w in all_in_one[-1].params['wait_topics'])[TOPIC_COIL] == '1'


def test_the_hosted_recorder_reads_sim_time_from_its_own_clock_messages():
    """recorder_node.clock_message_ns: the time of a serialized rosgraph_msgs/Clock, as rclpy's Time."""
    from rclpy.serialization import serialize_message
    from rclpy.time import Time
    from rosgraph_msgs.msg import Clock
    from ehas_bringup.recording.recorder_node import clock_message_ns
    for sec, nanosec in ((0, 0), (12, 345_678), (2**31 - 1, 999_999_999)):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = sec, nanosec
        assert clock_message_ns(serialize_message(msg)) == Time.from_msg(msg.clock).nanoseconds
