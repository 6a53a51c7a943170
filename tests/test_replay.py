"""``ehas replay`` (ehas_bringup.recording.replay): a recording republished on its own topics, and the controller check.

One short lockstep recording per module (``run_graph``, single_cylinder, 1 cycle). Then:

* replayed at rate 1 into a fresh recorder node: every topic's messages equal the original's byte for byte,
  with two differences that are said and checked exactly: the new recorder's own status messages on
  ``/diagnostics`` (it records the topic it publishes on), and the ``/ehas/rig_description`` message, which
  the original recorder wrote from ``serialize_message`` (no DDS) while the replayed one came through DDS,
  which pads a serialised payload to a multiple of 4 bytes;
* ``--check-controller``: 0 for the recording's own controller, the same nonzero figure as ``--offline``
  for a gain change;
* ``/clock``: recorded (the new recorder's sim-time log times take only recorded clock values) or, for a
  recording without one, synthesised from the log times, which a sim-time node follows;
* ``--loop`` starts again until SIGINT; bad input exits 2 with a clear message.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.skipif(not os.environ.get('AMENT_PREFIX_PATH'), reason='needs the ./ehas environment')

_DOMAINS = [0]


def _domain() -> int:
    """A ROS_DOMAIN_ID of this module: 200..214, beside the bringup's 1..100, the recording tests' 100..199
    and run_processes.fresh_domain's 215..229."""
    _DOMAINS[0] += 1
    return 200 + (os.getpid() * 3 + _DOMAINS[0]) % 15


def _env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                PYTHONUNBUFFERED='1')


def _cli(args: list[str], domain: int, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'ehas_bringup.cli', 'replay', *args], env=_env(domain),
                          capture_output=True, text=True, timeout=timeout)


def _by_topic(path) -> dict[str, list[bytes]]:
    from ehas_bringup.recording.mcap_reader import read_raw_messages
    out: dict[str, list[bytes]] = {}
    for m in read_raw_messages(path):
        out.setdefault(m.topic, []).append(bytes(m.data))
    return out


