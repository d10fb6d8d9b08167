"""Read and write rosbag2 bags in MCAP storage.

A bag is what ``ros2 bag record --storage mcap`` (Jazzy) writes: a folder holding
``metadata.yaml`` (rosbag2 metadata version 9) and one ``<folder name>_0.mcap`` with MCAP profile
``ros2``, schema encoding ``ros2msg`` and message encoding ``cdr``. Such a bag opens in
``ros2 bag``, in ``rosbags`` and in Foxglove. The readers also take a bare ``.mcap`` file, bags
written by ``rosbags`` (``rosbags.rosbag2.Writer`` with MCAP storage), and bags in rosbag2's
sqlite3 storage (the default of Humble and Iron, ``.db3``; :class:`_Sqlite3`, through Python's
own ``sqlite3``), folder or bare file; they are read as they are, nothing converted.

Decisions, each following what rosbag2 itself does (ros2/rosbag2, branch ``jazzy``):

- Schema text (``rosbag2_cpp/.../local_message_definition_source.cpp``): the ``.msg`` file of the
  type as installed in ``share/<pkg>/msg/``, then every dependency, depth first, each one once,
  in sorted order per type, after a line of 80 ``=`` and a ``MSG: pkg/Name`` line. Where a
  ``.msg`` file is not installed the text is generated from the message class's fields (no
  constants and no comments; neither changes the wire format nor the type hash).
- ``type_description_hash`` and the channel's ``topic_type_hash``: the RIHS01 hash from the
  type's ``share/<pkg>/msg/<Name>.json`` (empty when not installed; rosbag2 accepts that).
- QoS (``rosbag2_storage/src/rosbag2_storage/qos.cpp``): version 9 writes policies as strings;
  ``metadata.yaml`` holds them as a YAML list, the MCAP channel metadata as a YAML string. By
  default a topic gets the profile ``ros2 bag record`` stores for a publisher with rclpy's
  default QoS (history unknown and depth 0, since DDS discovery does not carry them; reliable;
  volatile; infinite deadline, lifespan and lease; automatic liveliness). ``ros2 bag play`` then
  offers keep-last 10 with that reliability and durability.
- Topic names are stored fully qualified (``/vehicle/imu``), as ``ros2 bag record`` stores them;
  readers accept names with or without the leading ``/``.
- Chunks are not compressed (rosbag2's default storage preset). The message log time and publish
  time are both the ``stamp_ns`` given to :meth:`BagWriter.write`; sequence numbers are 0, as
  rosbag2 writes them.
- Messages come back in log-time order (ties in file order), as ``ros2 bag play`` sends them.

What is read by whom: MCAP through the ``mcap`` package (:class:`_Mcap`: summary, chunks,
decompression, CRCs), with the messages of a chunk located through its message index as arrays;
sqlite3 through Python's ``sqlite3`` (:class:`_Sqlite3`, one query); ``sensor_msgs/Imu`` decoded
in bulk (:func:`read_imu`), everything else by rclpy. Not ``rosbags`` (a test dependency, the
independent reader of the tests): its ``Reader`` needs a ``metadata.yaml`` (no bare files, as
Foxglove and ``mcap`` write them), adds four packages at run time (apsw among them), and
reads the payloads 2.5 times as slowly as ``read_imu`` decodes them (``bench/replay_speed.py``
prints both).
"""

import copy
import dataclasses
import heapq
import importlib
import json
import operator
import os
from pathlib import Path
import re
import secrets
import shutil
import sqlite3
import struct
import sys
from typing import NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk, get_chunk_data_stream, StreamReader
from mcap.writer import CompressionType, Writer
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
import yaml
from zstandard import ZstdError

__all__ = [
    'BagError',
    'BagInfo',
    'BagWriter',
    'ImuSeries',
    'TopicInfo',
    'bag_info',
    'message_definition',
    'read_imu',
    'read_messages',
]

IMU_TYPE = 'sensor_msgs/msg/Imu'
METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'

_SEPARATOR = '=' * 80
_YAML_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
# The two patterns and the primitive list are rosbag2's own (local_message_definition_source.cpp),
# so that dependencies are found, ordered and named exactly as rosbag2 does.
_MSG_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PACKAGE_TYPENAME_RE = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$')
_PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string'})
_IDL_TO_MSG = {'boolean': 'bool', 'octet': 'byte', 'float': 'float32', 'double': 'float64'}

# RMW_DURATION_INFINITE as rmw reports it: {sec: 9223372036, nsec: 854775807}.
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_DEFAULT_QOS = {
    'history': 'unknown',
    'depth': 0,
    'reliability': 'reliable',
    'durability': 'volatile',
    'deadline': dict(_INFINITE),
    'lifespan': dict(_INFINITE),
    'liveliness': 'automatic',
    'liveliness_lease_duration': dict(_INFINITE),
    'avoid_ros_namespace_conventions': False,
}

_OP_MESSAGE = 0x05
_OP_MESSAGE_INDEX = 0x07
_MAGIC = b'\x89MCAP0\r\n'
_U32 = struct.Struct('<I')
_INDEX_HEAD = struct.Struct('<BQHI')  # opcode, record length, channel, entries length
_EMPTY_I64 = np.zeros(0, np.int64)
#: The chunk compressions of the MCAP specification ('' for none), which mcap decompresses
_COMPRESSIONS = ('', 'zstd', 'lz4')
#: What mcap's readers raise on damaged data (a CRC mismatch is a ValueError, a damaged lz4
#: frame a RuntimeError)
_DAMAGED = (McapError, struct.error, ValueError, KeyError, IndexError, EOFError,
            UnicodeDecodeError, MemoryError, RuntimeError, ZstdError)

# CDR layout of sensor_msgs/Imu after the frame id: 37 float64 (orientation xyzw, its covariance,
# angular velocity, its covariance, linear acceleration, its covariance).
_IMU_DOUBLES = 37
_IMU_TAIL_BYTES = 8 * _IMU_DOUBLES


class BagError(ValueError):
    """A bag that cannot be read or written as asked; the message says what to do."""


