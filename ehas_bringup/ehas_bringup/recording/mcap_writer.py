"""MCAP recording core: write files that ``ros2 bag`` (rosbag2, Jazzy) reads as its own.

No rclpy here: the writer takes already serialised CDR bytes (from a raw
subscription or :func:`rclpy.serialization.serialize_message`) and integer
nanosecond times.

What a file written here holds (the ``ros2`` MCAP profile as written by
rosbag2's ``rosbag2_storage_mcap`` plugin):

* Header record with profile ``ros2``.
* One Schema record per message type: name ``pkg/msg/Type``, encoding
  ``ros2msg``, data = the type's ``.msg`` text followed, for every nested type
  (recursively, each once, dependencies of one message in sorted order), by a
  line ``"=" * 80``, a line ``MSG: pkg/Type`` and that type's ``.msg`` text
  (see :func:`message_definition`). A type with no ``.msg`` but an ``.idl``
  falls back to encoding ``ros2idl`` with ``IDL: pkg/msg/Type`` headers, as
  rosbag2 does.
* One Channel record per topic: message encoding ``cdr``, metadata
  ``offered_qos_profiles`` (a YAML *string*, list of QoS dicts with rosbag2
  v9 policy names) and, when known, ``topic_type_hash`` (RIHS01).
* Messages in chunks (optionally zstd or lz4 compressed) with message indexes.
* At :meth:`Rosbag2McapWriter.close`: a Metadata record named ``rosbag2`` with
  key ``serialized_metadata`` (the bag metadata YAML, version 9 as in Jazzy)
  and key ``ROS_DISTRO``, then the summary section (schemas, channels,
  statistics, chunk and metadata indexes, summary offsets) and the footer;
  and, unless ``bag_metadata_file=False``, the rosbag2 ``metadata.yaml``
  beside the file (:func:`write_bag_metadata_file`), so that the folder is a
  rosbag2 bag (``ros2 bag info DIR``, ``rosbags.rosbag2.Reader(DIR)``).
* Attachments (:meth:`Rosbag2McapWriter.add_attachment`) go between chunks at
  once: the recorder attaches the run's rig description
  (:data:`RIG_DESCRIPTION_ATTACHMENT`) and run information
  (:data:`RUN_INFO_ATTACHMENT`: software version, command line) right after
  the header, so a killed recording keeps them too.

Crash safety. The file is opened unbuffered at the Python level, so whatever
the MCAP library hands over is in the kernel at once; a chunk is handed over
when it exceeds ``chunk_size`` bytes (default 64 KiB) or when
``flush_interval_s`` (default 0.5 s, wall clock) has passed since the last
chunk was written and a message arrives (or :meth:`flush_if_due` /
:meth:`flush` is called, which the recorder node does from a timer). If the
process is killed (SIGKILL, os._exit, a crash) the file has no summary and no
footer but every complete chunk before the kill can be read in streaming
mode (:func:`ehas_bringup.recording.mcap_reader.read_messages` does this
automatically) and ``ehas repair`` (:mod:`ehas_bringup.recording.mcap_repair`) gives
it its summary and index back. What is lost is at most the chunk being built: at most
``chunk_size`` bytes of messages and at most ``flush_interval_s`` seconds of
them (plus the time to the next message or timer tick). At 6 JointState
topics x 1 kHz (about 1.9 MB/s) a 64 KiB chunk is about 35 ms of data. No
fsync is done per chunk: a killed process loses nothing the kernel already
has; only a power loss or kernel crash can lose more. :meth:`close` fsyncs
once.
"""
from __future__ import annotations

import json
import operator
import os
import re
import shlex
import subprocess
import sys
import threading
import time
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml
from mcap.writer import CompressionType

from ehas_plant.errors import RigError

from .mcap_fast import FastWriter

__all__ = [
    'RecorderError', 'Rosbag2McapWriter', 'message_definition', 'schema_for_type', 'type_description_hash',
    'normalize_type_name', 'qos_profile_to_dict', 'dump_qos_profiles', 'DEFAULT_CHUNK_SIZE',
    'DEFAULT_FLUSH_INTERVAL_S', 'ROSBAG2_METADATA_VERSION', 'PROFILE', 'SCHEMA_ENCODING_MSG',
    'SCHEMA_ENCODING_IDL', 'MESSAGE_ENCODING', 'RIG_DESCRIPTION_TOPIC', 'RIG_DESCRIPTION_TYPE',
    'RIG_DESCRIPTION_ATTACHMENT', 'RUN_INFO_ATTACHMENT', 'YAML_MEDIA_TYPE', 'BAG_METADATA_FILE',
    'rig_description_qos', 'software_version', 'run_info', 'write_bag_metadata_file', 'bag_metadata_document',
]


