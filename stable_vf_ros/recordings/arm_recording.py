"""Write an arm's joint states and end-effector poses as one MCAP recording (no rclpy).

What ``ros2 bag record /joint_states /ee_pose`` would write from a robot: sensor_msgs/JointState
and geometry_msgs/PoseStamped, each stamped (header and log time) with the sample's time,
through the package's one writer, :class:`~stable_vf_ros.recordings.writer.McapRecorder`.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Sequence

import numpy as np

from stable_vf_ros.recordings.writer import NS_PER_S, POSE_STAMPED, McapRecorder

JOINT_STATE = 'sensor_msgs/msg/JointState'


def write_arm_mcap(path: str | os.PathLike[str], stamps: np.ndarray, joint_names: Sequence[str],
                   joint_positions: np.ndarray, joint_velocities: np.ndarray,
                   ee_positions: np.ndarray, ee_orientations: np.ndarray, *, frame_id: str,
                   joint_topic: str = '/joint_states', pose_topic: str = '/ee_pose',
                   epoch: float = 1_700_000_000.0, overwrite: bool = False) -> pathlib.Path:
    """Write joint states and end-effector poses to a new MCAP file, atomically.

    Parameters
    ----------
    path : path
        Output ``.mcap`` file.
    stamps : ndarray, shape (n,)
        Sample times, s (``epoch`` is added: ROS stamps are wall-clock times).
    joint_names : sequence of str, length d
        Names in the order of the columns.
    joint_positions, joint_velocities : ndarray, shape (n, d)
        rad, rad/s.
    ee_positions : ndarray, shape (n, 3)
        m, in ``frame_id``.
    ee_orientations : ndarray, shape (n, 4)
        Quaternions ``(x, y, z, w)``.
    frame_id : str
        Header frame of the poses.
    joint_topic, pose_topic : str
        Topic names.
    epoch : float
        Added to every stamp, s.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    n = len(stamps)
    shapes = {'joint_positions': (np.shape(joint_positions), (n, len(joint_names))),
              'joint_velocities': (np.shape(joint_velocities), (n, len(joint_names))),
              'ee_positions': (np.shape(ee_positions), (n, 3)),
              'ee_orientations': (np.shape(ee_orientations), (n, 4))}
    for name, (shape, expected) in shapes.items():
        if shape != expected:
            raise ValueError(f'{name} has shape {shape}, expected {expected}')
    recorder = McapRecorder(path, overwrite=overwrite)
    try:
        factory = recorder.messages
        joint_state = factory.types[JOINT_STATE]
        recorder.add_topic(joint_topic, JOINT_STATE)
        recorder.add_topic(pose_topic, POSE_STAMPED)
        for index in range(n):
            ns = round((float(stamps[index]) + epoch) * NS_PER_S)
            message = joint_state(
                header=factory.header(ns, ''), name=list(joint_names),
                position=np.asarray(joint_positions[index], dtype=np.float64),
                velocity=np.asarray(joint_velocities[index], dtype=np.float64),
                effort=np.zeros(0, dtype=np.float64))
            recorder.write_cdr(joint_topic, ns, factory.serialize(message, JOINT_STATE))
            pose = factory.pose_stamped(ns, frame_id, ee_positions[index],
                                        ee_orientations[index])
            recorder.write_cdr(pose_topic, ns, factory.serialize(pose, POSE_STAMPED))
    except BaseException:
        recorder.abort()
        raise
    return recorder.close()


__all__ = ['JOINT_STATE', 'write_arm_mcap']
