"""Serialized CDR of the rig's named-channel messages, without building a message object (issue 9; no rclpy).

Every rig topic is a ``sensor_msgs/JointState`` whose ``name`` is fixed for the run (:mod:`ehas_plant.runtime.topics`),
so all of a topic's bytes but the stamp and the position values are the same from tick to tick. A
:class:`ChannelCodec` lays that message out once and then

* :meth:`~ChannelCodec.encode` writes a sample as the fixed bytes with the stamp and the values packed in
  (what rclpy's publisher sends as it is when given ``bytes``), and
* :meth:`~ChannelCodec.decode` reads the stamp and the values of a sample that has exactly the expected
  layout by two ``struct`` reads and one comparison of the fixed bytes. Any other sample (another name list,
  a frame id, velocities, a big-endian or XCDR2 writer) goes through :func:`parse_joint_state`, the general
  reader, and is then checked like a typed message; bytes that are no JointState are refused as
  ``malformed``.

Measured on this machine (``tests/test_channel_codec.py`` checks the bytes, ``./ehas bench --message-path``
the costs): a 10-channel JointState built, published, taken and read as a message object costs about 6x the
same sample as bytes. The layout is XCDR1 (the encapsulation rmw_fastrtps writes for ROS types): a 4-byte
encapsulation header, then the body with every primitive aligned to its size from the body's start.
"""
from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import lru_cache
from typing import NamedTuple

from .message_guard import Rejected

__all__ = ['ChannelCodec', 'JointStateSample', 'parse_joint_state', 'CDR_LE', 'CDR_BE', 'CDR2_LE', 'CDR2_BE']

# encapsulation identifiers (first two bytes, big-endian; the next two are options)
CDR_BE, CDR_LE, CDR2_BE, CDR2_LE = 0x0000, 0x0001, 0x0006, 0x0007
_STAMP = struct.Struct('<iI')


class JointStateSample(NamedTuple):
    """What a general read of a ``sensor_msgs/JointState`` gives."""
    stamp_ns: int
    frame_id: str
    name: list[str]
    position: list[float]
    velocity: list[float]
    effort: list[float]


class _Writer:
    """Little-endian XCDR1 body writer (alignment from the body's start)."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def align(self, n: int) -> None:
        self.buf += b'\0' * (-len(self.buf) % n)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack('<I', v)

    def string(self, s: str) -> None:
        raw = s.encode('utf-8') + b'\0'
        self.u32(len(raw))
        self.buf += raw


class ChannelCodec:
    """A ``sensor_msgs/JointState`` with the fixed channel ``names``, empty frame id, velocity and effort.

    ``encode(stamp_ns, values) -> bytes``; ``decode(data) -> (stamp_ns, values)`` or :class:`Rejected`
    (``channels``, ``length``, ``malformed``: the message is not one this topic carries). Non-finite values are
    the caller's check (:meth:`~ehas_plant.runtime.message_guard.MessageGuard.finite`).
    """

    def __init__(self, names: Sequence[str], topic: str = '') -> None:
        self.names = [str(n) for n in names]
        self.topic = topic
        n = len(self.names)
        w = _Writer()
        w.buf += struct.pack('<iI', 0, 0)    # header.stamp (sec, nanosec)
        w.string('')                          # header.frame_id
        w.u32(n)                              # name[]
        for s in self.names:
            w.string(s)
        w.u32(n)                              # position[]: count, then float64 aligned to 8
        if n:
            w.align(8)
        self._values_at = 4 + len(w.buf)
        self._values = struct.Struct(f'<{n}d')
        body_head = bytes(w.buf)
        w.buf += b'\0' * (8 * n)
        w.u32(0)                              # velocity[]
        w.u32(0)                              # effort[]
        self._tail = bytes(w.buf[len(body_head) + 8 * n:])
        self._head = struct.pack('>HH', CDR_LE, 0) + body_head
        self._fixed_head = self._head[12:]    # what follows the stamp, up to the values
        self.size = len(self._head) + 8 * n + len(self._tail)
        self._tail_at = self._values_at + 8 * n
        self._pre = self._head[:4]
        self._last_in: object = None          # decode's newest input (kept: its id is not reused) and result
        self._last_out: tuple[int, tuple[float, ...]] = (0, ())

    def encode(self, stamp_ns: int, values: Sequence[float]) -> bytes:
        """The serialized message of one sample (``len(values)`` must be the channel count)."""
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        return b''.join((self._pre, _STAMP.pack(sec, nsec), self._fixed_head, self._values.pack(*values), self._tail))

    def decode(self, data: bytes) -> tuple[int, tuple[float, ...]]:
        """(stamp [ns], values in channel order) of a serialized JointState of this topic. The same ``bytes``
        object a second time (the readers of a container's :class:`~ehas_plant.runtime.spin.SharedInput`, each
        with the codec of :func:`shared_codec`) gives the first call's result without reading it again."""
        if data is self._last_in:
            return self._last_out
        out = self._decode(data)
        if type(data) is bytes:        # immutable: the next reader of the same object gets the same values
            self._last_in, self._last_out = data, out
        return out

    def _decode(self, data: bytes) -> tuple[int, tuple[float, ...]]:
        if (len(data) == self.size and data[:4] == self._pre
                and data[12:self._values_at] == self._fixed_head and data[self._tail_at:] == self._tail):
            sec, nsec = _STAMP.unpack_from(data, 4)
            return sec * 1_000_000_000 + nsec, self._values.unpack_from(data, self._values_at)
        msg = parse_joint_state(data, self.topic)
        if msg.name != self.names:
            raise Rejected('channels', f'{self.topic}: channels {msg.name} do not match the expected {self.names}')
        if len(msg.position) != len(self.names):
            raise Rejected('length', f'{self.topic}: {len(msg.position)} values for {len(self.names)} channels')
        return msg.stamp_ns, tuple(msg.position)


