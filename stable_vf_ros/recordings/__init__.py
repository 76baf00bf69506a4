"""Recordings in and out, without ROS.

rosbag2 (sqlite3, mcap), bare MCAP and ROS 1 bags, TF chains, pose samples, and the one MCAP
writer. Imports no rclpy; only :mod:`stable_vf_ros.core` lies below it.
"""

from stable_vf_ros.recordings.reader import PoseTrack, list_pose_topics, read_pose_track
from stable_vf_ros.recordings.samples import RecordingError

__all__ = ['PoseTrack', 'RecordingError', 'list_pose_topics', 'read_pose_track']
