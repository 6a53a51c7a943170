"""Recordings that stand alone: the run's description inside the MCAP, the run folder a rosbag2 bag, and
``ehas repair`` of a recording whose writer was killed.

Every repaired file is read back with two independent readers (``rosbags``' rosbag2 reader on the folder and
the ``mcap`` library's indexed reader) and compared message by message with what the complete chunks of the
original held.
"""
from __future__ import annotations

import io
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pytest

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

import yaml  # noqa: E402
from mcap.data_stream import ReadDataStream  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap.records import Chunk  # noqa: E402
from mcap.stream_reader import breakup_chunk  # noqa: E402
from mcap.records import Message  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbags.rosbag2 import Reader as BagReader  # noqa: E402

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from ehas_bringup.recording.mcap_reader import (attachments, is_complete, read_raw_messages, rig_description,  # noqa: E402
                                                run_info as read_run_info, summary)
from ehas_bringup.recording.mcap_repair import repair  # noqa: E402
from ehas_bringup.recording.mcap_writer import (BAG_METADATA_FILE, RIG_DESCRIPTION_ATTACHMENT, RIG_DESCRIPTION_TOPIC,  # noqa: E402
                                                RIG_DESCRIPTION_TYPE, RUN_INFO_ATTACHMENT, RecorderError,
                                                Rosbag2McapWriter, dump_qos_profiles, rig_description_qos, run_info)

