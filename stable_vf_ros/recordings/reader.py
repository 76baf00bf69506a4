"""Read demonstrations (pose tracks) from recordings: rosbag2, bare MCAP / sqlite3, ROS 1 bags.

Public API: :class:`PoseTrack`, :class:`RecordingError`, :func:`read_pose_track`,
:func:`list_pose_topics`.

``path`` may be a rosbag2 directory (``metadata.yaml``; MCAP or sqlite3 storage), a bare
``.mcap`` or ``.db3`` file, or a ROS 1 ``.bag`` file. Pose-like message types:
geometry_msgs/msg/PoseStamped, PoseWithCovarianceStamped, TransformStamped, nav_msgs/msg/Odometry,
and tf2_msgs/msg/TFMessage on ``/tf`` + ``/tf_static`` (pass ``tf_parent`` and ``tf_child``;
the chain between them is composed, see :mod:`~stable_vf_ros.recordings.tf_chain` for the
timing rule).
Time, ordering and duplicate rules are in :mod:`stable_vf_ros.recordings.samples`.

PoseStamped topics in MCAP storage take a fast path (:mod:`~stable_vf_ros.recordings.mcap_fast`);
everything else is read with rosbags' ``AnyReader``. No rclpy here.

No silent loss in MCAP storage: rosbags reads MCAP through its indexes, which no CRC covers, so
what it returns is compared with a walk of the data section (receive time and payload CRC of
every message); when they differ the walked messages are used (noted in the track's notes).
Channels that only the data section defines (files written without repeated channels) are found
by walking it too. The fast path never uses message indexes. Damage the walk cannot get past
raises :class:`RecordingError` naming the file.
"""

from __future__ import annotations

import math
import zlib
from array import array
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any, TypeVar

import numpy as np
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from stable_vf_ros.core.quaternion import normalized
from stable_vf_ros.recordings import mcap_fast, ros1_scan, tf_chain
from stable_vf_ros.recordings.samples import (
    CleanPoses,
    FieldNames,
    PositionJump,
    RawPoses,
    RecordingError,
    choose_time_source,
    clean,
    concatenate,
)

__all__ = ['JOINT_STATE', 'JOINT_UNITS', 'POSE_TYPES', 'TF_MESSAGE', 'PoseTrack', 'RecordingError',
           'TopicKinds', 'list_pose_topics', 'read_joint_track', 'read_pose_track',
           'topic_kinds']

POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
POSE_WITH_COVARIANCE_STAMPED = 'geometry_msgs/msg/PoseWithCovarianceStamped'
TRANSFORM_STAMPED = 'geometry_msgs/msg/TransformStamped'
ODOMETRY = 'nav_msgs/msg/Odometry'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
#: TF message types: tf2's, and the ROS 1 ``tf/tfMessage`` of old bags (same layout).
TF_TYPES = (TF_MESSAGE, 'tf/msg/tfMessage')
#: Message types read as a pose track (one pose per message).
POSE_TYPES = (POSE_STAMPED, POSE_WITH_COVARIANCE_STAMPED, TRANSFORM_STAMPED, ODOMETRY)
FIELDS = {
    POSE_STAMPED: FieldNames('pose.position', 'pose.orientation'),
    POSE_WITH_COVARIANCE_STAMPED: FieldNames('pose.pose.position', 'pose.pose.orientation'),
    ODOMETRY: FieldNames('pose.pose.position', 'pose.pose.orientation'),
    TRANSFORM_STAMPED: FieldNames('transform.translation', 'transform.rotation'),
}
JOINT_STATE = 'sensor_msgs/msg/JointState'
#: The unit of joint positions in messages (a JointState does not say which are prismatic).
JOINT_UNITS = 'rad'
TF_FIELDS = FieldNames('transforms[].transform.translation', 'transforms[].transform.rotation')
DEFAULT_TF_TOPIC = '/tf'
#: One message: topic, message type, receive time (ns), serialised payload.
Message = tuple[str, str, int, bytes]
T = TypeVar('T')


@dataclass(frozen=True)
class PoseTrack:
    """One pose topic (or TF chain) of one recording, cleaned and sorted.

    Attributes
    ----------
    source : str
        Path of the recording.
    topic : str
        Topic read, or ``'/tf:<parent>-><child>'``.
    frame_id : str
        header.frame_id (for TF: the parent frame).
    stamps : array, shape (n,)
        Seconds (float64), strictly increasing; duplicates dropped.
    positions : array, shape (n, 3)
        Metres as recorded.
    orientations : array, shape (n, 4)
        Quaternions x, y, z, w.
    time_source : str
        ``'header'``, or ``'receive'`` when header stamps were zero (bag receive times used).
    notes : tuple of str
        Human-readable notes for the report (sorting, duplicates, fallbacks, TF rule used).
    msgtype : str
        Message type read (``tf2_msgs/msg/TFMessage`` for TF).
    child_frame_id : str
        Child frame (Odometry, TransformStamped, TF), else ''.
    names : tuple of str
        sensor_msgs/JointState tracks (:func:`read_joint_track`): the joint of each position
        column (``positions`` then has shape (n, len(names)), radians or metres as recorded,
        and ``orientations`` shape (n, 0)); else ().
    jumps : tuple of PositionJump
        Position jumps kept when read with ``keep_jumps`` (in time order), else ().
    """

    source: str
    topic: str
    frame_id: str
    stamps: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    time_source: str
    notes: tuple[str, ...]
    msgtype: str = ''
    child_frame_id: str = ''
    names: tuple[str, ...] = ()
    jumps: tuple[PositionJump, ...] = ()

    @property
    def units(self) -> str:
        """Return the unit of the positions: ``rad`` for joint states, else ``m``."""
        return JOINT_UNITS if self.msgtype == JOINT_STATE else 'm'

    @property
    def duration(self) -> float:
        """Return the time from the first to the last pose, seconds."""
        return float(self.stamps[-1] - self.stamps[0])

    def __len__(self) -> int:
        """Return the number of poses."""
        return len(self.stamps)


