"""Write real recordings for tests: rosbag2 (MCAP, sqlite3), bare .mcap / .db3, ROS 1 .bag.

Everything is written with rosbags (and the ``mcap`` library for bare MCAP files, the way
Foxglove and ``ros2 bag`` write them: chunked, optionally zstd / lz4 compressed).

Main entry points
-----------------
``write_pose_bag(path, positions, ...)``
    One pose topic (PoseStamped, PoseWithCovarianceStamped, TransformStamped or Odometry) at a
    fixed rate or at given stamps; zero header stamps, zero receive times, NaN poses, extra topics.
``write_tf_bag(path, [TfLink(...), ...], ...)``
    ``/tf`` and ``/tf_static`` (tf2_msgs/msg/TFMessage) from a list of frame links.
``write_bag(path, records, storage=...)``
    The general writer: any sequence of :class:`BagRecord`.
``truncate_file(path, keep_fraction)``, ``storage_file(path)``
    Damage a recording / find the storage file inside a rosbag2 directory.

Storages (``storage=``): ``'rosbag2_mcap'`` (directory, what ``ros2 bag record`` writes in Jazzy),
``'rosbag2_sqlite3'`` (directory), ``'mcap'`` (bare file), ``'db3'`` (bare file), ``'ros1'``
(``.bag`` file). ``path`` is the directory or file to create; it must not exist. Every writer
returns the path to hand to ``read_pose_track``.
"""

from __future__ import annotations

import shutil
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
POSE_WITH_COVARIANCE_STAMPED = 'geometry_msgs/msg/PoseWithCovarianceStamped'
TRANSFORM_STAMPED = 'geometry_msgs/msg/TransformStamped'
ODOMETRY = 'nav_msgs/msg/Odometry'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
JOINT_STATE = 'sensor_msgs/msg/JointState'
POSE_TYPES = (POSE_STAMPED, POSE_WITH_COVARIANCE_STAMPED, TRANSFORM_STAMPED, ODOMETRY)
STORAGES = ('rosbag2_mcap', 'rosbag2_sqlite3', 'mcap', 'db3', 'ros1')
#: ``compression=`` values: rosbag2 directories take 'zstd' (chunk / file storage compression)
#: and 'zstd_message' (per-message); bare MCAP files take 'zstd' and 'lz4'.
COMPRESSIONS = ('none', 'zstd', 'lz4', 'zstd_message', 'zstd_file')

DEFAULT_START_S = 1_700_000_000.0
IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class PoseMsg:
    """A stamped pose, written as whichever pose-like type the record asks for.

    ``position`` (3,) and ``orientation`` (4,) x, y, z, w; NaN allowed (that is the point).
    """

    stamp_ns: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = IDENTITY
    frame_id: str = 'world'
    child_frame_id: str = 'tool'


@dataclass(frozen=True)
class TfMsg:
    """A tf2_msgs/msg/TFMessage: one TransformStamped per :class:`PoseMsg` (parent = frame_id)."""

    transforms: tuple[PoseMsg, ...]


@dataclass(frozen=True)
class JointMsg:
    """A sensor_msgs/msg/JointState: ``names``, ``positions`` (NaN allowed), empty velocities."""

    stamp_ns: int
    names: tuple[str, ...]
    positions: tuple[float, ...]
    frame_id: str = ''


@dataclass(frozen=True)
class FieldsMsg:
    """Any flat message type built from keyword fields, e.g. ``std_msgs/msg/String(data='x')``."""

    fields: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RawMsg:
    """Pre-serialised payload (CDR for rosbag2 / MCAP), written as is."""

    data: bytes


@dataclass(frozen=True)
class BagRecord:
    """One message of a recording: topic, type, the bag's receive time and the payload."""

    topic: str
    msgtype: str
    receive_ns: int
    message: PoseMsg | TfMsg | FieldsMsg | RawMsg | JointMsg


@dataclass(frozen=True)
class TfLink:
    """A parent -> child link over time for :func:`write_tf_bag`.

    ``stamps`` (n,) seconds, ``positions`` (n, 3), ``orientations`` (n, 4) or None (identity).
    ``static`` links are written once on ``/tf_static`` (only the first sample is used).
    """

    parent: str
    child: str
    stamps: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray | None = None
    static: bool = False


