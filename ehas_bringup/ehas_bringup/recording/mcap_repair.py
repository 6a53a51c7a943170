"""``ehas repair RUN.mcap``: rebuild the summary and index of a recording whose writer was killed.

No rclpy here. A writer killed outright (SIGKILL, a crash, a power cut with the
kernel's pages on disk) leaves an MCAP file with no summary, no footer, no
``rosbag2`` metadata record and maybe a partial last record (a chunk being
written, the message indexes after a chunk, a summary half written). Readers
that need the index (``rosbags``, ``mcap``'s seeking reader, ``ros2 bag
play``) refuse it; a streaming reader reads its complete chunks.

What :func:`repair` does:

1. Scans the file record by record from the start. A record is kept if it is
   complete and sound: a chunk must decompress to its stated size, match its
   CRC (when it has one) and consist of whole schema/channel/message records
   whose channels are defined; an attachment must match its CRC. The scan stops
   at the first record that is cut off or damaged, at the ``DataEnd`` record or
   at a summary record: everything from there on (the partial tail, a damaged
   chunk and what follows it, a half-written summary) is dropped and counted.
2. Writes a new file: the magic and header, then every kept record *verbatim*
   in file order (chunks byte for byte, not recompressed), each chunk followed by
   message index records regenerated from its contents (the original ones are
   dropped: the last chunk's may be cut off), then a ``rosbag2`` metadata record
   rebuilt from the kept messages (unless the file kept its own), ``DataEnd``
   with the data section's CRC, the summary (schemas, channels, statistics,
   chunk, attachment and metadata indexes, summary offsets), the footer with
   its CRC and the closing magic. Nothing is invented: every message of the
   repaired file is a message of a complete chunk of the original.
3. Rewrites the rosbag2 ``metadata.yaml`` beside the repaired file
   (:func:`ehas_bringup.recording.mcap_writer.write_bag_metadata_file`; one that belongs
   to another bag is left alone).

Where the result goes: by default *in place with a backup*: the original file
is renamed ``RUN.mcap.orig`` (``.orig.1``, ... if that exists; not ``*.mcap``, so
the run folder keeps one recording) and the repaired file takes its name, so
``RUN/`` is a rosbag2 bag again under the same name. With ``output`` the
repaired file is written there and the original is left untouched. A file that
already has its summary and footer is left alone (nothing to do) unless
``force``.
"""
from __future__ import annotations

import io
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.records import (Attachment, AttachmentIndex, Channel, ChunkIndex, DataEnd, Footer, Metadata,
                          MetadataIndex, Opcode, Schema, Statistics, SummaryOffset)
from mcap.data_stream import ReadDataStream, RecordBuilder

from .mcap_reader import _path as recording_path
from .mcap_writer import (MESSAGE_ENCODING, ROSBAG2_METADATA_VERSION, RUN_INFO_ATTACHMENT, RecorderError,
                          write_bag_metadata_file)

__all__ = ['RepairResult', 'repair', 'scan', 'format_result']

_MAGIC = b'\x89MCAP0\r\n'
_SUMMARY_OPCODES = {Opcode.FOOTER, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX, Opcode.METADATA_INDEX,
                    Opcode.STATISTICS, Opcode.SUMMARY_OFFSET}


class _Damaged(Exception):
    """A record that is complete in length but not sound (bad CRC, bad contents)."""


@dataclass
class _Chunk:
    start: int                      # the record (opcode, length, body) in the source file: [start, end)
    end: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    t_min: int
    t_max: int
    n_messages: int
    index: dict[int, bytearray]     # channel id -> packed (log time, offset in the uncompressed records), '<QQ'


@dataclass
class _Record:
    op: int
    start: int                      # in the source file: [start, end)
    end: int
    name: str = ''                  # attachment / metadata name
    media_type: str = ''
    log_time: int = 0
    create_time: int = 0
    data_size: int = 0