def _recording_kind(path: Path) -> str:
    if path.is_dir():
        if not (path / 'metadata.yaml').is_file():
            raise RecordingError(f'{path}: a directory without metadata.yaml is not a rosbag2 '
                                 'recording')
        return 'rosbag2'
    if path.suffix in ('.mcap', '.db3', '.bag'):
        return path.suffix[1:]
    raise RecordingError(f'{path}: not a recording: expected a rosbag2 directory, a .mcap, '
                         f'.db3 or ROS 1 .bag file')


@contextmanager
def _open(path: Path) -> Iterator[AnyReader]:
    """Open ``path`` with rosbags, turning every reader failure into a RecordingError."""
    if not path.exists():
        raise RecordingError(f'{path}: recording not found')
    _recording_kind(path)
    reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
    try:
        reader.open()
    except RecordingError:
        raise
    except Exception as err:
        raise RecordingError(f'{path}: cannot read recording (corrupt, truncated or not a bag): '
                             f'{err}') from err
    try:
        yield reader
    except (RecordingError, tf_chain.TfChainError):
        raise
    except Exception as err:
        raise RecordingError(f'{path}: error while reading messages (corrupt or truncated?): '
                             f'{err}') from err
    finally:
        reader.close()


def _topic_types(reader: AnyReader) -> dict[str, set[str]]:
    types: dict[str, set[str]] = {}
    for connection in reader.connections:
        types.setdefault(connection.topic, set()).add(connection.msgtype)
    return types


def _pose_like(types: dict[str, set[str]]) -> list[tuple[str, str]]:
    return sorted((topic, msgtype) for topic, msgtypes in types.items() for msgtype in msgtypes
                  if msgtype in (*POSE_TYPES, *TF_TYPES))


def list_pose_topics(path: str | Path) -> list[tuple[str, str]]:
    """Return ``(topic, msgtype)`` of the pose-like topics of a recording, sorted by topic.

    Pose-like: the :data:`POSE_TYPES` and tf2_msgs/msg/TFMessage.

    Raises
    ------
    RecordingError
        Missing, unreadable or corrupt recording.
    """
    return _pose_like(_recorded_types(Path(path)))


def _recorded_types(path: Path, wanted: tuple[str, ...] = ()) -> dict[str, set[str]]:
    """Return ``{topic: message types}``; the MCAP data is walked if none of ``wanted`` shows.

    (rosbags may be blind to channels defined only in the data section.)
    """
    with _open(path) as reader:
        storage = _mcap_storage(path)
        types = _discover_types(path, reader, storage)
        if wanted and not any(kinds.intersection(wanted) for kinds in types.values()):
            _add_scanned_types(storage, types)
    return types


@dataclass(frozen=True)
class TopicKinds:
    """The topics of a recording by what the trainer reads of them, each sorted by topic.

    Attributes
    ----------
    poses : tuple of (str, str)
        Topics of the :data:`POSE_TYPES` with their type.
    joint_states : tuple of str
        sensor_msgs/msg/JointState topics.
    tf : tuple of str
        tf2_msgs/msg/TFMessage topics (poses through ``tf_parent`` / ``tf_child``).
    others : tuple of (str, str)
        Every other topic with its type.
    """

    poses: tuple[tuple[str, str], ...]
    joint_states: tuple[str, ...]
    tf: tuple[str, ...]
    others: tuple[tuple[str, str], ...]

    def describe(self) -> str:
        """Return every topic with its type, as error messages list them."""
        pairs = sorted([*self.poses, *((topic, JOINT_STATE) for topic in self.joint_states),
                        *((topic, TF_MESSAGE) for topic in self.tf), *self.others])
        return ', '.join(f'{topic} [{msgtype}]' for topic, msgtype in pairs) or 'no topics'


def topic_kinds(path: str | Path) -> TopicKinds:
    """Return the topics of a recording by kind (raises RecordingError as list_pose_topics)."""
    types = _recorded_types(Path(path), (*POSE_TYPES, JOINT_STATE))
    pairs = sorted((topic, msgtype) for topic, kinds in types.items() for msgtype in kinds)
    return TopicKinds(
        poses=tuple(pair for pair in pairs if pair[1] in POSE_TYPES),
        joint_states=tuple(topic for topic, msgtype in pairs if msgtype == JOINT_STATE),
        tf=tuple(topic for topic, msgtype in pairs if msgtype in TF_TYPES),
        others=tuple(pair for pair in pairs
                     if pair[1] not in (*POSE_TYPES, JOINT_STATE, *TF_TYPES)))


def _describe(pose_like: list[tuple[str, str]]) -> str:
    if not pose_like:
        return 'it has no pose-like topics'
    return 'pose-like topics: ' + ', '.join(f'{topic} [{msgtype}]' for topic, msgtype in pose_like)


TypeCounts = Callable[[str], dict[str, int]]
"""``counts(topic)``: ``{message type: number of messages}`` of one topic (see
:func:`_type_counter`)."""