@dataclasses.dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag.

    Attributes
    ----------
    name : str
        Topic name as stored (fully qualified, e.g. ``/vehicle/imu``).
    type : str
        Message type, ``pkg/msg/Name``.
    message_count : int
        Messages on the topic.
    serialization_format : str
        Message encoding, ``cdr`` for ROS 2.
    """

    name: str
    type: str
    message_count: int
    serialization_format: str


@dataclasses.dataclass(frozen=True)
class BagInfo:
    """Summary of a bag, from its MCAP summary section (not from ``metadata.yaml``).

    Attributes
    ----------
    path : pathlib.Path
        The bag folder or ``.mcap`` file.
    files : tuple of pathlib.Path
        The ``.mcap`` files read.
    topics : tuple of TopicInfo
        Topics in order of name.
    message_count : int
        All messages.
    start_ns, end_ns : int or None
        Earliest and latest message log time, ns; None for a bag without messages.
    duration_ns : int
        ``end_ns - start_ns`` (0 without messages), ns.
    """

    path: Path
    files: tuple
    topics: tuple
    message_count: int
    start_ns: int | None
    end_ns: int | None
    duration_ns: int

    def topic(self, name):
        """Return the :class:`TopicInfo` of ``name`` (with or without the leading ``/``)."""
        for info in self.topics:
            if _same_topic(info.name, name):
                return info
        raise BagError(
            f'{self.path}: no topic {name!r}; it has {_describe_topics(self.topics)}')


class ImuSeries(NamedTuple):
    """Arrays of a ``sensor_msgs/Imu`` topic, in log-time order.

    Attributes
    ----------
    stamp_ns : numpy.ndarray, shape (N,), int64
        ``header.stamp`` in ns.
    specific_force : numpy.ndarray, shape (N, 3), float64
        ``linear_acceleration`` (specific force, REP-145: +9.81 on z at rest), m/s^2.
    angular_velocity : numpy.ndarray, shape (N, 3), float64
        ``angular_velocity``, rad/s.
    orientation : numpy.ndarray, shape (N, 4), float64
        ``orientation`` quaternion as stored, (x, y, z, w).

    Notes
    -----
    Following REP-145 (and the comment in ``Imu.msg``), a message whose covariance element 0 is
    -1 has no estimate of that quantity: its row is NaN here, so that it cannot pass for zero.
    """

    stamp_ns: np.ndarray
    specific_force: np.ndarray
    angular_velocity: np.ndarray
    orientation: np.ndarray


# --------------------------------------------------------------------------------------------
# Message types and definitions


def _type_name(msg_class):
    """``pkg/msg/Name`` of a generated ROS message class."""
    parts = getattr(msg_class, '__module__', '').split('.')
    if len(parts) < 2 or not hasattr(msg_class, 'get_fields_and_field_types'):
        raise BagError(
            f'{msg_class!r} is not a ROS 2 message class; pass an instance of a generated '
            'message such as sensor_msgs.msg.Imu')
    return f'{parts[0]}/{parts[1]}/{msg_class.__name__}'


def _split_type(type_name):
    """(package, interface kind, name) of ``pkg/msg/Name`` or ``pkg/Name``."""
    parts = type_name.split('/')
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], 'msg', parts[1]
    return None


def _message_class(type_name):
    """The rclpy message class of ``type_name``, or None when Python does not know it."""
    split = _split_type(type_name)
    if split is None:
        return None
    package, kind, name = split
    try:
        module = importlib.import_module(f'{package}.{kind}')
    except ImportError:
        return None
    msg_class = getattr(module, name, None)
    if msg_class is None or not hasattr(msg_class, 'get_fields_and_field_types'):
        return None
    return msg_class


def _share_dirs(package):
    """Folders that may be ``share/<package>``, most specific first."""
    dirs = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share' / package)
    # A wheel or colcon install puts share/ beside lib/pythonX.Y/site-packages/<package>.
    try:
        module_file = importlib.import_module(package).__file__
    except ImportError:
        module_file = None
    if module_file:
        for parent in Path(module_file).resolve().parents:
            dirs.append(parent / 'share' / package)
    dirs.append(Path(sys.prefix) / 'share' / package)
    return dirs


def _interface_file(type_name, suffix):
    """Installed ``share/<pkg>/<kind>/<Name><suffix>`` of a type, or None."""
    match = _PACKAGE_TYPENAME_RE.match(type_name)
    split = _split_type(type_name)
    if match is None or split is None:
        return None
    package, kind, name = split
    for share in _share_dirs(package):
        candidate = share / kind / f'{name}{suffix}'
        if candidate.is_file():
            return candidate
    return None


def _idl_type_to_msg(slot_type):
    """``.msg`` spelling of a rosidl_parser type from a message class's SLOT_TYPES."""
    from rosidl_parser import definition as idl

    if isinstance(slot_type, idl.Array):
        return f'{_idl_type_to_msg(slot_type.value_type)}[{slot_type.size}]'
    if isinstance(slot_type, idl.BoundedSequence):
        return f'{_idl_type_to_msg(slot_type.value_type)}[<={slot_type.maximum_size}]'
    if isinstance(slot_type, idl.UnboundedSequence):
        return f'{_idl_type_to_msg(slot_type.value_type)}[]'
    if isinstance(slot_type, idl.BoundedString):
        return f'string<={slot_type.maximum_size}'
    if isinstance(slot_type, idl.BoundedWString):
        return f'wstring<={slot_type.maximum_size}'
    if isinstance(slot_type, idl.UnboundedWString):
        return 'wstring'
    if isinstance(slot_type, idl.UnboundedString):
        return 'string'
    if isinstance(slot_type, idl.NamespacedType):
        return f'{slot_type.namespaces[0]}/{slot_type.name}'
    return _IDL_TO_MSG.get(slot_type.typename, slot_type.typename)


def _generated_msg_text(type_name):
    """``.msg`` text made from the message class (fields only), or None if the class is unknown."""
    msg_class = _message_class(type_name)
    if msg_class is None:
        return None
    names = list(msg_class.get_fields_and_field_types())
    lines = [f'{_idl_type_to_msg(t)} {n}' for t, n in zip(msg_class.SLOT_TYPES, names)]
    return '\n'.join(lines) + '\n'


def _msg_text(type_name):
    """Text of one ``.msg`` definition: the installed file, else generated from the class."""
    path = _interface_file(type_name, '.msg')
    if path is not None:
        return path.read_text(encoding='utf-8')
    return _generated_msg_text(type_name)


def message_definition(type_name):
    """Complete ``ros2msg`` schema text of a message type, as rosbag2 stores it in MCAP.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Name``.

    Returns
    -------
    str
        The type's ``.msg`` text, then each dependency after a line of 80 ``=`` and a line
        ``MSG: pkg/Name``.

    Raises
    ------
    BagError
        If neither a ``.msg`` file nor a Python message class of the type (or of a dependency)
        can be found.
    """
    seen = set()

    def append(name, package, depth):
        if depth <= 0:
            raise BagError(f'{type_name}: message definitions nest too deeply (cyclic?)')
        text = _msg_text(name)
        if text is None:
            raise BagError(
                f'message type {name!r} is unknown here: install or source the package that '
                'defines it')
        dependencies = set()
        for match in _MSG_FIELD_TYPE_RE.finditer(text):
            field_type = match.group(1)
            if field_type in _PRIMITIVE_TYPES:
                continue
            dependencies.add(field_type if '/' in field_type else f'{package}/{field_type}')
        result = text
        for dependency in sorted(dependencies):
            if dependency not in seen:
                seen.add(dependency)
                result += f'\n{_SEPARATOR}\nMSG: {dependency}\n'
                result += append(dependency, dependency.split('/')[0], depth - 1)
        return result

    return append(type_name, type_name.split('/')[0], 50)


def _type_hash(type_name):
    """RIHS01 type hash from the installed type description JSON, or '' if not installed."""
    path = _interface_file(type_name, '.json')
    if path is None:
        return ''
    try:
        hashes = json.loads(path.read_text(encoding='utf-8'))['type_hashes']
        split = _split_type(type_name)
        full_name = f'{split[0]}/{split[1]}/{split[2]}'
        return next(h['hash_string'] for h in hashes if h['type_name'] == full_name)
    except (ValueError, KeyError, TypeError, StopIteration):
        return ''


class _LayoutMismatch(Exception):
    """The CDR walk disagrees with the bytes: keep the payload as rclpy made it."""


