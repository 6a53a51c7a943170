"""The recorder's MCAP message path (:mod:`ehas_bringup.recording.mcap_fast`): the same file, byte for byte, as mcap's
own ``Writer.add_message``, with any channels, sizes, times and compression; and the fast path active on
the pinned mcap (the test fails loudly the day an mcap upgrade loses it)."""
from __future__ import annotations

import io

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ehas_bringup.recording import mcap_fast
from ehas_bringup.recording.mcap_fast import FastWriter

MESSAGES = st.lists(st.tuples(st.integers(0, 2), st.integers(0, 2**40), st.binary(max_size=700),
                              st.integers(0, 2**40), st.integers(0, 2**32 - 1)), max_size=120)


def _write(cls: type, messages: list, chunk_size: int, compression: CompressionType) -> bytes:
    out = io.BytesIO()
    w = cls(out, chunk_size=chunk_size, compression=compression)
    w.start('ros2', 'ehas-test')
    schema = w.register_schema('sensor_msgs/msg/JointState', 'ros2msg', b'float64[] position')
    channels = [w.register_channel(f'/t{i}', 'cdr', schema, {'k': str(i)}) for i in range(3)]
    for ch, log, data, pub, seq in messages:
        w.add_message(channels[ch], log, data, pub, seq)
    w.finish()
    return out.getvalue()


def test_the_fast_path_is_active_on_the_pinned_mcap():
    assert mcap_fast.FAST_PATH, 'mcap changed its Writer internals: FastWriter falls back to add_message'


@settings(max_examples=60, deadline=None)
@given(messages=MESSAGES, chunk_size=st.sampled_from([64, 1024, 65536]),
       compression=st.sampled_from([CompressionType.NONE, CompressionType.ZSTD, CompressionType.LZ4]))
def test_same_bytes_as_the_library(messages, chunk_size, compression):
    assert _write(FastWriter, messages, chunk_size, compression) == _write(Writer, messages, chunk_size, compression)


def test_the_file_reads_back_in_log_time_order():
    msgs = [(k % 3, 1000 - k, bytes([k]) * (k + 1), 5 + k, k) for k in range(50)]
    data = _write(FastWriter, msgs, 256, CompressionType.NONE)
    got = [(ch.topic, m.log_time, m.data, m.publish_time, m.sequence)
           for _s, ch, m in make_reader(io.BytesIO(data)).iter_messages(log_time_order=True)]
    want = sorted(((f'/t{c}', lt, d, pt, sq) for c, lt, d, pt, sq in msgs), key=lambda r: r[1])
    assert got == want


def test_fallback_without_the_private_state_writes_the_same(monkeypatch):
    msgs = [(k % 2, k, b'abc' * k, k, k) for k in range(40)]
    fast = _write(FastWriter, msgs, 128, CompressionType.NONE)
    monkeypatch.setattr(mcap_fast, 'FAST_PATH', False)
    assert _write(FastWriter, msgs, 128, CompressionType.NONE) == fast


@pytest.mark.parametrize('use_chunking', [False])
def test_an_unchunked_file_takes_the_library_path(use_chunking):
    out = io.BytesIO()
    w = FastWriter(out, use_chunking=use_chunking)
    w.start()
    ch = w.register_channel('/t', 'cdr', 0)
    w.add_message(ch, 1, b'x', 1)
    w.finish()
    assert [m.data for _s, _c, m in make_reader(io.BytesIO(out.getvalue())).iter_messages()] == [b'x']