def _type_counter(reader: AnyReader, storage: _McapStorage | None) -> TypeCounts:
    """Return a function counting the messages of each type on a topic of this recording.

    MCAP storage is walked (no index or summary trusted, and some channels are defined only in
    the data section); the other storages count as rosbags reads them (database, bag index).
    """
    def counts(topic: str) -> dict[str, int]:
        found: dict[str, int] = {}
        if storage is not None:
            for result in _scan(storage, set()):
                for (name, msgtype), count in result.counts.items():
                    if name == topic and msgtype:
                        found[msgtype] = found.get(msgtype, 0) + count
        else:
            for connection in reader.connections:
                if connection.topic == topic:
                    found[connection.msgtype] = (found.get(connection.msgtype, 0)
                                                 + connection.msgcount)
        return found
    return counts


def _only_type(path: Path, topic: str, types: dict[str, set[str]], counts: TypeCounts) -> str:
    """Return the one message type of ``topic``; several are an error naming each with its count.

    Every reader here reads a topic as one type: messages of another type on it would be
    decoded with the wrong layout.
    """
    msgtypes = sorted(types[topic])
    if len(msgtypes) == 1:
        return msgtypes[0]
    found = counts(topic)
    listing = ', '.join(f'{msgtype} ({count} message{"" if count == 1 else "s"})'
                        for msgtype, count in ((m, found.get(m, 0)) for m in msgtypes))
    raise RecordingError(f'{path}: topic {topic!r} carries {len(msgtypes)} message types: '
                         f'{listing}; a topic must carry one type to be read')


def _resolve_topic(path: Path, types: dict[str, set[str]], topic: str | None,
                   counts: TypeCounts) -> tuple[str, str]:
    """Return ``(topic, msgtype)`` to read, or raise naming what exists."""
    pose_like = _pose_like(types)
    if topic is None:
        candidates = [(t, m) for t, m in pose_like if m in POSE_TYPES]
        if not candidates:
            hint = ('; it has TF: pass tf_parent and tf_child'
                    if any(m in TF_TYPES for _, m in pose_like) else '')
            raise RecordingError(f'{path}: no pose topic found ({_describe(pose_like)}){hint}')
        if len({t for t, _ in candidates}) > 1:
            raise RecordingError(f'{path}: several pose topics, choose one with topic: '
                                 + ', '.join(f'{t} [{m}]' for t, m in candidates))
        topic = candidates[0][0]
    if topic not in types:
        raise RecordingError(f'{path}: topic {topic!r} is not in the recording; '
                             f'{_describe(pose_like)}')
    msgtype = _only_type(path, topic, types, counts)
    if msgtype in TF_TYPES:
        raise RecordingError(f'{path}: topic {topic!r} is {msgtype}: pass tf_parent and '
                             'tf_child to read a TF chain')
    if msgtype not in POSE_TYPES:
        raise RecordingError(f'{path}: topic {topic!r} has type {msgtype}; expected one of '
                             f'{", ".join(POSE_TYPES)}')
    return topic, msgtype


def _mcap_files(path: Path) -> list[Path] | None:
    """Return the MCAP storage files the fast path can read directly, or None."""
    if path.is_file():
        return [path] if path.suffix == '.mcap' else None
    try:
        info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        if info.get('storage_identifier') != 'mcap':
            return None
        if (info.get('compression_mode') or 'none').lower() not in ('', 'none'):
            return None
        files = [path / PurePath(name).name for name in info['relative_file_paths']]
    except (OSError, KeyError, TypeError, AttributeError, yaml.YAMLError):
        return None
    return files if all(f.suffix == '.mcap' and f.is_file() for f in files) else None


def _pose_of(msg: Any, msgtype: str) -> tuple[Any, Any, Any]:
    """Return (position-like, orientation-like, child_frame_id) of a deserialised message."""
    if msgtype == POSE_STAMPED:
        return msg.pose.position, msg.pose.orientation, ''
    if msgtype == POSE_WITH_COVARIANCE_STAMPED:
        return msg.pose.pose.position, msg.pose.pose.orientation, ''
    if msgtype == ODOMETRY:
        return msg.pose.pose.position, msg.pose.pose.orientation, msg.child_frame_id
    return msg.transform.translation, msg.transform.rotation, msg.child_frame_id


def _read_generic(messages: Iterable[Message], deserialize: Callable[[bytes, str], Any],
                  where: str) -> RawPoses:
    """Deserialise every message of one pose topic."""
    # Typed arrays keep 8 bytes per value (no Python objects per message): memory grows with
    # the poses kept, as on the fast path.
    header_ns = array('q')
    receive_ns = array('q')
    values = array('d')
    frame_id: str | None = None
    child_frame_id = ''
    for _, msgtype, receive, raw in messages:
        msg: Any = deserialize(raw, msgtype)
        position, orientation, child = _pose_of(msg, msgtype)
        frame = msg.header.frame_id
        if frame_id is None:
            frame_id, child_frame_id = frame, child
        elif frame != frame_id:
            raise RecordingError(
                f'{where}: header.frame_id changes within the topic: {frame_id!r} before, '
                f'{frame!r} at message #{len(header_ns)} (receive time {receive / 1e9:.6f} s)')
        stamp = msg.header.stamp
        header_ns.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
        receive_ns.append(receive)
        values.extend((position.x, position.y, position.z,
                       orientation.x, orientation.y, orientation.z, orientation.w))
    table = np.frombuffer(values, dtype=np.float64).reshape(-1, 7).copy()
    return RawPoses(np.frombuffer(header_ns, dtype=np.int64).copy(),
                    np.frombuffer(receive_ns, dtype=np.int64).copy(),
                    table[:, :3], table[:, 3:], frame_id or '', child_frame_id)


@dataclass(frozen=True)
class _McapStorage:
    """The MCAP files of a recording and whether payloads are stored as written."""

    files: tuple[Path, ...]
    raw_payloads: bool


