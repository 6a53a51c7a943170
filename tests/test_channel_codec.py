"""The named-channel CDR codec (issue 9): its bytes are the middleware's, and what it reads is what was sent."""
from __future__ import annotations

import math
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

rclpy = pytest.importorskip('rclpy')
from builtin_interfaces.msg import Time  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from ehas_plant.runtime.channel_codec import ChannelCodec, parse_joint_state  # noqa: E402
from ehas_plant.runtime.message_guard import MessageGuard, Rejected  # noqa: E402
from ehas_plant.runtime.topics import command_channels, coil_channels, sensor_channels  # noqa: E402

names = st.lists(st.text(alphabet='abcxyz/_0123456789', max_size=20), max_size=40)
finite = st.floats(allow_nan=False, allow_infinity=False)
stamps = st.integers(min_value=0, max_value=2 ** 31 * 1_000_000_000 - 1)


def _msg(channels, values, stamp_ns, **extra) -> JointState:
    m = JointState()
    m.header.stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    m.name, m.position = list(channels), list(values)
    m.header.frame_id = extra.pop('frame_id', '')
    for k, v in extra.items():
        setattr(m, k, v)
    return m


@settings(max_examples=200, deadline=None)
@given(names, st.data(), stamps)
def test_encoded_bytes_are_the_message(channels, data, stamp_ns):
    """rclpy's own deserializer reads the codec's bytes as the message they stand for, and the codec reads
    rclpy's serialization of that message back to the same stamp and values."""
    values = data.draw(st.lists(finite, min_size=len(channels), max_size=len(channels)))
    codec = ChannelCodec(channels, '/t')
    raw = codec.encode(stamp_ns, values)
    assert len(raw) == codec.size
    assert deserialize_message(raw, JointState) == _msg(channels, values, stamp_ns)
    assert codec.decode(raw) == (stamp_ns, tuple(values))
    assert codec.decode(serialize_message(_msg(channels, values, stamp_ns))) == (stamp_ns, tuple(values))


@settings(max_examples=100, deadline=None)
@given(names, st.data(), stamps, st.text(max_size=12))
def test_the_general_reader_reads_any_joint_state(channels, data, stamp_ns, frame_id):
    """A frame id, velocities and efforts (another writer's JointState): the general reader gets every field as
    rclpy's deserializer does, and the codec still gives the position values of its channels."""
    n = len(channels)
    values = data.draw(st.lists(finite, min_size=n, max_size=n))
    vel = data.draw(st.lists(finite, max_size=n))
    eff = data.draw(st.lists(finite, max_size=n))
    m = _msg(channels, values, stamp_ns, velocity=vel, effort=eff, frame_id=frame_id)
    raw = serialize_message(m)
    got = parse_joint_state(raw)
    # a ROS string is a C string: rclpy's own round trip ends it at its first NUL (hypothesis found '\x00')
    carried = deserialize_message(raw, JointState).header.frame_id
    assert carried == frame_id.split('\x00', 1)[0]
    assert (got.stamp_ns, got.frame_id, got.name, got.position, got.velocity, got.effort) == \
        (stamp_ns, carried, list(channels), values, vel, eff)
    assert ChannelCodec(channels).decode(raw) == (stamp_ns, tuple(values))


def test_big_endian_cdr_is_read():
    """A big-endian XCDR1 writer (another middleware): the same sample as the little-endian bytes."""
    body = struct.pack('>iI', 7, 250) + struct.pack('>I', 1) + b'\0\0\0\0'      # stamp, frame_id '' (+3 pad)
    body += struct.pack('>I', 1) + struct.pack('>I', 4) + b'a/x\0'                # name ['a/x']
    body += struct.pack('>I', 1) + struct.pack('>d', 2.5)                       # position [2.5], at 32: aligned
    body += struct.pack('>II', 0, 0)                                             # velocity, effort
    raw = b'\x00\x00\x00\x00' + body
    assert ChannelCodec(['a/x']).decode(raw) == (7_000_000_250, (2.5,))


def test_a_typed_publisher_sends_the_codecs_bytes():
    """On the wire a typed rclpy publisher's JointState is byte for byte the codec's (so the fast path of
    :meth:`ChannelCodec.decode` serves typed writers too), and a bytes publisher's arrives unchanged."""
    rclpy.init()
    try:
        node = rclpy.create_node('codec_wire')
        pub = node.create_publisher(JointState, '/codec_wire', 10)
        sub = node.create_subscription(JointState, '/codec_wire', lambda m: None, 10, raw=True)
        channels = sensor_channels(['lower', 'upper'])
        codec = ChannelCodec(channels)
        values = [0.1, -2.0, 3.5e6, 1e-4]

        def take() -> bytes:
            end = time.monotonic() + 5.0
            while time.monotonic() < end:
                got = sub.handle.take_message(sub.msg_type, True)
                if got is not None:
                    return got[0]
                time.sleep(0.01)
            raise AssertionError('nothing arrived')
        pub.publish(_msg(channels, values, 123_456_789_012))
        assert take() == codec.encode(123_456_789_012, values)
        pub.publish(codec.encode(5, values))
        assert take() == codec.encode(5, values)
        node.destroy_node()
    finally:
        rclpy.shutdown()


@pytest.mark.parametrize('channels', [sensor_channels(['cylinder']), coil_channels(['lower', 'upper']),
                                      command_channels('valve07')])
def test_the_guard_refuses_what_the_typed_path_refuses(channels):
    """The same kinds and texts as the typed path: other channels, a value short, NaN and inf; and bytes that
    are no JointState are ``malformed``."""
    codec, guard, n = ChannelCodec(channels, '/t'), MessageGuard(), len(channels)
    good = [float(i) for i in range(n)]
    assert guard.sample(codec, codec.encode(9, good), '/t') == (9, tuple(good))
    assert guard.sample(codec, _msg(channels, good, 9), '/t') == (9, good)
    cases = {'channels': _msg(channels[::-1] + ['x'], good + [0.0], 9),
             'length': _msg(channels, good[:-1], 9),
             'non_finite': _msg(channels, good[:-1] + [math.nan], 9)}
    for kind, m in cases.items():
        for data in (m, serialize_message(m)):
            with pytest.raises(Rejected) as exc:
                guard.sample(codec, data, '/t')
            assert exc.value.kind == kind, (kind, type(data))
    with pytest.raises(Rejected) as exc:
        guard.sample(codec, codec.encode(9, good[:-1] + [-math.inf]), '/t')
    assert exc.value.kind == 'non_finite' and repr(channels[-1]) in str(exc.value)
    for junk in (b'', b'\x00\x01\x00\x00', codec.encode(9, good)[:-9], b'\x12\x34' + bytes(60)):
        with pytest.raises(Rejected) as exc:
            guard.sample(codec, junk, '/t')
        assert exc.value.kind == 'malformed', junk
    # huge finite values whose sum overflows are still finite
    assert guard.sample(codec, codec.encode(1, [1e308] * n), '/t')[1] == (1e308,) * n