@dataclass
class _Scan:
    size: int
    header: bytes = b''
    items: list[_Chunk | _Record] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    start: int | None = None
    end: int | None = None
    valid_end: int = 0               # end of the last record kept
    stop_reason: str = ''
    complete: bool = False           # a footer and the closing magic were found
    rosbag2_metadata: bool = False
    message_index_records: int = 0
    run_info: bytes = b''            # the run information attachment (for the rebuilt rosbag2 metadata)

    def count(self, channel_id: int, log_time: int) -> None:
        self.counts[channel_id] = self.counts.get(channel_id, 0) + 1
        self.start = log_time if self.start is None else min(self.start, log_time)
        self.end = log_time if self.end is None else max(self.end, log_time)


def _stream(data: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(data))


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise _Damaged(f'unknown chunk compression {compression!r}')


def _read_chunk(body: bytes, start: int, scan: _Scan) -> _Chunk:
    """Parse and check a chunk record; its schemas and channels join ``scan`` only if the whole chunk is sound."""
    try:
        _t0, _t1, usize, crc = struct.unpack_from('<QQQI', body, 0)
        (clen,) = struct.unpack_from('<I', body, 28)
        compression = body[32:32 + clen].decode('utf-8')
        pos = 32 + clen
        (rlen,) = struct.unpack_from('<Q', body, pos)
        records = body[pos + 8:pos + 8 + rlen]
        if len(records) != rlen or pos + 8 + rlen != len(body):
            raise _Damaged('chunk records do not fill the chunk record')
        data = _decompress(compression, records, usize)
    except _Damaged:
        raise
    except Exception as exc:  # noqa: BLE001 - struct, unicode, decompression errors: a damaged chunk
        raise _Damaged(f'chunk cannot be read: {exc}') from None
    if len(data) != usize:
        raise _Damaged(f'chunk decompresses to {len(data)} bytes, not the {usize} it states')
    if crc and zlib.crc32(data) != crc:
        raise _Damaged('chunk CRC mismatch')
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counted: list[int] = []
    index: dict[int, bytearray] = {}
    times: list[int] = []
    off = 0
    try:
        while off < len(data):
            op, length = struct.unpack_from('<BQ', data, off)
            rec = data[off + 9:off + 9 + length]
            if len(rec) != length:
                raise _Damaged('a record inside the chunk is cut off')
            if op == Opcode.SCHEMA:
                s = Schema.read(_stream(rec))
                schemas[s.id] = s
            elif op == Opcode.CHANNEL:
                c = Channel.read(_stream(rec))
                channels[c.id] = c
            elif op == Opcode.MESSAGE:
                channel_id, _seq, log_time = struct.unpack_from('<HIQ', rec, 0)
                if channel_id not in channels and channel_id not in scan.channels:
                    raise _Damaged(f'chunk has a message on channel {channel_id}, which is never defined')
                if length < 22:
                    raise _Damaged('message record too short')
                index.setdefault(channel_id, bytearray()).extend(struct.pack('<QQ', log_time, off))
                times.append(log_time)
                counted.append(channel_id)
            off += 9 + length
    except _Damaged:
        raise
    except Exception as exc:  # noqa: BLE001
        raise _Damaged(f'chunk contents cannot be read: {exc}') from None
    scan.schemas.update(schemas)
    scan.channels.update(channels)
    for channel_id, log_time in zip(counted, times):
        scan.count(channel_id, log_time)
    return _Chunk(start, start + 9 + len(body), compression, len(records), usize, min(times, default=0),
                  max(times, default=0), len(times), index)