def _mcap_storage(path: Path) -> _McapStorage | None:
    """Return the MCAP storage files of a recording (any message compression), or None."""
    if path.is_file():
        return _McapStorage((path,), True) if path.suffix == '.mcap' else None
    try:
        info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        if info.get('storage_identifier') != 'mcap':
            return None
        mode = (info.get('compression_mode') or 'none').lower()
        files = [path / PurePath(name).name for name in info['relative_file_paths']]
    except (OSError, KeyError, TypeError, AttributeError, yaml.YAMLError):
        return None
    if not files or not all(f.suffix == '.mcap' and f.is_file() for f in files):
        return None
    return _McapStorage(tuple(files), mode in ('', 'none'))


def _scan(storage: _McapStorage, topics: set[str], *,
          keep: bool = False) -> list[mcap_fast.ScanResult]:
    """Walk every MCAP file of a recording (no index used); damage raises RecordingError."""
    results = []
    for file in storage.files:
        try:
            results.append(mcap_fast.scan_messages(file, topics, keep=keep))
        except mcap_fast.McapFormatError as err:
            raise RecordingError(f'{file}: corrupt or truncated MCAP file: {err}') from err
    return results


def _scan_types(storage: _McapStorage) -> dict[str, set[str]]:
    """Return ``{topic: message types}`` of the CDR channels found by walking the files."""
    types: dict[str, set[str]] = {}
    for result in _scan(storage, set()):
        for topic, kinds in result.topics.items():
            types.setdefault(topic, set()).update(name for name, encoding in kinds
                                                  if encoding == 'cdr' and name)
    return types


def _discover_types(path: Path, reader: AnyReader, storage: _McapStorage | None,
                    ) -> dict[str, set[str]]:
    """Return ``{topic: message types}``: rosbags' view, plus a scan where it may be blind.

    rosbags learns MCAP channels from the summary when it has statistics; a file written
    without repeated channels (or without a summary) has its channels only in the data
    section, so it is walked.
    """
    types = _topic_types(reader)
    if storage is not None and not all(mcap_fast.summary_lists_channels(file)
                                       for file in storage.files):
        _add_scanned_types(storage, types)
    return types


def _add_scanned_types(storage: _McapStorage | None, types: dict[str, set[str]]) -> None:
    """Add the channels a walk of the MCAP data section finds (rosbags may be blind to them)."""
    if storage is not None:
        for topic, msgtypes in _scan_types(storage).items():
            types.setdefault(topic, set()).update(msgtypes)


def _check_sample_rate(path: Path, sample_rate: float) -> None:
    """Refuse a sample_rate that is not a finite rate >= 0 Hz, naming the file."""
    if not (math.isfinite(sample_rate) and sample_rate >= 0.0):
        raise RecordingError(f'{path}: sample_rate must be a finite rate >= 0 Hz (0: use the '
                             f'stamps), got {sample_rate}')


def _deserializer(reader: AnyReader) -> Callable[[bytes, str], Any]:
    """Return ``reader.deserialize``, falling back on the Jazzy types for channels it lacks."""
    def deserialize(raw: bytes, msgtype: str) -> Any:
        try:
            return reader.deserialize(raw, msgtype)
        except KeyError:  # a channel rosbags did not see (found by walking the data section)
            return get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(raw, msgtype)
    return deserialize


def _rosbags_messages(reader: AnyReader, topics: dict[str, str],
                      seen: list[tuple[str, int, int]] | None) -> Iterator[Message]:
    """Yield the messages of ``topics`` as rosbags reads them, noting each in ``seen``."""
    connections = [c for c in reader.connections if c.topic in topics]
    for connection, receive, raw in reader.messages(connections=connections):
        if seen is not None:
            seen.append((connection.topic, receive, zlib.crc32(raw)))
        yield connection.topic, connection.msgtype, receive, raw


def _read_ros1_verified(path: Path, reader: AnyReader, topics: dict[str, str],
                        consume: Callable[[Iterable[Message]], T], where: str) -> T:
    """Read a ROS 1 bag with rosbags (through its index) and check it against a record walk."""
    seen: list[tuple[str, int, int]] = []
    result = consume(_rosbags_messages(reader, topics, seen))
    try:
        digests = ros1_scan.scan_messages(path, set(topics))
    except ros1_scan.Ros1FormatError as err:
        raise RecordingError(f'{path}: corrupt or truncated ROS 1 bag: {err}') from err
    found = [(topic, receive, crc) for topic, entries in digests.items()
             for receive, crc in entries]
    if sorted(seen) != sorted(found):
        raise RecordingError(f'{where}: the bag\'s index leads to {len(seen)} messages, its '
                             f'records hold {len(found)} (index or records damaged): corrupt')
    return result


