"""Read MCAP recordings (ours or rosbag2's): raw records, rclpy messages, and a ``ros2 bag info``-like summary.

No rclpy at import time; :func:`read_messages` imports ``rclpy.serialization``
(and ``rosidl_runtime_py`` when installed) on first use.

A complete file (summary and footer present) is read through its indexes in
log-time order. An incomplete file (the writer was killed before ``close()``)
is read in streaming mode, in file order, up to the last complete chunk; the
truncated tail is skipped silently (``summary()['complete']`` tells which);
``ehas repair`` (:mod:`ehas_bringup.recording.mcap_repair`) rebuilds its summary.

A recording of ours carries its run: :func:`rig_description` (the resolved rig
YAML, from the ``rig_description.yaml`` attachment or the latched
``/ehas/rig_description`` topic) and :func:`run_info` (software version,
command line), so that it is analysed from the ``.mcap`` alone.
"""
from __future__ import annotations

import importlib
import io
import os
import struct
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

import yaml
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.reader import SeekingReader
from mcap.stream_reader import StreamReader, breakup_chunk

from .mcap_writer import (RIG_DESCRIPTION_ATTACHMENT, RIG_DESCRIPTION_TOPIC, RUN_INFO_ATTACHMENT, RecorderError,
                          normalize_type_name)

__all__ = ['RawMessage', 'run_complete', 'is_complete', 'read_raw_messages', 'read_messages', 'summary', 'format_summary',
           'get_message_class', 'attachments', 'rig_description', 'run_info', 'decode_string_cdr']

_MAGIC = b'\x89MCAP0\r\n'
_FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc


class RawMessage(NamedTuple):
    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def _path(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.is_dir():
        found = sorted(p.glob('*.mcap'))
        if len(found) != 1:
            raise RecorderError(f'{p} is a directory with {len(found)} .mcap files; name the file')
        p = found[0]
    if not p.is_file():
        raise RecorderError(f'no such file: {p}')
    return p


def is_complete(path: str | os.PathLike) -> bool:
    """True if the file ends with a footer and the closing magic (it was closed properly)."""
    p = _path(path)
    size = p.stat().st_size
    if size < 2 * len(_MAGIC) + _FOOTER_RECORD_SIZE:
        return False
    with open(p, 'rb') as f:
        head = f.read(len(_MAGIC))
        f.seek(size - len(_MAGIC) - _FOOTER_RECORD_SIZE)
        tail = f.read()
    return head == _MAGIC and tail[-len(_MAGIC):] == _MAGIC and tail[0] == 0x02


def _stream_records(f: io.BufferedReader) -> Iterator[Any]:
    """Records of a possibly truncated file; stops quietly at the first damaged/partial record."""
    records = StreamReader(f, skip_magic=False).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception:  # noqa: BLE001 - a killed writer leaves a partial record of any kind at the end
            return
        yield record


def _iter_raw(p: Path, topics: set[str] | None) -> Iterator[tuple[Schema | None, Channel, Message]]:
    with open(p, 'rb') as f:
        if is_complete(p):
            reader = SeekingReader(f)
            yield from reader.iter_messages(topics=sorted(topics) if topics is not None else None,
                                            log_time_order=True)
            return
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in _stream_records(f):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None or (topics is not None and channel.topic not in topics):
                    continue
                yield schemas.get(channel.schema_id), channel, record


def read_raw_messages(path: str | os.PathLike, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
    """(topic, type_name, log_time_ns, publish_time_ns, CDR bytes) of every message, optionally of some topics."""
    p = _path(path)
    wanted = None if topics is None else ({topics} if isinstance(topics, str) else set(topics))
    for schema, channel, message in _iter_raw(p, wanted):
        type_name = schema.name if schema is not None else ''
        yield RawMessage(channel.topic, type_name, message.log_time, message.publish_time, message.data)


def get_message_class(type_name: str) -> type:
    """The rclpy message class of ``pkg/msg/Type`` (rosidl_runtime_py when installed, else a plain import)."""
    full = normalize_type_name(type_name)
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    if get_message is not None:
        try:
            return get_message(full)
        except (AttributeError, ModuleNotFoundError, ValueError) as exc:
            raise RecorderError(f'no Python message class for {full}: {exc}') from exc
    pkg, ns, name = full.split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.{ns}'), name)
    except (ImportError, AttributeError) as exc:
        raise RecorderError(f'no Python message class for {full}: {exc}') from exc


def read_messages(path: str | os.PathLike, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, type_name, log_time_ns, message) with the message deserialised by rclpy."""
    from rclpy.serialization import deserialize_message

    classes: dict[str, type] = {}
    for raw in read_raw_messages(path, topics):
        cls = classes.get(raw.type_name)
        if cls is None:
            cls = classes[raw.type_name] = get_message_class(raw.type_name)
        yield raw.topic, raw.type_name, raw.log_time_ns, deserialize_message(raw.data, cls)


def attachments(path: str | os.PathLike) -> dict[str, Attachment]:
    """The file's attachments by name (the first of a name wins); an incomplete file is scanned."""
    p = _path(path)
    out: dict[str, Attachment] = {}
    with open(p, 'rb') as f:
        if is_complete(p):
            records: Iterable[Any] = SeekingReader(f).iter_attachments()
            for a in records:
                out.setdefault(a.name, a)
            return out
        for record in _stream_records(f):
            if isinstance(record, Attachment):
                out.setdefault(record.name, record)
    return out


def decode_string_cdr(data: bytes) -> str:
    """The ``data`` field of a CDR-serialised ``std_msgs/String`` (either byte order)."""
    if len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        raise RecorderError('not a CDR std_msgs/String')
    (n,) = struct.unpack('<I' if data[1] == 1 else '>I', data[4:8])
    if n < 1 or 8 + n > len(data):
        raise RecorderError('not a CDR std_msgs/String (bad length)')
    return data[8:8 + n - 1].decode('utf-8')


def run_complete(path: str | os.PathLike) -> dict[str, Any] | None:
    """The plant's ``run complete`` status of a recording (``/diagnostics``): ``ticks``, ``wall_time_s`` (first
    tick to last), ``realtime_factor``, ``overruns``, ``mode``; None when the run did not complete (stopped,
    killed) or predates it. The one real-time factor of a run: the plant's log, the run summary, ``--json``
    and the bench all give this figure."""
    found = None
    for _topic, _type, _t, msg in read_messages(path, ['/diagnostics']):
        for st in msg.status:
            if st.name == 'plant' and st.message == 'run complete':
                found = {kv.key: kv.value for kv in st.values}
    if found is None:
        return None
    out: dict[str, Any] = {'mode': found.get('mode', '')}
    for key, conv in (('ticks', int), ('wall_time_s', float), ('realtime_factor', float), ('overruns', int)):
        try:
            out[key] = conv(found[key])
        except (KeyError, ValueError):
            pass
    if 'realtime_factor' not in out and out.get('wall_time_s'):
        return None        # an older recording's status without the factor: not this figure
    return out


def rig_description(path: str | os.PathLike) -> str | None:
    """The resolved rig YAML a recording carries, or None (a recording made before they did).

    The ``rig_description.yaml`` attachment, else the first message of the latched
    ``/ehas/rig_description`` topic (std_msgs/String).
    """
    found = attachments(path).get(RIG_DESCRIPTION_ATTACHMENT)
    if found is not None:
        return bytes(found.data).decode('utf-8')
    for raw in read_raw_messages(path, topics=[RIG_DESCRIPTION_TOPIC]):
        return decode_string_cdr(raw.data)
    return None


def run_info(path: str | os.PathLike) -> dict[str, Any] | None:
    """The run information attachment (software version, command line, ...) as a dict, or None."""
    found = attachments(path).get(RUN_INFO_ATTACHMENT)
    if found is None:
        return None
    try:
        data = yaml.safe_load(bytes(found.data).decode('utf-8'))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise RecorderError(f'{path}: attachment {RUN_INFO_ATTACHMENT} is not YAML: {exc}') from exc
    return data if isinstance(data, dict) else None


def _rosbag2_metadata(records: Iterable[Metadata]) -> tuple[dict[str, Any] | None, str | None]:
    for record in records:
        if record.name != 'rosbag2':
            continue
        bag = None
        text = record.metadata.get('serialized_metadata')
        if text:
            try:
                bag = yaml.safe_load(text)
            except yaml.YAMLError:
                bag = None
        distro = record.metadata.get('ROS_DISTRO') or (bag or {}).get('ros_distro')
        return bag, distro
    return None, None


def summary(path: str | os.PathLike) -> dict[str, Any]:
    """What ``ros2 bag info`` shows, as a dict.

    Keys: ``path``, ``size_bytes``, ``storage_identifier`` ('mcap'),
    ``profile``, ``library``, ``complete`` (closed properly), ``ros_distro``,
    ``message_count``, ``start_time_ns``, ``end_time_ns``, ``duration_ns``
    (None times when empty), ``chunk_count``, ``compression`` (set of chunk
    compressions) and ``topics``: {topic: {``type``, ``count``,
    ``serialization_format``, ``offered_qos_profiles`` (list of dicts)}}.
    An incomplete file is scanned to the last complete chunk.
    """
    p = _path(path)
    complete = is_complete(p)
    out: dict[str, Any] = {'path': str(p), 'size_bytes': p.stat().st_size, 'storage_identifier': 'mcap',
                           'complete': complete}
    counts: dict[int, int] = {}
    channels: dict[int, Channel] = {}
    schemas: dict[int, Schema] = {}
    start = end = None
    chunk_count = 0
    compressions: set[str] = set()
    attached: list[str] = []
    with open(p, 'rb') as f:
        if complete:
            reader = SeekingReader(f)
            header = reader.get_header()
            s = reader.get_summary()
            if s is None:
                raise RecorderError(f'{p} has no summary section')
            channels, schemas = dict(s.channels), dict(s.schemas)
            if s.statistics is not None:
                counts = dict(s.statistics.channel_message_counts)
                if s.statistics.message_count:
                    start, end = s.statistics.message_start_time, s.statistics.message_end_time
            chunk_count = len(s.chunk_indexes)
            compressions = {ci.compression for ci in s.chunk_indexes}
            attached = [ai.name for ai in s.attachment_indexes]
            bag, distro = _rosbag2_metadata(reader.iter_metadata())
        else:
            header = None
            metadata_records: list[Metadata] = []
            records = StreamReader(f, skip_magic=False, emit_chunks=True).records
            while True:
                try:
                    record = next(records)
                    inner = breakup_chunk(record) if isinstance(record, Chunk) else [record]
                except StopIteration:
                    break
                except Exception:  # noqa: BLE001 - truncated tail of a killed writer
                    break
                if isinstance(record, Chunk):
                    chunk_count += 1
                    compressions.add(record.compression)
                for r in inner:
                    if isinstance(r, Header):
                        header = r
                    elif isinstance(r, Schema):
                        schemas[r.id] = r
                    elif isinstance(r, Channel):
                        channels[r.id] = r
                    elif isinstance(r, Metadata):
                        metadata_records.append(r)
                    elif isinstance(r, Attachment):
                        attached.append(r.name)
                    elif isinstance(r, Message):
                        counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
                        start = r.log_time if start is None else min(start, r.log_time)
                        end = r.log_time if end is None else max(end, r.log_time)
            bag, distro = _rosbag2_metadata(metadata_records)
    topics: dict[str, dict[str, Any]] = {}
    for cid, ch in sorted(channels.items()):
        schema = schemas.get(ch.schema_id)
        qos_text = ch.metadata.get('offered_qos_profiles', '')
        try:
            qos = yaml.safe_load(qos_text) if qos_text else []
        except yaml.YAMLError:
            qos = []
        entry = topics.setdefault(ch.topic, {'type': schema.name if schema else '', 'count': 0,
                                             'serialization_format': ch.message_encoding,
                                             'offered_qos_profiles': qos or []})
        entry['count'] += counts.get(cid, 0)
    out.update({
        'profile': header.profile if header is not None else '',
        'library': header.library if header is not None else '',
        'ros_distro': distro,
        'message_count': sum(t['count'] for t in topics.values()),
        'start_time_ns': start,
        'end_time_ns': end,
        'duration_ns': (end - start) if start is not None else None,
        'chunk_count': chunk_count,
        'compression': compressions,
        'topics': topics,
        'rosbag2_metadata': bag,
        'attachments': attached,
    })
    return out


def format_summary(info: dict[str, Any]) -> str:
    """Text like ``ros2 bag info`` of a :func:`summary` dict."""
    def t(ns: int | None) -> str:
        return 'n/a' if ns is None else f'{ns / 1e9:.9f} s'

    lines = [
        f"Files:             {info['path']}{'' if info['complete'] else '  (INCOMPLETE: not closed)'}",
        f"Bag size:          {info['size_bytes'] / 1024:.1f} KiB",
        f"Storage id:        {info['storage_identifier']}",
        f"ROS Distro:        {info.get('ros_distro') or 'unknown'}",
        f"Duration:          {t(info['duration_ns'])}",
        f"Start:             {t(info['start_time_ns'])}",
        f"End:               {t(info['end_time_ns'])}",
        f"Messages:          {info['message_count']}",
    ]
    if info.get('attachments'):
        lines.append(f"Attachments:       {', '.join(info['attachments'])}")
    first = True
    for name, topic in info['topics'].items():
        prefix = 'Topic information: ' if first else ' ' * 19
        lines.append(f"{prefix}Topic: {name} | Type: {topic['type']} | Count: {topic['count']} | "
                     f"Serialization Format: {topic['serialization_format']}")
        first = False
    return '\n'.join(lines)