def scan(path: str | os.PathLike) -> _Scan:
    """Every complete, sound record of an MCAP file up to the first cut-off or damaged one (see the module doc)."""
    path = Path(path)
    if not path.is_file():
        raise RecorderError(f'no such file: {path}')
    size = path.stat().st_size
    result = _Scan(size=size)
    with open(path, 'rb') as f:
        if f.read(8) != _MAGIC:
            raise RecorderError(f'{path} is not an MCAP file (no MCAP magic at its start)')
        pos = 8
        result.valid_end = pos
        first = True
        while True:
            head = f.read(9)
            if len(head) == 0:
                result.stop_reason = 'end of file'
                break
            if len(head) < 9:
                result.stop_reason = f'a record header cut off at byte {pos}'
                break
            op, length = struct.unpack('<BQ', head)
            if length > size - pos - 9:
                result.stop_reason = f'a record (opcode 0x{op:02x}) cut off at byte {pos} ({size - pos} of ' \
                                     f'{9 + length} bytes present)'
                break
            body = f.read(length)
            raw = head + body
            if first:
                if op != Opcode.HEADER:
                    raise RecorderError(f'{path}: the first record is not an MCAP header (opcode 0x{op:02x})')
                result.header = raw
                first = False
            elif op == Opcode.DATA_END:
                result.stop_reason = 'the data end record (the summary after it is rebuilt)'
                tail = size - pos - len(raw)
                if tail >= 8 + 29:
                    f.seek(size - 8 - 29)
                    last = f.read()
                    result.complete = last[-8:] == _MAGIC and last[0] == Opcode.FOOTER
                break
            elif op in _SUMMARY_OPCODES:
                result.stop_reason = f'a summary record (opcode 0x{op:02x}) without a data end record'
                break
            elif op == Opcode.CHUNK:
                try:
                    chunk = _read_chunk(body, pos, result)
                except _Damaged as exc:
                    result.stop_reason = f'a damaged chunk at byte {pos}: {exc}'
                    break
                result.items.append(chunk)
            elif op == Opcode.MESSAGE_INDEX:
                result.message_index_records += 1      # regenerated after each chunk
            else:
                try:
                    obj = _read_record(op, body)
                except _Damaged as exc:
                    result.stop_reason = f'a damaged record (opcode 0x{op:02x}) at byte {pos}: {exc}'
                    break
                if op == Opcode.SCHEMA:
                    result.schemas[obj.id] = obj
                elif op == Opcode.CHANNEL:
                    result.channels[obj.id] = obj
                elif op == Opcode.MESSAGE:
                    if obj.channel_id not in result.channels:
                        result.stop_reason = f'a message at byte {pos} on channel {obj.channel_id}, never defined'
                        break
                    result.count(obj.channel_id, obj.log_time)
                elif op == Opcode.METADATA and obj.name == 'rosbag2':
                    result.rosbag2_metadata = True
                rec = _Record(op, pos, pos + len(raw))
                if op == Opcode.ATTACHMENT:
                    if obj.name == RUN_INFO_ATTACHMENT and not result.run_info:
                        result.run_info = bytes(obj.data)
                    rec.name, rec.media_type, rec.log_time, rec.create_time, rec.data_size = (
                        obj.name, obj.media_type, obj.log_time, obj.create_time, len(obj.data))
                elif op == Opcode.METADATA:
                    rec.name = obj.name
                result.items.append(rec)
            pos += len(raw)
            result.valid_end = pos
    if first:
        raise RecorderError(f'{path} holds no complete MCAP header: nothing to repair')
    return result


def _read_record(op: int, body: bytes) -> Any:
    try:
        if op == Opcode.SCHEMA:
            return Schema.read(_stream(body))
        if op == Opcode.CHANNEL:
            return Channel.read(_stream(body))
        if op == Opcode.MESSAGE:
            from mcap.records import Message
            return Message.read(_stream(body), len(body))
        if op == Opcode.ATTACHMENT:
            att = Attachment.read(_stream(body))
            (crc,) = struct.unpack_from('<I', body, len(body) - 4)
            if crc and zlib.crc32(body[:-4]) != crc:
                raise _Damaged('attachment CRC mismatch')
            return att
        if op == Opcode.METADATA:
            return Metadata.read(_stream(body))
    except _Damaged:
        raise
    except Exception as exc:  # noqa: BLE001
        raise _Damaged(str(exc)) from None
    return None   # another record kind (unknown to this reader): kept verbatim, not indexed


