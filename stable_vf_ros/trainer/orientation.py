"""Learned orientation: demonstrations in pose coordinates (position, rotation vector) (no rclpy).

With ``orientation: learned`` the model's state is ``(p, r)``: the position on the model's
axes and ``r = log(q_goal^-1 q)``, the rotation vector (radians, body frame of the goal) of
the recorded orientation relative to the goal orientation, so the goal pose is ``(p*, 0)``.
One coupled field on this state reproduces motions that tie the orientation to the position
(tilt the cup while approaching), which a position field and a separate orientation field
cannot.

Rules:

* **Choice** (``orientation: auto``): learned when some demonstration sample is turned by
  more than :data:`LEARN_ABOVE_DEG` from the goal orientation, else the goal law.
* **Goal orientation**: the average of the demonstrations' end orientations; their spread
  (largest angle from the average) must stay within ``goal_angle_tolerance`` unless
  ``align_goals``, which measures each demonstration's r from its own end orientation.
* **Signs**: q and -q are one rotation; samples are made sign-continuous before resampling
  (:func:`~stable_vf_ros.core.quaternion.hemisphere_continuous`) and r takes the short way
  (|r| <= pi).
* **Velocities**: dr/dt by the same Savitzky-Golay differentiation as the positions.
* **Omega** for r: the data's box plus ``workspace_margin`` (of the r box's largest side), or
  the last three values of ``workspace_low/high``; every corner must lie inside the ball
  ``|r| < pi`` where log is one-to-one (an error names the demonstration otherwise).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.workspace import Workspace
from stable_vf_ros.trainer.demonstrations import (
    Demonstration,
    DemonstrationError,
    DifferentiationOptions,
    GoalEstimate,
    average_quaternion,
    savgol_velocity,
)
from stable_vf_ros.trainer.omega import OmegaChoice, choose_omega

#: ``orientation: auto`` learns the orientation when it turns by more than this (degrees).
LEARN_ABOVE_DEG = 5.0
#: Names of the rotation-vector axes of a pose-space model.
ROTATION_AXES = ('rx', 'ry', 'rz')
#: Largest |r| a corner of Omega may have (log is one-to-one below pi; a small safety band).
BALL_RADIUS = math.pi * 0.999


@dataclass(frozen=True)
class OrientationChoice:
    """What the trainer does with the recorded orientations.

    Attributes
    ----------
    mode : str
        ``'learned'`` or ``'goal_law'``.
    reason : str
        Why (one log line).
    largest_angle_deg : float
        Largest angle of a demonstration sample from the goal orientation (nan without data).
    """

    mode: str
    reason: str
    largest_angle_deg: float


def angles_from(goal: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
    """Return the rotation angles (rad, in [0, pi]) of quaternions relative to ``goal``.

    Parameters
    ----------
    goal : ndarray, shape (4,)
    quaternions : ndarray, shape (n, 4)

    Returns
    -------
    ndarray, shape (n,)
    """
    dots = np.abs(quat.normalized(quaternions) @ quat.normalized(goal))
    return 2.0 * np.arccos(np.clip(dots, 0.0, 1.0))


def choose_orientation(mode: str, demonstrations: Sequence[Demonstration],
                       goal_orientation: np.ndarray | None) -> OrientationChoice:
    """Apply the ``orientation`` parameter (``auto``, ``learned`` or ``goal_law``).

    Raises
    ------
    DemonstrationError
        ``learned`` without recorded orientations.
    """
    recorded = [demo.orientations for demo in demonstrations if demo.orientations is not None]
    if goal_orientation is None or len(recorded) != len(demonstrations):
        if mode == 'learned':
            raise DemonstrationError(
                'orientation:=learned needs recorded orientations in every demonstration; '
                'these recordings have none usable (zero or non-finite quaternions)')
        return OrientationChoice('goal_law', 'no usable orientations recorded', math.nan)
    largest = math.degrees(max(float(angles_from(goal_orientation, q).max()) for q in recorded))
    if mode == 'learned':
        return OrientationChoice('learned', 'orientation:=learned', largest)
    if mode == 'goal_law':
        return OrientationChoice('goal_law', 'orientation:=goal_law', largest)
    if largest > LEARN_ABOVE_DEG:
        return OrientationChoice('learned', (
            f'orientation:=auto: the demonstrations turn by up to {largest:.1f} deg from the '
            f'goal orientation (> {LEARN_ABOVE_DEG:g} deg)'), largest)
    return OrientationChoice('goal_law', (
        f'orientation:=auto: the demonstrations turn by at most {largest:.1f} deg from the '
        f'goal orientation (<= {LEARN_ABOVE_DEG:g} deg); the generator\'s goal law applies'),
        largest)


def goal_orientation_checked(demonstrations: Sequence[Demonstration], tolerance_deg: float,
                             align: bool) -> np.ndarray:
    """Average the end orientations and check their spread.

    Parameters
    ----------
    demonstrations : sequence of Demonstration
        Each with ``end_orientation``.
    tolerance_deg : float
        Largest allowed angle (degrees) of an end orientation from the average.
    align : bool
        Skip the check (each demonstration is then measured from its own end orientation).

    Returns
    -------
    ndarray, shape (4,)
        The goal orientation (canonical unit quaternion).
    """
    ends = np.stack([demo.end_orientation for demo in demonstrations
                     if demo.end_orientation is not None])
    goal = average_quaternion(ends)
    spread = np.degrees(angles_from(goal, ends))
    if not align and float(spread.max()) > tolerance_deg:
        listing = '; '.join(f'#{i} {demo.source} at {demo.start_time:.2f} s ends '
                            f'{angle:.2f} deg away' for i, (demo, angle)
                            in enumerate(zip(demonstrations, spread, strict=True)))
        raise DemonstrationError(
            f'the demonstrations end in different orientations: spread {spread.max():.3g} deg > '
            f'goal_angle_tolerance {tolerance_deg:g} deg (worst #{int(np.argmax(spread))}); '
            f'{listing}. Set align_goals:=true to measure each one from its own end '
            'orientation, or raise goal_angle_tolerance')
    return goal


def rotation_profile(goal_orientation: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """Return ``r = log(q_goal^-1 q)`` for each sample (short way, |r| <= pi).

    Parameters
    ----------
    goal_orientation : ndarray, shape (4,)
    orientations : ndarray, shape (n, 4)

    Returns
    -------
    ndarray, shape (n, 3)
    """
    return quat.relative_rotation(goal_orientation, np.reshape(orientations, (-1, 4)))


def pose_demonstrations(goal: GoalEstimate, goal_orientation: np.ndarray,
                        differentiation: DifferentiationOptions) -> GoalEstimate:
    """Return the goal estimate with every demonstration in pose coordinates ``(p, r)``.

    Parameters
    ----------
    goal : GoalEstimate
        Position goal and demonstrations (with orientations on their grids).
    goal_orientation : ndarray, shape (4,)
        Where r = 0.
    differentiation : DifferentiationOptions
        The positions' Savitzky-Golay settings, for dr/dt.

    Returns
    -------
    GoalEstimate
        Goal ``(p*, 0, 0, 0)``, end points with their r, demonstrations of 3 more columns.
    """
    demos, ends = [], []
    for number, demo in enumerate(goal.demonstrations):
        assert demo.orientations is not None  # checked by choose_orientation
        reference = (demo.end_orientation if goal.aligned and demo.end_orientation is not None
                     else goal_orientation)
        r = rotation_profile(reference, demo.orientations)
        jumps = np.linalg.norm(np.diff(r, axis=0), axis=1)
        if jumps.size and float(jumps.max()) > 0.5 * math.pi:
            k = int(np.argmax(jumps))
            raise DemonstrationError(
                f'demonstration #{number} ({demo.source}) turns through the far side of the goal '
                f'orientation (|r| reaches pi) at {demo.start_time + k * demo.dt:.3f} s: the '
                'rotation vector jumps there; a learned orientation needs every sample less '
                'than 180 deg from the goal orientation')
        r_end = (np.zeros(3) if goal.aligned
                 else rotation_profile(goal_orientation, demo.end_orientation[None, :])[0]
                 if demo.end_orientation is not None else r[-1])
        demos.append(replace(
            demo, positions=np.hstack([demo.positions, r]),
            velocities=np.hstack([demo.velocities, savgol_velocity(r, demo.dt, differentiation)]),
            end_point=np.concatenate([demo.end_point, r_end])))
        ends.append(np.concatenate([goal.end_points[number], r_end]))
    return replace(goal, goal=np.concatenate([goal.goal, np.zeros(3)]),
                   end_points=np.stack(ends), demonstrations=tuple(demos))


def pose_omega(demonstrations: Sequence[Demonstration], goal: np.ndarray,
               axes: tuple[str, ...], *, margin: float, workspace_low: Sequence[float] = (),
               workspace_high: Sequence[float] = ()) -> OmegaChoice:
    """Omega of a pose-space model: position box and r box, the r box inside ``|r| < pi``.

    Without ``workspace_low/high`` the position part and the r part get their margins
    separately (metres and radians do not share a scale).

    Parameters
    ----------
    demonstrations : sequence of Demonstration
        In pose coordinates.
    goal : ndarray, shape (n_dims,)
        ``(p*, 0, 0, 0)``.
    axes : tuple of str
        Position axes then ``rx, ry, rz``.
    margin : float
        ``workspace_margin``.
    workspace_low, workspace_high : sequence of float
        Explicit Omega, one value per axis (empty: from the data).

    Returns
    -------
    OmegaChoice
    """
    if workspace_low or workspace_high:
        choice = choose_omega(demonstrations, goal, axes, margin=margin,
                              workspace_low=workspace_low, workspace_high=workspace_high)
    else:
        n_pos = len(axes) - 3
        parts = [choose_omega([replace(demo, positions=demo.positions[:, columns])
                               for demo in demonstrations], goal[columns], axes[columns],
                              margin=margin).workspace
                 for columns in (slice(0, n_pos), slice(n_pos, None))]
        choice = OmegaChoice(Workspace(np.concatenate([part.low for part in parts]),
                                       np.concatenate([part.high for part in parts])), 'data')
    corner = np.maximum(np.abs(choice.workspace.low[-3:]), np.abs(choice.workspace.high[-3:]))
    if float(np.linalg.norm(corner)) >= BALL_RADIUS:
        # Name the demonstration that reaches furthest on the axis that matters most.
        axis = int(np.argmax(corner))
        reach = [float(np.abs(demo.positions[:, len(axes) - 3 + axis]).max())
                 for demo in demonstrations]
        worst = int(np.argmax(reach))
        low, high = (np.round(side[-3:], 3).tolist()
                     for side in (choice.workspace.low, choice.workspace.high))
        raise DemonstrationError(
            f'Omega for the orientation (from {choice.source}) [{low}, {high}] rad has a '
            f'corner at |r| = '
            f'{np.linalg.norm(corner):.3f} rad >= pi: the rotation vector is one-to-one only '
            f'inside the ball |r| < pi. Demonstration #{worst} '
            f'({demonstrations[worst].source}) reaches |{axes[len(axes) - 3 + axis]}| = '
            f'{reach[worst]:.3f} rad. Demonstrate smaller turns from the goal orientation, '
            'lower workspace_margin or set workspace_low/high; or orientation:=goal_law')
    return choice


__all__ = ['LEARN_ABOVE_DEG', 'ROTATION_AXES', 'OrientationChoice', 'angles_from',
           'choose_orientation', 'goal_orientation_checked', 'pose_demonstrations',
           'pose_omega', 'rotation_profile']