_PRIMITIVE_SIZES = {
    'boolean': 1, 'octet': 1, 'char': 1, 'int8': 1, 'uint8': 1, 'int16': 2, 'uint16': 2,
    'int32': 4, 'uint32': 4, 'float': 4, 'int64': 8, 'uint64': 8, 'double': 8}
_PRIM, _STR, _MSG, _ARRAY, _SEQ = range(5)
_CDR_PLANS = {}


def _slot_plan(slot_type):
    """(kind, element kind, element size, count) of one field type, or None if unsupported."""
    from rosidl_parser import definition as idl

    if isinstance(slot_type, idl.AbstractNestedType):
        element = _slot_plan(slot_type.value_type)
        if element is None or element[0] not in (_PRIM, _STR, _MSG):
            return None
        if isinstance(slot_type, idl.Array):
            return _ARRAY, element[0], element[2], slot_type.size
        return _SEQ, element[0], element[2], None
    if isinstance(slot_type, idl.AbstractWString):
        return None  # its CDR form differs between implementations: leave such payloads alone
    if isinstance(slot_type, idl.AbstractString):
        return _STR, None, 4, None
    if isinstance(slot_type, idl.NamespacedType):
        return _MSG, None, 0, None
    if isinstance(slot_type, idl.BasicType) and slot_type.typename in _PRIMITIVE_SIZES:
        return _PRIM, None, _PRIMITIVE_SIZES[slot_type.typename], None
    return None


def _cdr_plan(msg_class):
    """Per-field CDR plan of a message class (cached), or None if a field is unsupported."""
    try:
        return _CDR_PLANS[msg_class]
    except KeyError:
        pass
    plan = []
    for name, slot_type in zip(msg_class.get_fields_and_field_types(), msg_class.SLOT_TYPES):
        field = _slot_plan(slot_type)
        if field is None:
            plan = None
            break
        plan.append((name, *field))
    _CDR_PLANS[msg_class] = plan
    return plan


def _cdr_align(buffer, pos, size):
    """Zero the alignment padding before a field of ``size`` bytes at ``pos``; new position."""
    end = pos + (-pos % size)
    if end != pos:
        if 4 + end > len(buffer):
            raise _LayoutMismatch
        buffer[4 + pos:4 + end] = bytes(end - pos)
    return end


def _cdr_length(buffer, pos, expected):
    """Skip a uint32 length prefix that must equal ``expected``."""
    pos = _cdr_align(buffer, pos, 4)
    if 4 + pos + 4 > len(buffer) or _U32.unpack_from(buffer, 4 + pos)[0] != expected:
        raise _LayoutMismatch
    return pos + 4


def _cdr_walk(msg, buffer, pos):
    """Walk one message's plain little-endian CDR (XCDR1), zeroing padding; end position."""
    plan = _cdr_plan(type(msg))
    if plan is None:
        raise _LayoutMismatch
    if not plan:
        return pos + 1  # an empty message carries one uint8
    for name, kind, element, size, count in plan:
        value = getattr(msg, name)
        if kind == _PRIM:
            pos = _cdr_align(buffer, pos, size) + size
            continue
        if kind == _STR:
            length = len(value.encode('utf-8')) + 1
            pos = _cdr_length(buffer, pos, length) + length
            continue
        if kind == _MSG:
            pos = _cdr_walk(value, buffer, pos)
            continue
        n = len(value)
        if kind == _SEQ:
            pos = _cdr_length(buffer, pos, n)
        elif n != count:
            raise _LayoutMismatch
        if element == _PRIM:
            if n:
                pos = _cdr_align(buffer, pos, size) + size * n
        elif element == _STR:
            for item in value:
                length = len(item.encode('utf-8')) + 1
                pos = _cdr_length(buffer, pos, length) + length
        else:
            for item in value:
                pos = _cdr_walk(item, buffer, pos)
    return pos


def _clean_cdr(msg, data):
    """The payload of ``serialize_message`` with zeroed padding and without trailing bytes.

    rmw_fastrtps sizes the buffer by its estimate, which exceeds the real CDR length after an
    empty sequence of 8-byte values (an empty ``JointState.effort``); the extra bytes and the
    padding hold whatever memory held. Strict readers (rosbags) reject the extra bytes, and
    the garbage makes bags differ run to run. Any disagreement keeps ``data`` as it is.
    """
    if len(data) < 4 or data[0] != 0 or data[1] != 1:
        return data
    buffer = bytearray(data)
    try:
        end = 4 + _cdr_walk(msg, buffer, 0)
    except (_LayoutMismatch, AttributeError, TypeError, UnicodeEncodeError):
        return data
    if end > len(buffer):
        return data
    del buffer[end:]
    return bytes(buffer)


def _qos_dict(qos):
    """rosbag2 version-9 QoS mapping of an ``rclpy.qos.QoSProfile`` (None: rosbag2's default)."""
    if qos is None:
        return copy.deepcopy(_DEFAULT_QOS)

    def duration(value):
        nanoseconds = int(value.nanoseconds)
        return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}

    try:
        return {
            'history': qos.history.name.lower(),
            'depth': int(qos.depth),
            'reliability': qos.reliability.name.lower(),
            'durability': qos.durability.name.lower(),
            'deadline': duration(qos.deadline),
            'lifespan': duration(qos.lifespan),
            'liveliness': qos.liveliness.name.lower(),
            'liveliness_lease_duration': duration(qos.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
        }
    except AttributeError:
        raise BagError(f'qos must be an rclpy.qos.QoSProfile or None, not {qos!r}') from None


def _dump_yaml(data):
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, width=4096)


# --------------------------------------------------------------------------------------------
# Writing


def _absolute_topic(topic):
    if not isinstance(topic, str) or not topic.strip('/') or any(c.isspace() for c in topic):
        raise BagError(f'invalid topic name {topic!r}; use a ROS name such as vehicle/imu')
    return '/' + topic.lstrip('/')


def _is_replaceable_bag(path):
    """True for a folder that only holds what a rosbag2 bag holds (safe to replace)."""
    if not path.is_dir() or path.is_symlink():
        return False
    for entry in path.iterdir():
        name = entry.name
        if entry.is_dir() or not (
                name == 'metadata.yaml' or name.endswith(('.mcap', '.db3', '.zstd'))):
            return False
    return True