def ros2_typestore() -> Typestore:
    """Return the ROS 2 Jazzy typestore used for every rosbag2 / MCAP recording."""
    return get_typestore(Stores.ROS2_JAZZY)


def ros1_typestore() -> Typestore:
    """Return the ROS 1 Noetic typestore plus tf2_msgs/TFMessage (Noetic's store lacks it)."""
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg('geometry_msgs/TransformStamped[] transforms', TF_MESSAGE))
    return store


def seconds_to_ns(seconds: float) -> int:
    """Return integer nanoseconds for a time in seconds (rounded, not truncated)."""
    return round(float(seconds) * 1e9)


def _header(store: Typestore, stamp_ns: int, frame_id: str, ros1: bool) -> Any:
    time = store.types['builtin_interfaces/msg/Time'](
        sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))
    header_type = store.types['std_msgs/msg/Header']
    if ros1:
        return header_type(seq=0, stamp=time, frame_id=frame_id)
    return header_type(stamp=time, frame_id=frame_id)


def _pose_parts(store: Typestore, pose: PoseMsg) -> tuple[Any, Any]:
    types = store.types
    point = types['geometry_msgs/msg/Point'](*map(float, pose.position))
    quaternion = types['geometry_msgs/msg/Quaternion'](*map(float, pose.orientation))
    return point, quaternion


def _transform_stamped(store: Typestore, pose: PoseMsg, ros1: bool) -> Any:
    types = store.types
    translation = types['geometry_msgs/msg/Vector3'](*map(float, pose.position))
    rotation = types['geometry_msgs/msg/Quaternion'](*map(float, pose.orientation))
    return types[TRANSFORM_STAMPED](
        header=_header(store, pose.stamp_ns, pose.frame_id, ros1),
        child_frame_id=pose.child_frame_id,
        transform=types['geometry_msgs/msg/Transform'](translation=translation, rotation=rotation))


def build_message(store: Typestore, msgtype: str,
                  message: PoseMsg | TfMsg | FieldsMsg | JointMsg, *, ros1: bool = False) -> Any:
    """Return the rosbags message object of type ``msgtype`` for a payload description."""
    types = store.types
    if isinstance(message, FieldsMsg):
        return types[msgtype](**message.fields)
    if isinstance(message, JointMsg):
        empty = np.zeros(0)
        return types[JOINT_STATE](
            header=_header(store, message.stamp_ns, message.frame_id, ros1),
            name=list(message.names), position=np.asarray(message.positions, dtype=float),
            velocity=empty, effort=empty)
    if isinstance(message, TfMsg):
        if msgtype != TF_MESSAGE:
            raise ValueError(f'TfMsg must be written as {TF_MESSAGE}, not {msgtype}')
        return types[TF_MESSAGE](
            transforms=[_transform_stamped(store, pose, ros1) for pose in message.transforms])
    if msgtype == TRANSFORM_STAMPED:
        return _transform_stamped(store, message, ros1)
    header = _header(store, message.stamp_ns, message.frame_id, ros1)
    point, quaternion = _pose_parts(store, message)
    pose = types['geometry_msgs/msg/Pose'](position=point, orientation=quaternion)
    if msgtype == POSE_STAMPED:
        return types[POSE_STAMPED](header=header, pose=pose)
    covariance_pose = types['geometry_msgs/msg/PoseWithCovariance'](
        pose=pose, covariance=np.zeros(36))
    if msgtype == POSE_WITH_COVARIANCE_STAMPED:
        return types[POSE_WITH_COVARIANCE_STAMPED](header=header, pose=covariance_pose)
    if msgtype == ODOMETRY:
        zero = types['geometry_msgs/msg/Vector3'](0.0, 0.0, 0.0)
        twist = types['geometry_msgs/msg/TwistWithCovariance'](
            twist=types['geometry_msgs/msg/Twist'](linear=zero, angular=zero),
            covariance=np.zeros(36))
        return types[ODOMETRY](header=header, child_frame_id=message.child_frame_id,
                               pose=covariance_pose, twist=twist)
    raise ValueError(f'PoseMsg cannot be written as {msgtype}')


