"""The one recording writer: MCAP files (replay recordings) and rosbag2 bags (the example bag).

Both write through :class:`~stable_vf_ros.core.files.StagedPath`, so a recording appears
complete or not at all, and an existing one is replaced only with ``overwrite``. Messages are
built and serialised with rosbags' Jazzy type store; no rclpy here.
"""

from __future__ import annotations

import os
import pathlib
import threading
from collections.abc import Sequence
from typing import Any, BinaryIO

import numpy as np

from stable_vf_ros.core.files import StagedPath, staged_path

POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
NS_PER_S = 1_000_000_000


def ros2_typestore() -> Any:
    """Return rosbags' ROS 2 Jazzy type store (message classes, CDR serialisation)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class MessageFactory:
    """Builds rosbags message objects of the few types the package writes.

    Parameters
    ----------
    typestore : rosbags type store, optional
        Default :func:`ros2_typestore`.
    """

    def __init__(self, typestore: Any | None = None) -> None:
        self.typestore = typestore if typestore is not None else ros2_typestore()
        self.types = self.typestore.types

    def time(self, ns: int) -> Any:
        """Return builtin_interfaces/Time of an int64 nanosecond stamp."""
        return self.types['builtin_interfaces/msg/Time'](sec=int(ns // NS_PER_S),
                                                         nanosec=int(ns % NS_PER_S))

    def header(self, ns: int, frame_id: str) -> Any:
        """Return std_msgs/Header."""
        return self.types['std_msgs/msg/Header'](stamp=self.time(ns), frame_id=frame_id)

    def vector3(self, values: Sequence[float] | np.ndarray) -> Any:
        """Return geometry_msgs/Vector3 of shape-(3,) values."""
        return self.types['geometry_msgs/msg/Vector3'](
            x=float(values[0]), y=float(values[1]), z=float(values[2]))

    def pose_stamped(self, ns: int, frame_id: str, position: Sequence[float] | np.ndarray,
                     orientation: Sequence[float] | np.ndarray) -> Any:
        """Return geometry_msgs/PoseStamped (position (3,), quaternion x, y, z, w (4,))."""
        point = self.types['geometry_msgs/msg/Point'](
            x=float(position[0]), y=float(position[1]), z=float(position[2]))
        quaternion = self.types['geometry_msgs/msg/Quaternion'](
            x=float(orientation[0]), y=float(orientation[1]), z=float(orientation[2]),
            w=float(orientation[3]))
        pose = self.types['geometry_msgs/msg/Pose'](position=point, orientation=quaternion)
        return self.types[POSE_STAMPED](header=self.header(ns, frame_id), pose=pose)

    def serialize(self, message: Any, msgtype: str) -> bytes:
        """Return the CDR bytes of a message."""
        return bytes(self.typestore.serialize_cdr(message, msgtype))


class McapRecorder:
    """Write CDR messages to an MCAP file (ros2msg schemas, zstd chunks) atomically.

    Thread-safe: subscription callbacks of several topics may write concurrently.

    Parameters
    ----------
    path : path
        Output file; it appears on :meth:`close`, complete.
    overwrite : bool
        Replace an existing file.

    Raises
    ------
    FileExistsError, FileNotFoundError
        The file exists and ``overwrite`` is false, or its directory does not exist.
    """

    def __init__(self, path: str | os.PathLike[str], *, overwrite: bool = False) -> None:
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        self._staged = StagedPath(path, overwrite=overwrite)
        self.path = self._staged.target
        self._stream: BinaryIO = self._staged.temp.open('wb')
        self._writer = McapWriter(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile='ros2', library='stable_vf_ros')
        self.messages = MessageFactory()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self._closed = False
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Register a channel (idempotent)."""
        with self._lock:
            if topic in self._channels:
                return
            if msgtype not in self._schemas:
                msgdef, _ = self.messages.typestore.generate_msgdef(msgtype, ros_version=2)
                self._schemas[msgtype] = self._writer.register_schema(
                    msgtype, 'ros2msg', msgdef.encode())
            self._channels[topic] = self._writer.register_channel(
                topic, 'cdr', self._schemas[msgtype])
            self.counts[topic] = 0

    def write_cdr(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """Write one serialized message on a registered topic (ignored once closed)."""
        with self._lock:
            if self._closed:
                return  # a subscription callback racing the end of the recording
            self._writer.add_message(self._channels[topic], int(log_time_ns), bytes(data),
                                     int(log_time_ns), self._sequence)
            self._sequence += 1
            self.counts[topic] += 1

    def write_message(self, topic: str, msgtype: str, log_time_ns: int, message: Any) -> None:
        """Serialize a rosbags message object and write it."""
        self.add_topic(topic, msgtype)
        self.write_cdr(topic, log_time_ns, self.messages.serialize(message, msgtype))

    def close(self) -> pathlib.Path:
        """Finish the file and move it into place; return its path."""
        with self._lock:
            self._closed = True
            try:
                self._writer.finish()  # type: ignore[no-untyped-call]
                self._stream.close()
            except BaseException:
                self._staged.abort()
                raise
            return self._staged.commit()

    def abort(self) -> None:
        """Drop the partial file."""
        with self._lock:
            self._closed = True
            try:
                self._stream.close()
            finally:
                self._staged.abort()


def write_pose_bag(path: pathlib.Path, stamps: np.ndarray, positions: np.ndarray,
                   orientations: np.ndarray, *, topic: str, frame_id: str,
                   receive_delay: float = 1e-3, overwrite: bool = False) -> pathlib.Path:
    """Write PoseStamped messages to a new rosbag2 directory with MCAP storage, atomically.

    Parameters
    ----------
    path : pathlib.Path
        Bag directory to create.
    stamps : ndarray, shape (n,)
        Header stamps (s).
    positions : ndarray, shape (n, 3)
        Positions (m).
    orientations : ndarray, shape (n, 4)
        Orientations (x, y, z, w).
    topic, frame_id : str
        Topic name and header frame.
    receive_delay : float
        Receive time minus header stamp (s), as a recorder on the same machine would log.
    overwrite : bool
        Replace an existing ``path``; otherwise an existing path raises FileExistsError.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    factory = MessageFactory()
    with staged_path(path, overwrite=overwrite, directory=True) as bag_dir:
        with Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            connection = writer.add_connection(topic, POSE_STAMPED, typestore=factory.typestore)
            for stamp, position, orientation in zip(stamps, positions, orientations,
                                                    strict=True):
                nanoseconds = round(float(stamp) * 1e9)
                message = factory.pose_stamped(nanoseconds, frame_id, position, orientation)
                writer.write(connection, nanoseconds + round(receive_delay * 1e9),
                             factory.serialize(message, POSE_STAMPED))
    return pathlib.Path(path)


__all__ = ['McapRecorder', 'MessageFactory', 'ros2_typestore', 'write_pose_bag']
