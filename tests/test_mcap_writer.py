"""MCAP recording core (ehas_bringup.recording.mcap_writer / mcap_reader) and the recorder node.

Files written here are read back independently with ``rosbags`` and the
``mcap`` library, and with our own reader.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

# rclpy and message_definition() need an ament prefix; the venv is one.
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

import yaml  # noqa: E402
from mcap.reader import NonSeekingReader, make_reader  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag2 import Reader as Rosbag2Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore, get_types_from_msg  # noqa: E402

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout  # noqa: E402

from ehas_plant.errors import RigError  # noqa: E402
from ehas_bringup.recording.mcap_reader import is_complete, read_messages, read_raw_messages, summary  # noqa: E402
from ehas_bringup.recording.mcap_writer import (  # noqa: E402
                                                RecorderError, Rosbag2McapWriter, dump_qos_profiles,
                                                message_definition, qos_profile_to_dict,
                                                type_description_hash)

REPO = Path(__file__).resolve().parents[1]
PKG_PATHS = [str(REPO / p) for p in ('ehas_plant', 'ehas_control', 'ehas_kinematics', 'ehas_bringup')]
DELIM = '\n' + '=' * 80 + '\n'

QOS = [{
    'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile',
    'deadline': {'sec': 9223372036, 'nsec': 854775807}, 'lifespan': {'sec': 9223372036, 'nsec': 854775807},
    'liveliness': 'automatic', 'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
    'avoid_ros_namespace_conventions': False,
}]

TOPICS = {
    '/ehas/joint_states': 'sensor_msgs/msg/JointState',
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/ehas/array': 'std_msgs/msg/Float64MultiArray',
}


def _subprocess_env(domain_id: int | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(PKG_PATHS + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


def _messages(n: int):
    """(topic, message, log_time_ns) of n rounds of the four types, times 1 ms apart from 1e9 ns."""
    out = []
    for i in range(n):
        t = 1_000_000_000 + i * 1_000_000
        stamp = Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)
        js = JointState(name=['cyl1', 'cyl2'], position=[0.001 * i, -0.5], velocity=[1.0, 2.0 * i],
                        effort=[] if i % 2 else [3.0, 4.0])
        js.header.stamp = stamp
        js.header.frame_id = 'rig'
        out.append(('/ehas/joint_states', js, t))
        out.append(('/clock', Clock(clock=stamp), t))
        diag = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.WARN, name=f'd{i}', message='m',
                                                        hardware_id='h', values=[KeyValue(key='k', value=str(i))])])
        diag.header.stamp = stamp
        out.append(('/diagnostics', diag, t + 1))
        arr = Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(label='x', size=3, stride=3)]),
                                data=[float(i), 1.5, -2.25])
        out.append(('/ehas/array', arr, t + 2))
    return out


def _write(path: Path, messages, **kwargs) -> dict[str, list[bytes]]:
    written: dict[str, list[bytes]] = {topic: [] for topic in TOPICS}
    with Rosbag2McapWriter(path, **kwargs) as writer:
        for topic, type_name in TOPICS.items():
            writer.add_topic(topic, type_name, qos_profiles_yaml=dump_qos_profiles(QOS))
        for topic, msg, t in messages:
            data = serialize_message(msg)
            writer.write(topic, data, t)
            written[topic].append(data)
    return written


def _rosbags_decode(typestore, raw: bytes, type_name: str):
    """Deserialise with rosbags, from the types parsed out of our schema text.

    rclpy's serialize_message (rmw_serialize of this Jazzy build) reports the
    *estimated* size for messages with empty sequences, so its buffer can end
    with up to 8 stale bytes (and alignment padding is not zeroed); rosbags'
    strict ``deserialize_cdr`` rejects a buffer more than 3 bytes too long.
    DDS samples (what the recorder receives) are exact and are checked
    strictly in the recorder test. Here the decoder must consume the buffer
    up to at most those 8 bytes, and the caller compares the field values.
    """
    msgdef = typestore.get_msgdef(type_name)
    assert raw[:4] == b'\x00\x01\x00\x00'  # CDR little endian
    msg, pos = msgdef.deserialize_cdr_le(raw[4:], 0, msgdef.cls, typestore)
    assert 4 + pos <= len(raw) <= 4 + pos + 8
    assert len(typestore.serialize_cdr(msg, type_name)) == 4 + pos
    return msg


# --------------------------------------------------------------------------- message definitions

def test_message_definition_joint_state_has_every_dependency_once():
    text = message_definition('sensor_msgs/msg/JointState')
    own = Path(sys.prefix, 'share/sensor_msgs/msg/JointState.msg')
    if own.exists() and own.parent.parent.parent.parent == Path(os.environ['AMENT_PREFIX_PATH'].split(os.pathsep)[0]):
        assert text.startswith(own.read_text())
    assert text.count(DELIM + 'MSG: std_msgs/Header\n') == 1
    assert text.count(DELIM + 'MSG: builtin_interfaces/Time\n') == 1
    assert text.index('MSG: std_msgs/Header') < text.index('MSG: builtin_interfaces/Time')
    assert message_definition('sensor_msgs/JointState') == text  # short form accepted
    types = get_types_from_msg(text, 'sensor_msgs/msg/JointState')
    assert set(types) == {'sensor_msgs/msg/JointState', 'std_msgs/msg/Header', 'builtin_interfaces/msg/Time'}


def test_message_definition_same_package_bare_names_and_nested_arrays():
    text = message_definition('diagnostic_msgs/msg/DiagnosticArray')
    for dep in ('diagnostic_msgs/DiagnosticStatus', 'diagnostic_msgs/KeyValue', 'std_msgs/Header',
                'builtin_interfaces/Time'):
        assert text.count(DELIM + f'MSG: {dep}\n') == 1, dep
    types = get_types_from_msg(text, 'diagnostic_msgs/msg/DiagnosticArray')
    assert 'diagnostic_msgs/msg/KeyValue' in types
    assert type_description_hash('sensor_msgs/msg/JointState').startswith('RIHS01_')


def test_message_definition_parser_cases(tmp_path, monkeypatch):
    """Header resolution, bounded strings, arrays, constants and comments in a fake ament prefix."""
    share = tmp_path / 'share'
    (share / 'ament_index/resource_index/packages').mkdir(parents=True)
    for pkg in ('fake_msgs', 'own_header_msgs'):
        (share / 'ament_index/resource_index/packages' / pkg).write_text('')
        (share / pkg / 'msg').mkdir(parents=True)
    (share / 'fake_msgs/msg/Thing.msg').write_text(textwrap.dedent('''\
        # a comment line; Header below is bare
        Header header   # trailing comment
        byte OK=0
        int32 LIMIT = 5 # comment after constant
        string NAME="a # not a comment"
        string<=10 bounded
        string<=5[3] bounded_array
        int32[<=3] up_to_three
        float64[4] four
        Part[] parts
        fake_msgs/Part single
        fake_msgs/msg/Part qualified
        geometry_msgs/Point p
        uint8 with_default 7
        '''))
    (share / 'fake_msgs/msg/Part.msg').write_text('float64 x\nbuiltin_interfaces/Time t\n')
    (share / 'own_header_msgs/msg/Header.msg').write_text('uint32 seq\n')
    (share / 'own_header_msgs/msg/Stamped.msg').write_text('Header header\nfloat32 v\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([str(tmp_path), sys.prefix]))

    text = message_definition('fake_msgs/msg/Thing')
    headers = [line for line in text.splitlines() if line.startswith('MSG: ')]
    assert headers == ['MSG: fake_msgs/Part', 'MSG: builtin_interfaces/Time', 'MSG: geometry_msgs/Point',
                       'MSG: std_msgs/Header']
    types = get_types_from_msg(text, 'fake_msgs/msg/Thing')
    assert set(types) == {'fake_msgs/msg/Thing', 'fake_msgs/msg/Part', 'builtin_interfaces/msg/Time',
                          'geometry_msgs/msg/Point', 'std_msgs/msg/Header'}
    consts = {name: value for name, _, value in types['fake_msgs/msg/Thing'][0]}
    assert consts['LIMIT'] == 5 and consts['NAME'] == 'a # not a comment'

    own = message_definition('own_header_msgs/Stamped')
    assert [line for line in own.splitlines() if line.startswith('MSG: ')] == ['MSG: own_header_msgs/Header']

    with pytest.raises(RecorderError):
        message_definition('fake_msgs/msg/Missing')
    with pytest.raises(RecorderError):
        message_definition('not a type')
    (share / 'fake_msgs/msg/Broken.msg').write_text('NoSuchType x\n')
    with pytest.raises(RecorderError, match='NoSuchType'):
        message_definition('fake_msgs/msg/Broken')


# --------------------------------------------------------------------------- round trip

@pytest.mark.parametrize('compression', [None, 'zstd', 'lz4'])
def test_round_trip_rosbags_mcap_and_own_reader(tmp_path, compression):
    path = tmp_path / 'run.mcap'
    messages = _messages(300)
    written = _write(path, messages, compression=compression, chunk_size=8 * 1024)
    assert is_complete(path)

    # rosbags, independent reader, on the lone .mcap file
    typestore = get_typestore(Stores.EMPTY)
    with AnyReader([path]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        assert reader.message_count == len(messages)
        assert reader.start_time == 1_000_000_000
        for conn in reader.connections:
            assert conn.msgcount == 300
            assert conn.ext.serialization_format == 'cdr'
            qos = conn.ext.offered_qos_profiles
            assert len(qos) == 1 and qos[0].depth == 10 and qos[0].reliability.name == 'RELIABLE'
            typestore.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))  # our schema text parses
        got: dict[str, list[tuple[int, bytes]]] = {topic: [] for topic in TOPICS}
        for conn, t, raw in reader.messages():
            got[conn.topic].append((t, bytes(raw)))
    for topic in TOPICS:
        assert [raw for _, raw in got[topic]] == written[topic]  # byte identical, in order
    by_topic = {}
    for topic, msg, t in messages:
        by_topic.setdefault(topic, []).append((t, msg))
    for topic, type_name in TOPICS.items():
        assert [t for t, _ in got[topic]] == [t for t, _ in by_topic[topic]]
        decoded = [_rosbags_decode(typestore, raw, type_name) for _, raw in got[topic]]
        if topic == '/ehas/joint_states':
            for d, (_, m) in zip(decoded, by_topic[topic]):
                assert list(d.name) == list(m.name) and list(d.position) == list(m.position)
                assert list(d.effort) == list(m.effort) and d.header.frame_id == 'rig'
                assert (d.header.stamp.sec, d.header.stamp.nanosec) == (m.header.stamp.sec, m.header.stamp.nanosec)
        elif topic == '/diagnostics':
            assert [d.status[0].values[0].value for d in decoded] == [str(i) for i in range(300)]
        elif topic == '/ehas/array':
            assert [list(d.data) for d in decoded] == [list(m.data) for _, m in by_topic[topic]]
            assert decoded[0].layout.dim[0].label == 'x'
        else:
            assert [d.clock.nanosec for d in decoded] == [m.clock.nanosec for _, m in by_topic[topic]]

    # rosbags' rosbag2 reader also accepts the lone file
    with Rosbag2Reader(path) as reader:
        assert reader.message_count == len(messages)
        assert sorted(reader.topics) == sorted(TOPICS)

    # the mcap library sees the ros2 profile
    with open(path, 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        s = reader.get_summary()
        assert {sc.name: sc.encoding for sc in s.schemas.values()} == {v: 'ros2msg' for v in TOPICS.values()}
        for ch in s.channels.values():
            assert ch.message_encoding == 'cdr'
            assert yaml.safe_load(ch.metadata['offered_qos_profiles']) == QOS
        assert s.statistics.message_count == len(messages)
        assert len(s.chunk_indexes) > 1
        assert {ci.compression for ci in s.chunk_indexes} == {compression or ''}
        metas = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        assert len(metas) == 1
        assert metas[0].metadata['ROS_DISTRO']
        bag = yaml.safe_load(metas[0].metadata['serialized_metadata'])
        assert bag['version'] == 9 and bag['storage_identifier'] == 'mcap'
        assert bag['message_count'] == len(messages)
        assert bag['starting_time']['nanoseconds_since_epoch'] == 1_000_000_000
        assert bag['duration']['nanoseconds'] == 299 * 1_000_000 + 2
        assert bag['relative_file_paths'] == ['run.mcap']
        tm = {t['topic_metadata']['name']: t for t in bag['topics_with_message_count']}
        assert set(tm) == set(TOPICS)
        for topic, entry in tm.items():
            assert entry['message_count'] == 300
            assert entry['topic_metadata']['type'] == TOPICS[topic]
            assert entry['topic_metadata']['serialization_format'] == 'cdr'
            assert entry['topic_metadata']['offered_qos_profiles'] == QOS
            assert entry['topic_metadata']['type_description_hash'].startswith('RIHS01_')

    # our reader: rclpy messages equal to the originals, in log time order
    back = list(read_messages(path))
    assert len(back) == len(messages)
    assert [t for _, _, t, _ in back] == sorted(t for _, _, t in messages)
    originals = {(topic, t): msg for topic, msg, t in messages}
    for topic, type_name, t, msg in back:
        assert type_name == TOPICS[topic]
        assert msg == originals[(topic, t)]
    only = list(read_messages(path, topics=['/clock']))
    assert len(only) == 300 and {x[0] for x in only} == {'/clock'}
    info = summary(path)
    assert info['complete'] and info['profile'] == 'ros2' and info['message_count'] == len(messages)
    assert {k: v['count'] for k, v in info['topics'].items()} == {k: 300 for k in TOPICS}
    assert {k: v['type'] for k, v in info['topics'].items()} == TOPICS
    assert info['start_time_ns'] == 1_000_000_000 and info['end_time_ns'] == 1_000_000_000 + 299_000_000 + 2


def test_empty_file_and_schema_written_once(tmp_path):
    path = tmp_path / 'empty'
    with Rosbag2McapWriter(path) as writer:
        assert writer.path == tmp_path / 'empty.mcap'
        a = writer.add_topic('/a', 'std_msgs/msg/Float64MultiArray')
        b = writer.add_topic('/b', 'std_msgs/Float64MultiArray')
        assert a != b and writer.add_topic('/a', 'std_msgs/msg/Float64MultiArray') == a
    with open(tmp_path / 'empty.mcap', 'rb') as f:
        s = make_reader(f).get_summary()
        assert len(s.schemas) == 1 and len(s.channels) == 2 and s.statistics.message_count == 0
    info = summary(tmp_path / 'empty.mcap')
    assert info['message_count'] == 0 and info['start_time_ns'] is None
    with AnyReader([tmp_path / 'empty.mcap']) as reader:
        assert reader.message_count == 0


def test_errors(tmp_path):
    assert issubclass(RecorderError, RigError)
    path = tmp_path / 'e.mcap'
    writer = Rosbag2McapWriter(path)
    writer.add_topic('/a', 'rosgraph_msgs/msg/Clock')
    data = serialize_message(Clock())
    with pytest.raises(RecorderError, match='not registered'):
        writer.write('/nope', data, 1)
    with pytest.raises(RecorderError, match='integer'):
        writer.write('/a', data, 1.5)
    with pytest.raises(RecorderError):
        writer.write('/a', data, -1)
    with pytest.raises(RecorderError, match='already recorded'):
        writer.add_topic('/a', 'std_msgs/msg/Float64MultiArray')
    with pytest.raises(RecorderError):
        writer.add_topic('/b', 'nonexistent_msgs/msg/Nothing')
    with pytest.raises(RecorderError):
        writer.add_topic('/c', 'rosgraph_msgs/msg/Clock', qos_profiles_yaml='{not: a list}')
    writer.write('/a', data, 10)
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(RecorderError, match='closed'):
        writer.write('/a', data, 11)
    with pytest.raises(RecorderError, match='exists'):
        Rosbag2McapWriter(path)
    with pytest.raises(RecorderError):
        Rosbag2McapWriter(tmp_path / 'x.mcap', compression='gzip')
    with pytest.raises(RecorderError):
        Rosbag2McapWriter(tmp_path / 'y.mcap', storage_id='sqlite3')
    assert summary(path)['message_count'] == 1


def test_qos_profile_to_dict_from_rclpy_profile():
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    d = qos_profile_to_dict(QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT,
                                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert d['history'] == 'keep_last' and d['depth'] == 7
    assert d['reliability'] == 'best_effort' and d['durability'] == 'transient_local'
    assert set(d) == set(QOS[0])
    assert yaml.safe_load(dump_qos_profiles([d])) == [d]


# --------------------------------------------------------------------------- crash safety

KILLED_WRITER = textwrap.dedent('''\
    import os, sys
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from ehas_bringup.recording.mcap_writer import Rosbag2McapWriter
    path, flushed, pending = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    w = Rosbag2McapWriter(path, chunk_size=4096, flush_interval_s=None, compression='zstd')
    w.add_topic('/ehas/joint_states', 'sensor_msgs/msg/JointState')
    for i in range(flushed + pending):
        msg = JointState(name=['c'], position=[float(i)], velocity=[0.0], effort=[0.0])
        w.write('/ehas/joint_states', serialize_message(msg), 1_000_000 * (i + 1))
        if i + 1 == flushed:
            w.flush()
    os._exit(0)  # killed: no close(), no summary, no footer
''')


def test_killed_writer_leaves_complete_chunks_readable(tmp_path):
    path = tmp_path / 'killed.mcap'
    flushed, pending = 2000, 10  # 10 JointStates are < 4096 bytes: they stay in the unflushed chunk
    subprocess.run([sys.executable, '-c', KILLED_WRITER, str(path), str(flushed), str(pending)],
                   env=_subprocess_env(), check=True, timeout=120)
    assert path.exists() and not is_complete(path)

    # the mcap library's streaming (non-indexed) reader
    positions = []
    with open(path, 'rb') as f:
        try:
            for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                positions.append(message.log_time)
        except Exception:  # noqa: BLE001 - the file ends without DataEnd/footer
            pass
    assert positions == [1_000_000 * (i + 1) for i in range(flushed)]

    # our reader copes too, in streaming mode
    back = list(read_messages(path))
    assert [m.position[0] for _, _, _, m in back] == [float(i) for i in range(flushed)]
    info = summary(path)
    assert not info['complete'] and info['message_count'] == flushed and info['chunk_count'] > 1

    # a kill in the middle of writing a chunk (cut the file in the middle): the partial record is skipped
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    raw = list(read_raw_messages(cut))
    assert 0 < len(raw) < flushed
    assert [r.log_time_ns for r in raw] == [1_000_000 * (i + 1) for i in range(len(raw))]


def test_time_based_flush(tmp_path):
    path = tmp_path / 'slow.mcap'
    data = serialize_message(Clock())
    with Rosbag2McapWriter(path, flush_interval_s=0.05) as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        writer.write('/clock', data, 1)
        before = writer.bytes_written
        assert not writer.flush_if_due()
        time.sleep(0.06)
        assert writer.flush_if_due()
        assert writer.bytes_written > before  # the chunk with the message is in the file now
        writer.write('/clock', data, 2)
        time.sleep(0.06)
        after = writer.bytes_written
        writer.write('/clock', data, 3)  # due: this write flushes the chunk
        assert writer.bytes_written > after
        assert len(list(read_raw_messages(path))) == 3  # readable while still open


# --------------------------------------------------------------------------- recorder node

PUBLISH_COUNT = 1000


def _domain_id(offset: int) -> int:
    return 100 + (os.getpid() * 7 + offset) % 100


class _TestGraph:
    """A private rclpy context in this process (own domain id), for publishing and watching diagnostics."""

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('recorder_test', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.diag_counts: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name == 'recorder':
                self.diag_counts = {kv.key: int(kv.value) for kv in status.values if kv.value.isdigit()}

    def spin_until(self, predicate, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _start_recorder(output: Path, domain_id: int, *params: str) -> subprocess.Popen:
    cmd = [sys.executable, '-m', 'ehas_bringup.recording.recorder_node', '--ros-args', '-p', f'output:={output}',
           *params]
    return subprocess.Popen(cmd, env=_subprocess_env(domain_id), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def _stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise AssertionError(f'recorder did not stop on SIGINT:\n{out}')
    return out


def test_recorder_node_records_listed_topics(tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    domain = _domain_id(0)
    output = tmp_path / 'rec.mcap'
    proc = _start_recorder(output, domain, '-p', 'topics:=[/ehas/joint_states, /ehas/not_published]')
    graph = _TestGraph(domain)
    try:
        pub = graph.node.create_publisher(JointState, '/ehas/joint_states',
                                          QoSProfile(depth=PUBLISH_COUNT, reliability=ReliabilityPolicy.RELIABLE))
        subscribed = graph.spin_until(lambda: pub.get_subscription_count() > 0, 30)
        if subscribed:
            for i in range(PUBLISH_COUNT):
                msg = JointState(name=['cyl1'], position=[float(i)], velocity=[0.0], effort=[0.0])
                msg.header.frame_id = 'rig'
                pub.publish(msg)
        reported = subscribed and graph.spin_until(
            lambda: graph.diag_counts.get('/ehas/joint_states') == PUBLISH_COUNT, 30)
    finally:
        graph.close()
        out = _stop(proc)
    assert subscribed, f'recorder never subscribed:\n{out}'
    assert reported, f'diagnostics: {graph.diag_counts}\n{out}'
    assert proc.returncode == 0, out
    assert is_complete(output), out

    typestore = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([output], default_typestore=typestore) as reader:
        assert [c.topic for c in reader.connections] == ['/ehas/joint_states']
        assert reader.message_count == PUBLISH_COUNT
        positions, times = [], []
        for conn, t, raw in reader.messages():
            positions.append(reader.deserialize(raw, conn.msgtype).position[0])  # strict: DDS data is exact
            times.append(t)
    assert positions == [float(i) for i in range(PUBLISH_COUNT)]
    assert times == sorted(times) and times[0] > 1_600_000_000 * 10**9  # system clock, ns
    info = summary(output)
    assert info['topics']['/ehas/joint_states']['count'] == PUBLISH_COUNT
    qos = info['topics']['/ehas/joint_states']['offered_qos_profiles']
    # offered QoS as discovery reports it (history/depth are not propagated by DDS: 'unknown', 0, as in rosbag2)
    assert len(qos) == 1 and qos[0]['reliability'] == 'reliable' and qos[0]['durability'] == 'volatile'


def test_recorder_node_discovers_ehas_namespace(tmp_path):
    from std_msgs.msg import Float64MultiArray as Arr
    domain = _domain_id(1)
    output = tmp_path / 'disc.mcap'
    proc = _start_recorder(output, domain, '-p', 'discovery_period:=0.2', '-p', 'use_sim_time:=true')
    graph = _TestGraph(domain)
    try:
        wanted = graph.node.create_publisher(Arr, '/ehas/rig/command', 100)
        other = graph.node.create_publisher(Arr, '/elsewhere/command', 100)
        clock = graph.node.create_publisher(Clock, '/clock', 100)
        subscribed = graph.spin_until(
            lambda: wanted.get_subscription_count() > 0 and clock.get_subscription_count() > 0, 30)
        if subscribed:
            for i in range(100):
                wanted.publish(Arr(data=[float(i)]))
                other.publish(Arr(data=[float(i)]))
                clock.publish(Clock(clock=Time(sec=i)))
        reported = subscribed and graph.spin_until(
            lambda: graph.diag_counts.get('/ehas/rig/command') == 100 and graph.diag_counts.get('/clock') == 100, 30)
    finally:
        graph.close()
        out = _stop(proc)
    assert subscribed, f'recorder never discovered the topics:\n{out}'
    assert reported, f'diagnostics: {graph.diag_counts}\n{out}'
    assert proc.returncode == 0, out
    info = summary(output)
    assert info['complete']
    assert set(info['topics']) == {'/ehas/rig/command', '/clock', '/diagnostics'}, out
    assert info['topics']['/ehas/rig/command']['count'] == 100
    assert info['topics']['/clock']['count'] == 100
    assert info['topics']['/diagnostics']['type'] == 'diagnostic_msgs/msg/DiagnosticArray'
    # use_sim_time: log times are the /clock time (0 before the first /clock, at most 99 s here)
    times = [r.log_time_ns for r in read_raw_messages(output, topics=['/ehas/rig/command'])]
    assert len(times) == 100 and max(times) <= 99 * 10**9


def test_recorder_node_requires_output(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'ehas_bringup.recording.recorder_node'],
                          env=_subprocess_env(_domain_id(2)), capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert 'recorder.output' in proc.stderr


def test_recorder_node_refuses_a_rig_description_that_is_not_a_mapping(tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'/recorder': {'ros__parameters': {
        'output': str(tmp_path / 'r.mcap'), 'rig_description': '- just\n- a list\n'}}}))
    proc = subprocess.run([sys.executable, '-m', 'ehas_bringup.recording.recorder_node', '--ros-args', '--params-file',
                           str(params)], env=_subprocess_env(_domain_id(4)), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode != 0
    assert 'recorder.rig_description' in proc.stderr and 'mapping' in proc.stderr


def test_writer_attachments(tmp_path):
    path = tmp_path / 'att.mcap'
    with Rosbag2McapWriter(path) as writer:
        writer.add_attachment('notes.txt', 'héllo', 'text/plain')
        writer.add_attachment('blob.bin', b'\x00\x01', 'application/octet-stream', log_time_ns=5)
        with pytest.raises(RecorderError, match='attachment name'):
            writer.add_attachment('', b'x')
        assert writer.attachments() == ['notes.txt', 'blob.bin']
    with pytest.raises(RecorderError, match='closed'):
        writer.add_attachment('late.txt', 'x')
    with open(path, 'rb') as f:
        got = {a.name: a for a in make_reader(f).iter_attachments()}
    assert got['notes.txt'].data == 'héllo'.encode() and got['notes.txt'].media_type == 'text/plain'
    assert got['blob.bin'].data == b'\x00\x01' and got['blob.bin'].log_time == 5
