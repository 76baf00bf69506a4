"""Generator settings: the single source of every generator parameter's default and range.

``config/generator.yaml``, the ROS parameters of ``stable_vf_generator`` (descriptors, ranges,
read-only flags, the on-set check) and the README table come from :class:`GeneratorConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from stable_vf_ros.core.settings import SettingError, check_all, setting

#: Outputs of a joint-space model (its ``space`` is ``'joint'``).
JOINT_OUTPUTS = ('joint_velocity', 'joint_trajectory')
OUTPUT_MODES = ('twist', 'pose', *JOINT_OUTPUTS)
TIMER_MODES = ('executor', 'thread')
POSE_SOURCES = ('topic', 'tf')
#: The hard cap on every command: at most this many times the model's fastest demonstrated
#: speed (``model.demonstrated_speed``, in the model's own units), after every other limit.
#: No parameter lifts it; ``0`` for a speed limit means "no limit of that kind" below it.
HARD_SPEED_FACTOR = 10.0
#: The hard cap on the angular velocity of models that did not learn the orientation (their
#: demonstrations carry no angular speed to scale): one turn per second, rad/s.
HARD_ANGULAR_SPEED = math.tau
#: Upper bound of the speed factor (binding: a command law is no place for 1e308).
MAX_SPEED_SCALE = 10.0
#: Upper bound of the first-order gains, 1/s (a 10 ms time constant).
MAX_GAIN = 100.0
STALE_POSE_RULES = ('resume', 'latch')


class GeneratorConfigError(SettingError):
    """A generator parameter has a value the generator cannot run with."""


@dataclass(frozen=True)
class GeneratorConfig:
    """Generator settings; the ROS parameters of the same names (see ``config/generator.yaml``).

    Settings marked read-only are fixed while the node runs (they shape its topics, timers or
    the model it runs); the others can be changed live with ``ros2 param set`` and take effect
    from the next command on.
    """

    model_path: str = setting(
        '', 'Model file written by the trainer (required unless model_paths is given).',
        read_only=True
    )
    model_paths: tuple[str, ...] = setting(
        (),
        'Skill library: model files and/or directories of *.json models, one skill each, '
        "named by the model's report 'skill' entry or its file stem (same frame and space).",
        read_only=True,
    )
    skill: str = setting(
        '',
        "The skill to run ('': model_path's, else the library's first); a change switches at "
        'rest, or through a stop while moving.',
    )
    rate_hz: float = setting(
        100.0, 'Command rate, Hz.', low=0.0, low_inclusive=False, high=5_000.0, read_only=True
    )
    output: str = setting(
        'twist',
        "'twist': TwistStamped on cmd_twist; 'pose': PoseStamped on cmd_pose (task-space "
        "models); 'joint_velocity': std_msgs/Float64MultiArray on "
        "/forward_velocity_controller/commands; 'joint_trajectory': a one-point "
        'trajectory_msgs/JointTrajectory on /joint_trajectory_controller/joint_trajectory '
        '(joint-space models; both read sensor_msgs/JointState on joint_states).',
        choices=OUTPUT_MODES,
        read_only=True,
    )
    pose_source: str = setting(
        'topic',
        "Task-space models: 'topic' reads PoseStamped on current_pose; 'tf' the pose of "
        'ee_frame in base_frame composed from /tf and /tf_static (as robot_state_publisher '
        'publishes it), stamped with the chain\'s latest common time.',
        choices=POSE_SOURCES, read_only=True,
    )
    base_frame: str = setting(
        '', "TF input: the frame the pose is expressed in; '' uses the model frame (it must be "
        'the model frame).', read_only=True
    )
    ee_frame: str = setting(
        '', 'TF input: the end-effector frame whose pose is the state (required with '
        "pose_source 'tf').", read_only=True
    )
    tf_timeout: float = setting(
        0.1, 'TF input: a moving link whose newest transform is older than this is stale (no '
        'pose, so the pose watchdog stops with the link named), s.',
        low=0.0, low_inclusive=False, high=10.0,
    )
    goal_frame: str = setting(
        '', "A TF frame whose pose is the goal, re-read with every TF message (a moving object: "
        "the attractor and Omega follow it); '': the model's goal, or goal messages.",
        read_only=True,
    )
    goal_speed_fraction: float = setting(
        0.5, 'goal_frame: fastest goal speed taken, as a fraction of the linear speed limit '
        '(max_linear_speed, or the hard cap when 0); a faster goal is held (goal_rejected).',
        low=0.0, low_inclusive=False, high=1.0,
    )
    goal_margin: float = setting(
        0.02, 'goal_frame: the current state must stay this fraction of its sides inside the '
        'moved Omega, or the goal pose is held (goal_rejected).', low=0.0, high=0.4,
    )
    pose_timeout: float = setting(
        0.1, 'Stop when no pose arrived for this long, s.', low=0.0, low_inclusive=False,
        high=10.0,
    )
    stale_pose: str = setting(
        'resume',
        "After a stale_pose stop: 'resume' runs again after resume_ticks fresh poses (newer "
        "stamps, inside Omega, no jump); 'latch' waits for ~/reset.",
        choices=STALE_POSE_RULES,
    )
    resume_ticks: int = setting(
        3, 'Fresh poses in a row that resume after a stale_pose stop.', low=1, high=100
    )
    resume_jump: float = setting(
        0.05,
        'Largest step between two poses that still resumes, as a fraction of the diagonal of '
        'Omega (a larger one latches the stale_pose stop until ~/reset).',
        low=0.0, low_inclusive=False, high=1.0,
    )
    max_linear_speed: float = setting(
        0.25, 'Norm limit of the linear velocity, model units/s (0: none; the hard cap of '
        f'{HARD_SPEED_FACTOR:g}x the fastest demonstrated speed always holds).', low=0.0
    )
    max_angular_speed: float = setting(
        1.0, 'Norm limit of the angular velocity, rad/s (0: none; the hard cap always '
        'holds).', low=0.0, high=4.0 * HARD_ANGULAR_SPEED,
    )
    max_joint_speed: float = setting(
        0.5, 'Joint outputs: norm limit of the joint velocity vector, rad/s (0: none; the '
        'hard cap always holds).', low=0.0
    )
    joints: tuple[str, ...] = setting(
        (),
        "Joint outputs: the joints the controller expects, in its order (its 'joints' "
        "parameter); must equal the model's joints (checked at start). Empty: the model's.",
        read_only=True,
    )
    speed_scale: float = setting(1.0, 'Factor applied to the learned field.', low=0.0,
                                 high=MAX_SPEED_SCALE)
    goal_tolerance: float = setting(
        0.005, 'Within this distance of the goal the field command is zero.', low=0.0
    )
    lookahead: float = setting(
        0.1, 'Pose mode: integration horizon of the target, s.', low=0.0, low_inclusive=False,
        high=10.0,
    )
    substeps: int = setting(4, 'Pose mode: RK4 steps over the look-ahead.', low=1, high=1000)
    frame_id: str = setting(
        '', "Expected frame of poses and goals; '' uses the model frame.", read_only=True
    )
    orientation_gain: float = setting(
        1.0,
        'k in omega = -k log(q q_goal^-1), 1/s (0: orientation free); unused by pose-space '
        'models (learned orientation), whose angular velocity comes from the field.',
        low=0.0, high=MAX_GAIN,
    )
    off_axis_gain: float = setting(
        1.0, 'First-order gain on position axes outside the model, 1/s.', low=0.0,
        high=MAX_GAIN,
    )
    path_rate_hz: float = setting(
        2.0, 'Rate of ~/planned_path, Hz (0: off).', low=0.0, high=1000.0, read_only=True
    )
    markers_rate_hz: float = setting(
        2.0, 'Rate of ~/markers (Omega, goal, a sparse arrow field, the state), Hz (0: off).',
        low=0.0, high=100.0, read_only=True
    )
    path_horizon: float = setting(
        5.0, 'Time covered by ~/planned_path, s.', low=0.0, low_inclusive=False, high=3600.0,
    )
    path_points: int = setting(100, 'Integration steps of ~/planned_path.', low=1, high=100_000)
    allow_uncertified: bool = setting(
        False, 'Run a model without a stability certificate.', read_only=True
    )
    start_enabled: bool = setting(
        True, 'Start enabled; false waits for ~/enable true.', read_only=True
    )
    autostart: bool = setting(
        True,
        'Configure and activate the managed (lifecycle) node at start, as a plain node runs; '
        'false: wait for the lifecycle transitions (configure, activate).',
        read_only=True,
    )
    require_signature_key_file: str = setting(
        '',
        "Run only models signed with this key file (the trainer's signing_key_file); "
        "'': signatures are not checked.",
        read_only=True,
    )
    obstacles_file: str = setting(
        '', "Static obstacles YAML (doc/obstacles.md), avoided besides those on the obstacles "
        "topic; '': none.", read_only=True,
    )
    obstacle_margin: float = setting(
        0.0, 'Safety margin added to every obstacle, model units (doc/obstacles.md).', low=0.0,
        read_only=True,
    )
    obstacle_influence: float = setting(
        1.0, "Influence distance of the avoidance, x each inflated obstacle's largest "
        'half-extent (beyond it the field is left alone).', low=0.0, low_inclusive=False,
        high=100.0, read_only=True,
    )
    timer_mode: str = setting(
        'executor',
        "'executor': rclpy timer and pose callback; 'thread': own loop thread "
        'that takes the poses itself (opt-in for 1 kHz, relies on rclpy internals).',
        choices=TIMER_MODES,
        read_only=True,
    )

    def __post_init__(self) -> None:
        """Reject values the generator cannot run with, naming the parameter."""
        try:
            check_all(self)
        except SettingError as error:
            raise GeneratorConfigError(str(error)) from None


__all__ = [
    'HARD_ANGULAR_SPEED',
    'HARD_SPEED_FACTOR',
    'JOINT_OUTPUTS',
    'MAX_GAIN',
    'MAX_SPEED_SCALE',
    'OUTPUT_MODES',
    'POSE_SOURCES',
    'STALE_POSE_RULES',
    'TIMER_MODES',
    'GeneratorConfig',
    'GeneratorConfigError',
]