REPO = Path(__file__).resolve().parents[1]
PKG_PATHS = [str(REPO / p) for p in ('ehas_plant', 'ehas_control', 'ehas_kinematics', 'ehas_bringup')]
RIG_YAML = (REPO / 'ehas_bringup' / 'config' / 'single_cylinder.yaml').read_text()
TOPICS = {'/ehas/joint_states': 'sensor_msgs/msg/JointState', '/clock': 'rosgraph_msgs/msg/Clock',
          '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}


def _subprocess_env(domain_id: int | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(PKG_PATHS + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


def _record(path: Path, rounds: int = 400, compression: str | None = None, chunk_size: int = 2048) -> Path:
    """A recording as the recorder writes one: attachments, the rig description first (flushed), then topics."""
    w = Rosbag2McapWriter(path, chunk_size=chunk_size, flush_interval_s=None, compression=compression,
                          custom_data={'ehas_version': 'test'})
    w.add_attachment(RUN_INFO_ATTACHMENT, yaml.safe_dump(run_info(['ehas', 'run', '--cycles', '1'])))
    w.add_attachment(RIG_DESCRIPTION_ATTACHMENT, RIG_YAML)
    w.add_topic(RIG_DESCRIPTION_TOPIC, RIG_DESCRIPTION_TYPE,
                qos_profiles_yaml=dump_qos_profiles([rig_description_qos()]))
    w.write(RIG_DESCRIPTION_TOPIC, serialize_message(String(data=RIG_YAML)), 0)
    w.flush()
    for topic, type_name in TOPICS.items():
        w.add_topic(topic, type_name)
    for i in range(rounds):
        t = 1_000_000 * (i + 1)
        stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
        js = JointState(name=['cylinder/position'], position=[0.001 * i])
        js.header.stamp = stamp
        w.write('/ehas/joint_states', serialize_message(js), t)
        w.write('/clock', serialize_message(Clock(clock=stamp)), t)
        if i % 10 == 0:
            diag = DiagnosticArray(status=[DiagnosticStatus(name=f'd{i}', message='x' * (i % 37))])
            w.write('/diagnostics', serialize_message(diag), t + 1)
    w.close()
    return w.path


# --------------------------------------------------------------------------- helpers on the original's layout

def _layout(path: Path):
    """(chunks, data_end_offset, summary_start, topic of channel id) of a complete file, each chunk as
    (start, end of record, end of its message indexes, [(topic, log_time, data), ...])."""
    data = path.read_bytes()
    with open(path, 'rb') as f:
        reader = make_reader(f)
        s = reader.get_summary()
    topics = {cid: ch.topic for cid, ch in s.channels.items()}
    chunks = []
    for ci in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset):
        start = ci.chunk_start_offset
        body = data[start + 9:start + ci.chunk_length]
        chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        msgs = [(topics[r.channel_id], r.log_time, bytes(r.data)) for r in breakup_chunk(chunk, validate_crc=True)
                if isinstance(r, Message)]
        chunks.append((start, start + ci.chunk_length, start + ci.chunk_length + ci.message_index_length, msgs))
    (summary_start,) = struct.unpack_from('<Q', data, len(data) - 8 - 29 + 9)
    return chunks, summary_start - 13, summary_start


def _by_topic(messages) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    for topic, t, data in messages:
        out.setdefault(topic, []).append((t, data))
    return {k: sorted(v) for k, v in out.items()}


def _read_bag(folder: Path):
    """Every message of a rosbag2 folder via rosbags, and its per-topic counts from metadata.yaml."""
    with BagReader(folder) as reader:
        msgs = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert reader.message_count == len(msgs)
    return msgs, counts


def _read_mcap(path: Path):
    """Every message via the mcap library's indexed reader (CRCs checked), and the summary's per-topic counts."""
    with open(path, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        s = reader.get_summary()
        msgs = [(ch.topic, m.log_time, bytes(m.data)) for _sc, ch, m in reader.iter_messages(log_time_order=False)]
    # every channel, with the ones that got no message at 0 (as rosbag2's metadata lists them; the mcap
    # library's statistics leave them out)
    counts = {ch.topic: 0 for ch in s.channels.values()}
    for cid, n in s.statistics.channel_message_counts.items():
        counts[s.channels[cid].topic] = counts.get(s.channels[cid].topic, 0) + n
    assert s.statistics.message_count == len(msgs)
    return msgs, counts, s


def _check_crcs(path: Path) -> None:
    """The data section's CRC in DataEnd and the summary CRC in the footer, recomputed from the bytes."""
    data = path.read_bytes()
    assert data[-8:] == b'\x89MCAP0\r\n'
    footer = data[-8 - 29:-8]
    assert footer[0] == 0x02
    summary_start, offsets_start, crc = struct.unpack_from('<QQI', footer, 9)
    data_end = summary_start - 13
    assert data[data_end] == 0x0F
    (data_crc,) = struct.unpack_from('<I', data, data_end + 9)
    assert data_crc == zlib.crc32(data[:data_end])
    assert offsets_start > summary_start
    assert crc == zlib.crc32(data[summary_start:len(data) - 8 - 4])


def _counts(messages) -> dict[str, int]:
    out: dict[str, int] = {}
    for topic, _t, _d in messages:
        out[topic] = out.get(topic, 0) + 1
    return out


# --------------------------------------------------------------------------- description and bag folder

def test_description_attachments_and_bag_folder(tmp_path):
    path = _record(tmp_path / 'run' / 'run.mcap')
    assert is_complete(path)
    assert rig_description(path) == RIG_YAML
    info = read_run_info(path)
    assert info['command_line'] == 'ehas run --cycles 1' and info['version'] and info['source'] in ('git', 'package')
    att = attachments(path)
    assert set(att) == {RIG_DESCRIPTION_ATTACHMENT, RUN_INFO_ATTACHMENT}
    assert att[RIG_DESCRIPTION_ATTACHMENT].media_type == 'application/yaml'
    # the latched topic carries the same text, as the file's first message
    first = next(iter(read_raw_messages(path)))
    assert first.topic == RIG_DESCRIPTION_TOPIC and first.type_name == RIG_DESCRIPTION_TYPE
    info = summary(path)
    assert info['topics'][RIG_DESCRIPTION_TOPIC]['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert info['attachments'] == [RUN_INFO_ATTACHMENT, RIG_DESCRIPTION_ATTACHMENT]
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(path.read_bytes()[:path.stat().st_size // 2])   # streamed: the same attachments
    assert summary(cut)['attachments'] == info['attachments'] and rig_description(cut) == RIG_YAML

    # the folder is a rosbag2 bag: rosbags reads every message; counts equal the MCAP's
    meta = yaml.safe_load((path.parent / BAG_METADATA_FILE).read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap' and meta['relative_file_paths'] == ['run.mcap']
    assert meta['custom_data'] == {'ehas_version': 'test'}
    bag_msgs, bag_counts = _read_bag(path.parent)
    mcap_msgs, mcap_counts, s = _read_mcap(path)
    assert bag_counts == mcap_counts == _counts(mcap_msgs) == _counts(bag_msgs)
    assert _by_topic(bag_msgs) == _by_topic(mcap_msgs)
    assert meta['message_count'] == len(mcap_msgs) == 1 + 400 + 400 + 40
    assert {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']} == mcap_counts
    assert meta['starting_time']['nanoseconds_since_epoch'] == 0
    assert meta['duration']['nanoseconds'] == 400 * 1_000_000
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in meta['topics_with_message_count']}
    assert qos[RIG_DESCRIPTION_TOPIC] == [rig_description_qos()]


def test_metadata_yaml_of_another_bag_is_left_alone(tmp_path):
    first = _record(tmp_path / 'a.mcap', rounds=5)
    before = (tmp_path / BAG_METADATA_FILE).read_text()
    w = Rosbag2McapWriter(tmp_path / 'b.mcap')
    w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    w.close()
    assert w.bag_metadata_path is None and 'another bag' in w.bag_metadata_note
    assert (tmp_path / BAG_METADATA_FILE).read_text() == before
    assert _read_bag(tmp_path)[1][RIG_DESCRIPTION_TOPIC] == 1 and first.exists()
    # the same name again (overwrite): its own metadata.yaml is rewritten
    w = Rosbag2McapWriter(tmp_path / 'a.mcap', overwrite=True)
    w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    w.write('/clock', serialize_message(Clock()), 5)
    w.close()
    assert w.bag_metadata_path == tmp_path / BAG_METADATA_FILE
    assert _read_bag(tmp_path)[1] == {'/clock': 1}


# --------------------------------------------------------------------------- repair

CUTS = ['inside_first_attachment', 'inside_chunk', 'inside_message_index', 'between_chunks', 'before_data_end',
        'inside_summary']


def _cut_at(kind: str, chunks, data_end: int, summary_start: int, header_end: int) -> int:
    k = len(chunks) // 2
    start, rec_end, idx_end, _ = chunks[k]
    return {'inside_first_attachment': header_end + 20,
            'inside_chunk': start + (rec_end - start) // 2,
            'inside_message_index': rec_end + 3,
            'between_chunks': idx_end,
            'before_data_end': data_end,
            'inside_summary': summary_start + 40}[kind]


@pytest.mark.parametrize('compression', [None, 'zstd'])
@pytest.mark.parametrize('kind', CUTS)
def test_repair_of_a_truncated_recording(tmp_path, kind, compression):
    original = _record(tmp_path / 'orig' / 'run.mcap', compression=compression)
    data = original.read_bytes()
    chunks, data_end, summary_start = _layout(original)
    assert len(chunks) > 10
    header_end = 8 + 9 + struct.unpack_from('<Q', data, 9)[0]
    cut = _cut_at(kind, chunks, data_end, summary_start, header_end)
    kept_chunks = [c for c in chunks if c[1] <= cut]
    expected = [m for c in kept_chunks for m in c[3]]
    if kind == 'inside_chunk':
        assert 0 < len(kept_chunks) < len(chunks)

    run = tmp_path / 'killed'
    run.mkdir()
    path = run / 'run.mcap'
    path.write_bytes(data[:cut])
    assert not is_complete(path)
    res = repair(path)
    assert not res.already_complete and res.output == path and res.backup == run / 'run.mcap.orig'
    assert res.backup.read_bytes() == data[:cut]            # the original is kept, byte for byte
    assert res.message_count == len(expected) and res.chunks_kept == len(kept_chunks)
    assert res.bytes_kept + res.bytes_dropped == cut
    if kind == 'inside_chunk':
        assert res.bytes_dropped == cut - chunks[len(chunks) // 2][0]     # exactly the partial chunk
    if kind == 'inside_message_index':
        assert res.bytes_dropped == 3
    if kind == 'between_chunks':
        assert res.bytes_dropped == 0
    if kind == 'inside_first_attachment':
        assert res.attachments_kept == [] and res.message_count == 0
    else:
        assert res.attachments_kept == [RUN_INFO_ATTACHMENT, RIG_DESCRIPTION_ATTACHMENT]
        assert rig_description(path) == RIG_YAML and read_run_info(path)['command_line'] == 'ehas run --cycles 1'
    _check_crcs(path)
    assert is_complete(path)

    # two independent readers see exactly the complete chunks' messages: none lost, none invented
    mcap_msgs, mcap_counts, s = _read_mcap(path)
    bag_msgs, bag_counts = _read_bag(run)
    assert _by_topic(mcap_msgs) == _by_topic(bag_msgs) == _by_topic(expected)
    assert {k: v for k, v in mcap_counts.items() if v} == _counts(expected)
    assert {k: v for k, v in bag_counts.items() if v} == _counts(expected)
    assert {k: v for k, v in res.topics.items() if v} == _counts(expected)
    assert len(s.chunk_indexes) == len(kept_chunks)
    meta = yaml.safe_load((run / BAG_METADATA_FILE).read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == len(expected) and meta['relative_file_paths'] == ['run.mcap']
    if expected:
        assert meta['starting_time']['nanoseconds_since_epoch'] == min(t for _, t, _ in expected)
    with open(path, 'rb') as f:
        rosbag2 = [m for m in make_reader(f).iter_metadata() if m.name == 'rosbag2']
    assert len(rosbag2) == 1
    assert yaml.safe_load(rosbag2[0].metadata['serialized_metadata'])['message_count'] == len(expected)

    again = repair(path)
    assert again.already_complete and again.output is None and again.message_count == len(expected)


def test_repair_stops_at_a_damaged_chunk_and_can_write_elsewhere(tmp_path):
    original = _record(tmp_path / 'orig' / 'run.mcap')
    data = bytearray(original.read_bytes())
    chunks, _data_end, _ss = _layout(original)
    k = 5
    start, rec_end, _idx_end, _ = chunks[k]
    data[(start + rec_end) // 2] ^= 0xFF                    # one flipped bit pattern inside chunk k's records
    cut = chunks[k + 3][1]
    killed = tmp_path / 'killed.mcap'
    killed.write_bytes(bytes(data[:cut]))
    out = tmp_path / 'elsewhere' / 'fixed.mcap'
    res = repair(killed, out)
    assert res.output == out and res.backup is None and killed.read_bytes() == bytes(data[:cut])
    assert 'damaged chunk' in res.stop_reason and 'CRC' in res.stop_reason
    expected = [m for c in chunks[:k] for m in c[3]]
    assert res.bytes_dropped == cut - start
    assert _by_topic(_read_mcap(out)[0]) == _by_topic(expected)
    assert _by_topic(_read_bag(out.parent)[0]) == _by_topic(expected)
    with pytest.raises(RecorderError, match='exists'):
        repair(killed, out)


def test_repair_errors_and_the_cli(tmp_path, capsys):
    from ehas_bringup.cli import main
    with pytest.raises(RecorderError, match='no such file'):
        repair(tmp_path / 'nosuch.mcap')
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    with pytest.raises(RecorderError, match='not an MCAP file'):
        repair(junk)
    assert main(['repair', str(tmp_path / 'nosuch.mcap')]) == 2
    assert f'no such file: {tmp_path / "nosuch.mcap"}' in capsys.readouterr().err
    original = _record(tmp_path / 'run' / 'run.mcap', rounds=200)
    data = original.read_bytes()
    original.write_bytes(data[:len(data) * 2 // 3])
    assert main(['repair', str(original.parent), '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['output'] == str(original) and out['backup'] == str(original) + '.orig'
    assert out['messages_per_topic'][RIG_DESCRIPTION_TOPIC] == 1
    assert sum(out['messages_per_topic'].values()) == out['message_count'] > 1
    assert main(['repair', str(original)]) == 0
    assert 'already complete' in capsys.readouterr().out
    before = _by_topic(_read_mcap(original)[0])
    assert main(['repair', str(original), '--force', '--json']) == 0      # rebuilt anyway: the same messages
    forced = json.loads(capsys.readouterr().out)
    assert forced['backup'] == str(original) + '.orig.1' and forced['message_count'] == out['message_count']
    assert _by_topic(_read_mcap(original)[0]) == before == _by_topic(_read_bag(original.parent)[0])


def test_repair_refuses_a_file_a_live_writer_holds(tmp_path):
    w = Rosbag2McapWriter(tmp_path / 'live.mcap', flush_interval_s=None)
    w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    w.write('/clock', serialize_message(Clock()), 1)
    w.flush()
    with pytest.raises(RecorderError, match='still being written'):
        repair(w.path)
    with pytest.raises(RecorderError, match='being written by another process'):
        Rosbag2McapWriter(w.path, overwrite=True)   # and a second writer neither truncates nor joins it
    assert [r.log_time_ns for r in read_raw_messages(w.path)] == [1]
    w.close()
    assert repair(w.path).already_complete


# --------------------------------------------------------------------------- a real recorder, killed

def _domain_id(offset: int) -> int:
    return 100 + (os.getpid() * 11 + offset) % 100


def _recorder_and_a_node(tmp_path: Path, parameters: dict, domain_offset: int, name: str):
    """A recorder node in its own process with ``parameters`` (a params file), and an rclpy node of this test in
    the same private domain: (process, context, node)."""
    import rclpy
    from rclpy.context import Context
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'/recorder': {'ros__parameters': parameters}}))
    domain = _domain_id(domain_offset)
    proc = subprocess.Popen([sys.executable, '-m', 'ehas_bringup.recording.recorder_node', '--ros-args',
                             '--params-file', str(params)], env=_subprocess_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    return proc, context, rclpy.create_node(name, context=context)


def test_killed_recorder_node_is_repaired(tmp_path):
    """The recorder node, given a rig description, publishes it latched; SIGKILLed after every message is on disk
    (its time-based flush), the file keeps the description and ``repair`` makes it a bag again."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    n = 500
    output = tmp_path / 'rec' / 'run.mcap'
    proc, context, node = _recorder_and_a_node(tmp_path, {
        'output': str(output), 'topics': ['/ehas/joint_states'], 'flush_interval': 0.2,
        'rig_description': RIG_YAML, 'run_info': yaml.safe_dump({'version': 'v-test', 'command_line': 'ehas run'})},
        3, 'recorder_test')
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    latched: list[str] = []
    node.create_subscription(String, RIG_DESCRIPTION_TOPIC, lambda m: latched.append(m.data), QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    pub = node.create_publisher(JointState, '/ehas/joint_states', QoSProfile(depth=n))

    def spin_until(pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not pred():
            executor.spin_once(timeout_sec=0.05)
        return pred()

    def on_disk() -> int:
        return sum(1 for r in read_raw_messages(output, topics=['/ehas/joint_states'])) if output.exists() else 0

    try:
        subscribed = spin_until(lambda: pub.get_subscription_count() > 0 and bool(latched), 60)
        if subscribed:
            for i in range(n):
                pub.publish(JointState(name=['c'], position=[float(i)]))
        flushed = subscribed and spin_until(lambda: on_disk() == n, 60)
    finally:
        proc.send_signal(signal.SIGKILL)
        out, _ = proc.communicate(timeout=30)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert subscribed, f'recorder never subscribed or never published the description:\n{out}'
    assert latched == [RIG_YAML]                      # a transient-local reader gets the description once
    assert flushed, f'{on_disk()} of {n} messages on disk:\n{out}'
    assert proc.returncode == -signal.SIGKILL
    assert not is_complete(output) and not (output.parent / BAG_METADATA_FILE).exists()
    assert rig_description(output) == RIG_YAML       # the attachment survives the kill

    res = repair(output)
    assert res.topics == {RIG_DESCRIPTION_TOPIC: 1, '/ehas/joint_states': n}
    assert res.attachments_kept == [RUN_INFO_ATTACHMENT, RIG_DESCRIPTION_ATTACHMENT]
    bag_msgs, counts = _read_bag(output.parent)
    assert counts == {RIG_DESCRIPTION_TOPIC: 1, '/ehas/joint_states': n}
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    positions = [store.deserialize_cdr(d, 'sensor_msgs/msg/JointState').position[0]
                 for topic, _t, d in sorted(bag_msgs, key=lambda m: m[1]) if topic == '/ehas/joint_states']
    assert positions == [float(i) for i in range(n)]
    assert _counts(_read_mcap(output)[0]) == counts
    meta = yaml.safe_load((output.parent / BAG_METADATA_FILE).read_text())['rosbag2_bagfile_information']
    assert meta['custom_data']['ehas_version'] == 'v-test'


def test_batched_recorder_keeps_every_message_at_its_reception_time(tmp_path):
    """On the system clock the recorder takes its messages in batches (``batch_period``); each keeps its own
    DDS reception time as log time (not the time of the batch's take), every message is written, and a
    reader gets them in log-time order."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile

    batch, n = 0.08, 300
    output = tmp_path / 'batched.mcap'
    topics = ['/ehas/a', '/ehas/b']
    proc, context, node = _recorder_and_a_node(tmp_path, {'output': str(output), 'topics': topics,
                                                          'batch_period': batch}, 5, 'batch_test')
    pubs = [node.create_publisher(JointState, t, QoSProfile(depth=n)) for t in topics]
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and not all(p.get_subscription_count() for p in pubs):
            time.sleep(0.05)
        subscribed = all(p.get_subscription_count() for p in pubs)
        time.sleep(0.6)      # the recorder's subscriptions matched our publishers too
        for i in range(n if subscribed else 0):
            for p in pubs:
                p.publish(JointState(name=['c'], position=[float(i)]))
            time.sleep(1e-3)
        for p in pubs:
            p.wait_for_all_acked(Duration(seconds=10))
        time.sleep(0.3)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert subscribed, out
    assert proc.returncode == 0, out
    raw = list(read_raw_messages(output, topics=topics))
    assert {t: sum(r.topic == t for r in raw) for t in topics} == {t: n for t in topics}, out
    lags = sorted(r.log_time_ns - r.publish_time_ns for r in raw)
    assert lags[0] >= 0                                       # received after it was sent (one clock)
    # the take of a batch comes up to batch_period after the message; its reception within a few ms
    assert lags[len(lags) // 2] < 0.25 * batch * 1e9, lags[len(lags) // 2]
    logs = [r.log_time_ns for r in raw]
    assert logs == sorted(logs)                               # read in log-time order


# --------------------------------------------------------------------------- a real run

@pytest.fixture(scope='module')
def graph_run(tmp_path_factory):
    if not os.environ.get('EHAS_ROOT'):
        pytest.skip('needs the ./ehas environment (the node graph)')
    from ehas_bringup.bringup import run_graph
    from ehas_plant.rig.description import load_rig
    rig = load_rig('single_cylinder').with_options(controller='osffpi', frequency=1.0, cycles=1)
    res = run_graph(rig, mode='lockstep', run_root=tmp_path_factory.mktemp('run'), progress=False)
    assert res.ok, res.problems
    return rig, res


def test_a_run_folder_is_a_bag_that_carries_its_rig(graph_run):
    from ehas_bringup.bringup import effective_raw
    from ehas_bringup.recording.mcap_writer import software_version
    rig, res = graph_run
    assert yaml.safe_load(rig_description(res.mcap)) == effective_raw(rig)
    topic = [r for r in read_raw_messages(res.mcap, topics=[RIG_DESCRIPTION_TOPIC])]
    assert len(topic) == 1
    from ehas_bringup.recording.mcap_reader import decode_string_cdr
    assert decode_string_cdr(topic[0].data) == rig_description(res.mcap)
    info = read_run_info(res.mcap)
    assert info['version'] == software_version()['version'] and info['mode'] == 'lockstep'
    assert info['command_line'] and info['rig'] == 'single_cylinder'
    bag_msgs, bag_counts = _read_bag(res.run_dir)
    mcap_msgs, mcap_counts, _s = _read_mcap(res.mcap)
    # a topic subscribed but silent in this run (/parameter_events when every node declared its parameters
    # before the recorder matched) is listed in both with 0 messages
    assert bag_counts == mcap_counts
    assert {k: v for k, v in mcap_counts.items() if v} == _counts(bag_msgs) == _counts(mcap_msgs)
    assert mcap_counts[RIG_DESCRIPTION_TOPIC] == 1 and mcap_counts['/ehas/measurements'] == res.ticks


def test_analyze_and_identify_work_from_the_mcap_alone(graph_run, tmp_path, capsys):
    from ehas_bringup.reports import identification as identify_report
    from ehas_bringup.analysis.run import AnalysisError, analyze
    from ehas_bringup.cli import main
    _rig, res = graph_run
    copy = tmp_path / 'copy.mcap'
    shutil.copy(res.mcap, copy)
    assert main(['analyze', str(copy), '--json', '--no-plots']) == 0
    alone = json.loads(capsys.readouterr().out)
    want = analyze(res.mcap)
    assert alone['indices'] == want['indices'] and alone['rig'] == 'single_cylinder'
    rig, _problem = identify_report.problem_of(str(copy), 'osff')
    assert rig.controller.type == 'osffpi'
    assert main(['analyze', str(tmp_path / 'nosuch.mcap')]) == 2
    assert f'no such file: {tmp_path / "nosuch.mcap"}' in capsys.readouterr().err

    # a recording made before recordings carried their rig: params.yaml beside it is the fallback
    old = tmp_path / 'old' / 'run.mcap'
    w = Rosbag2McapWriter(old)
    types = {t: v['type'] for t, v in summary(res.mcap)['topics'].items() if t != RIG_DESCRIPTION_TOPIC}
    for t, ty in types.items():
        w.add_topic(t, ty)
    for r in read_raw_messages(res.mcap):
        if r.topic != RIG_DESCRIPTION_TOPIC:
            w.write(r.topic, r.data, r.log_time_ns, r.publish_time_ns)
    w.close()
    assert rig_description(old) is None
    with pytest.raises(AnalysisError, match='carries no rig description'):
        analyze(old)
    shutil.copy(res.run_dir / 'params.yaml', old.parent / 'params.yaml')
    assert analyze(old)['indices'] == want['indices']


def test_software_version_without_git_is_the_package_version(tmp_path, monkeypatch):
    from ehas_bringup.recording.mcap_writer import software_version
    software_version.cache_clear()
    try:
        if (REPO / '.git').exists() and shutil.which('git'):
            with_git = software_version()
            assert with_git['source'] == 'git' and len(with_git['commit']) == 40
        software_version.cache_clear()
        monkeypatch.setenv('EHAS_ROOT', str(tmp_path))            # no checkout there
        plain = software_version()
        assert plain['source'] in ('package', 'package.xml') and plain['version'] == '0.1.0' and not plain['commit']
    finally:
        software_version.cache_clear()