def _read_verified(path: Path, reader: AnyReader, storage: _McapStorage | None,
                   topics: dict[str, str], consume: Callable[[Iterable[Message]], T],
                   where: str) -> tuple[T, tuple[str, ...]]:
    """Read ``topics`` (``{topic: msgtype}``) with rosbags, checked against a scan for MCAP.

    rosbags reads MCAP through its indexes (chunk index time ranges, channel counts), which no
    CRC covers: a damaged index silently hides messages. For MCAP storage the data section is
    walked as well, and the messages rosbags returned (receive time and payload CRC) must be
    exactly those found there; otherwise the scanned messages are used (noted), or, with
    per-message compression, the recording is refused.

    Returns
    -------
    result, notes
        What ``consume`` returned and notes for the report.
    """
    if storage is None and path.suffix == '.bag':
        return _read_ros1_verified(path, reader, topics, consume, where), ()
    if storage is None:
        return consume(_rosbags_messages(reader, topics, None)), ()
    seen: list[tuple[str, int, int]] = []
    known = {c.topic for c in reader.connections}
    result = consume(_rosbags_messages(reader, topics, seen)) if set(topics) <= known else None
    found = [(topic, receive, crc) for scan in _scan(storage, set(topics))
             for topic, entries in scan.digests.items() for receive, crc in entries]
    if not storage.raw_payloads:  # rosbags yields decompressed payloads: compare times only
        found = [(topic, receive, 0) for topic, receive, _ in found]
        seen = [(topic, receive, 0) for topic, receive, _ in seen]
    if result is not None and sorted(seen) == sorted(found):
        return result, ()
    summary = (f'the recording\'s index lists {len(seen) if result is not None else 0} of the '
               f'{len(found)} messages found by walking the data section (index or summary '
               'damaged or incomplete)')
    if not storage.raw_payloads:
        raise RecordingError(f'{where}: {summary}; with per-message compression it cannot be '
                             'read without the index')
    messages = sorted(((receive, topic, payload) for scan in _scan(storage, set(topics),
                                                                   keep=True)
                       for topic, entries in scan.messages.items()
                       for receive, payload in entries), key=lambda item: item[0])
    return (consume((topic, topics[topic], receive, payload)
                    for receive, topic, payload in messages),
            (f'{summary}: read the messages by walking the data section',))


def _read_fast(files: list[Path], topic: str, where: str) -> RawPoses | None:
    parts: list[RawPoses] = []
    for file in files:
        try:
            part = mcap_fast.read_pose_stamped(file, topic, where)
        except mcap_fast.McapFormatError as err:
            raise RecordingError(f'{file}: corrupt or truncated MCAP file: {err}') from err
        if part is None:
            return None
        parts.append(part)
    frames = {p.frame_id for p in parts if len(p)}
    if len(frames) > 1:
        raise RecordingError(f'{where}: header.frame_id changes within the topic: '
                             f'{sorted(frames)}')
    non_empty = [p for p in parts if len(p)]
    raw = (non_empty[0] if len(non_empty) == 1
           else concatenate(non_empty, frames.pop() if frames else ''))
    # rosbags yields messages by receive time; match that order (ties keep file order).
    if np.any(raw.receive_ns[1:] < raw.receive_ns[:-1]):
        raw = raw.reordered(np.argsort(raw.receive_ns, kind='stable'))
    return raw


def _track(path: Path, topic: str, msgtype: str, raw: RawPoses, where: str,
           read_notes: tuple[str, ...] = (), sample_rate: float = 0.0,
           keep_jumps: bool = False) -> PoseTrack:
    if not len(raw):
        raise RecordingError(f'{where}: the topic has no messages')
    time_source, notes = choose_time_source([raw], where, sample_rate=sample_rate)
    poses: CleanPoses = clean(raw, time_source, where, FIELDS[msgtype],
                              sample_rate=sample_rate, keep_jumps=keep_jumps)
    return PoseTrack(str(path), topic, raw.frame_id, poses.stamps, poses.positions,
                     poses.orientations, time_source, read_notes + notes + poses.notes, msgtype,
                     raw.child_frame_id, jumps=poses.jumps)


def _strip(frame: str) -> str:
    # ROS 1 bags often name frames '/world'; tf2 in ROS 2 does not.
    return frame[1:] if frame.startswith('/') else frame


# Per TF link: (header stamp, receive time) pairs and (x, y, z, qx, qy, qz, qw) values.
_LinkArrays = tuple['array[int]', 'array[float]']


def _tf_topics(path: Path, tf_topic: str, types: dict[str, set[str]],
               counts: TypeCounts) -> dict[str, str]:
    """Return ``{topic: TF message type}`` of ``tf_topic`` and ``tf_topic + '_static'``."""
    return {topic: _only_type(path, topic, types, counts)
            for topic in (tf_topic, f'{tf_topic}_static')
            if set(TF_TYPES) & types.get(topic, set())}


def _read_tf_links(messages: Iterable[Message], deserialize: Callable[[bytes, str], Any],
                   tf_topic: str,
                   ) -> tuple[dict[tuple[str, str], _LinkArrays], set[tuple[str, str]]]:
    """Collect every transform of ``tf_topic`` and ``tf_topic + '_static'`` per link.

    Returns ``{(parent, child): (stamps and receive times as int64 pairs, 7 doubles each)}``
    in typed arrays (no Python object per transform), and the links seen on ``tf_topic``.
    """
    samples: dict[tuple[str, str], _LinkArrays] = {}
    dynamic: set[tuple[str, str]] = set()
    for topic, msgtype, receive, raw in messages:
        msg: Any = deserialize(raw, msgtype)
        for transform in msg.transforms:
            key = (_strip(transform.header.frame_id), _strip(transform.child_frame_id))
            t, q, stamp = (transform.transform.translation, transform.transform.rotation,
                           transform.header.stamp)
            times, values = samples.setdefault(key, (array('q'), array('d')))
            times.extend((stamp.sec * 1_000_000_000 + stamp.nanosec, receive))
            values.extend((t.x, t.y, t.z, q.x, q.y, q.z, q.w))
            if topic == tf_topic:
                dynamic.add(key)
    return samples, dynamic


def _link_raw(samples: _LinkArrays, parent: str, child: str) -> RawPoses:
    times = np.frombuffer(samples[0], dtype=np.int64).reshape(-1, 2)
    table = np.frombuffer(samples[1], dtype=np.float64).reshape(-1, 7)
    return RawPoses(times[:, 0].copy(), times[:, 1].copy(), table[:, :3].copy(),
                    table[:, 3:].copy(), parent, child)