def parse_joint_state(data: bytes, topic: str = '') -> JointStateSample:
    """Read any serialized ``sensor_msgs/JointState`` (XCDR1 or XCDR2, either byte order); :class:`Rejected`
    ``malformed`` when the bytes are not one."""
    try:
        return _parse(memoryview(data))
    except (struct.error, ValueError, IndexError, UnicodeDecodeError) as exc:
        raise Rejected('malformed', f'{topic}: {len(data)} bytes that are no sensor_msgs/JointState ({exc})') from None


def _parse(buf: memoryview) -> JointStateSample:
    kind = struct.unpack_from('>H', buf, 0)[0]
    if kind not in (CDR_BE, CDR_LE, CDR2_BE, CDR2_LE):
        raise ValueError(f'encapsulation 0x{kind:04x} is not plain CDR')
    end = '<' if kind in (CDR_LE, CDR2_LE) else '>'
    max_align = 8 if kind in (CDR_BE, CDR_LE) else 4
    body = buf[4:]
    pos = 0

    def align(n: int) -> None:
        nonlocal pos
        pos += -pos % min(n, max_align)

    def u32() -> int:
        nonlocal pos
        align(4)
        v = struct.unpack_from(end + 'I', body, pos)[0]
        pos += 4
        return v

    def string() -> str:
        nonlocal pos
        n = u32()
        if n == 0 or pos + n > len(body) or body[pos + n - 1] != 0:
            raise ValueError('bad string')
        s = bytes(body[pos:pos + n - 1]).decode('utf-8')
        pos += n
        return s

    def doubles() -> list[float]:
        nonlocal pos
        n = u32()
        if n:
            align(8)
        if pos + 8 * n > len(body):
            raise ValueError('sequence runs past the end')
        v = list(struct.unpack_from(f'{end}{n}d', body, pos))
        pos += 8 * n
        return v

    sec = struct.unpack_from(end + 'i', body, 0)[0]
    nsec = struct.unpack_from(end + 'I', body, 4)[0]
    pos = 8
    frame_id = string()
    count = u32()
    if count > len(body):
        raise ValueError('name count runs past the end')
    names = [string() for _ in range(count)]
    position, velocity, effort = doubles(), doubles(), doubles()
    return JointStateSample(sec * 1_000_000_000 + nsec, frame_id, names, position, velocity, effort)


@lru_cache(maxsize=256)
def _shared(names: tuple[str, ...], topic: str) -> ChannelCodec:
    return ChannelCodec(names, topic)


def shared_codec(names: Sequence[str], topic: str = '') -> ChannelCodec:
    """The process's one :class:`ChannelCodec` of a topic layout: the nodes of a container that read the same
    topic decode each message once (:meth:`ChannelCodec.decode` keeps its newest result)."""
    return _shared(tuple(str(n) for n in names), topic)