class BagWriter:
    """Write a rosbag2 bag (MCAP storage), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The bag folder to create. It holds ``metadata.yaml`` and ``<folder name>_0.mcap``.
    overwrite : bool
        Replace an existing bag at ``path``. Only a folder holding nothing but bag files is
        replaced; anything else raises :class:`BagError`.
    chunk_size : int
        MCAP chunk size, bytes (uncompressed chunks, as rosbag2's default preset).

    Notes
    -----
    The bag is built in a hidden sibling folder and renamed to ``path`` by :meth:`close`, so an
    exception or interrupt inside the ``with`` block leaves no bag (and no half bag) at ``path``;
    a killed process may leave the hidden ``.<name>.*.partial`` folder behind.

    Examples
    --------
    >>> with BagWriter('bags/run') as bag:  # doctest: +SKIP
    ...     bag.write('vehicle/imu', imu_msg, stamp_ns)
    """

    def __init__(self, path, overwrite=False, chunk_size=1024 * 1024):
        self.path = Path(path)
        self.overwrite = bool(overwrite)
        self.chunk_size = int(chunk_size)
        self._closed = False
        self._min = None
        self._max = None
        if self.path.suffix == '.mcap':
            raise BagError(
                f'{self.path}: BagWriter writes a rosbag2 bag folder; pass the folder path '
                'without .mcap (the file inside is named <folder>_0.mcap)')
        self._check_target()
        self._tmp_dir = None
        self._file = None
        self._writer = None
        self._schemas = {}
        self._topics = {}

    def _check_target(self):
        if os.path.lexists(self.path):
            if not self.overwrite:
                raise BagError(
                    f'{self.path} exists; pass overwrite=True to replace it or choose another '
                    'path')
            if not _is_replaceable_bag(self.path):
                raise BagError(
                    f'{self.path} exists and is not a rosbag2 bag folder; refusing to replace '
                    'it, choose another path')

    @property
    def mcap_name(self):
        """Name of the MCAP file inside the bag folder."""
        return f'{self.path.name}_0.mcap'

    def open(self):
        """Start the bag (the ``with`` statement calls this)."""
        if self._closed:
            raise BagError(f'BagWriter for {self.path} is closed; create a new one')
        if self._writer is not None:
            return self
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp_dir = _new_sibling(self.path, 'partial')
        except OSError as error:
            raise BagError(f'{self.path}: cannot create the bag folder ({error.strerror}); '
                           'check the path and permissions') from None
        self._file = open(self._tmp_dir / self.mcap_name, 'wb')
        self._writer = Writer(
            self._file, chunk_size=self.chunk_size, compression=CompressionType.NONE)
        self._writer.start(profile='ros2', library='washout_ros.bag (mcap python)')
        return self

    def __enter__(self):
        return self.open()

    def __exit__(self, exc_type, exc, traceback):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    def add_topic(self, topic, msg_type, qos=None):
        """Register a topic (:meth:`write` does this on first use).

        Parameters
        ----------
        topic : str
            Topic name, relative or absolute; stored fully qualified.
        msg_type : type or str
            Message class or ``pkg/msg/Name``.
        qos : rclpy.qos.QoSProfile, optional
            Offered QoS stored for ``ros2 bag play``; None stores rosbag2's record default.
        """
        if self._writer is None:
            self.open()
        name = _absolute_topic(topic)
        type_name = msg_type if isinstance(msg_type, str) else _type_name(msg_type)
        if name in self._topics:
            if self._topics[name]['type'] != type_name:
                raise BagError(
                    f'topic {name} already holds {self._topics[name]["type"]}, not {type_name}; '
                    'write each type on its own topic')
            return
        if _message_class(type_name) is None:
            raise BagError(
                f'message type {type_name!r} is unknown to this Python; install or source the '
                'package that defines it')
        type_hash = _type_hash(type_name)
        if type_name not in self._schemas:
            text = message_definition(type_name)
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg', data=text.encode('utf-8'))
        qos_profiles = [_qos_dict(qos)]
        channel_id = self._writer.register_channel(
            topic=name, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata={
                'offered_qos_profiles': _dump_yaml(qos_profiles).rstrip('\n'),
                'topic_type_hash': type_hash,
            })
        self._topics[name] = {
            'type': type_name, 'hash': type_hash, 'qos': qos_profiles, 'channel': channel_id,
            'count': 0}

    def write(self, topic, msg, stamp_ns):
        """Append one message.

        Parameters
        ----------
        topic : str
            Topic name, relative or absolute.
        msg : ROS 2 message
            Serialised with ``rclpy.serialization.serialize_message`` (CDR).
        stamp_ns : int
            Log time (receive time) of the message, ns since the epoch (or sim time), >= 0.
        """
        try:
            stamp = operator.index(stamp_ns)
        except TypeError:
            raise BagError(
                f'stamp_ns must be an integer number of nanoseconds, not {stamp_ns!r}') from None
        if not 0 <= stamp < 2**63:
            raise BagError(f'stamp_ns must be in [0, 2**63) ns, not {stamp}')
        if self._writer is None:
            self.open()
        name = _absolute_topic(topic)
        entry = self._topics.get(name)
        if entry is None:
            self.add_topic(name, type(msg))
            entry = self._topics[name]
        elif _type_name(type(msg)) != entry['type']:
            raise BagError(
                f'topic {name} holds {entry["type"]}, not {_type_name(type(msg))}; write each '
                'type on its own topic')
        try:
            data = _clean_cdr(msg, serialize_message(msg))
        except (RuntimeError, TypeError, AttributeError, ValueError) as error:
            raise BagError(f'cannot serialise {entry["type"]} for {name}: {error}') from None
        self._writer.add_message(
            channel_id=entry['channel'], log_time=stamp, data=data, publish_time=stamp,
            sequence=0)
        entry['count'] += 1
        self._min = stamp if self._min is None else min(self._min, stamp)
        self._max = stamp if self._max is None else max(self._max, stamp)

    def _metadata(self):
        count = sum(t['count'] for t in self._topics.values())
        # rosbag2 writes this start and duration for a bag without messages.
        start = 2**63 - 1 if self._min is None else self._min
        duration = 0 if self._max is None else self._max - start
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {
                    'topic_metadata': {
                        'name': name,
                        'type': t['type'],
                        'serialization_format': 'cdr',
                        'offered_qos_profiles': t['qos'],
                        'type_description_hash': t['hash'],
                    },
                    'message_count': t['count'],
                }
                for name, t in self._topics.items()
            ],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.mcap_name],
            'files': [{
                'path': self.mcap_name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': count,
            }],
            'custom_data': None,
            'ros_distro': ROS_DISTRO,
        }

    def close(self):
        """Finish the MCAP file, write ``metadata.yaml`` and move the bag to ``path``."""
        if self._writer is None:
            self.open()
        try:
            metadata = self._metadata()
            # rosbag2's MCAP plugin also stores the metadata inside the file (update_metadata).
            self._writer.add_metadata('rosbag2', {'serialized_metadata': _dump_yaml(metadata)})
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            meta_path = self._tmp_dir / 'metadata.yaml'
            with open(meta_path, 'w', encoding='utf-8') as stream:
                stream.write(_dump_yaml({'rosbag2_bagfile_information': metadata}))
                stream.flush()
                os.fsync(stream.fileno())
            self._check_target()
            trash = None
            if os.path.lexists(self.path):
                trash = self.path.with_name(
                    f'.{self.path.name}.{os.getpid()}.{secrets.token_hex(4)}.old')
                os.replace(self.path, trash)
            os.replace(self._tmp_dir, self.path)
            self._tmp_dir = None
            if trash is not None:
                shutil.rmtree(trash, ignore_errors=True)
            _fsync_dir(self.path.parent)
        except BaseException:
            self.abort()
            raise
        finally:
            self._writer = None
            self._closed = True

    def abort(self):
        """Drop the bag being written; nothing appears at ``path``."""
        self._closed = True
        if self._file is not None and not self._file.closed:
            self._file.close()
        if self._tmp_dir is not None:
            shutil.rmtree(self._tmp_dir, ignore_errors=True)
            self._tmp_dir = None
        self._writer = None


def _new_sibling(path, suffix):
    """Create a hidden, uniquely named folder beside ``path`` (mode from the umask)."""
    while True:
        candidate = path.with_name(
            f'.{path.name}.{os.getpid()}.{secrets.token_hex(4)}.{suffix}')
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            continue