def _read_tf(path: Path, reader: AnyReader, storage: _McapStorage | None,
             types: dict[str, set[str]], tf_topic: str, tf_parent: str,
             tf_child: str, keep_jumps: bool = False) -> PoseTrack:
    parent, child = _strip(tf_parent), _strip(tf_child)
    name = f'{tf_topic}:{parent}->{child}'
    if not any(set(TF_TYPES) & types.get(t, set()) for t in (tf_topic, f'{tf_topic}_static')):
        raise RecordingError(f'{path}: no {TF_MESSAGE} on {tf_topic!r} for tf_parent/tf_child; '
                             f'{_describe(_pose_like(types))}')
    (samples, dynamic), read_notes = _read_verified(
        path, reader, storage, _tf_topics(path, tf_topic, types, _type_counter(reader, storage)),
        lambda messages: _read_tf_links(messages, _deserializer(reader), tf_topic), str(path))
    raws = {key: _link_raw(link_samples, *key) for key, link_samples in samples.items()}
    parents: dict[str, set[str]] = {}
    for p, c in raws:
        parents.setdefault(c, set()).add(p)
    try:
        steps = tf_chain.find_chain(parents, parent, child)
    except tf_chain.TfChainError as err:
        links = ', '.join(f'{p}->{c}' for p, c in sorted(raws)) or 'none'
        raise RecordingError(f'{path}: {name}: {err}; links in the recording: {links}') from err
    keys = [(step.parent, step.child) for step in steps]
    dynamic_keys = [key for key in keys if key in dynamic]
    where = f'{path}: {name}'
    time_source, notes = choose_time_source([raws[key] for key in dynamic_keys], where)
    cleaned = {key: clean(raws[key], time_source if key in dynamic else 'receive',
                          f'{path}: link {key[0]}->{key[1]} of {name}', TF_FIELDS, min_poses=1,
                          keep_jumps=keep_jumps)
               for key in keys}
    # Interpolate on exact times relative to one origin (epoch float seconds resolve ~0.2 us).
    origin_ns = min(int(poses.stamps_ns[0]) for poses in cleaned.values())
    resolved: dict[tuple[str, str], tf_chain.LinkSamples] = {}
    for key in keys:
        poses = cleaned[key]
        try:
            rotations = normalized(poses.orientations)
        except ValueError as err:
            raise RecordingError(f'{path}: link {key[0]}->{key[1]} of {name}: '
                                 f'transform.rotation: {err}') from None
        resolved[key] = tf_chain.LinkSamples(key[0], key[1], key not in dynamic,
                                             (poses.stamps_ns - origin_ns) / 1e9,
                                             poses.positions, rotations)
    try:
        composed = tf_chain.compose_recorded(steps, resolved)
    except tf_chain.TfChainError as err:
        raise RecordingError(f'{where}: {err}') from err
    if len(composed.stamps) < 2:
        raise RecordingError(f'{where}: only {len(composed.stamps)} pose(s) after composing '
                             f'the chain; need at least 2 ({"; ".join(composed.notes)})')
    stamps = (origin_ns + np.round(composed.stamps * 1e9).astype(np.int64)) / 1e9
    # A jump of any link of the chain is a jump of the composed pose (at the link's stamps).
    jumps = tuple(sorted((jump for poses in cleaned.values() for jump in poses.jumps),
                         key=lambda jump: jump.stamp))
    return PoseTrack(str(path), name, parent, stamps, composed.positions,
                     composed.orientations, time_source, read_notes + notes + composed.notes,
                     TF_MESSAGE, child, jumps=jumps)


def read_pose_track(path: str | Path, *, topic: str | None = None, tf_parent: str | None = None,
                    tf_child: str | None = None, fast: bool = True,
                    sample_rate: float = 0.0, keep_jumps: bool = False) -> PoseTrack:
    """Read one pose track from a recording.

    Parameters
    ----------
    path : str or Path
        rosbag2 directory, bare ``.mcap`` / ``.db3`` file, or ROS 1 ``.bag`` file.
    topic : str, optional
        Pose topic. None: the recording's only pose topic (several is an error listing them).
        With ``tf_parent`` / ``tf_child``: the TF topic (default ``/tf``, plus ``<topic>_static``).
    tf_parent, tf_child : str, optional
        Read the pose of ``tf_child`` in ``tf_parent`` from TF, composing the chain between them.
    fast : bool
        Use the fast MCAP PoseStamped decoder where it applies (False: always rosbags; the
        results are identical, this exists for verification and benchmarks).
    sample_rate : float
        Rate (Hz) the poses were taken at, for recordings without usable stamps: message #i
        (in receive order) gets the time ``i / sample_rate``. 0 (default): use the stamps.
        Pose topics only (not TF chains).
    keep_jumps : bool
        Keep position jumps in ``PoseTrack.jumps`` for the caller to judge instead of refusing
        them (the trainer splits a paused recording there).

    Returns
    -------
    PoseTrack
        Sorted, de-duplicated poses with their frame, time source and notes.

    Raises
    ------
    RecordingError
        With a message naming the file and the topic or field: missing path, not a bag,
        corrupt or truncated file, empty recording, topic absent (lists the pose-like topics),
        wrong message type, fewer than two poses, NaN / inf values, no usable timestamps
        (degenerate stamps name ``sample_rate``), a clock jump without usable receive times,
        position jumps, the frame changing within the topic, TF frames not connected.
    """
    path = Path(path)
    _check_sample_rate(path, sample_rate)
    if sample_rate and tf_parent is not None:
        raise RecordingError(f'{path}: sample_rate applies to pose topics, not to TF chains')
    if (tf_parent is None) != (tf_child is None):
        raise RecordingError(f'{path}: give both tf_parent and tf_child (got '
                             f'tf_parent={tf_parent!r}, tf_child={tf_child!r})')
    with _open(path) as reader:
        storage = _mcap_storage(path)
        types = _discover_types(path, reader, storage)
        if not reader.message_count and (storage is None or not any(
                scan.digests for scan in _scan(storage, set(types)))):
            raise RecordingError(f'{path}: the recording contains no messages')
        if tf_parent is not None and tf_child is not None:
            return _read_tf(path, reader, storage, types, topic or DEFAULT_TF_TOPIC, tf_parent,
                            tf_child, keep_jumps)
        if (topic not in types) if topic else not any(
                m in POSE_TYPES for _, m in _pose_like(types)):
            _add_scanned_types(storage, types)
        topic, msgtype = _resolve_topic(path, types, topic, _type_counter(reader, storage))
        where = f'{path}: topic {topic!r}'
        raw = None
        if fast and msgtype == POSE_STAMPED and (files := _mcap_files(path)) is not None:
            raw = _read_fast(files, topic, where)
        if raw is not None:
            return _track(path, topic, msgtype, raw, where, sample_rate=sample_rate,
                          keep_jumps=keep_jumps)
        generic, notes = _read_verified(
            path, reader, storage, {topic: msgtype},
            lambda messages: _read_generic(messages, _deserializer(reader), where), where)
        return _track(path, topic, msgtype, generic, where, notes, sample_rate, keep_jumps)