class _Node:
    """An rclpy node of the test process in its own context and domain (use_sim_time as asked)."""

    def __init__(self, domain: int, sim_time: bool = False) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain)
        self.node = rclpy.create_node('replay_test', context=self.context, parameter_overrides=[
            Parameter('use_sim_time', Parameter.Type.BOOL, sim_time)])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not pred():
            self.executor.spin_once(timeout_sec=0.02)
        return bool(pred())

    def close(self) -> None:
        import rclpy
        self.executor.shutdown(timeout_sec=0.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _reader_qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


@pytest.fixture(scope='module')
def original(tmp_path_factory) -> Path:
    """A 1-cycle lockstep recording of single_cylinder (OSFFPI 1 Hz: 1000 ticks)."""
    from ehas_bringup.bringup import run_graph
    from ehas_plant.rig.description import load_rig
    rig = load_rig('single_cylinder').with_options(cycles=1)
    res = run_graph(rig, mode='lockstep', run_root=tmp_path_factory.mktemp('original'), progress=False)
    assert res.ok, res.problems
    return res.mcap


@pytest.fixture(scope='module')
def replayed(original, tmp_path_factory):
    """``ehas replay original --wait-readers 1`` at rate 1 into a recorder node (sim time) on every recorded
    topic, started first; returns (its recording, the replay's --json result)."""
    from ehas_bringup.bringup import find_executable
    from ehas_bringup.recording.mcap_reader import summary
    out = tmp_path_factory.mktemp('replayed') / 'replay.mcap'
    params = out.with_name('recorder.yaml')
    params.write_text(yaml.safe_dump({'/recorder': {'ros__parameters': {
        'output': str(out), 'topics': list(summary(original)['topics']), 'discovery_period': 0.1}}}))
    domain = _domain()
    log = open(out.with_name('recorder.log'), 'w')
    rec = subprocess.Popen(find_executable('ehas_bringup', 'recorder') + [
        '--ros-args', '--params-file', str(params), '-p', 'use_sim_time:=true'], env=_env(domain), stdout=log,
        stderr=subprocess.STDOUT, start_new_session=True)
    try:
        proc = _cli([str(original), '--rate', '1', '--wait-readers', '1', '--wait-timeout', '60', '--json'], domain)
    finally:
        os.killpg(rec.pid, signal.SIGINT)
        try:
            rec.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(rec.pid, signal.SIGKILL)
            rec.wait(10)
        log.close()
    assert proc.returncode == 0, proc.stderr
    assert rec.returncode == 0, out.with_name('recorder.log').read_text()
    return out, json.loads(proc.stdout)


def test_recording_a_replay_gives_the_original_messages(original, replayed):
    """Per topic the same messages in the same order, byte for byte, but for two differences checked exactly:

    * ``/diagnostics`` of the replay's recording also holds the new recorder's own status messages;
    * the messages the original recorder took from itself (its ``/ehas/rig_description``, written from
      ``serialize_message``, and its own ``/diagnostics`` status, delivered within its process) were not
      padded; everything that crossed DDS between processes, the replayed messages included, has its CDR
      payload padded with zero bytes to a multiple of 4.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    out, res = replayed
    a, b = _by_topic(original), _by_topic(out)
    assert set(b) == set(a)
    # every recorded topic is replayed, one with no message too (e.g. /parameter_events: the nodes' declarations
    # come before the recorder has matched them, so a run with no live change has none)
    from ehas_bringup.recording.mcap_reader import summary
    assert set(res['topics']) == set(summary(original)['topics'])
    assert {t: n for t, n in res['topics'].items() if n} == {t: len(v) for t, v in a.items()}
    assert res['clock'] == 'recorded'
    assert len(a['/ehas/demand']) == 1000 and len(a['/clock']) >= 1000

    def status_of(data: bytes, path: Path) -> bool:
        return any(s.name == 'recorder' and Path(s.hardware_id).resolve() == path.resolve()
                   for s in deserialize_message(data, DiagnosticArray).status)

    padded = 0
    for topic in a:
        got = b[topic]
        if topic == '/diagnostics':
            own = [m for m in got if status_of(m, out)]
            assert own, 'the new recorder published no status of its own?'
            got = [m for m in got if m not in own]
        assert len(got) == len(a[topic]), f'{topic}: {len(got)} messages for {len(a[topic])}'
        for k, (x, y) in enumerate(zip(a[topic], got)):
            if x == y:
                continue
            assert len(x) % 4 and y == x + bytes(-len(x) % 4), f'{topic} message {k} differs'
            assert topic == '/ehas/rig_description' or (topic == '/diagnostics' and status_of(x, original)), \
                f'{topic} message {k}: padded, but not one the original recorder took from itself'
            padded += 1
    assert padded >= 1      # the rig description at least


def test_replay_offers_the_recorded_qos(original, replayed):
    """Each /ehas topic and /clock is offered again with the recorded reliability and durability (the
    new recording's offered_qos_profiles are the replay's publishers')."""
    from ehas_bringup.recording.mcap_reader import summary
    out, _res = replayed
    qa, qb = summary(original)['topics'], summary(out)['topics']
    checked = 0
    for topic, info in qa.items():
        if topic == '/diagnostics':
            continue
        want = {(p['reliability'], p['durability']) for p in info['offered_qos_profiles']}
        got = {(p['reliability'], p['durability']) for p in qb[topic]['offered_qos_profiles']}
        assert got == want, topic
        checked += 1
    assert checked >= 8
    assert {(p['reliability'], p['durability']) for p in qb['/ehas/rig_description']['offered_qos_profiles']} == \
        {('reliable', 'transient_local')}


def test_a_sim_time_recorder_follows_the_replayed_clock(original, replayed):
    """The new recorder ran on sim time: each log time is 0 (before the first /clock) or a recorded /clock
    value, and its clock reached the end of the recording."""
    from ehas_bringup.recording.mcap_reader import read_messages, read_raw_messages
    out, _res = replayed
    clock = sorted({m.clock.sec * 10**9 + m.clock.nanosec for _t, _ty, _l, m in read_messages(original, ['/clock'])})
    logs = [m.log_time_ns for m in read_raw_messages(out) if m.topic != '/ehas/rig_description']
    assert set(logs) <= set(clock) | {0}
    assert max(logs) >= clock[-100]      # within the last 0.1 s of sim time of its end (1 s recorded)


def test_check_controller_is_zero_for_the_same_controller(original):
    """The recording's own controller, replayed lockstep into a fresh node: every command channel exactly
    as recorded on every tick; the same offline."""
    proc = _cli([str(original), '--check-controller', '--json'], _domain())
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    v = res['valves']['cylinder']
    assert res['how'] == 'ros' and v['ticks_compared'] == v['ticks_recorded'] == 1000
    assert v['max_abs_diff_v'] == 0.0 and set(v['max_abs_diff'].values()) == {0.0}
    assert res['node_exit_codes'] == {'valve_controller': 0}
    off = json.loads(_cli([str(original), '--offline', '--json'], _domain()).stdout)
    assert off['valves']['cylinder']['max_abs_diff'] == v['max_abs_diff']


def test_check_controller_gives_the_offline_figure_for_a_gain_change(original):
    """K_P 180 -> 250: a nonzero voltage difference (through the feedback voltage v_b only), the same on
    ROS and offline, channel by channel."""
    args = [str(original), '--set', 'controller.gains.kp=250', '--json']
    proc = _cli(args[:1] + ['--check-controller'] + args[1:], _domain())
    assert proc.returncode == 0, proc.stderr
    ros = json.loads(proc.stdout)
    proc = _cli(args[:1] + ['--offline'] + args[1:], _domain())
    assert proc.returncode == 0, proc.stderr
    off = json.loads(proc.stdout)
    assert ros['gains']['kp'] == off['gains']['kp'] == 250
    r, o = ros['valves']['cylinder'], off['valves']['cylinder']
    assert r['max_abs_diff_v'] > 1e-3
    assert r['max_abs_diff'] == o['max_abs_diff'] and r['worst_time_s'] == o['worst_time_s']
    assert r['max_abs_diff']['v_b'] > 0 and r['max_abs_diff']['v_f0'] == 0.0


def _demand_only(original: Path, path: Path, realtime: bool = False) -> tuple[list[int], list[bytes]]:
    """A recording of the original's /ehas/demand alone (no /clock), its log times kept; ``realtime``: with
    the original's rig description and a run information saying mode realtime."""
    from ehas_bringup.recording.mcap_reader import read_raw_messages, rig_description, summary
    from ehas_bringup.recording.mcap_writer import (RIG_DESCRIPTION_ATTACHMENT, RUN_INFO_ATTACHMENT, Rosbag2McapWriter,
                                                    dump_qos_profiles)
    qos = summary(original)['topics']['/ehas/demand']['offered_qos_profiles']
    w = Rosbag2McapWriter(path, bag_metadata_file=False)
    if realtime:
        w.add_attachment(RUN_INFO_ATTACHMENT, yaml.safe_dump({'mode': 'realtime'}))
        w.add_attachment(RIG_DESCRIPTION_ATTACHMENT, rig_description(original))
    w.add_topic('/ehas/demand', 'sensor_msgs/msg/JointState', qos_profiles_yaml=dump_qos_profiles(qos))
    logs, data = [], []
    for m in read_raw_messages(original, ['/ehas/demand']):
        w.write('/ehas/demand', bytes(m.data), m.log_time_ns, m.publish_time_ns)
        logs.append(m.log_time_ns)
        data.append(bytes(m.data))
    w.close()
    return logs, data


@pytest.mark.parametrize('rate', ['1', '0'])
def test_clock_is_synthesised_from_the_log_times_without_a_recorded_one(original, tmp_path, rate):
    """A recording without /clock: one /clock per message whose log time is >= 1 ms after the last clock
    published, and the last log time at the end; a sim-time node's clock ends at the last log time. At rate
    1 and as fast as the reader takes it (rate 0), every message arrives, in order, as recorded."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    path = tmp_path / 'demand_only.mcap'
    logs, data = _demand_only(original, path)
    expected, last = [], None
    for t in logs:
        if last is None or t >= last + 1_000_000:
            expected.append(t)
            last = t
    if expected[-1] != logs[-1]:
        expected.append(logs[-1])
    domain = _domain()
    node = _Node(domain, sim_time=True)
    clocks: list[int] = []
    demands: list[bytes] = []
    try:
        node.node.create_subscription(Clock, '/clock', lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                                      _reader_qos())
        node.node.create_subscription(JointState, '/ehas/demand', lambda m: demands.append(bytes(m)),
                                      _reader_qos(), raw=True)
        proc = subprocess.Popen([sys.executable, '-m', 'ehas_bringup.cli', 'replay', str(path), '--wait-readers', '1',
                                 '--rate', rate, '--json'], env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            node.spin_until(lambda: proc.poll() is not None and len(demands) >= len(data)
                            and len(clocks) >= len(expected), 180)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert proc.returncode == 0, err
        res = json.loads(out)
        assert res['clock'] == 'synthesised' and res['topics'] == {'/ehas/demand': len(data), '/clock': len(expected)}
        assert clocks == expected
        assert demands == data
        assert node.spin_until(lambda: node.node.get_clock().now().nanoseconds == logs[-1], 10)
    finally:
        node.close()


def test_loop_starts_again_until_sigint(original):
    """--loop --topics /ehas/demand: after the last demand the first one comes again; SIGINT ends it (exit 0)."""
    from ehas_bringup.recording.mcap_reader import read_messages
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
              for _t, _ty, _l, m in read_messages(original, ['/ehas/demand'])]
    domain = _domain()
    node = _Node(domain)
    got: list[int] = []
    try:
        node.node.create_subscription(JointState, '/ehas/demand', lambda m: got.append(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), _reader_qos())
        node.node.create_subscription(Clock, '/clock', lambda m: None, _reader_qos())   # --wait-readers counts it
        proc = subprocess.Popen([sys.executable, '-m', 'ehas_bringup.cli', 'replay', str(original), '--loop',
                                 '--topics', '/ehas/demand', '--wait-readers', '1', '--json'], env=_env(domain),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            looped = node.spin_until(lambda: len(got) >= len(stamps) + 20 or proc.poll() is not None, 240)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert looped and proc.returncode == 0, err
        res = json.loads(out)
        assert res['stopped_by'] == 'SIGINT' and res['loops'] >= 1
        assert got[:len(stamps)] == stamps and got[len(stamps):len(stamps) + 20] == stamps[:20]
    finally:
        node.close()


def test_bad_input_exits_2_with_a_clear_message(original, tmp_path):
    """No such file; a topic the recording lacks; a negative rate; an unknown --set key; a controller check
    of a recording without a rig, or of a realtime one: exit 2, one line saying what is wrong."""
    d = _domain()
    cases = [
        ([str(tmp_path / 'nosuch.mcap')], 'no such file'),
        ([str(original), '--topics', '/ehas/nosuch'], 'topic /ehas/nosuch is not in'),
        ([str(original), '--rate', '-1'], 'must be a number >= 0'),
        ([str(original), '--check-controller', '--set', 'controller.gains.nosuch=1'], 'nosuch'),
    ]
    path = tmp_path / 'demand_only.mcap'
    _demand_only(original, path)
    cases.append(([str(path), '--offline'], 'no rig description'))
    path = tmp_path / 'realtime.mcap'
    _demand_only(original, path, realtime=True)
    cases.append(([str(path), '--check-controller'], 'needs a lockstep recording'))
    for args, text in cases:
        proc = _cli(args, d, timeout=120)
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        assert text in proc.stderr and 'Traceback' not in proc.stderr, (args, proc.stderr)