def _serialize(store: Typestore, record: BagRecord, ros1: bool) -> bytes:
    if isinstance(record.message, RawMsg):
        return record.message.data
    message = build_message(store, record.msgtype, record.message, ros1=ros1)
    if ros1:
        return bytes(store.serialize_ros1(message, record.msgtype))
    return bytes(store.serialize_cdr(message, record.msgtype))


def _connections(records: Sequence[BagRecord]) -> list[tuple[str, str]]:
    """Return the (topic, msgtype) pairs in first-seen order: a topic may carry several types."""
    return list(dict.fromkeys((record.topic, record.msgtype) for record in records))


def _write_rosbag2(path: Path, records: Sequence[BagRecord], plugin: StoragePlugin,
                   compression: str) -> None:
    store = ros2_typestore()
    writer = Writer2(path, version=9, storage_plugin=plugin)
    if compression in ('zstd', 'zstd_message', 'zstd_file'):
        mode = {'zstd': CompressionMode.STORAGE if plugin == StoragePlugin.MCAP
                else CompressionMode.FILE,
                'zstd_message': CompressionMode.MESSAGE,
                'zstd_file': CompressionMode.FILE}[compression]
        writer.set_compression(mode, CompressionFormat.ZSTD)
    elif compression != 'none':
        raise ValueError(f'rosbag2 directories take compression none/zstd/zstd_message/zstd_file, '
                         f'not {compression!r}')
    with writer:
        connections = {key: writer.add_connection(*key, typestore=store)
                       for key in _connections(records)}
        for record in records:
            writer.write(connections[record.topic, record.msgtype], record.receive_ns,
                         _serialize(store, record, ros1=False))


def _write_mcap_file(path: Path, records: Sequence[BagRecord], compression: str,
                     chunk_size: int, mcap_options: dict[str, Any]) -> None:
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter

    kinds = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
             'lz4': CompressionType.LZ4}
    if compression not in kinds:
        raise ValueError(f'bare MCAP files take compression none/zstd/lz4, not {compression!r}')
    store = ros2_typestore()
    with path.open('xb') as stream:
        writer = McapWriter(stream, chunk_size=chunk_size, compression=kinds[compression],
                            **mcap_options)
        writer.start(profile='ros2', library='stable_vf_ros-test-bag_factory')
        schemas: dict[str, int] = {}
        channels: dict[tuple[str, str], int] = {}
        for topic, msgtype in _connections(records):
            if msgtype not in schemas:
                msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
                schemas[msgtype] = writer.register_schema(msgtype, 'ros2msg', msgdef.encode())
            channels[topic, msgtype] = writer.register_channel(topic, 'cdr', schemas[msgtype])
        for sequence, record in enumerate(records):
            writer.add_message(channels[record.topic, record.msgtype], record.receive_ns,
                               _serialize(store, record, ros1=False), record.receive_ns,
                               sequence)
        writer.finish()


def _write_ros1(path: Path, records: Sequence[BagRecord]) -> None:
    store = ros1_typestore()
    with Writer1(path) as writer:
        connections = {key: writer.add_connection(*key, typestore=store)
                       for key in _connections(records)}
        for record in records:
            if isinstance(record.message, RawMsg):
                raise ValueError('RawMsg payloads are CDR: not for ROS 1 bags')
            writer.write(connections[record.topic, record.msgtype], record.receive_ns,
                         _serialize(store, record, ros1=True))


