"""Bad messages into a running graph (issue 12): NaN, inf, wrong lengths, channel names that do not match the
rig, stamps from the past and the future, and a 10 kHz flood, published by an intruder node on the command,
measurement, demand, sensor and coil topics of a lockstep run. Each receiving node refuses them, counts them
by kind on ``/diagnostics``, and the run goes on untouched: its good messages (read back with ``rosbags``)
equal the offline simulator sample for sample, one per tick.

The intruder's messages are all detectably bad. A forgery with the right names, finite values and the stamp
of the tick being waited for is indistinguishable from the genuine message without authentication (first
valid one wins); that is not covered here, see ``ehas_plant.runtime.message_guard``.
"""
import math
import os
import threading
import time

import numpy as np
import pytest
from ehas_bringup.bringup import run_graph
from ehas_bringup.recording.mcap_reader import read_messages
from ehas_bringup.offline.simulator import simulate
from ehas_plant.runtime.node_common import (LOCKSTEP_QOS, coil_channels, command_channels, demand_channels, measurement_channels,
                                            sensor_channels)
from ehas_plant.rig.description import load_rig
from ehas_plant.runtime.topics import TOPIC_COIL, TOPIC_DEMAND, TOPIC_MEASUREMENTS, TOPIC_SENSORS, command_topic
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

DOMAIN = 230 + os.getpid() % 2     # away from the bringup's 1..100 and the other graph tests' ranges


def _bad_messages(topic, channels, tick_ns, now_tick):
    """(kind, message) for every detectable fault of a message on ``topic``."""
    from sensor_msgs.msg import JointState

    def msg(names, values, tick):
        m = JointState()
        m.name = list(names)
        m.position = [float(v) for v in values]
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(tick * tick_ns), 10**9)
        return m
    n = len(channels)
    good = [0.1] * n
    return [('non_finite', msg(channels, [math.nan] + good[1:], now_tick)),
            ('non_finite', msg(channels, [math.inf] * n, now_tick)),
            ('length', msg(channels, good[:-1] if n > 1 else [], now_tick)),
            ('channels', msg([c + '_x' for c in channels], good, now_tick)),
            ('channels', msg(channels[::-1] + ['extra'], good + [0.0], now_tick)),
            ('stamp_past', msg(channels, good, max(0, now_tick - 400))),
            ('stamp_future', msg(channels, good, now_tick + 100_000))]