class RecorderError(RigError):
    """Recording failed or was used wrongly: unknown type or topic, bad time, write after close, I/O error."""


PROFILE = 'ros2'
SCHEMA_ENCODING_MSG = 'ros2msg'
SCHEMA_ENCODING_IDL = 'ros2idl'
MESSAGE_ENCODING = 'cdr'
#: rosbag2 bag metadata version written by Jazzy (rosbag2 0.26): QoS policies as names, QoS lists as YAML lists.
ROSBAG2_METADATA_VERSION = 9
DEFAULT_CHUNK_SIZE = 64 * 1024
DEFAULT_FLUSH_INTERVAL_S = 0.5
#: The run's resolved rig description: a latched topic (std_msgs/String holding the rig YAML), as /robot_description.
RIG_DESCRIPTION_TOPIC = '/ehas/rig_description'
RIG_DESCRIPTION_TYPE = 'std_msgs/msg/String'
#: MCAP attachments of a recording: the resolved rig YAML and the run information (version, command line).
RIG_DESCRIPTION_ATTACHMENT = 'rig_description.yaml'
RUN_INFO_ATTACHMENT = 'run_info.yaml'
YAML_MEDIA_TYPE = 'application/yaml'
#: The rosbag2 bag metadata file beside the .mcap.
BAG_METADATA_FILE = 'metadata.yaml'

_DELIMITER = '=' * 80 + '\n'
_MAX_DEPTH = 50
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32',
    'int64', 'uint64', 'string', 'wstring'))
