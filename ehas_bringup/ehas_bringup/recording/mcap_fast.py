"""mcap's :class:`~mcap.writer.Writer` with a cheaper ``add_message`` for chunked files (no ROS).

The library's ``add_message`` builds a ``Message`` record object and writes it field by field through
``RecordBuilder`` (seven small writes, a seek back for the length): 9.4 us per 300-byte message on this
machine, about a fifth of the whole recorder's work per message in a twelve-valve container (docs/timing.md,
"Shared inputs and the recorder"). :class:`FastWriter` writes the same record with one ``struct`` pack and
the payload, and keeps the same statistics and chunk message indexes, so the file is byte for byte the one
the library writes (``tests/test_mcap_fast.py`` compares the two). It reaches into the pinned mcap's
private state (the name-mangled ``_Writer__*`` attributes of mcap 1.6); :data:`FAST_PATH` is False where
those are not there, and the writer then falls back to the library's ``add_message``; a test fails loudly
when the pinned version loses the fast path.
"""
from __future__ import annotations

import struct
from typing import Any

from mcap.records import MessageIndex
from mcap.writer import Writer

__all__ = ['FAST_PATH', 'FastWriter']

#: MCAP message record: opcode 0x05, record length (u64), channel id (u16), sequence (u32), log time (u64),
#: publish time (u64), then the payload (MCAP specification, "Message")
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIXED = _MESSAGE.size - 9       # the record's fields before the payload: 22 bytes


def _has_fast_path() -> bool:
    from io import BytesIO

    from mcap.opcode import Opcode
    probe = Writer(BytesIO())
    chunk = getattr(probe, '_Writer__chunk_builder', None)
    return (Opcode.MESSAGE == _MESSAGE_OPCODE and chunk is not None
            and all(hasattr(probe, n) for n in ('_Writer__statistics', '_Writer__chunk_size',
                                                  '_Writer__finalize_chunk'))
            and all(hasattr(chunk, n) for n in ('num_messages', 'message_indices', 'message_start_time',
                                                'message_end_time', 'record_writer'))
            and hasattr(chunk.record_writer, '_buffer'))


#: whether this mcap has the private state :meth:`FastWriter.add_message` needs (mcap 1.6: yes)
FAST_PATH = _has_fast_path()


class FastWriter(Writer):
    """:class:`mcap.writer.Writer` whose ``add_message`` writes the record in one piece (chunked files)."""

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        chunk = getattr(self, '_Writer__chunk_builder', None) if FAST_PATH else None
        if chunk is None:
            super().add_message(channel_id, log_time, data, publish_time, sequence)
            return
        stats: Any = self._Writer__statistics
        if stats.message_count == 0:
            stats.message_start_time = log_time
        elif log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        if chunk.num_messages == 0:
            chunk.message_start_time = log_time
        elif log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        index = chunk.message_indices.get(channel_id)
        if not index:
            index = chunk.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buf = chunk.record_writer._buffer
        index.records.append((log_time, buf.tell()))
        chunk.num_messages += 1
        buf.write(_MESSAGE.pack(_MESSAGE_OPCODE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time,
                                publish_time))
        buf.write(data)
        if buf.tell() > self._Writer__chunk_size:
            self._Writer__finalize_chunk()