def _fsync_dir(path):
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# --------------------------------------------------------------------------------------------
# Reading: locating files


def _same_topic(a, b):
    return a.lstrip('/') == b.lstrip('/')


def _describe_topics(infos):
    if not infos:
        return 'no topics'
    return 'topics ' + ', '.join(f'{i.name} ({i.type})' for i in infos)


def _mcap_files(path):
    """The storage files (``.mcap`` or ``.db3``) of a bag folder or bare file, checked to exist
    and be non-empty."""
    path = Path(path)
    if not os.path.lexists(path):
        raise BagError(f'{path}: no such file or folder; pass a rosbag2 bag folder or a .mcap '
                       'or .db3 file')
    if path.is_file() and path.name == 'metadata.yaml':
        path = path.parent
    if path.is_file():
        files = [path]
    elif path.is_dir():
        files = _files_of_folder(path)
    else:
        raise BagError(f'{path}: not a file or folder; pass a rosbag2 bag folder or a .mcap '
                       'or .db3 file')
    for file in files:
        if not file.is_file():
            raise BagError(f'{file}: listed in metadata.yaml but missing; copy the whole bag '
                           'folder, or fix relative_file_paths in metadata.yaml')
        if file.stat().st_size == 0:
            raise BagError(f'{file}: empty file (0 bytes); the recording never wrote data or '
                           'the copy is incomplete, record or copy it again')
    return path, files


def _files_of_folder(folder):
    meta_path = folder / 'metadata.yaml'
    if meta_path.is_file():
        try:
            info = yaml.load(meta_path.read_text(encoding='utf-8'), Loader=_YAML_LOADER)
            info = info['rosbag2_bagfile_information']
            storage = info.get('storage_identifier', 'mcap')
            relative = list(info.get('relative_file_paths') or [])
            compression_mode = (info.get('compression_mode') or '').lower()
        except (yaml.YAMLError, KeyError, TypeError, AttributeError, UnicodeDecodeError):
            raise BagError(
                f'{meta_path}: not a rosbag2 metadata file; fix it or delete it (the .mcap '
                'files are then read directly)') from None
        if storage not in ('mcap', 'sqlite3'):
            raise BagError(
                f'{folder}: storage {storage!r} is not supported; convert the bag to MCAP '
                '(ros2 bag convert) or record with --storage mcap')
        if compression_mode == 'file':
            raise BagError(
                f'{folder}: file-compressed bag; convert it to an uncompressed MCAP bag with '
                'ros2 bag convert')
        if compression_mode == 'message':
            raise BagError(
                f'{folder}: {storage} bag with compressed messages; convert it to an '
                'uncompressed MCAP bag with ros2 bag convert')
        if relative:
            return [folder / name for name in relative]
    files = sorted(folder.glob('*.mcap'), key=_split_index) or sorted(
        folder.glob('*.db3'), key=_split_index)
    if not files:
        raise BagError(f'{folder}: folder holds no .mcap or .db3 file; pass a rosbag2 bag '
                       'folder, or the .mcap or .db3 file itself')
    return files


def _split_index(path):
    match = re.search(r'_(\d+)\.(?:mcap|db3)$', path.name)
    return (int(match.group(1)) if match else -1, path.name)


# --------------------------------------------------------------------------------------------
# Reading: MCAP


