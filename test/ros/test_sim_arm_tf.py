"""The sim arm's links on /tf and /tf_static, composed by the TF buffer, are its ee_pose
(installed sim_arm over loopback DDS; matched by message stamps)."""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np
import pytest
from sim_processes import ArmWatcher, installed_process

from stable_vf_ros.core.tf_tree import UNKNOWN_FRAME, TfChainError
from stable_vf_ros.ros.tf_input import TfListener, stamp_ns
from stable_vf_ros.runtime.tf_buffer import TfBuffer
from stable_vf_ros.sim.arm import READY

pytestmark = pytest.mark.ros

START = READY + np.array([0.2, 0.1, 0.0, 0.2, 0.0, 0.0, 0.0])
TOLERANCE = 1e-9


class TfWatcher:
    """Feeds a TfBuffer from /tf and /tf_static and looks the chains up after each /tf
    message; records ee_pose and joint_states by their exact stamps (ns)."""

    def __init__(self, ros: Any, chains: list[tuple[str, str]]) -> None:
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState

        self.node = ros.create_node('sim_arm_tf_watcher')
        self.buffer = TfBuffer(history=1.0)
        self.refused: list[str] = []
        self.static_links: list[list[tuple[str, str]]] = []
        self.chains = chains
        self.looked_up: dict[tuple[str, str], dict[int, tuple[np.ndarray, np.ndarray]]] = {
            chain: {} for chain in chains}
        self.errors: list[TfChainError] = []
        self.poses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.joint_stamps: set[int] = set()
        self.tf_stamps: list[set[int]] = []
        self.listener = TfListener(self.node, self.buffer, self.refused.append, self._on_tf)
        self.node.create_subscription(PoseStamped, 'ee_pose', self._on_pose, 100)
        self.node.create_subscription(JointState, 'joint_states', lambda message: (
            self.joint_stamps.add(stamp_ns(message.header.stamp))), 100)

    def _on_pose(self, message: Any) -> None:
        p, o = message.pose.position, message.pose.orientation
        self.poses[stamp_ns(message.header.stamp)] = (np.array([p.x, p.y, p.z]),
                                                       np.array([o.x, o.y, o.z, o.w]))

    def _on_tf(self, message: Any, static: bool) -> None:
        links = [(t.header.frame_id, t.child_frame_id) for t in message.transforms]
        if static:
            self.static_links.append(links)
            return
        stamps = {stamp_ns(t.header.stamp) for t in message.transforms}
        self.tf_stamps.append(stamps)
        # Time judged from the stamps: "now" is this message's stamp.
        for chain in self.chains:
            try:
                pose = self.buffer.lookup(*chain, now_ns=max(stamps), timeout=0.5)
            except TfChainError as error:  # before /tf_static arrived, for instance
                self.errors.append(error)
                continue
            self.looked_up[chain][pose.stamp_ns] = (pose.position, pose.orientation)


def test_tf_chain_of_the_sim_arm_is_its_ee_pose(tmp_path: pathlib.Path, ros: Any) -> None:
    chains = [('base', 'ee'), ('link0', 'ee'), ('ee', 'base')]
    # The TF listener exists first, so that its /tf callback runs before the lookup one.
    tf = TfWatcher(ros, chains)
    # 100 Hz: a test node on a loaded machine keeps up with every message.
    with installed_process('sim_arm', tmp_path / 'sim_arm.log',
                           {'initial_positions': START, 'command_timeout': 0.2,
                            'rate_hz': 100.0}) as process:
        watcher = ArmWatcher(ros)
        watcher.wait_ready(process)

        def compared() -> int:
            return len(set(tf.looked_up[('base', 'ee')]) & set(tf.poses))

        # The arm moves while compared: joints 1, 2 and 6 turn, so every moving link changes.
        command = np.array([0.5, -0.3, 0.0, 0.0, 0.0, 0.4, 0.0])
        for _ in range(100):
            watcher.stream(lambda: watcher.send_joint_velocities(command), 0.2)
            if compared() >= 100 and process.poll() is None:
                break
        assert compared() >= 100, (compared(), len(tf.poses), tf.errors[-3:])
    poses = tf.poses
    # /tf_static: the fixed links in one latched message; /tf: the seven joint links at one
    # stamp, the joint_states stamp.
    assert tf.static_links == [[('base', 'link0'), ('link7', 'ee')]]
    assert all(len(stamps) == 1 for stamps in tf.tf_stamps)
    assert len(set().union(*tf.tf_stamps) & tf.joint_stamps) >= 100
    assert tf.refused == []
    by_stamp = tf.looked_up[('base', 'ee')]
    common = sorted(set(by_stamp) & set(poses))
    assert len(common) >= 100
    moved = max(np.linalg.norm(poses[s][0] - poses[common[0]][0]) for s in common)
    assert moved > 0.05, 'the arm did not move while compared'
    for stamp in common:
        position, orientation = by_stamp[stamp]
        expected_position, expected_orientation = poses[stamp]
        assert np.abs(position - expected_position).max() <= TOLERANCE, stamp
        sign = 1.0 if float(np.dot(orientation, expected_orientation)) >= 0.0 else -1.0
        assert np.abs(sign * orientation - expected_orientation).max() <= TOLERANCE, stamp
        # The arm's base link is the base frame (identity), and the inverse chain inverts.
        link0_position, _ = tf.looked_up[('link0', 'ee')][stamp]
        assert np.abs(link0_position - position).max() <= TOLERANCE
        back_position, _ = tf.looked_up[('ee', 'base')][stamp]
        assert abs(np.linalg.norm(back_position) - np.linalg.norm(position)) <= TOLERANCE
    # The latest common time of each lookup is the stamp of a /tf message.
    assert set(by_stamp) <= set().union(*tf.tf_stamps)
    # The buffer keeps one second of each moving link (100 Hz), not the whole run.
    assert 2 <= tf.buffer.transforms_held('link3', 'link4') <= 101
    assert all(error.reason == UNKNOWN_FRAME for error in tf.errors), tf.errors


def test_publish_tf_false_publishes_no_links(tmp_path: pathlib.Path, ros: Any) -> None:
    with installed_process('sim_arm', tmp_path / 'sim_arm.log',
                           {'publish_tf': False}) as process:
        watcher = ArmWatcher(ros)
        watcher.wait_ready(process)
        assert watcher.node.count_publishers('/tf') == 0
        assert watcher.node.count_publishers('/tf_static') == 0
        assert watcher.node.count_publishers('ee_pose') == 1