_LEGACY_BUILTINS = {'time': ('builtin_interfaces', 'Time'), 'duration': ('builtin_interfaces', 'Duration')}
_NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_ARRAY_SUFFIX_RE = re.compile(r'\[[^\]]*\]$')
_IDL_INCLUDE_RE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([A-Za-z0-9_/]+)\.idl(?:"|>)')
_COMPRESSION = {None: CompressionType.NONE, 'none': CompressionType.NONE, '': CompressionType.NONE,
                'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4}


# --------------------------------------------------------------------------- message definitions

def normalize_type_name(type_name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``; raises :class:`RecorderError` otherwise."""
    pkg, ns, name = _split_type_name(type_name)
    return f'{pkg}/{ns}/{name}'


def _split_type_name(type_name: str) -> tuple[str, str, str]:
    parts = str(type_name).strip().split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(_NAME_RE.match(p) for p in parts):
        raise RecorderError(f'message type {type_name!r} is not of the form pkg/msg/Type')
    return parts[0], parts[1], parts[2]


def _ament_prefixes() -> tuple[str, ...]:
    return tuple(p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p)


def _find_file(prefixes: tuple[str, ...], pkg: str, ns: str, name: str, ext: str) -> Path | None:
    """The interface file in the share directory of ``pkg`` (first prefix that registers the package wins)."""
    marked = [p for p in prefixes if (Path(p) / 'share/ament_index/resource_index/packages' / pkg).exists()]
    for prefix in marked + [p for p in prefixes if p not in marked]:
        candidate = Path(prefix) / 'share' / pkg / ns / f'{name}{ext}'
        if candidate.is_file():
            return candidate
    return None


def _msg_dependencies(text: str, pkg: str, prefixes: tuple[str, ...], where: str) -> set[tuple[str, str]]:
    """(package, Type) of every non-primitive field type of a ``.msg`` text.

    Comments and blank lines are skipped; constants (``byte OK=0``) have a
    primitive type; array suffixes (``[]``, ``[3]``, ``[<=3]``) and string
    bounds (``string<=8``) are stripped. A bare ``Type`` is in the same package;
    a bare ``Header`` resolves to ``std_msgs/Header`` unless the package has its
    own ``Header.msg``. ``time``/``duration`` (ROS 1 spelling) resolve to
    ``builtin_interfaces``.
    """
    deps: set[tuple[str, str]] = set()
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith('#'):
            continue
        tokens = line.split(None, 1)
        if len(tokens) < 2 or tokens[1].startswith('#'):
            raise RecorderError(f'{where}:{lineno}: cannot parse field line {raw!r}')
        base = _ARRAY_SUFFIX_RE.sub('', tokens[0]).split('<=')[0]
        if base in _PRIMITIVES:
            continue
        if base in _LEGACY_BUILTINS:
            deps.add(_LEGACY_BUILTINS[base])
            continue
        parts = base.split('/')
        if len(parts) == 1:
            if base == 'Header' and pkg != 'std_msgs' and _find_file(prefixes, pkg, 'msg', 'Header', '.msg') is None:
                deps.add(('std_msgs', 'Header'))
            else:
                deps.add((pkg, base))
        elif len(parts) == 2 or (len(parts) == 3 and parts[1] == 'msg'):
            deps.add((parts[0], parts[-1]))
        else:
            raise RecorderError(f'{where}:{lineno}: field type {tokens[0]!r} is not understood')
        if not all(_NAME_RE.match(p) for p in (parts[0], parts[-1])):
            raise RecorderError(f'{where}:{lineno}: field type {tokens[0]!r} is not understood')
    return deps


@lru_cache(maxsize=256)
def _schema_cached(type_name: str, prefixes: tuple[str, ...]) -> tuple[str, str]:
    pkg, ns, name = _split_type_name(type_name)
    root = _find_file(prefixes, pkg, ns, name, '.msg')
    if root is not None:
        return SCHEMA_ENCODING_MSG, _msg_full_text(pkg, name, root, prefixes)
    root = _find_file(prefixes, pkg, ns, name, '.idl')
    if root is not None:
        return SCHEMA_ENCODING_IDL, _idl_full_text(f'{pkg}/{ns}/{name}', prefixes)
    raise RecorderError(
        f'no definition of {type_name!r}: {pkg}/share/{ns}/{name}.msg (or .idl) is in none of the '
        f'AMENT_PREFIX_PATH prefixes {list(prefixes)}')


def _msg_full_text(pkg: str, name: str, root: Path, prefixes: tuple[str, ...]) -> str:
    seen = {(pkg, name)}

    def text_of(dep_pkg: str, dep_name: str, path: Path | None, depth: int) -> str:
        if depth > _MAX_DEPTH:
            raise RecorderError(f'message definition of {pkg}/msg/{name} nests deeper than {_MAX_DEPTH}')
        if path is None:
            path = _find_file(prefixes, dep_pkg, 'msg', dep_name, '.msg')
            if path is None:
                raise RecorderError(
                    f'{pkg}/msg/{name} depends on {dep_pkg}/msg/{dep_name}, whose .msg is in none of '
                    f'the AMENT_PREFIX_PATH prefixes {list(prefixes)}')
        text = path.read_text(encoding='utf-8')
        out = text
        for dep in sorted(_msg_dependencies(text, dep_pkg, prefixes, str(path)), key=lambda d: f'{d[0]}/{d[1]}'):
            if dep in seen:
                continue
            seen.add(dep)
            out += f'\n{_DELIMITER}MSG: {dep[0]}/{dep[1]}\n' + text_of(dep[0], dep[1], None, depth + 1)
        return out

    return text_of(pkg, name, root, 0)


def _idl_full_text(full_name: str, prefixes: tuple[str, ...]) -> str:
    seen = {full_name}

    def text_of(ident: str, depth: int) -> str:
        if depth > _MAX_DEPTH:
            raise RecorderError(f'IDL definition of {full_name} nests deeper than {_MAX_DEPTH}')
        pkg, ns, name = _split_type_name(ident)
        path = _find_file(prefixes, pkg, ns, name, '.idl')
        if path is None:
            raise RecorderError(f'{full_name} depends on {ident}, whose .idl is in no AMENT_PREFIX_PATH prefix')
        text = path.read_text(encoding='utf-8')
        out = text
        for dep in sorted(set(_IDL_INCLUDE_RE.findall(text))):
            if dep in seen:
                continue
            seen.add(dep)
            out += f'\n{_DELIMITER}IDL: {dep}\n' + text_of(dep, depth + 1)
        return out

    return f'{_DELIMITER}IDL: {full_name}\n' + text_of(full_name, 0)


def schema_for_type(type_name: str) -> tuple[str, str]:
    """(schema encoding, schema text) of a message type, as rosbag2 stores them.

    ``ros2msg`` from the ``.msg`` files when there is one, else ``ros2idl``
    from the ``.idl`` files. Looked up in the share directories of the
    prefixes in ``AMENT_PREFIX_PATH``; cached per (type, AMENT_PREFIX_PATH).
    """
    return _schema_cached(normalize_type_name(type_name), _ament_prefixes())


def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` definition text of ``pkg/msg/Type`` with every nested type appended.

    Format (as ``rosbag2_storage_mcap``'s message definition cache): the
    type's own ``.msg`` text verbatim; then for each dependency not yet
    emitted, depth first, dependencies of one message in sorted order: a
    newline, 80 ``=``, newline, ``MSG: pkg/Type``, newline and that type's
    ``.msg`` text. Raises :class:`RecorderError` if the type has no ``.msg``.
    """
    encoding, text = schema_for_type(type_name)
    if encoding != SCHEMA_ENCODING_MSG:
        raise RecorderError(f'{type_name!r} has no .msg definition (only .idl)')
    return text


@lru_cache(maxsize=256)
def _hash_cached(type_name: str, prefixes: tuple[str, ...]) -> str:
    pkg, ns, name = _split_type_name(type_name)
    path = _find_file(prefixes, pkg, ns, name, '.json')
    if path is None:
        return ''
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
        for entry in data.get('type_hashes', []):
            if entry.get('type_name') == type_name:
                return str(entry.get('hash_string', ''))
    except (OSError, ValueError, AttributeError):
        return ''
    return ''


def type_description_hash(type_name: str) -> str:
    """RIHS01 type hash from ``share/<pkg>/msg/<Type>.json`` (generated by rosidl), or '' if unknown."""
    return _hash_cached(normalize_type_name(type_name), _ament_prefixes())


# --------------------------------------------------------------------------- QoS

def _policy_name(value: Any) -> str:
    name = getattr(value, 'name', None)
    if name is None:
        return str(value).lower()
    return 'unknown' if name == 'UNKNOWN' else name.lower()


def _duration_dict(value: Any) -> dict[str, int]:
    ns = getattr(value, 'nanoseconds', value)
    ns = int(ns() if callable(ns) else ns)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_profile_to_dict(profile: Any) -> dict[str, Any]:
    """rosbag2 v9 dict of a QoS profile (an ``rclpy.qos.QoSProfile`` or anything with the same attributes).

    Policies become rosbag2's names (``keep_last``, ``reliable``,
    ``volatile``, ``automatic``, ...), durations ``{sec, nsec}``; infinite
    durations come out as ``{sec: 9223372036, nsec: 854775807}`` as in rosbag2.
    """
    if isinstance(profile, Mapping):
        return dict(profile)
    return {
        'history': _policy_name(profile.history),
        'depth': int(profile.depth),
        'reliability': _policy_name(profile.reliability),
        'durability': _policy_name(profile.durability),
        'deadline': _duration_dict(profile.deadline),
        'lifespan': _duration_dict(profile.lifespan),
        'liveliness': _policy_name(profile.liveliness),
        'liveliness_lease_duration': _duration_dict(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def dump_qos_profiles(profiles: Iterable[Any]) -> str:
    """The ``offered_qos_profiles`` string of a channel: a YAML list of :func:`qos_profile_to_dict` dicts."""
    dicts = [qos_profile_to_dict(p) for p in profiles]
    if not dicts:
        return ''
    return yaml.safe_dump(dicts, sort_keys=False, default_flow_style=False)


# --------------------------------------------------------------------------- run description

def rig_description_qos() -> dict[str, Any]:
    """QoS of :data:`RIG_DESCRIPTION_TOPIC` as rosbag2 stores it: reliable, keep-last 1, transient local
    (robot_state_publisher's ``/robot_description``), other policies at their defaults."""
    infinite = {'sec': 9223372036, 'nsec': 854775807}
    return {'history': 'keep_last', 'depth': 1, 'reliability': 'reliable', 'durability': 'transient_local',
            'deadline': dict(infinite), 'lifespan': dict(infinite), 'liveliness': 'automatic',
            'liveliness_lease_duration': dict(infinite), 'avoid_ros_namespace_conventions': False}


def _source_root() -> Path:
    """The checkout this module runs from (EHAS_ROOT from ./ehas, else derived from this file's real path)."""
    env = os.environ.get('EHAS_ROOT')
    return Path(env) if env else Path(__file__).resolve().parents[3]


@lru_cache(maxsize=1)
def software_version() -> dict[str, str]:
    """What software wrote a recording: ``git describe --always --dirty --tags`` and the commit of the
    checkout, or the installed package version where there is no git checkout."""
    out: dict[str, str] = {}
    root = _source_root()
    try:
        def git(*args: str) -> str:
            # --no-optional-locks: --dirty must not refresh (lock) the index of a checkout others commit in
            return subprocess.run(['git', '--no-optional-locks', '-C', str(root), *args], capture_output=True,
                                  text=True, timeout=5, check=True).stdout.strip()
        out['version'] = git('describe', '--always', '--dirty', '--tags')
        out['commit'] = git('rev-parse', 'HEAD')
        out['source'] = 'git'
    except (OSError, subprocess.SubprocessError):
        out = {}
    if not out:
        try:
            from importlib.metadata import version
            out = {'version': version('ehas_bringup'), 'commit': '', 'source': 'package'}
        except Exception:  # noqa: BLE001 - not installed as a distribution: the ament index's package.xml
            xml = _find_file(_ament_prefixes(), 'ehas_bringup', '', 'package', '.xml')
            found = re.search(r'<version>\s*([^<\s]+)\s*</version>', xml.read_text()) if xml else None
            out = {'version': found.group(1) if found else 'unknown', 'commit': '',
                   'source': 'package.xml' if found else 'none'}
    return out


def _display_argv(argv: list[str]) -> list[str]:
    """``python -m ehas_bringup.cli run ...`` (what ./ehas execs) shown as ``ehas run ...``."""
    argv = [str(a) for a in argv]
    if argv and Path(argv[0]).name == 'cli.py' and Path(argv[0]).parent.name == 'ehas_bringup':
        return ['ehas', *argv[1:]]
    return argv


def run_info(argv: list[str] | None = None, **extra: Any) -> dict[str, Any]:
    """The run information a recording carries (:data:`RUN_INFO_ATTACHMENT`): software version, command
    line (``argv``, default this process's), working directory, host, start time, and ``extra`` keys."""
    import platform
    argv = _display_argv(list(sys.argv if argv is None else argv))
    info: dict[str, Any] = {'software': 'ehas', **software_version(), 'command_line': shlex.join(argv),
                            'argv': argv, 'cwd': os.getcwd(), 'host': platform.node(),
                            'python': platform.python_version(),
                            'ros_distro': os.environ.get('ROS_DISTRO') or 'jazzy',
                            'started_utc': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}
    info.update(extra)
    return info


def bag_metadata_document(bag: Mapping[str, Any]) -> str:
    """The text of a rosbag2 ``metadata.yaml``: ``rosbag2_bagfile_information:`` and the bag metadata."""
    return yaml.safe_dump({'rosbag2_bagfile_information': dict(bag)}, sort_keys=False, default_flow_style=False)


def write_bag_metadata_file(mcap_path: str | os.PathLike, bag: Mapping[str, Any]) -> tuple[Path | None, str]:
    """Write ``metadata.yaml`` beside ``mcap_path`` (atomically); returns (path or None, why not).

    Not written (None and the reason) when a ``metadata.yaml`` already there names other files (another
    bag's folder): a recording never overwrites another bag's metadata.
    """
    mcap_path = Path(mcap_path)
    target = mcap_path.parent / BAG_METADATA_FILE
    if target.exists():
        try:
            old = yaml.safe_load(target.read_text(encoding='utf-8')) or {}
            files = [Path(str(f)).name for f in old['rosbag2_bagfile_information']['relative_file_paths']]
        except (OSError, yaml.YAMLError, KeyError, TypeError):
            files = None
        if files is None:
            return None, f'{target} exists and is not a rosbag2 metadata file; left alone'
        if files != [mcap_path.name]:
            return None, f'{target} belongs to another bag ({", ".join(files)}); left alone'
    tmp = target.with_name(target.name + '.tmp')
    try:
        tmp.write_text(bag_metadata_document(bag), encoding='utf-8')
        os.replace(tmp, target)
    except OSError as exc:
        return None, f'cannot write {target}: {exc}'
    return target, ''


# --------------------------------------------------------------------------- writer

class _UnbufferedFile:
    """Minimal stream for :class:`mcap.writer.Writer`: every write goes to the kernel at once.

    Deliberately not a :class:`io.RawIOBase` (the MCAP writer would wrap that
    in a buffered writer, whose buffer a killed process loses).
    """

    def __init__(self, path: Path, overwrite: bool):
        flags = os.O_WRONLY | os.O_CREAT | (0 if overwrite else os.O_EXCL)   # truncated once locked
        try:
            self._fd = os.open(path, flags, 0o644)
        except FileExistsError:
            raise RecorderError(f'{path} exists; refusing to overwrite a recording (pass overwrite=True)') from None
        except OSError as exc:
            raise RecorderError(f'cannot create {path}: {exc}') from exc
        try:
            # held while the file is written (released by the kernel however the process ends): ``ehas
            # repair`` refuses a file a live writer holds
            import fcntl
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not POSIX
            pass
        except OSError:
            os.close(self._fd)
            raise RecorderError(f'{path} is being written by another process') from None
        if overwrite:
            os.ftruncate(self._fd, 0)
        self._pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        total = len(view)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._pos += total
        return total

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class _Topic:
    __slots__ = ('name', 'type_name', 'channel_id', 'qos_yaml', 'type_hash', 'count', 'sequence')

    def __init__(self, name: str, type_name: str, channel_id: int, qos_yaml: str, type_hash: str):
        self.name = name
        self.type_name = type_name
        self.channel_id = channel_id
        self.qos_yaml = qos_yaml
        self.type_hash = type_hash
        self.count = 0
        self.sequence = 0


class Rosbag2McapWriter:
    """Write one rosbag2-compatible ``.mcap`` file (a lone file, no bag directory or metadata.yaml).

    Usage::

        with Rosbag2McapWriter('/tmp/run.mcap', compression='zstd') as w:
            w.add_topic('/ehas/joint_states', 'sensor_msgs/msg/JointState')
            w.write('/ehas/joint_states', serialize_message(msg), t_ns)

    ``path``: the file; ``.mcap`` is appended if missing (``self.path`` is the
    final name); parent directories are created; an existing file is an error
    unless ``overwrite=True``. ``storage_id`` must be ``'mcap'`` (kept for
    symmetry with rosbag2 storage options). ``compression``: ``None``
    (default, as rosbag2), ``'zstd'`` or ``'lz4'``, per chunk. ``chunk_size``
    bytes and ``flush_interval_s`` seconds bound what a killed process loses
    (see the module docstring). Times are integer nanoseconds; ``log_time``
    is the receive time (rosbag2's ``recv_timestamp``), ``publish_time`` the
    send time (defaults to ``log_time``). ``bag_metadata_file``: at
    :meth:`close` also write the rosbag2 ``metadata.yaml`` beside the file
    (:func:`write_bag_metadata_file`; ``self.bag_metadata_path`` is where, or
    None with the reason in ``self.bag_metadata_note``). Thread safe (one lock).
    """

    def __init__(self, path: str | os.PathLike, *, storage_id: str = 'mcap', compression: str | None = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, flush_interval_s: float | None = DEFAULT_FLUSH_INTERVAL_S,
                 overwrite: bool = False, ros_distro: str | None = None,
                 custom_data: Mapping[str, str] | None = None, bag_metadata_file: bool = True):
        if storage_id != 'mcap':
            raise RecorderError(f"storage_id {storage_id!r} is not supported; only 'mcap' is")
        key = compression.lower() if isinstance(compression, str) else compression
        if key not in _COMPRESSION:
            raise RecorderError(f"compression {compression!r} is not one of None, 'zstd', 'lz4'")
        if int(chunk_size) < 1:
            raise RecorderError(f'chunk_size must be positive, got {chunk_size!r}')
        if flush_interval_s is not None and not float(flush_interval_s) > 0:
            raise RecorderError(f'flush_interval_s must be positive or None, got {flush_interval_s!r}')
        path = Path(path)
        if path.suffix != '.mcap':
            path = path.with_name(path.name + '.mcap')
        self.path = path
        self.storage_id = storage_id
        self.compression = '' if _COMPRESSION[key] is CompressionType.NONE else key
        self.ros_distro = ros_distro or os.environ.get('ROS_DISTRO') or 'jazzy'
        self._custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._flush_interval = None if flush_interval_s is None else float(flush_interval_s)
        self._bag_metadata_file = bool(bag_metadata_file)
        self.bag_metadata_path: Path | None = None
        self.bag_metadata_note = ''
        self._attachments: list[str] = []
        self._lock = threading.Lock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._count = 0
        self._start = None
        self._end = None
        self._closed = False
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecorderError(f'cannot create directory {path.parent}: {exc}') from exc
        self._file = _UnbufferedFile(path, overwrite)
        try:
            from mcap import __version__ as mcap_version
        except ImportError:  # pragma: no cover
            mcap_version = '?'
        try:
            self._mcap = FastWriter(self._file, chunk_size=int(chunk_size), compression=_COMPRESSION[key],
                                enable_crcs=True)
            self._mcap.start(profile=PROFILE, library=f'ehas_bringup.recording.mcap_writer (python mcap {mcap_version})')
        except Exception as exc:
            self._file.close()
            raise RecorderError(f'cannot start MCAP file {path}: {exc}') from exc
        self._last_flush = time.monotonic()

    # -- context manager
    def __enter__(self) -> 'Rosbag2McapWriter':
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    # -- properties
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        return self._count

    def topic_counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        with self._lock:
            return {t.name: t.count for t in self._topics.values()}

    def topics(self) -> dict[str, str]:
        """Registered topics and their types."""
        with self._lock:
            return {t.name: t.type_name for t in self._topics.values()}

    @property
    def bytes_written(self) -> int:
        """Bytes handed to the kernel so far (excludes the chunk being built)."""
        return self._file.tell()

    # -- topics and messages
    def add_topic(self, topic: str, type_name: str, *, qos_profiles_yaml: str | None = None) -> int:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``); returns its channel id.

        The schema is written once per type. ``qos_profiles_yaml`` is the
        channel's ``offered_qos_profiles`` string (see :func:`dump_qos_profiles`);
        ``None`` stores ''. Registering a topic again with the same type
        returns the same id; with another type it raises :class:`RecorderError`.
        """
        if not isinstance(topic, str) or not topic:
            raise RecorderError(f'topic name must be a non-empty string, got {topic!r}')
        type_name = normalize_type_name(type_name)
        qos_yaml = '' if qos_profiles_yaml is None else str(qos_profiles_yaml)
        if qos_yaml:
            try:
                parsed = yaml.safe_load(qos_yaml)
            except yaml.YAMLError as exc:
                raise RecorderError(f'offered_qos_profiles of {topic} is not YAML: {exc}') from exc
            if parsed is not None and not isinstance(parsed, list):
                raise RecorderError(f'offered_qos_profiles of {topic} must be a YAML list, got {type(parsed).__name__}')
        with self._lock:
            self._check_open()
            known = self._topics.get(topic)
            if known is not None:
                if known.type_name != type_name:
                    raise RecorderError(f'topic {topic} is already recorded as {known.type_name}, not {type_name}')
                return known.channel_id
            type_hash = type_description_hash(type_name)
            try:
                schema_id = self._schemas.get(type_name)
                if schema_id is None:
                    encoding, text = schema_for_type(type_name)
                    schema_id = self._mcap.register_schema(type_name, encoding, text.encode('utf-8'))
                    self._schemas[type_name] = schema_id
                metadata = {'offered_qos_profiles': qos_yaml}
                if type_hash:
                    metadata['topic_type_hash'] = type_hash
                channel_id = self._mcap.register_channel(topic, MESSAGE_ENCODING, schema_id, metadata)
            except RecorderError:
                raise
            except Exception as exc:
                raise RecorderError(f'cannot register topic {topic} in {self.path}: {exc}') from exc
            self._topics[topic] = _Topic(topic, type_name, channel_id, qos_yaml, type_hash)
            return channel_id

    def write(self, topic: str, serialized_cdr: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialised message of a registered topic."""
        try:
            log_time_ns = operator.index(log_time_ns)
            publish_time_ns = log_time_ns if publish_time_ns is None else operator.index(publish_time_ns)
        except TypeError:
            raise RecorderError(
                f'times must be integer nanoseconds, got {log_time_ns!r}, {publish_time_ns!r}') from None
        if log_time_ns < 0 or publish_time_ns < 0:
            raise RecorderError(f'times must be >= 0 ns, got log {log_time_ns}, publish {publish_time_ns}')
        with self._lock:
            if self._closed:
                raise RecorderError(f'write to {topic} after {self.path} was closed')
            entry = self._topics.get(topic)
            if entry is None:
                raise RecorderError(f'topic {topic} was not registered with add_topic()')
            pos = self._file.tell()
            try:
                self._mcap.add_message(entry.channel_id, log_time_ns, serialized_cdr, publish_time_ns,
                                       entry.sequence)
                if self._file.tell() != pos:  # the MCAP writer wrote a full chunk
                    self._last_flush = time.monotonic()
                elif self._flush_interval is not None:
                    now = time.monotonic()
                    if now - self._last_flush >= self._flush_interval:
                        self._mcap.flush()
                        self._last_flush = now
            except OSError as exc:
                raise RecorderError(f'cannot write to {self.path}: {exc}') from exc
            entry.sequence = (entry.sequence + 1) & 0xFFFFFFFF
            entry.count += 1
            self._count += 1
            if self._start is None or log_time_ns < self._start:
                self._start = log_time_ns
            if self._end is None or log_time_ns > self._end:
                self._end = log_time_ns

    def add_attachment(self, name: str, data: bytes | str, media_type: str = YAML_MEDIA_TYPE, *,
                       log_time_ns: int | None = None) -> None:
        """Write an MCAP attachment now (between chunks: it survives a later kill). ``str`` data is UTF-8.

        ``log_time_ns`` (default: now, system clock) is the attachment's log time; its create time is now.
        """
        if not isinstance(name, str) or not name:
            raise RecorderError(f'attachment name must be a non-empty string, got {name!r}')
        payload = data.encode('utf-8') if isinstance(data, str) else bytes(data)
        now = time.time_ns()
        with self._lock:
            self._check_open()
            try:
                self._mcap.add_attachment(create_time=now, log_time=now if log_time_ns is None else int(log_time_ns),
                                          name=name, media_type=str(media_type), data=payload)
            except OSError as exc:
                raise RecorderError(f'cannot write to {self.path}: {exc}') from exc
            self._attachments.append(name)

    def attachments(self) -> list[str]:
        """Names of the attachments written so far."""
        with self._lock:
            return list(self._attachments)

    def flush(self) -> None:
        """Write the chunk being built now (a smaller chunk); everything so far then survives a kill."""
        with self._lock:
            if self._closed:
                return
            try:
                self._mcap.flush()
            except OSError as exc:
                raise RecorderError(f'cannot write to {self.path}: {exc}') from exc
            self._last_flush = time.monotonic()

    def flush_if_due(self) -> bool:
        """:meth:`flush` if ``flush_interval_s`` has passed since the last chunk; True if it flushed."""
        if self._flush_interval is None or self._closed:
            return False
        if time.monotonic() - self._last_flush < self._flush_interval:
            return False
        self.flush()
        return True

    # -- metadata and close
    def bag_metadata(self) -> dict[str, Any]:
        """The rosbag2 ``BagMetadata`` (version 9) of what was written so far, as a dict."""
        with self._lock:
            return self._bag_metadata()

    def _bag_metadata(self) -> dict[str, Any]:
        start = self._start if self._start is not None else 0
        duration = (self._end - self._start) if self._start is not None else 0
        name = self.path.name
        topics = []
        for t in self._topics.values():
            qos = yaml.safe_load(t.qos_yaml) if t.qos_yaml else None
            topics.append({
                'topic_metadata': {
                    'name': t.name,
                    'type': t.type_name,
                    'serialization_format': MESSAGE_ENCODING,
                    'offered_qos_profiles': qos if qos is not None else [],
                    'type_description_hash': t.type_hash,
                },
                'message_count': t.count,
            })
        return {
            'version': ROSBAG2_METADATA_VERSION,
            'storage_identifier': self.storage_id,
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self._count,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [name],
            'files': [{
                'path': name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': self._count,
            }],
            'custom_data': dict(self._custom_data),
            'ros_distro': self.ros_distro,
        }

    def close(self) -> None:
        """Write the ``rosbag2`` metadata record, the summary and the footer; close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._mcap.flush()
                serialized = yaml.safe_dump(self._bag_metadata(), sort_keys=False, default_flow_style=False)
                self._mcap.add_metadata('rosbag2', {'serialized_metadata': serialized,
                                                    'ROS_DISTRO': self.ros_distro})
                self._mcap.finish()
                self._file.fsync()
            except OSError as exc:
                raise RecorderError(f'cannot finish {self.path}: {exc}') from exc
            finally:
                self._file.close()
            if self._bag_metadata_file:
                self.bag_metadata_path, self.bag_metadata_note = write_bag_metadata_file(
                    self.path, self._bag_metadata())

    def _check_open(self) -> None:
        if self._closed:
            raise RecorderError(f'{self.path} is closed')