def write_bag(path: str | Path, records: Iterable[BagRecord], *, storage: str = 'rosbag2_mcap',
              compression: str = 'none', chunk_size: int = 1024 * 1024,
              mcap_options: dict[str, Any] | None = None) -> Path:
    """Write ``records`` (in the given order) as a recording and return its path.

    Parameters
    ----------
    path : str or Path
        Directory (rosbag2 storages) or file (``.mcap`` / ``.db3`` / ``.bag``) to create.
    records : iterable of BagRecord
        Messages in write order (receive times need not be sorted).
    storage : str
        One of :data:`STORAGES`.
    compression : str
        One of :data:`COMPRESSIONS` that the storage supports.
    chunk_size : int
        Chunk size in bytes for bare MCAP files.
    mcap_options : dict, optional
        Further ``mcap.writer.Writer`` arguments for bare MCAP files, e.g.
        ``{'use_chunking': False}`` or ``{'index_types': IndexType.NONE, 'repeat_channels':
        False}`` (files other writers produce).

    Returns
    -------
    Path
        The recording to read.
    """
    path = Path(path)
    records = list(records)
    if path.exists():
        raise FileExistsError(f'{path} exists already')
    if storage == 'rosbag2_mcap':
        _write_rosbag2(path, records, StoragePlugin.MCAP, compression)
    elif storage == 'rosbag2_sqlite3':
        _write_rosbag2(path, records, StoragePlugin.SQLITE3, compression)
    elif storage == 'mcap':
        _write_mcap_file(path, records, compression, chunk_size, mcap_options or {})
    elif storage == 'db3':
        # rosbags writes .db3 only inside a rosbag2 directory: write one and keep just the file.
        scratch = path.with_name(path.name + '.dir')
        _write_rosbag2(scratch, records, StoragePlugin.SQLITE3, compression)
        storage_file(scratch).rename(path)
        shutil.rmtree(scratch)
    elif storage == 'ros1':
        _write_ros1(path, records)
    else:
        raise ValueError(f'unknown storage {storage!r}; expected one of {STORAGES}')
    return path


def storage_file(path: str | Path) -> Path:
    """Return the one storage file (``*.mcap`` / ``*.db3``) of a rosbag2 directory, or ``path``."""
    path = Path(path)
    if not path.is_dir():
        return path
    files = sorted(p for p in path.iterdir() if p.suffix in ('.mcap', '.db3', '.zstd'))
    if len(files) != 1:
        raise ValueError(f'{path}: expected one storage file, found {[f.name for f in files]}')
    return files[0]


def truncate_file(path: str | Path, keep_fraction: float = 0.6) -> Path:
    """Cut a recording's storage file to ``keep_fraction`` of its size; return the file cut."""
    target = storage_file(path)
    size = target.stat().st_size
    with target.open('r+b') as stream:
        stream.truncate(int(size * keep_fraction))
    return target


def stamps_at_rate(n_samples: int, rate_hz: float, start_s: float = DEFAULT_START_S) -> np.ndarray:
    """Return ``n_samples`` stamps in seconds, shape (n_samples,), ``1 / rate_hz`` apart."""
    return start_s + np.arange(n_samples) / rate_hz


