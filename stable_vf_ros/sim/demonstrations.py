"""Scripted demonstrations with the simulated arm, as a person would teach them (no rclpy).

A teacher moves the end effector from where it is to one goal pose along a curved path (a
quadratic Bezier curve through a via point to one side and above the straight line), with a
minimum-jerk time profile, turning the hand towards the goal orientation on the way (or, in
joint space, kinesthetic teaching, moves the joints to one goal posture along a curved path).
The arm follows by twist commands (feed-forward velocity plus a position and orientation feedback)
mapped to its joints by damped least squares, so what is recorded is what the arm did. It
rests for a while before and after each reach, like a person who starts and stops a recording.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from stable_vf_ros.core.quaternion import (
    conjugate,
    log_map,
    multiply,
    normalized,
    slerp,
    world_error,
)
from stable_vf_ros.sim.arm import READY, FloatArray, SimulatedArm, check_joint_positions
from stable_vf_ros.sim.errors import SimError

POSITION_GAIN = 20.0
"""Feedback gain of the teacher on the position error, 1/s."""
ORIENTATION_GAIN = 10.0
"""Feedback gain of the teacher on the orientation error, 1/s."""

#: Where the example's demonstrations start (joint positions, rad) and end (ee pose, base frame).
EXAMPLE_STARTS: FloatArray = READY + np.array([
    [0.55, 0.20, 0.0, 0.25, 0.0, 0.05, 0.0],
    [-0.55, 0.15, 0.0, 0.30, 0.0, 0.10, 0.0],
    [0.15, -0.25, 0.0, -0.35, 0.0, 0.0, 0.0],
    [-0.20, 0.35, 0.0, 0.55, 0.0, 0.20, 0.0],
])
EXAMPLE_GOAL_POSITION: FloatArray = np.array([0.50, 0.05, 0.30])
EXAMPLE_GOAL_ORIENTATION: FloatArray = normalized(np.array([0.0, 0.0, np.sin(0.15), np.cos(0.15)]))
#: Where the joint-space example's reaches end (a posture, rad): every joint moves.
EXAMPLE_GOAL_JOINTS: FloatArray = READY + np.array([0.1, 0.25, 0.15, 0.2, -0.1, 0.4, 0.2])


@dataclass(frozen=True)
class ArmRecording:
    """Samples of the arm's state, in time order.

    Attributes
    ----------
    stamps : ndarray, shape (n,)
        Time, s.
    joint_positions, joint_velocities : ndarray, shape (n, 7)
        rad, rad/s.
    ee_positions : ndarray, shape (n, 3)
        m, base frame.
    ee_orientations : ndarray, shape (n, 4)
        Unit quaternions ``(x, y, z, w)``, ``w >= 0``.
    """

    stamps: FloatArray
    joint_positions: FloatArray
    joint_velocities: FloatArray
    ee_positions: FloatArray
    ee_orientations: FloatArray

    @staticmethod
    def concatenate(parts: list[ArmRecording]) -> ArmRecording:
        """Return the recordings one after the other (their stamps must already increase)."""
        return ArmRecording(*(np.concatenate([getattr(part, name) for part in parts])
                              for name in ('stamps', 'joint_positions', 'joint_velocities',
                                           'ee_positions', 'ee_orientations')))


def minimum_jerk(fraction: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return the minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5 and ds/du, u in [0, 1]."""
    u = np.clip(fraction, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2), 30 * u**2 * (1 - u) ** 2


def scripted_reach(arm: SimulatedArm, goal_position: ArrayLike, goal_orientation: ArrayLike, *,
                   duration: float = 2.5, bulge: ArrayLike = (0.0, 0.0, 0.1),
                   rest: float = 0.8, start_time: float = 0.0, sample_every: int = 5
                   ) -> ArmRecording:
    """Teach one reach from the arm's present pose to the goal pose; return what it did.

    Parameters
    ----------
    arm : SimulatedArm
        The arm, at rest where the reach starts; it is stepped (and left at the goal).
    goal_position : array, shape (3,)
        m, base frame.
    goal_orientation : array, shape (4,)
        Unit quaternion ``(x, y, z, w)``.
    duration : float
        Time of the motion, s.
    bulge : array, shape (3,)
        Offset of the Bezier control point from the middle of the straight line, m: the
        curve's mid point lies half this far from the line.
    rest : float
        Time at rest before and after the motion, s.
    start_time : float
        Stamp of the first sample, s.
    sample_every : int
        Record every this many physics steps (5 at a 2 ms step: 100 Hz).

    Returns
    -------
    ArmRecording
        The samples, stamped from ``start_time``.
    """
    goal = np.asarray(goal_position, dtype=float)
    goal_q = normalized(goal_orientation)
    start, start_q = arm.ee_pose()
    via = 0.5 * (start + goal) + np.asarray(bulge, dtype=float)
    turn = log_map(multiply(goal_q, conjugate(start_q)))  # world frame, start to goal
    posture = arm.joint_positions()

    def command(s: float, rate: float) -> None:
        wanted = (1 - s) ** 2 * start + 2 * (1 - s) * s * via + s**2 * goal
        wanted_velocity = (2 * (1 - s) * (via - start) + 2 * s * (goal - via)) * rate
        wanted_q = slerp(start_q[None], goal_q[None], np.array([s]))[0]
        position, orientation = arm.ee_pose()
        linear = wanted_velocity + POSITION_GAIN * (wanted - position)
        angular = turn * rate - ORIENTATION_GAIN * world_error(orientation, wanted_q)
        arm.command_twist(linear, angular, posture=posture, posture_gain=0.5)

    return _taught(arm, command, duration, rest, start_time, sample_every)