class _Mcap:
    """One MCAP file, through the ``mcap`` package: its header and summary (``make_reader``),
    each chunk's record and its decompression and CRC check (``Chunk.read``,
    ``get_chunk_data_stream``), files without a chunk index (``StreamReader``) and chunks
    without message indexes (``breakup_chunk``). Ours is only the location of a chunk's
    messages from its message index records, vectorised (:meth:`_indexed`): a fixed layout
    read as one array, where ``mcap``'s readers make one object per message
    (``bench/replay_speed.py``: its ``iter_messages`` takes 12 times as long as ``read_imu``)."""

    def __init__(self, path):
        self.path = path
        try:
            self.file = open(path, 'rb')
        except OSError as error:
            raise BagError(f'{path}: cannot open ({error.strerror}); check the path and '
                           'permissions') from None
        try:
            self._open()
        except BaseException:
            self.file.close()
            raise

    def _open(self):
        head = self.file.read(len(_MAGIC))
        if head != _MAGIC:
            raise BagError(f'{self.path}: not an MCAP file (bad magic bytes); pass a bag '
                           'recorded with --storage mcap')
        size = os.fstat(self.file.fileno()).st_size
        self.file.seek(max(0, size - len(_MAGIC)))
        if size < 2 * len(_MAGIC) or self.file.read() != _MAGIC:
            raise BagError(
                f'{self.path}: truncated MCAP file (no footer; was the recording interrupted?); '
                'recover it with `mcap recover` or record it again')
        self.file.seek(0)
        try:
            reader = make_reader(self.file)
            self.profile = reader.get_header().profile
            self.summary = reader.get_summary()
        except _DAMAGED as error:
            raise BagError(f'{self.path}: corrupted MCAP summary ({type(error).__name__}: '
                           f'{error}); recover it with `mcap recover` or record it again'
                           ) from None
        self._linear = None
        if self.summary is None or not self.summary.chunk_indexes:
            self._scan_linear()
            self.schemas, self.channels = self._linear[0], self._linear[1]
        else:
            self.schemas, self.channels = self.summary.schemas, self.summary.channels

    def close(self):
        self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _corrupt(self, what):
        return BagError(f'{self.path}: corrupted MCAP file ({what}); recover it with '
                        '`mcap recover` or record it again')

    def _scan_linear(self):
        """Read a file without chunk index through mcap's stream reader (rare, slower)."""
        schemas, channels, messages = {}, {}, []
        self.file.seek(0)
        try:
            for record in StreamReader(self.file, validate_crcs=True).records:
                kind = type(record).__name__
                if kind == 'Schema':
                    schemas[record.id] = record
                elif kind == 'Channel':
                    channels[record.id] = record
                elif kind == 'Message':
                    messages.append((record.log_time, record.channel_id, record.data))
        except _DAMAGED as error:
            raise self._corrupt(f'{type(error).__name__}: {error}') from None
        self._linear = (schemas, channels, messages)

    def chunks(self, channel_ids):
        """Yield (chunk start time, records, log times, channel ids, data starts, data lengths).

        ``records`` is the chunk's uncompressed record bytes; the other four are int64 arrays
        over the messages of ``channel_ids`` in the chunk, in file order. A message's CDR
        payload is ``records[start:start + length]``. Chunks come in order of their earliest
        log time.
        """
        if self._linear is not None:
            selected = [m for m in self._linear[2] if m[1] in channel_ids]
            lengths = np.array([len(m[2]) for m in selected], np.int64)
            starts = np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(np.int64)
            yield (0, b''.join(m[2] for m in selected),
                   np.array([m[0] for m in selected], np.uint64).astype(np.int64),
                   np.array([m[1] for m in selected], np.int64), starts, lengths)
            return
        indexes = [
            c for c in self.summary.chunk_indexes
            # Without message indexes a chunk's channels are unknown: it must be read.
            if not c.message_index_offsets or channel_ids & c.message_index_offsets.keys()]
        indexes.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
        for index in indexes:
            chunk = self._chunk(index)
            if index.message_index_offsets:
                records = self._records(index, chunk)
                yield (index.message_start_time, records,
                       *self._indexed(index, records, channel_ids))
            else:
                yield (index.message_start_time, *self._walk(chunk, channel_ids))

    def _indexed(self, index, records, channel_ids):
        """Locate messages through the chunk's message index records (no per-message Python)."""
        wanted = sorted(channel_ids & index.message_index_offsets.keys())
        first = min(index.message_index_offsets.values())
        self.file.seek(first)
        region = self.file.read(index.message_index_length)
        parts = []
        for cid in wanted:
            pos = index.message_index_offsets[cid] - first
            try:
                opcode, _, channel, size = _INDEX_HEAD.unpack_from(region, pos)
            except struct.error:
                raise self._corrupt('message index cut short') from None
            if opcode != _OP_MESSAGE_INDEX or channel != cid or size % 16 or (
                    pos + _INDEX_HEAD.size + size > len(region)):
                raise self._corrupt(f'bad message index at offset {first + pos}')
            entries = np.frombuffer(region, '<u8', size // 8, pos + _INDEX_HEAD.size)
            parts.append((entries[0::2], entries[1::2], cid))
        log_times = np.concatenate([p[0] for p in parts]).astype(np.int64)
        offsets = np.concatenate([p[1] for p in parts]).astype(np.int64)
        cids = np.concatenate([np.full(len(p[0]), p[2], np.int64) for p in parts])
        buffer = np.frombuffer(records, np.uint8)
        if len(offsets) and (offsets.min() < 0 or offsets.max() > len(buffer) - 31):
            raise self._corrupt('message index points outside its chunk')
        head = buffer[offsets[:, None] + np.arange(31)]
        record_length = head[:, 1:9].copy().view('<u8')[:, 0].astype(np.int64)
        channel = head[:, 9:11].copy().view('<u2')[:, 0]
        if (np.any(head[:, 0] != _OP_MESSAGE) or np.any(channel != cids)
                or np.any(record_length < 22)
                or np.any(offsets + 9 + record_length > len(buffer))):
            raise self._corrupt('message index does not match the chunk records')
        order = np.argsort(offsets, kind='stable')
        return (log_times[order], cids[order], offsets[order] + 31,
                record_length[order] - 22)

    def _chunk(self, index):
        """The chunk record at ``index``, through mcap's parser."""
        self.file.seek(index.chunk_start_offset)
        try:
            head = self.file.read(9)
            if len(head) != 9 or head[0] != Opcode.CHUNK:
                raise self._corrupt(f'no chunk at offset {index.chunk_start_offset}')
            chunk = Chunk.read(ReadDataStream(self.file))
        except _DAMAGED as error:
            raise self._corrupt(f'chunk at offset {index.chunk_start_offset}: '
                                f'{type(error).__name__}: {error}') from None
        if chunk.compression not in _COMPRESSIONS:   # mcap would take it as uncompressed
            raise BagError(f'{self.path}: unknown chunk compression {chunk.compression!r}; '
                           'convert the bag with ros2 bag convert')
        return chunk

    def _records(self, index, chunk):
        """A chunk's records, uncompressed and CRC-checked by mcap (zstd and lz4 through its
        own dependencies)."""
        try:
            stream, size = get_chunk_data_stream(chunk, validate_crc=True)
            records = stream.read(size)
        except _DAMAGED as error:
            raise self._corrupt(f'chunk at offset {index.chunk_start_offset}: '
                                f'{type(error).__name__}: {error}') from None
        if len(records) != chunk.uncompressed_size:
            raise self._corrupt(f'chunk at offset {index.chunk_start_offset} has the wrong size')
        return records

    def _walk(self, chunk, channel_ids):
        """(records, log times, channel ids, starts, lengths) of a chunk without message
        index, through mcap's own record walk, which also decompresses and CRC-checks it
        (rare, slower: one object per message)."""
        try:
            messages = [r for r in breakup_chunk(chunk, validate_crc=True)
                        if isinstance(r, Message) and r.channel_id in channel_ids]
        except _DAMAGED as error:
            raise self._corrupt(f'{type(error).__name__}: {error}') from None
        lengths = np.array([len(m.data) for m in messages], np.int64)
        return (b''.join(m.data for m in messages),
                np.array([m.log_time for m in messages], np.uint64).astype(np.int64),
                np.array([m.channel_id for m in messages], np.int64),
                np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(np.int64), lengths)

    def topic_infos(self):
        """TopicInfo per channel id, counts from the statistics record (or counted)."""
        counts = None
        stats = self.summary.statistics if self.summary is not None else None
        if stats is not None and self._linear is None:
            counts = dict(stats.channel_message_counts)
        if counts is None:
            counts = dict.fromkeys(self.channels, 0)
            for _, _, _, cids, _, _ in self.chunks(set(self.channels)):
                for cid in cids.tolist():
                    counts[cid] += 1
        return {cid: TopicInfo(ch.topic, self._schema_name(ch), counts.get(cid, 0),
                               ch.message_encoding) for cid, ch in self.channels.items()}

    def time_range(self):
        stats = self.summary.statistics if self.summary is not None else None
        if stats is not None and self._linear is None:
            if stats.message_count == 0:
                return None
            return stats.message_start_time, stats.message_end_time
        times = [log_times for _, _, log_times, _, _, _ in self.chunks(set(self.channels))
                 if len(log_times)]
        if not times:
            return None
        return min(int(t.min()) for t in times), max(int(t.max()) for t in times)

    def _schema_name(self, channel):
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ''


_SQLITE_MAGIC = b'SQLite format 3\x00'


def _is_sqlite3(file):
    """Whether ``file`` is an SQLite database (by its header, whatever its name)."""
    try:
        with open(file, 'rb') as fh:
            return fh.read(len(_SQLITE_MAGIC)) == _SQLITE_MAGIC
    except OSError:
        return False


class _Named(NamedTuple):
    name: str


class _Channel(NamedTuple):
    topic: str
    schema_id: int
    message_encoding: str


class _Sqlite3:
    """One rosbag2 sqlite3 storage file (``.db3``), with :class:`_Mcap`'s reading interface.

    rosbag2's schema (``rosbag2_storage_sqlite3``): ``topics(id, name, type,
    serialization_format, offered_qos_profiles, ...)`` and ``messages(id, topic_id, timestamp,
    data)``, ``data`` the message's CDR payload. The database is opened read-only; its
    messages come as one "chunk" per read, in ``timestamp`` order (ties by row id, the order
    they were written), so the bulk Imu decode and the per-message path of the MCAP files
    apply unchanged.
    """

    def __init__(self, path):
        self.path = path
        self.db = None
        try:
            self.db = sqlite3.connect(f'{Path(path).resolve().as_uri()}?mode=ro', uri=True)
            rows = self.db.execute(
                'SELECT id, name, type, serialization_format FROM topics').fetchall()
        except sqlite3.Error as error:
            if self.db is not None:
                self.db.close()
            raise BagError(f'{path}: not a readable rosbag2 sqlite3 file ({error}); pass a '
                           'bag recorded by ros2 bag, or convert it to MCAP') from None
        self.schemas = {cid: _Named(type_name) for cid, _, type_name, _ in rows}
        self.channels = {cid: _Channel(name, cid, encoding)
                         for cid, name, _, encoding in rows}

    def close(self):
        self.db.close()

    def _query(self, sql, args=()):
        try:
            return self.db.execute(sql, args).fetchall()
        except sqlite3.Error as error:
            raise BagError(f'{self.path}: corrupted sqlite3 bag ({error}); record or copy it '
                           'again') from None

    def chunks(self, channel_ids):
        """One (start time, records, log times, channel ids, data starts, data lengths) of the
        messages of ``channel_ids`` (see :meth:`_Mcap.chunks`); none when there are none."""
        ids = sorted(int(c) for c in channel_ids)
        if not ids:
            return
        rows = self._query(
            f'SELECT timestamp, topic_id, data FROM messages WHERE topic_id IN '
            f'({", ".join("?" * len(ids))}) ORDER BY timestamp, id', ids)
        if not rows:
            return
        times, cids, data = zip(*rows)
        lengths = np.fromiter(map(len, data), np.int64, len(data))
        starts = np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(np.int64)
        log_times = np.array(times, np.int64)
        yield (int(log_times[0]), b''.join(data), log_times, np.array(cids, np.int64), starts,
               lengths)

    def topic_infos(self):
        counts = dict(self._query('SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id'))
        return {cid: TopicInfo(ch.topic, self.schemas[cid].name, int(counts.get(cid, 0)),
                               ch.message_encoding) for cid, ch in self.channels.items()}

    def time_range(self):
        (first, last), = self._query('SELECT MIN(timestamp), MAX(timestamp) FROM messages')
        return None if first is None else (int(first), int(last))


def _open_all(path):
    """(resolved path, list of open _Mcap) of a bag; closes what it opened on error."""
    path, files = _mcap_files(path)
    opened = []
    try:
        for file in files:
            opened.append(_Sqlite3(file) if _is_sqlite3(file) else _Mcap(file))
    except BaseException:
        for mc in opened:
            mc.close()
        raise
    return path, opened


def _all_topics(mcaps):
    """Aggregated TopicInfo per (name, type) over files."""
    merged = {}
    for mc in mcaps:
        for info in mc.topic_infos().values():
            key = (info.name, info.type)
            if key in merged:
                old = merged[key]
                info = dataclasses.replace(old, message_count=old.message_count
                                           + info.message_count)
            merged[key] = info
    return tuple(sorted(merged.values(), key=lambda i: (i.name, i.type)))


def _select_channels(mc, topics):
    """Channel ids of ``mc`` for the requested topics (all when None)."""
    if topics is None:
        return set(mc.channels)
    return {cid for cid, channel in mc.channels.items()
            if any(_same_topic(channel.topic, t) for t in topics)}


def _check_topics(path, topics, all_infos):
    for topic in topics:
        if not any(_same_topic(info.name, topic) for info in all_infos):
            raise BagError(
                f'{path}: no topic {topic!r}; it has {_describe_topics(all_infos)}; pass one '
                'of these')


def bag_info(path):
    """Topics, types, counts and time range of a bag.

    Parameters
    ----------
    path : str or os.PathLike
        A rosbag2 bag folder, its ``metadata.yaml``, or a ``.mcap`` or ``.db3`` file.

    Returns
    -------
    BagInfo
    """
    path, mcaps = _open_all(path)
    try:
        topics = _all_topics(mcaps)
        ranges = [r for r in (mc.time_range() for mc in mcaps) if r is not None]
    finally:
        for mc in mcaps:
            mc.close()
    start = min(r[0] for r in ranges) if ranges else None
    end = max(r[1] for r in ranges) if ranges else None
    return BagInfo(
        path=path, files=tuple(mc.path for mc in mcaps), topics=topics,
        message_count=sum(t.message_count for t in topics), start_ns=start, end_ns=end,
        duration_ns=(end - start) if ranges else 0)


def _channel_class(path, channel, schemas):
    """The rclpy class for a channel, or BagError saying why not."""
    schema = schemas.get(channel.schema_id)
    if schema is None or not schema.name:
        raise BagError(f'{path}: topic {channel.topic} has no message type (schemaless '
                       'channel); record it again with a typed publisher')
    if channel.message_encoding != 'cdr':
        raise BagError(f'{path}: topic {channel.topic} is encoded as '
                       f'{channel.message_encoding!r}, not cdr; only ROS 2 bags are supported')
    msg_class = _message_class(schema.name)
    if msg_class is None:
        raise BagError(
            f'{path}: message type {schema.name!r} of topic {channel.topic} is unknown to this '
            'Python; install or source the package that defines it, or leave the topic out')
    return msg_class


def read_messages(path, topics=None):
    """Iterate over the messages of a bag, deserialised with rclpy.

    Parameters
    ----------
    path : str or os.PathLike
        A rosbag2 bag folder, its ``metadata.yaml``, or a ``.mcap`` or ``.db3`` file.
    topics : iterable of str, optional
        Topic names (with or without the leading ``/``); None reads every topic.

    Returns
    -------
    iterator of (str, message, int)
        ``(topic, msg, log_time_ns)``: the topic name as stored (fully qualified), an instance
        of the rclpy class of the topic's type, and the log (receive) time in ns.

    Raises
    ------
    BagError
        For a missing, empty, truncated or corrupted bag, a requested topic that the bag lacks,
        or a message type that Python does not know (raised by the call itself), and for a
        damaged chunk met while iterating.
    """
    if isinstance(topics, str):
        topics = [topics]
    topics = None if topics is None else list(topics)
    # Check everything now, so that errors surface at the call and not at the first next().
    resolved, mcaps = _open_all(path)
    try:
        _selection(resolved, mcaps, topics)
    finally:
        for mc in mcaps:
            mc.close()
    return _iter_messages(path, topics)


def _selection(path, mcaps, topics):
    """[(channel ids, {channel id: message class})] per file, or BagError."""
    all_infos = _all_topics(mcaps)
    if topics is not None:
        _check_topics(path, topics, all_infos)
    selection = []
    for mc in mcaps:
        channel_ids = _select_channels(mc, topics)
        selection.append((channel_ids, {cid: _channel_class(path, mc.channels[cid], mc.schemas)
                                        for cid in channel_ids}))
    return selection


def _iter_messages(path, topics):
    resolved, mcaps = _open_all(path)
    try:
        for mc, (channel_ids, classes) in zip(mcaps, _selection(resolved, mcaps, topics)):
            yield from _merge_chunks(mc, channel_ids, classes)
    finally:
        for mc in mcaps:
            mc.close()


def _merge_chunks(mc, channel_ids, classes):
    """Messages of one file in log-time order, holding only overlapping chunks in memory."""
    pending = []
    order = 0
    for chunk_start, records, log_times, cids, starts, lengths in mc.chunks(channel_ids):
        # Whatever is older than this chunk's earliest message cannot be preceded by it.
        while pending and pending[0][0] < chunk_start:
            yield _deserialise(mc, heapq.heappop(pending), classes)
        view = memoryview(records)
        for log_time, cid, start, length in zip(
                log_times.tolist(), cids.tolist(), starts.tolist(), lengths.tolist()):
            heapq.heappush(pending, (log_time, order, cid, bytes(view[start:start + length])))
            order += 1
        view.release()
    while pending:
        yield _deserialise(mc, heapq.heappop(pending), classes)


def _deserialise(mc, item, classes):
    log_time, _, cid, data = item
    channel = mc.channels[cid]
    try:
        msg = deserialize_message(data, classes[cid])
    except RuntimeError as error:  # rclpy's RMWError for CDR it cannot read
        raise BagError(
            f'{mc.path}: message on {channel.topic} at log time {log_time} ns cannot be '
            f'deserialised as {classes[cid].__name__} ({error}); the bag is corrupted or '
            'was written with another definition of the type') from None
    return channel.topic, msg, log_time


def read_imu(path, topic='vehicle/imu'):
    """Read a ``sensor_msgs/Imu`` topic into arrays, decoding the CDR payloads in bulk.

    Parameters
    ----------
    path : str or os.PathLike
        A rosbag2 bag folder, its ``metadata.yaml``, or a ``.mcap`` or ``.db3`` file.
    topic : str
        Topic name, with or without the leading ``/``.

    Returns
    -------
    ImuSeries
        ``(stamp_ns (N,) int64, specific_force (N, 3) m/s^2, angular_velocity (N, 3) rad/s,
        orientation (N, 4) xyzw)``, in log-time order.

    Raises
    ------
    BagError
        For a bag that cannot be read, without ``topic``, or whose ``topic`` is not
        ``sensor_msgs/msg/Imu``.

    Notes
    -----
    Little-endian CDR of ``sensor_msgs/Imu`` is fixed once the frame id length ``L`` (with its
    NUL) is known: encapsulation (4 bytes), ``stamp.sec`` int32, ``stamp.nanosec`` uint32, ``L``
    uint32, the frame id, padding to 8-byte alignment (counted after the encapsulation), then 37
    float64. Payloads are grouped by length and viewed through one structured dtype per group;
    anything else (big-endian, unexpected length) goes through rclpy message by message.
    """
    path, mcaps = _open_all(path)
    try:
        all_infos = _all_topics(mcaps)
        _check_topics(path, [topic], all_infos)
        for info in all_infos:
            if _same_topic(info.name, topic) and info.type != IMU_TYPE:
                raise BagError(f'{path}: topic {info.name} holds {info.type}, not {IMU_TYPE}; '
                               'pass the topic of the vehicle IMU')
        parts = []
        for mc in mcaps:
            channel_ids = {cid for cid, ch in mc.channels.items() if _same_topic(ch.topic, topic)}
            for _, records, log_times, _, starts, lengths in mc.chunks(channel_ids):
                if len(log_times):
                    parts.append((records, log_times, starts, lengths))
    finally:
        for mc in mcaps:
            mc.close()
    return _decode_imu(parts, path, topic)


def _imu_records(records, starts, size):
    """Structured view of the Imu payloads of one size in one chunk, or None if the layout is
    not the expected little-endian CDR."""
    if size < 16 + 1 + _IMU_TAIL_BYTES:
        return None
    dtype = np.dtype({
        'names': ['encoding', 'sec', 'nanosec', 'frame_length', 'doubles'],
        'formats': [('u1', 2), '<i4', '<u4', '<u4', ('<f8', _IMU_DOUBLES)],
        'offsets': [0, 4, 8, 12, size - _IMU_TAIL_BYTES],
        'itemsize': size})
    steps = np.diff(starts)
    if len(starts) == 1 or (steps[0] >= size and np.all(steps == steps[0])):
        # Evenly spaced records (one topic, or a regular interleave): a view, no copy.
        stride = int(steps[0]) if len(starts) > 1 else size
        payloads = np.ndarray((len(starts),), dtype, records, int(starts[0]), (stride,))
    else:
        view = memoryview(records)
        joined = b''.join([view[start:start + size] for start in starts.tolist()])
        view.release()
        payloads = np.frombuffer(joined, dtype)
    frame_length = payloads['frame_length'].astype(np.int64)
    # Little-endian CDR, a NUL-terminated frame id, and the 37 doubles ending exactly at the end
    # of the payload (the frame id is padded to 8-byte alignment after the encapsulation).
    expected = 4 + ((12 + frame_length + 7) // 8) * 8 + _IMU_TAIL_BYTES
    if (np.any(payloads['encoding'][:, 0] != 0) or np.any(payloads['encoding'][:, 1] != 1)
            or np.any(frame_length < 1) or np.any(expected != size)):
        return None
    return payloads


def _decode_imu(parts, path, topic):
    """ImuSeries of located Imu payloads, ``parts`` = [(records, log times, starts, lengths)]."""
    if not parts:
        return ImuSeries(_EMPTY_I64.copy(), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)))
    log_times = np.concatenate([p[1] for p in parts])
    order = np.argsort(log_times, kind='stable')
    n = len(order)
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    stamp = np.empty(n, np.int64)
    doubles = np.empty((n, _IMU_DOUBLES))
    first = 0
    for records, chunk_times, starts, lengths in parts:
        chunk_rows = rank[first:first + len(chunk_times)]
        first += len(chunk_times)
        for size in np.unique(lengths).tolist():
            mask = lengths == size
            payloads = _imu_records(records, starts[mask], size)
            if payloads is None:
                return _decode_imu_rclpy(parts, order, path, topic)
            rows = chunk_rows[mask]
            stamp[rows] = payloads['sec'].astype(np.int64) * 1_000_000_000 + payloads['nanosec']
            doubles[rows] = payloads['doubles']
    return _imu_series(stamp, doubles)