@dataclass(frozen=True)
class PoseMessages:
    """Every message of one pose topic as recorded, in receive order: nothing cleaned.

    What the replay publishes: NaN, repeated stamps and changing frames are kept, because
    replaying bad data against the generator is a use case.

    Attributes
    ----------
    topic : str
        Topic name in the recording.
    receive_ns : array, shape (n,)
        Receive (log) times, int64 nanoseconds.
    stamp_ns : array, shape (n,)
        Header stamps, int64 nanoseconds.
    frame_ids : tuple of str
        ``header.frame_id`` of each message.
    positions : array, shape (n, 3)
        Positions.
    orientations : array, shape (n, 4)
        Quaternions x, y, z, w.
    notes : tuple of str
        What the reader had to do (e.g. a damaged index: messages read by walking the data).
    """

    topic: str
    receive_ns: np.ndarray
    stamp_ns: np.ndarray
    frame_ids: tuple[str, ...]
    positions: np.ndarray
    orientations: np.ndarray
    notes: tuple[str, ...] = ()

    def __len__(self) -> int:
        """Return the number of messages."""
        return int(self.receive_ns.size)


def read_pose_messages(path: str | Path, topic: str) -> PoseMessages:
    """Read every message of a pose-like topic, keeping NaN and per-message frame ids.

    The same verified reading as :func:`read_pose_track` (no message hidden by a damaged
    index), without its cleaning.

    Parameters
    ----------
    path : str or Path
        rosbag2 directory, bare ``.mcap`` / ``.db3`` file, or ROS 1 ``.bag`` file.
    topic : str
        Topic to read; one of the :data:`POSE_TYPES`.

    Returns
    -------
    PoseMessages
        The messages in receive order (ties keep recording order).

    Raises
    ------
    RecordingError
        Missing or unreadable recording, absent topic (the pose-like topics are listed),
        unsupported type, or no message.
    """
    path = Path(path)
    with _open(path) as reader:
        storage = _mcap_storage(path)
        topic, msgtype = _resolve_topic(path, _discover_types(path, reader, storage), topic,
                                        _type_counter(reader, storage))
        where = f'{path}: topic {topic!r}'
        deserialize = _deserializer(reader)

        def collect(messages: Iterable[Message]) -> tuple[list[Any], list[int]]:
            decoded, receive = [], []
            for _, kind, log_time, raw in messages:
                decoded.append(deserialize(raw, kind))
                receive.append(log_time)
            return decoded, receive

        (decoded, receive), notes = _read_verified(path, reader, storage, {topic: msgtype},
                                                   collect, where)
    if not receive:
        raise RecordingError(f'{where}: the topic has no messages')
    values = np.empty((len(decoded), 7))
    stamps = np.empty(len(decoded), dtype=np.int64)
    for index, msg in enumerate(decoded):
        position, orientation, _ = _pose_of(msg, msgtype)
        values[index] = (position.x, position.y, position.z,
                         orientation.x, orientation.y, orientation.z, orientation.w)
        stamps[index] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    receive_ns = np.asarray(receive, dtype=np.int64)
    order = np.argsort(receive_ns, kind='stable')
    return PoseMessages(topic=topic, receive_ns=receive_ns[order], stamp_ns=stamps[order],
                        frame_ids=tuple(str(decoded[i].header.frame_id) for i in order),
                        positions=values[order, :3], orientations=values[order, 3:],
                        notes=notes)


def _resolve_joint_topic(path: Path, types: dict[str, set[str]], topic: str | None,
                         counts: TypeCounts) -> str:
    """Return the JointState topic to read, or raise naming what exists."""
    joint_topics = sorted(t for t, kinds in types.items() if JOINT_STATE in kinds)
    listing = ', '.join(joint_topics) or 'none'
    if topic is None:
        if not joint_topics:
            raise RecordingError(f'{path}: no {JOINT_STATE} topic found; '
                                 f'{_describe(_pose_like(types))} (space:=task reads poses)')
        if len(joint_topics) > 1:
            raise RecordingError(f'{path}: several {JOINT_STATE} topics, choose one with '
                                 f'topic: {listing}')
        topic = joint_topics[0]
    if topic not in types:
        raise RecordingError(f'{path}: topic {topic!r} is not in the recording; '
                             f'{JOINT_STATE} topics: {listing}')
    msgtype = _only_type(path, topic, types, counts)
    if msgtype != JOINT_STATE:
        raise RecordingError(f'{path}: topic {topic!r} has type {msgtype}; joint space reads '
                             f'{JOINT_STATE} (topics: {listing})')
    return topic