def scripted_joint_reach(arm: SimulatedArm, goal_positions: ArrayLike, *,
                         duration: float = 2.5, bulge: ArrayLike | None = None,
                         rest: float = 0.8, start_time: float = 0.0, sample_every: int = 5
                         ) -> ArmRecording:
    """Teach one reach in joint space (kinesthetic teaching) to a goal posture.

    The joints follow a quadratic Bezier curve through a via posture (the middle of the
    straight line plus ``bulge``, rad) with a minimum-jerk profile, by joint velocity commands
    (feed-forward plus feedback). Other parameters as :func:`scripted_reach`.
    """
    goal = check_joint_positions(goal_positions, 'goal posture')
    start = arm.joint_positions()
    via = 0.5 * (start + goal) + (np.zeros_like(goal) if bulge is None
                                  else np.asarray(bulge, dtype=float))

    def command(s: float, rate: float) -> None:
        wanted = (1 - s) ** 2 * start + 2 * (1 - s) * s * via + s**2 * goal
        wanted_velocity = (2 * (1 - s) * (via - start) + 2 * s * (goal - via)) * rate
        arm.command_joint_velocities(wanted_velocity
                                     + POSITION_GAIN * (wanted - arm.joint_positions()))

    return _taught(arm, command, duration, rest, start_time, sample_every)


def _taught(arm: SimulatedArm, command: Callable[[float, float], None], duration: float,
            rest: float, start_time: float, sample_every: int) -> ArmRecording:
    """Step the arm through rest, motion (``command(s, ds/dt)`` each step) and rest; record it."""
    if duration <= 0.0 or rest < 0.0 or sample_every < 1:
        raise SimError(f'duration must be > 0, rest >= 0 and sample_every >= 1, got {duration}, '
                       f'{rest}, {sample_every}')
    dt = arm.timestep
    steps = round((duration + 2 * rest) / dt)
    samples: list[tuple[float, FloatArray, FloatArray, FloatArray, FloatArray]] = []
    for step in range(steps + 1):
        if step % sample_every == 0:
            position, orientation = arm.ee_pose()
            samples.append((start_time + step * dt, arm.joint_positions(),
                            arm.joint_velocities(), position, orientation))
        u = (step * dt - rest) / duration
        s, ds = (float(value) for value in minimum_jerk(np.array(u)))
        command(s, ds / duration if 0.0 <= u <= 1.0 else 0.0)
        arm.step()
    arm.stop()
    stamps, q, qd, p, o = (np.array(column) for column in zip(*samples, strict=True))
    return ArmRecording(stamps, q, qd, p, o)


def teach_reaches(starts: ArrayLike = EXAMPLE_STARTS,
                  goal_position: ArrayLike = EXAMPLE_GOAL_POSITION,
                  goal_orientation: ArrayLike = EXAMPLE_GOAL_ORIENTATION, *, seed: int = 0,
                  gap: float = 1.0, timestep: float = 0.002, sample_every: int = 5,
                  goal_joints: ArrayLike | None = None) -> ArmRecording:
    """Teach one reach from each start to the goal, as one recording with gaps between them.

    Each reach bends to a side and upwards by a seeded random amount and takes a seeded random
    time, as a person's would; between reaches the arm is put back (no samples for ``gap``).

    Parameters
    ----------
    starts : array, shape (k, 7)
        Joint positions the reaches start from, rad.
    goal_position : array, shape (3,)
        m, base frame.
    goal_orientation : array, shape (4,)
        Unit quaternion ``(x, y, z, w)``.
    seed : int
        Seed of the bends and durations.
    gap : float
        Time without samples between reaches, s (longer than the trainer's ``split_gap``).
    timestep : float
        Physics step, s.
    sample_every : int
        See :func:`scripted_reach`.
    goal_joints : array, shape (7,), optional
        Teach in joint space instead (:func:`scripted_joint_reach`) to this posture, each reach
        bent by a seeded random via posture (the goal pose is then unused).

    Returns
    -------
    ArmRecording
        All reaches; stamps start at 0.
    """
    rng = np.random.default_rng(seed)
    start_positions = np.atleast_2d(np.asarray(starts, dtype=float))
    arm = SimulatedArm(check_joint_positions(start_positions[0], 'start 0'), timestep=timestep)
    parts = []
    time = 0.0
    for index, start in enumerate(start_positions):
        arm.reset(check_joint_positions(start, f'start {index}'))
        duration = float(rng.uniform(2.2, 3.0))
        if goal_joints is not None:
            joint_bulge = rng.uniform(-0.15, 0.15, arm.dof)
            part = scripted_joint_reach(arm, goal_joints, duration=duration, bulge=joint_bulge,
                                        start_time=time, sample_every=sample_every)
            parts.append(part)
            time = float(part.stamps[-1]) + gap
            continue
        begin, _ = arm.ee_pose()
        line = np.asarray(goal_position, dtype=float) - begin
        side = np.cross(line, [0.0, 0.0, 1.0])
        side /= max(float(np.linalg.norm(side)), 1e-9)
        bulge = side * rng.uniform(-0.12, 0.12) + np.array([0.0, 0.0, rng.uniform(0.05, 0.12)])
        part = scripted_reach(arm, goal_position, goal_orientation,
                              duration=duration, bulge=bulge,
                              start_time=time, sample_every=sample_every)
        parts.append(part)
        time = float(part.stamps[-1]) + gap
    return ArmRecording.concatenate(parts)


__all__ = ['EXAMPLE_GOAL_JOINTS', 'EXAMPLE_GOAL_ORIENTATION', 'EXAMPLE_GOAL_POSITION',
           'EXAMPLE_STARTS', 'ArmRecording', 'minimum_jerk', 'scripted_joint_reach',
           'scripted_reach', 'teach_reaches']