def _decode_imu_rclpy(parts, order, path, topic):
    """The general path: one rclpy deserialisation per message, same output as the bulk path."""
    from sensor_msgs.msg import Imu

    payloads = []
    for records, _, starts, lengths in parts:
        view = memoryview(records)
        payloads.extend(bytes(view[s:s + k]) for s, k in zip(starts.tolist(), lengths.tolist()))
        view.release()
    n = len(order)
    stamp = np.empty(n, np.int64)
    doubles = np.empty((n, _IMU_DOUBLES))
    for row, i in enumerate(order.tolist()):
        try:
            msg = deserialize_message(payloads[i], Imu)
        except RuntimeError as error:  # rclpy's RMWError for CDR it cannot read
            raise BagError(f'{path}: a message on {topic} cannot be deserialised as Imu '
                           f'({error}); the bag is corrupted') from None
        stamp[row] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
        doubles[row, 0:4] = (q.x, q.y, q.z, q.w)
        doubles[row, 4:13] = msg.orientation_covariance
        doubles[row, 13:16] = (w.x, w.y, w.z)
        doubles[row, 16:25] = msg.angular_velocity_covariance
        doubles[row, 25:28] = (a.x, a.y, a.z)
        doubles[row, 28:37] = msg.linear_acceleration_covariance
    return _imu_series(stamp, doubles)


def _imu_series(stamp, doubles):
    orientation = doubles[:, 0:4].copy()
    angular_velocity = doubles[:, 13:16].copy()
    specific_force = doubles[:, 25:28].copy()
    # REP-145: covariance element 0 == -1 means "no estimate of this quantity".
    orientation[doubles[:, 4] == -1.0] = np.nan
    angular_velocity[doubles[:, 16] == -1.0] = np.nan
    specific_force[doubles[:, 28] == -1.0] = np.nan
    return ImuSeries(stamp, specific_force, angular_velocity, orientation)