def pose_records(positions: np.ndarray, stamps: np.ndarray, *, topic: str = '/pose',
                 msgtype: str = POSE_STAMPED, frame_id: str = 'world',
                 child_frame_id: str = 'tool', orientations: np.ndarray | None = None,
                 receive_times: np.ndarray | None = None,
                 zero_stamps: bool = False) -> list[BagRecord]:
    """Return one :class:`BagRecord` per pose.

    Parameters
    ----------
    positions : array, shape (n, 3) or (n, 2)
        Positions in metres (2-D ones get z = 0).
    stamps : array, shape (n,)
        Header stamps in seconds.
    orientations : array, shape (n, 4), optional
        Quaternions x, y, z, w (identity when omitted).
    receive_times : array, shape (n,), optional
        The bag's receive times in seconds (default: stamps + 0.5 ms, as a recorder would see).
    zero_stamps : bool
        Write all header stamps as zero (receive times unchanged).
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] not in (2, 3):
        raise ValueError(f'positions must have shape (n, 2) or (n, 3), got {positions.shape}')
    if positions.shape[1] == 2:
        positions = np.column_stack([positions, np.zeros(len(positions))])
    stamps = np.asarray(stamps, dtype=float)
    if orientations is None:
        orientations = np.tile(IDENTITY, (len(positions), 1))
    receive = stamps + 5e-4 if receive_times is None else np.asarray(receive_times, dtype=float)
    records = []
    for index, position in enumerate(positions):
        stamp_ns = 0 if zero_stamps else seconds_to_ns(stamps[index])
        pose = PoseMsg(stamp_ns, tuple(position), tuple(orientations[index]), frame_id,
                       child_frame_id)
        records.append(BagRecord(topic, msgtype, seconds_to_ns(receive[index]), pose))
    return records


def write_pose_bag(path: str | Path, positions: np.ndarray, *, stamps: np.ndarray | None = None,
                   rate_hz: float = 100.0, start_s: float = DEFAULT_START_S,
                   orientations: np.ndarray | None = None, topic: str = '/pose',
                   msgtype: str = POSE_STAMPED, frame_id: str = 'world',
                   child_frame_id: str = 'tool', storage: str = 'rosbag2_mcap',
                   receive_times: np.ndarray | None = None, zero_stamps: bool = False,
                   extra: Sequence[BagRecord] = (), compression: str = 'none',
                   **bag_options: Any) -> Path:
    """Write one pose topic (plus ``extra`` records) and return the recording's path.

    Parameters
    ----------
    path : str or Path
        Directory or file to create (see :func:`write_bag`).
    positions : array, shape (n, 3) or (n, 2)
        Positions in metres; NaN allowed.
    stamps : array, shape (n,), optional
        Header stamps in seconds; default ``start_s + i / rate_hz``.
    rate_hz, start_s : float
        Used when ``stamps`` is None.
    orientations : array, shape (n, 4), optional
        Quaternions x, y, z, w.
    topic, msgtype, frame_id, child_frame_id : str
        What the pose topic looks like; ``msgtype`` one of :data:`POSE_TYPES`.
    storage, compression : str
        See :func:`write_bag`.
    receive_times : array, shape (n,), optional
        Receive times in seconds (default stamps + 0.5 ms); zeros for "no receive times".
    zero_stamps : bool
        Write zero header stamps.
    extra : sequence of BagRecord
        Further messages (other topics), written after the poses.
    **bag_options
        ``chunk_size`` / ``mcap_options`` for :func:`write_bag`.

    Returns
    -------
    Path
        The recording.
    """
    positions = np.asarray(positions, dtype=float)
    if stamps is None:
        stamps = stamps_at_rate(len(positions), rate_hz, start_s)
    records = pose_records(positions, stamps, topic=topic, msgtype=msgtype, frame_id=frame_id,
                           child_frame_id=child_frame_id, orientations=orientations,
                           receive_times=receive_times, zero_stamps=zero_stamps)
    return write_bag(path, [*records, *extra], storage=storage, compression=compression,
                     **bag_options)


def joint_records(positions: np.ndarray, stamps: np.ndarray, names: Sequence[str], *,
                  topic: str = '/joint_states', zero_stamps: bool = False,
                  receive_times: np.ndarray | None = None) -> list[BagRecord]:
    """Return one sensor_msgs/JointState :class:`BagRecord` per row of ``positions``.

    Parameters
    ----------
    positions : array, shape (n, n_joints)
        Joint positions (rad); NaN allowed.
    stamps : array, shape (n,)
        Header stamps in seconds.
    names : sequence of str
        Joint names, one per column.
    zero_stamps : bool
        Write all header stamps as zero.
    receive_times : array, shape (n,), optional
        Receive times in seconds (default stamps + 0.5 ms).
    """
    positions = np.asarray(positions, dtype=float)
    stamps = np.asarray(stamps, dtype=float)
    receive = stamps + 5e-4 if receive_times is None else np.asarray(receive_times, dtype=float)
    return [BagRecord(topic, JOINT_STATE, seconds_to_ns(receive[index]),
                      JointMsg(0 if zero_stamps else seconds_to_ns(stamps[index]), tuple(names),
                               tuple(float(value) for value in row)))
            for index, row in enumerate(positions)]


def tf_records(links: Sequence[TfLink], *, zero_stamps: bool = False,
               receive_delay_s: float = 5e-4) -> list[BagRecord]:
    """Return TFMessage records for ``links``: dynamic transforms with equal stamps share a message.

    Static links go into one ``/tf_static`` message received before the first dynamic one.
    """
    by_stamp: dict[int, list[PoseMsg]] = {}
    static: list[PoseMsg] = []
    first_ns = None
    for link in links:
        stamps = np.asarray(link.stamps, dtype=float)
        positions = np.asarray(link.positions, dtype=float)
        orientations = (np.tile(IDENTITY, (len(positions), 1)) if link.orientations is None
                        else np.asarray(link.orientations, dtype=float))
        for index in range(1 if link.static else len(stamps)):
            stamp_ns = seconds_to_ns(stamps[index])
            first_ns = stamp_ns if first_ns is None else min(first_ns, stamp_ns)
            pose = PoseMsg(0 if zero_stamps else stamp_ns, tuple(positions[index]),
                           tuple(orientations[index]), link.parent, link.child)
            (static if link.static else by_stamp.setdefault(stamp_ns, [])).append(pose)
    delay_ns = seconds_to_ns(receive_delay_s)
    records = []
    if static:
        records.append(BagRecord('/tf_static', TF_MESSAGE, (first_ns or 0) + delay_ns,
                                 TfMsg(tuple(static))))
    for stamp_ns in sorted(by_stamp):
        records.append(BagRecord('/tf', TF_MESSAGE, stamp_ns + delay_ns,
                                 TfMsg(tuple(by_stamp[stamp_ns]))))
    return records


def write_tf_bag(path: str | Path, links: Sequence[TfLink], *, storage: str = 'rosbag2_mcap',
                 zero_stamps: bool = False, extra: Sequence[BagRecord] = (),
                 compression: str = 'none') -> Path:
    """Write ``/tf`` + ``/tf_static`` for ``links`` (plus ``extra``) and return the path."""
    records = tf_records(links, zero_stamps=zero_stamps)
    return write_bag(path, [*records, *extra], storage=storage, compression=compression)


def string_records(topic: str, texts: Sequence[str], start_s: float = DEFAULT_START_S,
                   rate_hz: float = 10.0) -> list[BagRecord]:
    """Return std_msgs/msg/String records: an arbitrary non-pose topic."""
    return [BagRecord(topic, 'std_msgs/msg/String', seconds_to_ns(start_s + i / rate_hz),
                      FieldsMsg({'data': text})) for i, text in enumerate(texts)]


def encode_pose_stamped_cdr(stamps_ns: np.ndarray, positions: np.ndarray,
                            orientations: np.ndarray, frame_id: str) -> list[bytes]:
    """Serialise PoseStamped messages to CDR quickly (vectorised), for large benchmark bags.

    Byte-identical to rosbags ``serialize_cdr`` (checked in the tests).

    Parameters
    ----------
    stamps_ns : array, shape (n,)
        Header stamps, integer nanoseconds.
    positions : array, shape (n, 3)
    orientations : array, shape (n, 4)
    frame_id : str

    Returns
    -------
    list of bytes
        One CDR payload per message.
    """
    frame = frame_id.encode() + b'\x00'
    # The pose starts 8-aligned relative to the payload after the 4-byte encapsulation header.
    pose_offset = 4 + (12 + len(frame) + 7) // 8 * 8
    size = pose_offset + 56
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    n = len(stamps_ns)
    table = np.zeros((n, size), dtype=np.uint8)
    table[:, 0:4] = np.frombuffer(b'\x00\x01\x00\x00', dtype=np.uint8)
    table[:, 4:8] = (stamps_ns // 1_000_000_000).astype('<i4').view(np.uint8).reshape(n, 4)
    table[:, 8:12] = (stamps_ns % 1_000_000_000).astype('<u4').view(np.uint8).reshape(n, 4)
    table[:, 12:16] = np.frombuffer(struct.pack('<I', len(frame)), dtype=np.uint8)
    table[:, 16:16 + len(frame)] = np.frombuffer(frame, dtype=np.uint8)
    values = np.column_stack([np.asarray(positions, float), np.asarray(orientations, float)])
    table[:, pose_offset:] = values.astype('<f8').view(np.uint8).reshape(n, 56)
    blob = table.tobytes()
    return [blob[i * size:(i + 1) * size] for i in range(n)]