@dataclass
class RepairResult:
    """What :func:`repair` did."""

    source: Path
    output: Path | None              # None: nothing written (already complete)
    backup: Path | None
    already_complete: bool
    topics: dict[str, int]           # messages kept per topic
    message_count: int
    chunks_kept: int
    attachments_kept: list[str]
    bytes_in: int
    bytes_kept: int                  # the original's bytes up to the end of the last record kept
    bytes_dropped: int               # the original's bytes after it (partial or damaged tail, old summary)
    stop_reason: str
    bag_metadata: Path | None
    bag_metadata_note: str = ''

    def to_json(self) -> dict[str, Any]:
        return {'source': str(self.source), 'output': None if self.output is None else str(self.output),
                'backup': None if self.backup is None else str(self.backup),
                'already_complete': self.already_complete, 'messages_per_topic': dict(self.topics),
                'message_count': self.message_count, 'chunks_kept': self.chunks_kept,
                'attachments_kept': list(self.attachments_kept), 'bytes_in': self.bytes_in,
                'bytes_kept': self.bytes_kept, 'bytes_dropped': self.bytes_dropped, 'stopped_at': self.stop_reason,
                'metadata_yaml': None if self.bag_metadata is None else str(self.bag_metadata),
                'metadata_yaml_note': self.bag_metadata_note}


def _bag_metadata(s: _Scan, file_name: str) -> dict[str, Any]:
    """The rosbag2 bag metadata (version 9) of the kept messages, as :class:`Rosbag2McapWriter` writes it."""
    info: dict[str, Any] = {}
    text = s.run_info
    if text:
        try:
            loaded = yaml.safe_load(text.decode('utf-8'))
            info = loaded if isinstance(loaded, dict) else {}
        except (yaml.YAMLError, UnicodeDecodeError):
            info = {}
    start = s.start if s.start is not None else 0
    duration = (s.end - s.start) if s.start is not None else 0
    total = sum(s.counts.values())
    topics = []
    for cid, ch in sorted(s.channels.items()):
        schema = s.schemas.get(ch.schema_id)
        try:
            qos = yaml.safe_load(ch.metadata.get('offered_qos_profiles', '') or '') or []
        except yaml.YAMLError:
            qos = []
        topics.append({'topic_metadata': {'name': ch.topic, 'type': schema.name if schema else '',
                                          'serialization_format': ch.message_encoding or MESSAGE_ENCODING,
                                          'offered_qos_profiles': qos,
                                          'type_description_hash': ch.metadata.get('topic_type_hash', '')},
                       'message_count': s.counts.get(cid, 0)})
    custom = {f'ehas_{k}': str(info[k]) for k in ('version', 'commit', 'command_line') if info.get(k)}
    custom['ehas_repaired'] = 'summary and index rebuilt by ehas repair from the complete chunks'
    return {'version': ROSBAG2_METADATA_VERSION, 'storage_identifier': 'mcap', 'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start}, 'message_count': total,
            'topics_with_message_count': topics, 'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [file_name],
            'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration}, 'message_count': total}],
            'custom_data': custom, 'ros_distro': str(info.get('ros_distro') or os.environ.get('ROS_DISTRO') or 'jazzy')}


class _Out:
    """The output stream: position and the data section's CRC."""

    def __init__(self, f):
        self.f = f
        self.pos = 0
        self.crc = 0

    def write(self, data: bytes) -> int:
        self.f.write(data)
        self.crc = zlib.crc32(data, self.crc)
        start = self.pos
        self.pos += len(data)
        return start


def _built(record: Any) -> bytes:
    b = RecordBuilder()
    record.write(b)
    return bytes(b.end())


def _copy(src, start: int, end: int, out: _Out) -> int:
    """Copy the source's bytes [start, end) to ``out``; returns where they start in the output."""
    at = out.pos
    src.seek(start)
    left = end - start
    while left:
        block = src.read(min(left, 1 << 20))
        if not block:
            raise RecorderError('the file changed while it was being repaired')
        out.write(block)
        left -= len(block)
    return at


