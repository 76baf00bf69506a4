"""Settings of the simulated arm's node: the single source of every ``sim_arm`` parameter.

``config/sim_arm.yaml``, the ROS parameters of ``stable_vf_sim_arm`` (descriptors, ranges,
read-only flags) and the README table come from :class:`SimArmConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass

from stable_vf_ros.core.settings import SettingError, check_all, setting
from stable_vf_ros.sim.arm import EE_FRAME, LINK_NAMES, READY, check_joint_positions
from stable_vf_ros.sim.errors import SimError


class SimArmConfigError(SettingError):
    """A sim_arm parameter has a value the simulation cannot run with (the message names it)."""


@dataclass(frozen=True)
class SimArmConfig:
    """Simulated arm settings; the ROS parameters of the same names (``config/sim_arm.yaml``).

    All are read-only: they shape the model, the timers and the topics.
    """

    rate_hz: float = setting(
        500.0, 'Rate of joint_states and ee_pose, Hz.', low=1.0, high=2000.0, read_only=True
    )
    timestep: float = setting(
        0.002, 'Physics step, s (the simulation keeps up with the wall clock).', low=0.0001,
        high=0.01, read_only=True
    )
    command_timeout: float = setting(
        0.1, 'Without a new command for this long the arm is commanded to stop, s.', low=0.0,
        low_inclusive=False, read_only=True
    )
    initial_positions: tuple[float, ...] = setting(
        tuple(float(value) for value in READY),
        'Joint positions at start, rad (7 values, panda_joint1..7, within the Panda limits).',
        read_only=True,
    )
    frame_id: str = setting(
        'base', 'Frame of ee_pose and of accepted twists (the arm base).', read_only=True
    )
    damping: float = setting(
        0.05, 'Damped least squares lambda for twist commands (m/s, rad/s).', low=0.0,
        read_only=True
    )
    posture_gain: float = setting(
        0.5, 'Null-space pull of twist commands towards initial_positions, 1/s (0: none).',
        low=0.0, read_only=True
    )
    publish_tf: bool = setting(
        True, 'Publish the links on /tf and /tf_static as robot_state_publisher would '
        '(frame_id -> link0 .. link7 -> ee).', read_only=True
    )

    def __post_init__(self) -> None:
        """Reject values the simulation cannot run with, naming the parameter."""
        try:
            check_all(self)
            check_joint_positions(self.initial_positions, 'parameter initial_positions')
        except (SettingError, SimError) as error:
            raise SimArmConfigError(str(error)) from None
        if not self.frame_id:
            raise SimArmConfigError('parameter frame_id must not be empty')
        if self.publish_tf and self.frame_id in (*LINK_NAMES[1:], EE_FRAME):
            raise SimArmConfigError(
                f'parameter frame_id {self.frame_id!r} is a link of the arm in TF: the base '
                f'frame must be {LINK_NAMES[0]!r} or a frame outside the arm '
                f'({", ".join(LINK_NAMES[1:])}, {EE_FRAME} are the arm\'s)')
        if self.timestep > 1.0 / self.rate_hz:
            raise SimArmConfigError(
                f'parameter timestep ({self.timestep} s) must not be longer than a period of '
                f'rate_hz ({1.0 / self.rate_hz:g} s)')


__all__ = ['SimArmConfig', 'SimArmConfigError']