class _Intruder(threading.Thread):
    """Publishes bad messages into the run's domain while the plant ticks: a round of every kind on every
    topic, then a flood of FLOOD on the command topic at up to 10 kHz, then a round every 20 ms until the run
    ends. (Counted, not timed: a 0.3 s flood sent 1000-3000 depending on the machine's speed, and a flood
    before the first round could fill the whole window of a fast run.)"""

    FLOOD = 1000

    def __init__(self, rig, run_root):
        super().__init__(daemon=True)
        self.rig, self.run_root, self.sent, self.error = rig, run_root, 0, None
        self.stop = threading.Event()

    def run(self):
        try:
            self._run()
        except Exception as exc:     # reported by the test
            self.error = exc

    def _run(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        names = [a.name for a in self.rig.actuators]
        act = names[0]
        topics = {command_topic(act): command_channels(act), TOPIC_MEASUREMENTS: measurement_channels(names),
                  TOPIC_DEMAND: demand_channels(names), TOPIC_SENSORS: sensor_channels(names),
                  TOPIC_COIL: coil_channels(names)}
        tick_ns = int(round(self.rig.timing.tick * 1e9))
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=DOMAIN)
        node = rclpy.create_node('intruder', context=ctx)
        pubs = {t: node.create_publisher(JointState, t, LOCKSTEP_QOS) for t in topics}   # the rig's own QoS
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        now = [0]
        node.create_subscription(Clock, '/clock', lambda m: now.__setitem__(
            0, (m.clock.sec * 10**9 + m.clock.nanosec) // tick_ns), 10)
        try:
            while not self.stop.is_set() and now[0] < 300:        # the run is past its start-up
                executor.spin_once(timeout_sec=0.01)
            flooded = 0
            rounds = 0
            next_round = 0.0
            last = int(round(self.rig.duration / self.rig.timing.tick)) - 300     # 300 ticks before the end
            while not self.stop.is_set() and now[0] < last:
                executor.spin_once(timeout_sec=0.0)
                t = time.monotonic()
                if rounds and flooded < self.FLOOD:  # after the first round: up to 10 kHz on the command topic
                    flooded += 1
                    topic = command_topic(act)
                    for _k, m in _bad_messages(topic, topics[topic], tick_ns, now[0])[:1]:
                        pubs[topic].publish(m)
                        self.sent += 1
                    time.sleep(0.0001)
                    continue
                if t >= next_round:
                    next_round = t + 0.02
                    rounds += 1
                    for topic, ch in topics.items():
                        for _k, m in _bad_messages(topic, ch, tick_ns, now[0]):
                            pubs[topic].publish(m)
                            self.sent += 1
                time.sleep(0.002)
        finally:
            executor.shutdown(timeout_sec=0.0)
            node.destroy_node()
            rclpy.shutdown(context=ctx)


@pytest.fixture(scope='module')
def attacked_run(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv('ROS_DOMAIN_ID', str(DOMAIN))
    # five cycles: the flood and the rounds have ticks 300-4700 (three cycles' 300-2400 were over before a fresh-clone
    # CI's flood of 1000 was: 966 sent)
    rig = load_rig('single_cylinder').with_options(cycles=5)
    root = tmp_path_factory.mktemp('bad_messages')
    intruder = _Intruder(rig, root)
    intruder.start()
    try:
        res = run_graph(rig, mode='lockstep', run_root=root, progress=False)
    finally:
        intruder.stop.set()
        intruder.join(30)
        mp.undo()
    assert intruder.error is None, intruder.error
    return rig, res, intruder


def _good(mcap, topic, channels):
    """The recorded messages of ``topic`` a node would take (rosbags' reader): the right channels, one value
    each, finite, first per tick; as a (stamp_ns, values) list."""
    out, seen = [], set()
    with AnyReader([mcap], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _t, raw in reader.messages([c for c in reader.connections if c.topic == topic]):
            m = reader.deserialize(raw, conn.msgtype)
            ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            vals = list(m.position)
            if list(m.name) != channels or len(vals) != len(channels) or not all(map(math.isfinite, vals)) \
                    or ns in seen:
                continue
            seen.add(ns)
            out.append((ns, vals))
    return out


def test_the_run_goes_on_and_the_intruder_was_heard(attacked_run):
    rig, res, intruder = attacked_run
    assert res.ok, res.problems
    assert intruder.sent > _Intruder.FLOOD, intruder.sent     # the first round and the whole flood


def test_good_messages_equal_the_simulator_one_per_tick(attacked_run):
    rig, res, _ = attacked_run
    sim = simulate(rig)
    n = len(sim)
    tick_ns = int(round(rig.timing.tick * 1e9))
    names = [a.name for a in rig.actuators]
    coil = _good(res.mcap, TOPIC_COIL, coil_channels(names))
    stamps = [s for s, _ in coil if s % tick_ns == 0 and 0 <= s // tick_ns < n]
    assert len(stamps) == n, f'{len(stamps)} good coil messages for {n} ticks'
    recorded = np.array([v[0] for s, v in coil if s in set(stamps)])
    np.testing.assert_array_equal(recorded, sim['coil'])
    meas = _good(res.mcap, TOPIC_MEASUREMENTS, measurement_channels(names))
    y = np.array([v[0] for s, v in meas if 0 <= s // tick_ns < n and s % tick_ns == 0])
    np.testing.assert_array_equal(y, sim['y'])


def test_every_receiving_node_counted_the_refusals_by_kind(attacked_run):
    _, res, _ = attacked_run
    counts = {}
    for _topic, _type, _t, msg in read_messages(res.mcap, ['/diagnostics']):
        for st in msg.status:
            vals = {kv.key: kv.value for kv in st.values}
            if 'rejected total' in vals:
                node = st.name.split('/')[0]
                for k, v in vals.items():
                    if k.startswith('rejected /'):
                        counts[(node, *k.split()[1:])] = int(v)
    act = 'cylinder'
    for node, topic in [('io_module', command_topic(act)), ('io_module', TOPIC_SENSORS),
                        ('valve_controller', TOPIC_MEASUREMENTS), ('valve_controller', TOPIC_DEMAND),
                        ('plant', TOPIC_COIL)]:
        for kind in ('non_finite', 'length', 'channels', 'stamp_past', 'stamp_future'):
            assert counts.get((node, topic, kind), 0) > 0, (node, topic, kind, sorted(counts))