def _message_index(channel_id: int, entries: bytes) -> bytes:
    return struct.pack('<BQHI', Opcode.MESSAGE_INDEX, 2 + 4 + len(entries), channel_id, len(entries)) + entries


def _write_repaired(s: _Scan, src, out_path: Path, final_name: str) -> dict[str, Any]:
    chunk_indexes: list[ChunkIndex] = []
    attachment_indexes: list[AttachmentIndex] = []
    metadata_indexes: list[MetadataIndex] = []
    bag = _bag_metadata(s, final_name)
    with open(out_path, 'wb') as f:
        out = _Out(f)
        out.write(_MAGIC)
        out.write(s.header)
        for item in s.items:
            start = _copy(src, item.start, item.end, out)
            if isinstance(item, _Chunk):
                offsets: dict[int, int] = {}
                index_start = out.pos
                for channel_id, entries in item.index.items():
                    offsets[channel_id] = out.write(_message_index(channel_id, bytes(entries)))
                chunk_indexes.append(ChunkIndex(
                    chunk_length=item.end - item.start, chunk_start_offset=start, compression=item.compression,
                    compressed_size=item.compressed_size, message_end_time=item.t_max,
                    message_index_length=out.pos - index_start, message_index_offsets=offsets,
                    message_start_time=item.t_min, uncompressed_size=item.uncompressed_size))
            elif item.op == Opcode.ATTACHMENT:
                attachment_indexes.append(AttachmentIndex(
                    offset=start, length=item.end - item.start, create_time=item.create_time,
                    log_time=item.log_time, data_size=item.data_size, name=item.name, media_type=item.media_type))
            elif item.op == Opcode.METADATA:
                metadata_indexes.append(MetadataIndex(offset=start, length=item.end - item.start, name=item.name))
        if not s.rosbag2_metadata:
            record = Metadata(name='rosbag2', metadata={
                'serialized_metadata': yaml.safe_dump(bag, sort_keys=False, default_flow_style=False),
                'ROS_DISTRO': bag['ros_distro']})
            raw = _built(record)
            metadata_indexes.append(MetadataIndex(offset=out.write(raw), length=len(raw), name='rosbag2'))
        n_att = len(attachment_indexes)
        n_meta = len(metadata_indexes)
        out.write(_built(DataEnd(out.crc)))

        summary_start = out.pos
        summary = RecordBuilder()
        groups: list[SummaryOffset] = []

        def group(opcode: int, records: list[Any]) -> None:
            begin = summary.count
            for r in records:
                r.write(summary)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                        group_length=summary.count - begin))

        group(Opcode.SCHEMA, [s.schemas[k] for k in sorted(s.schemas)])
        group(Opcode.CHANNEL, [s.channels[k] for k in sorted(s.channels)])
        total = sum(s.counts.values())
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=n_att, channel_count=len(s.channels),
            channel_message_counts={k: s.counts[k] for k in sorted(s.counts)}, chunk_count=len(chunk_indexes),
            message_count=total, metadata_count=n_meta, message_start_time=s.start if total else 0,
            message_end_time=s.end if total else 0, schema_count=len(s.schemas))])
        group(Opcode.CHUNK_INDEX, chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, attachment_indexes)
        group(Opcode.METADATA_INDEX, metadata_indexes)
        summary_offset_start = summary_start + summary.count
        for g in groups:
            g.write(summary)
        data = bytes(summary.end())
        crc = zlib.crc32(data)
        crc = zlib.crc32(struct.pack('<BQQQ', Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start), crc)
        out.f.write(data)
        out.f.write(_built(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                  summary_crc=crc)))
        out.f.write(_MAGIC)
        out.f.flush()
        os.fsync(out.f.fileno())
    return bag


def _backup_name(path: Path) -> Path:
    cand = path.with_name(path.name + '.orig')
    k = 1
    while cand.exists():
        cand = path.with_name(f'{path.name}.orig.{k}')
        k += 1
    return cand


