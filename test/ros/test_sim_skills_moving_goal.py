"""Two skills and a moving goal frame in TF, with the sim arm (installed executables, real DDS).

The generator runs a library of two skills (``model_paths``: a directory) from TF
(``pose_source:=tf``) toward ``goal_frame:=mug``, a frame this test moves in /tf as a
perception node would. The arm follows the moving mug, reaches it once it stops; then the other
skill is selected through ``~/select_skill`` (at rest, or through a stop while the hand still
turns) and reaches the mug again after it moved on. The
lag is measured from stamps: the distance from the end effector to the mug when the mug stops.
"""

from __future__ import annotations

import pathlib
import shutil
from typing import Any

import numpy as np
import pytest
from conftest import wait_for
from sim_loop import GENERATOR_PARAMETERS, NEW_STARTS, record_and_train
from sim_processes import ArmWatcher, installed_process

pytestmark = pytest.mark.ros

TIMEOUT = 60.0
TOLERANCE = 0.005
MAX_SPEED = 0.25  # max_linear_speed; goal_speed_fraction 0.5: the goal may move at 0.125 m/s


@pytest.fixture(scope='module')
def library(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, Any]:
    directory = tmp_path_factory.mktemp('skills')
    model_path, model, log = record_and_train(directory, '-p', 'plot:=false')
    assert model.certified, log
    skills = directory / 'skills'
    skills.mkdir()
    shutil.copy(model_path, skills / 'approach.json')
    shutil.copy(model_path, skills / 'place.json')  # a second skill of the same cell
    return skills, model


class Mug:
    """Publishes the ``mug`` frame in ``base`` on /tf, moving at a constant speed."""

    def __init__(self, node: Any, position: np.ndarray, orientation: np.ndarray) -> None:
        from tf2_msgs.msg import TFMessage

        from stable_vf_ros.ros.topics import TF_TOPIC, tf_qos

        self.node = node
        self.publisher = node.create_publisher(TFMessage, TF_TOPIC, tf_qos())
        self.position = position.astype(float).copy()
        self.orientation = orientation
        self.velocity = np.zeros(3)
        self.message_type = TFMessage

    def publish(self, dt: float) -> float:
        """Move by ``velocity * dt``, publish, return the stamp (s)."""
        from geometry_msgs.msg import TransformStamped

        self.position += self.velocity * dt
        transform = TransformStamped()
        stamp = self.node.get_clock().now()
        transform.header.stamp = stamp.to_msg()
        transform.header.frame_id, transform.child_frame_id = 'base', 'mug'
        t, q = transform.transform.translation, transform.transform.rotation
        t.x, t.y, t.z = (float(v) for v in self.position)
        q.x, q.y, q.z, q.w = (float(v) for v in self.orientation)
        self.publisher.publish(self.message_type(transforms=[transform]))
        return stamp.nanoseconds * 1e-9


def test_two_skills_follow_a_moving_goal_frame_from_tf(
        library: tuple[pathlib.Path, Any], ros: Any, tmp_path: pathlib.Path) -> None:
    from stable_vf_ros_interfaces.srv import SelectSkill

    skills, model = library
    watcher = ArmWatcher(ros, name='skills_script')
    mug = Mug(watcher.node, model.goal[:3], model.goal_orientation)
    select = watcher.node.create_client(SelectSkill, '/stable_vf_generator/select_skill')

    def stream(condition: Any, timeout: float = TIMEOUT) -> bool:
        """Publish the mug at 50 Hz (by its own clock) until ``condition()`` holds."""
        def step() -> None:
            mug.publish(0.02)
            ros.spin_for(0.02)
        return wait_for(condition, timeout, spin=step)

    def error() -> float:
        return float(np.linalg.norm(watcher.latest_position() - mug.position))

    with installed_process('sim_arm', tmp_path / 'sim_arm.log',
                           {'initial_positions': NEW_STARTS[0]}) as arm:
        watcher.wait_ready(arm)
        parameters = {**GENERATOR_PARAMETERS, 'model_paths': [str(skills)], 'skill': 'approach',
                      'pose_source': 'tf', 'ee_frame': 'ee', 'goal_frame': 'mug',
                      'goal_tolerance': TOLERANCE, 'max_linear_speed': MAX_SPEED,
                      'tf_timeout': 0.5}  # a loaded 2-core machine delays /tf by 0.2 s
        with installed_process('generator', tmp_path / 'generator.log', parameters):
            log = tmp_path / 'generator.log'
            assert stream(lambda: error() < TOLERANCE), (
                f'approach did not reach the mug: {error():.4f} m; ' + log.read_text()[-1500:])
            # The mug moves at 10 % of the goal speed bound for 1 s: the arm follows.
            mug.velocity = np.array([0.0, 0.1 * 0.5 * MAX_SPEED, 0.0])
            stream(lambda: False, timeout=1.0)
            lag = error()
            mug.velocity = np.zeros(3)
            assert stream(lambda: error() < TOLERANCE), f'{error():.4f} m after the mug stopped'
            assert lag < 0.05, f'lag {lag:.4f} m'
            # The other skill takes over at rest and follows the mug to its next place.
            assert ros.spin_until(select.service_is_ready, TIMEOUT)
            future = select.call_async(SelectSkill.Request(skill='place'))
            assert ros.spin_until(future.done, TIMEOUT)
            answer = future.result()
            # At the goal in position but the hand may still turn: at rest or through a stop.
            assert answer.success and ('at rest' in answer.message
                                       or 'through a stop' in answer.message), answer.message
            future = select.call_async(SelectSkill.Request(skill='pour'))
            assert ros.spin_until(future.done, TIMEOUT)
            assert not future.result().success and 'unknown skill' in future.result().message
            mug.velocity = np.array([0.0, -0.1 * 0.5 * MAX_SPEED, 0.0])
            stream(lambda: False, timeout=1.0)
            mug.velocity = np.zeros(3)
            assert stream(lambda: error() < TOLERANCE), f'place: {error():.4f} m from the mug'
            assert "skill 'place'" in log.read_text()