def _read_joint_messages(messages: Iterable[Message], deserialize: Callable[[bytes, str], Any],
                         joints: tuple[str, ...], where: str,
                         ) -> tuple[RawPoses, tuple[str, ...]]:
    """Deserialise every JointState of one topic; return the raw samples and joint names.

    Every message must carry the same ``name`` list with one finite-or-not ``position`` per
    name (NaN is judged later, by :func:`~stable_vf_ros.recordings.samples.clean`).
    """
    header_ns = array('q')
    receive_ns = array('q')
    values = array('d')
    names: tuple[str, ...] | None = None
    columns: list[int] = []
    frame_id: str | None = None
    for _, msgtype, receive, raw in messages:
        msg: Any = deserialize(raw, msgtype)
        index = len(header_ns)
        stamp = msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        at = f'message #{index} (stamp {stamp_ns / 1e9:.6f} s, receive time {receive / 1e9:.6f} s)'
        message_names = tuple(str(name) for name in msg.name)
        if names is None:
            names, frame_id = message_names, str(msg.header.frame_id)
            if len(set(names)) != len(names):
                raise RecordingError(f'{where}: {at}: field name lists a joint twice: '
                                     f'{list(names)}')
            missing = [joint for joint in joints if joint not in names]
            if missing:
                raise RecordingError(f'{where}: joints {missing} (parameter joints) are not in '
                                     f'the field name of {at}: {list(names)}')
            columns = [names.index(joint) for joint in joints] if joints else list(
                range(len(names)))
        elif message_names != names:
            raise RecordingError(f'{where}: {at}: field name is {list(message_names)}, the '
                                 f'first message had {list(names)}; every message must name '
                                 'the same joints in the same order')
        position = msg.position
        if len(position) != len(names):
            raise RecordingError(f'{where}: {at}: field position has {len(position)} values for '
                                 f'{len(names)} names {list(names)}')
        header_ns.append(stamp_ns)
        receive_ns.append(receive)
        values.extend(float(position[column]) for column in columns)
    selected = tuple((names or ())[column] for column in columns)
    n = len(header_ns)
    table = np.frombuffer(values, dtype=np.float64).reshape(n, len(selected)).copy()
    # The cleaning rules work on poses: joint tracks carry a constant identity orientation.
    orientations = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return (RawPoses(np.frombuffer(header_ns, dtype=np.int64).copy(),
                     np.frombuffer(receive_ns, dtype=np.int64).copy(), table, orientations,
                     frame_id or ''), selected)


def read_joint_track(path: str | Path, *, topic: str | None = None,
                     joints: Iterable[str] = (), sample_rate: float = 0.0,
                     keep_jumps: bool = False) -> PoseTrack:
    """Read the joint positions of one sensor_msgs/JointState topic.

    The same verified reading (damaged indexes) and the same time, order, duplicate, NaN and
    jump rules (:mod:`~stable_vf_ros.recordings.samples`) as :func:`read_pose_track`; the
    recorded ``velocity`` field is not used (velocities come from the positions).

    Parameters
    ----------
    path : str or Path
        rosbag2 directory, bare ``.mcap`` / ``.db3`` file, or ROS 1 ``.bag`` file.
    topic : str, optional
        JointState topic. None: the recording's only one (several is an error listing them).
    joints : iterable of str
        Joints to read, in this order; empty: every joint of the messages, in message order.
    sample_rate, keep_jumps : float, bool
        As in :func:`read_pose_track`.

    Returns
    -------
    PoseTrack
        ``positions`` (n, n_joints), ``names`` the joints, ``orientations`` (n, 0).

    Raises
    ------
    RecordingError
        Naming the file, topic, message (index, stamp) and field: everything
        :func:`read_pose_track` refuses, a name list that differs between messages, names a
        joint twice or lacks a requested joint, and a position array of the wrong length.
    """
    path = Path(path)
    wanted = tuple(str(joint) for joint in joints)
    if len(set(wanted)) != len(wanted):
        raise RecordingError(f'{path}: parameter joints names a joint twice: {list(wanted)}')
    _check_sample_rate(path, sample_rate)
    with _open(path) as reader:
        storage = _mcap_storage(path)
        types = _discover_types(path, reader, storage)
        if (topic not in types) if topic else not any(
                JOINT_STATE in kinds for kinds in types.values()):
            _add_scanned_types(storage, types)
        topic = _resolve_joint_topic(path, types, topic, _type_counter(reader, storage))
        where = f'{path}: topic {topic!r}'
        (raw, names), notes = _read_verified(
            path, reader, storage, {topic: JOINT_STATE},
            lambda messages: _read_joint_messages(messages, _deserializer(reader), wanted, where),
            where)
    if not len(raw):
        raise RecordingError(f'{where}: the topic has no messages')
    if not names:
        raise RecordingError(f'{where}: the messages name no joints (field name is empty)')
    time_source, time_notes = choose_time_source([raw], where, sample_rate=sample_rate)
    labels = tuple(f'[{name!r}]' for name in names)
    cleaned = clean(raw, time_source, where,
                    FieldNames('position', 'orientation', labels, JOINT_UNITS),
                    sample_rate=sample_rate, keep_jumps=keep_jumps)
    return PoseTrack(str(path), topic, raw.frame_id, cleaned.stamps, cleaned.positions,
                     np.zeros((len(cleaned.stamps), 0)), time_source,
                     notes + time_notes + cleaned.notes, JOINT_STATE, '', names,
                     jumps=cleaned.jumps)