def repair(path: str | os.PathLike, output: str | os.PathLike | None = None, *, force: bool = False,
           bag_metadata: bool = True) -> RepairResult:
    """Rebuild the summary and index of ``path`` from its complete chunks (see the module docstring)."""
    src = recording_path(path)   # a run folder's one .mcap, or 'no such file' (the readers' rule)
    with open(src, 'rb') as held:
        _refuse_if_written(held, src)
        return _repair(src, held, output, force, bag_metadata)


def _refuse_if_written(f, path: Path) -> None:
    """A live writer holds an exclusive lock on its file (:class:`Rosbag2McapWriter`): refuse to touch it."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        raise RecorderError(f'{path} is still being written (a live recorder holds it); stop the recorder '
                            f'first, or repair a copy') from None


def _repair(src: Path, held, output: str | os.PathLike | None, force: bool, bag_metadata: bool) -> RepairResult:
    s = scan(src)
    per_topic: dict[str, int] = {}
    for cid, ch in sorted(s.channels.items()):
        per_topic[ch.topic] = per_topic.get(ch.topic, 0) + s.counts.get(cid, 0)
    common = dict(source=src, topics=per_topic, message_count=sum(s.counts.values()),
                  chunks_kept=sum(1 for it in s.items if isinstance(it, _Chunk)),
                  attachments_kept=[it.name for it in s.items if isinstance(it, _Record) and it.op == Opcode.ATTACHMENT],
                  bytes_in=s.size, bytes_kept=s.valid_end, bytes_dropped=s.size - s.valid_end,
                  stop_reason=s.stop_reason)
    if s.complete and not force:
        return RepairResult(output=None, backup=None, already_complete=True, bag_metadata=None,
                            bag_metadata_note='file is complete (summary and footer present); nothing written',
                            **common)
    if output is not None:
        out = Path(output)
        if out.suffix != '.mcap':
            raise RecorderError(f'--out {out}: the repaired file must end in .mcap')
        if out.resolve() == src.resolve():
            output = None
        elif out.exists():
            raise RecorderError(f'{out} exists; refusing to overwrite it')
    if output is None:
        tmp = src.with_name(src.name + '.repair-tmp')
        bag = _write_repaired(s, held, tmp, src.name)
        backup = _backup_name(src)
        os.replace(src, backup)
        os.replace(tmp, src)
        final = src
    else:
        backup = None
        final = Path(output)
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.with_name(final.name + '.repair-tmp')
        bag = _write_repaired(s, held, tmp, final.name)
        os.replace(tmp, final)
    meta_path, note = (write_bag_metadata_file(final, bag) if bag_metadata else (None, 'not asked for'))
    return RepairResult(output=final, backup=backup, already_complete=False, bag_metadata=meta_path,
                        bag_metadata_note=note, **common)


def format_result(r: RepairResult) -> str:
    """Text of a :class:`RepairResult`."""
    if r.already_complete:
        return (f'{r.source}: already complete (summary and footer present); nothing to repair. '
                f'{r.message_count} messages on {len(r.topics)} topics.')
    lines = [f'{r.source}: repaired -> {r.output}' + (f' (original kept as {r.backup})' if r.backup else ''),
             f'  kept {r.message_count} messages in {r.chunks_kept} complete chunks'
             + (f', attachments {", ".join(r.attachments_kept)}' if r.attachments_kept else ''),
             f'  dropped {r.bytes_dropped} of {r.bytes_in} bytes after byte {r.bytes_kept} '
             f'(scan stopped at {r.stop_reason})']
    width = max((len(t) for t in r.topics), default=0)
    lines += [f'    {t:<{width}}  {n}' for t, n in r.topics.items()]
    lines.append(f'  metadata.yaml: {r.bag_metadata}' if r.bag_metadata else
                 f'  metadata.yaml not written: {r.bag_metadata_note}')
    return '\n'.join(lines)
