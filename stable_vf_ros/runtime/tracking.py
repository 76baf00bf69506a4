"""The robot's state as the model sees it: poses or joint states in, the goal and Omega moved.

:class:`TrackedState` holds the latest pose (valid or not) and the last safe one, the model's
axes inside the pose (a subset of x, y, z, then ``rx, ry, rz`` for a pose-space model, or the
joints by name), the attractor and Omega as a goal message moved them, and the targets of the
axes outside the model. It judges inputs (finite, unit quaternion, inside Omega, the joints
present) and says why it refused one; what to do about it (a stop) is the state machine's
business (:mod:`~stable_vf_ros.runtime.state_machine`). No ROS here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.workspace import Workspace
from stable_vf_ros.runtime.config import GeneratorConfigError
from stable_vf_ros.runtime.limits import finite

FloatArray = NDArray[np.float64]

AXIS_INDEX = {'x': 0, 'y': 1, 'z': 2}


class PoseVerdict(StrEnum):
    """What the generator did with a pose or joint state."""

    ACCEPTED = 'accepted'
    WRONG_FRAME = 'wrong_frame'
    INVALID = 'invalid'
    OUTSIDE_OMEGA = 'outside_omega'


@dataclass(frozen=True)
class PathSnapshot:
    """State the planned path starts from (see :meth:`TrackedState.path_snapshot`).

    Attributes
    ----------
    position : array, shape (3,)
        Latest pose position.
    offset : array, shape (n_dims,)
        Goal offset ``goal_now - model.goal``.
    off_target : array, shape (3 - n_dims,)
        Targets of the axes outside the model.
    """

    position: FloatArray
    offset: FloatArray
    off_target: FloatArray


def model_axis_indices(axes: tuple[str, ...] | list[str]) -> tuple[int, ...]:
    """Return the pose-position indices of the model axes.

    Parameters
    ----------
    axes : sequence of str
        Model axis names, each one of ``'x'``, ``'y'``, ``'z'``, without repeats.

    Returns
    -------
    tuple of int
        Indices into a position array of shape (3,).
    """
    names = tuple(axes)
    if not names or len(set(names)) != len(names) or any(a not in AXIS_INDEX for a in names):
        raise GeneratorConfigError(
            f'the generator drives position models: model axes must be distinct names from '
            f'x, y, z, got {names!r}')
    return tuple(AXIS_INDEX[a] for a in names)


def _joint_limits(model: Any, n_dims: int) -> tuple[FloatArray, FloatArray] | None:
    """Return the joint limits the trainer stored in the model's report, or None."""
    stored = (getattr(model, 'report', None) or {}).get('joint_limits')
    if stored is None:
        return None
    try:
        lower = np.asarray(stored['lower'], dtype=float)
        upper = np.asarray(stored['upper'], dtype=float)
    except (KeyError, TypeError, ValueError):
        lower = upper = np.zeros(0)
    if lower.shape != (n_dims,) or upper.shape != (n_dims,) or not np.all(lower < upper):
        raise GeneratorConfigError(f'model report joint_limits {stored!r} are not {n_dims} '
                                   'lower < upper pairs')
    return lower, upper


class TrackedState:
    """The latest pose, the last safe pose, the goal and Omega (see the module docstring).

    Parameters
    ----------
    model : VectorFieldModel
        The learned model (axes, goal, workspace, space, goal orientation, report).
    joint_space : bool
        Whether the model's axes are joints.

    Raises
    ------
    GeneratorConfigError
        Axes, goal or workspace the generator cannot drive.
    """

    def __init__(self, model: Any, *, joint_space: bool) -> None:
        self.joint_space = joint_space
        #: Whether the model learned the orientation (state (p, r)).
        self.pose_space = getattr(model, 'space', 'task') == 'pose'
        #: The model's joints in its order (joint space), else ().
        self.joint_names: tuple[str, ...] = tuple(model.axes) if joint_space else ()
        self._joint_columns: dict[tuple[str, ...], list[int] | list[str]] = {}
        if joint_space:
            self.model_idx = np.arange(len(self.joint_names))
            self.off_idx = np.zeros(0, dtype=int)
        else:
            position_axes = tuple(model.axes)[:-3] if self.pose_space else tuple(model.axes)
            self.model_idx = np.array(model_axis_indices(position_axes), dtype=int)
            self.off_idx = np.array(
                [i for i in range(3) if i not in set(self.model_idx.tolist())], dtype=int)
        #: Pose-position indices of the model's position axes.
        self.pos_idx = self.model_idx.copy()
        if self.pose_space:
            if tuple(model.axes)[-3:] != ('rx', 'ry', 'rz'):
                raise GeneratorConfigError(f'a pose-space model ends with the axes rx, ry, rz; '
                                           f'got {list(model.axes)}')
            if getattr(model, 'goal_orientation', None) is None:
                raise GeneratorConfigError('a pose-space model needs a goal orientation')
            # The state holds the pose position then r: model axes index into it.
            self.model_idx = np.concatenate([self.pos_idx, [3, 4, 5]])
        state_dims = self.model_idx.size if joint_space else 6 if self.pose_space else 3
        self.model_goal = np.asarray(model.goal, dtype=float).copy()
        n_dims = self.model_idx.size
        try:
            self.omega0 = Workspace(model.workspace_low, model.workspace_high)
        except ValueError as error:
            raise GeneratorConfigError(f'model workspace: {error}') from None
        if self.model_goal.shape != (n_dims,) or self.omega0.n_dims != n_dims:
            raise GeneratorConfigError(
                f'model goal/workspace shapes {self.model_goal.shape}/{self.omega0.low.shape} '
                f'do not match its {n_dims} axes')
        self.joint_limits = _joint_limits(model, n_dims) if joint_space else None
        self.offset = np.zeros(n_dims)
        self.goal_moved = False
        self._set_workspace(self.omega0)
        self.goal = self.model_goal.copy()
        self.off_goal: FloatArray | None = None
        goal_q = getattr(model, 'goal_orientation', None)
        self.goal_q: FloatArray | None = quat.normalized(goal_q) if goal_q is not None else None

        # Latest pose in the expected frame (valid or not) and the last one that was safe.
        self.pose_time = -math.inf
        self.pose_valid = False
        self.position = np.zeros(state_dims)
        self.orientation = quat.IDENTITY_QUATERNION.copy()
        self.have_pose = False
        self.safe_position = np.zeros(state_dims)
        self.safe_orientation = quat.IDENTITY_QUATERNION.copy()
        self.have_safe_pose = False
        #: Source stamp (s) of the last accepted pose, None when unknown.
        self.accepted_stamp: float | None = None
        #: Bumped by every new pose or goal: the command is a function of them only.
        self.serial = 0
        self.refresh_axis_tables()

    # ----------------------------------------------------------------------------- inputs
    def take_pose(self, position: Iterable[float], orientation: Iterable[float], now: float, *,
                  orientation_free: bool, stamp: float | None = None
                  ) -> tuple[PoseVerdict, str]:
        """Take a pose in the expected frame; return the verdict and, if refused, why.

        Parameters
        ----------
        position : array, shape (3,)
        orientation : array, shape (4,)
            Quaternion x, y, z, w; all zeros reads as the identity when ``orientation_free``
            (position-only publishers leave it zero).
        now : float
            Arrival time (the pose watchdog counts from it).
        orientation_free : bool
            Whether the orientation is not used (gain 0, not a pose-space model).
        stamp : float, optional
            The message's source stamp, s (kept for the accepted pose).
        """
        self.pose_time = now
        self.have_pose = True
        self.serial += 1
        px, py, pz = (float(value) for value in position)
        qx, qy, qz, qw = (float(value) for value in orientation)
        p = self.position
        p[0], p[1], p[2] = px, py, pz
        if qx == qy == qz == qw == 0.0 and orientation_free:
            qw = 1.0
        unit = quat.normalized_scalar(qx, qy, qz, qw)
        # math.isfinite on the sum: one NaN/inf anywhere makes it non-finite.
        self.pose_valid = unit is not None and math.isfinite(px + py + pz)
        if unit is None or not self.pose_valid:
            return PoseVerdict.INVALID, (
                f'pose position {[px, py, pz]} orientation {[qx, qy, qz, qw]} is not finite '
                'or not a unit quaternion')
        q = self.orientation
        q[0], q[1], q[2], q[3] = unit
        if self.goal_q is None:
            self.goal_q = q.copy()
        if self.off_goal is None:
            self.off_goal = p[self.off_idx].copy()
            self.refresh_axis_tables()
        if self.pose_space:
            p[3:] = quat.relative_rotation(self.goal_q, q)
        if not self.inside_omega(p):
            return PoseVerdict.OUTSIDE_OMEGA, (
                f'state {p[self.model_idx].tolist()} left the workspace '
                f'[{self.low.tolist()}, {self.high.tolist()}]')
        self.safe_position[:] = p
        self.safe_orientation[:] = q
        self.have_safe_pose = True
        self.accepted_stamp = stamp
        return PoseVerdict.ACCEPTED, ''

    def take_joints(self, names: Iterable[str], positions: Iterable[float], now: float, *,
                    stamp: float | None = None) -> tuple[PoseVerdict, str]:
        """Take a joint state (the model's joints by name); return the verdict and why."""
        self.pose_time = now
        self.have_pose = True
        self.serial += 1
        picked = self.pick_joints(tuple(names), list(positions))
        if isinstance(picked, str):
            self.pose_valid = False
            return PoseVerdict.INVALID, picked
        self.position[:] = picked
        self.pose_valid = finite(picked.tolist())
        if not self.pose_valid:
            return PoseVerdict.INVALID, (
                f'joint positions {dict(zip(self.joint_names, picked.tolist(), strict=True))} '
                'are not finite')
        if not self.inside_omega(self.position):
            return PoseVerdict.OUTSIDE_OMEGA, (
                f'joint state {self.position.tolist()} ({list(self.joint_names)}) left the '
                f'workspace [{self.low.tolist()}, {self.high.tolist()}]')
        self.safe_position[:] = self.position
        self.have_safe_pose = True
        self.accepted_stamp = stamp
        return PoseVerdict.ACCEPTED, ''

    def pick_joints(self, names: tuple[str, ...], positions: list[float]) -> FloatArray | str:
        """Return the model's joints out of a joint state, or why they cannot be taken."""
        columns = self._joint_columns.get(names)
        if columns is None:
            missing = [joint for joint in self.joint_names if joint not in names]
            columns = missing or [names.index(joint) for joint in self.joint_names]
            if len(self._joint_columns) < 16:  # name lists repeat: remember a few
                self._joint_columns[names] = columns
        if columns and isinstance(columns[0], str):
            return (f'joint state lacks the model joints {columns} (it names {list(names)}; '
                    f'the model needs {list(self.joint_names)})')
        if len(positions) != len(names):
            return (f'joint state has {len(positions)} positions for {len(names)} names '
                    f'{list(names)}')
        return np.array([positions[int(k)] for k in columns], dtype=float)

    def goal_from_pose(self, position: Any, orientation: Any, *,
                       margin: float = 0.0) -> tuple[bool, str]:
        """Move the attractor (and Omega with it) to a goal pose; see :meth:`move_goal`."""
        p = np.asarray(position, dtype=float).reshape(3)
        if not np.isfinite(p).all():
            return False, f'goal refused: position {p.tolist()} is not finite'
        q_new: FloatArray | None = None
        if orientation is not None:
            q = np.asarray(orientation, dtype=float)
            if np.any(q != 0.0):
                if not quat.is_valid_quaternion(q):
                    return False, f'goal refused: orientation {q.tolist()} is not a unit quaternion'
                q_new = quat.normalized(q)
        goal = (np.concatenate([p[self.pos_idx], np.zeros(3)]) if self.pose_space
                else p[self.model_idx])
        return self.move_goal(goal, p[self.off_idx].copy(), q_new, p.tolist(), margin=margin)

    def goal_from_joints(self, names: Iterable[str],
                         positions: Iterable[float]) -> tuple[bool, str]:
        """Move the attractor (and Omega) to goal joint positions; see :meth:`move_goal`."""
        picked = self.pick_joints(tuple(names), list(positions))
        if isinstance(picked, str):
            return False, f'goal refused: {picked}'
        if not np.isfinite(picked).all():
            return False, f'goal refused: joint positions {picked.tolist()} are not finite'
        return self.move_goal(picked, np.zeros(0), None,
                              dict(zip(self.joint_names, picked.tolist(), strict=True)))

    def move_goal(self, goal: FloatArray, off_goal: FloatArray, q_new: FloatArray | None,
                  shown: object, *, margin: float = 0.0) -> tuple[bool, str]:
        """Shift the attractor to ``goal`` (model axes) unless the state would leave Omega.

        ``margin`` (a fraction of each side of Omega) is how far inside the moved Omega the
        current state must stay (a moving goal's rule).

        Returns
        -------
        (bool, str)
            Whether the goal was taken, and the message to log.
        """
        offset = goal - self.model_goal
        moved = self.omega0.translated(offset)
        if self.joint_limits is not None:
            lower, upper = self.joint_limits
            beyond = np.flatnonzero((moved.low < lower) | (moved.high > upper))
            if beyond.size:
                k = int(beyond[0])
                return False, (f'goal {goal.tolist()} refused: the moved workspace '
                               f'[{moved.low[k]:.6g}, {moved.high[k]:.6g}] of joint '
                               f'{self.joint_names[k]!r} would exceed its limits '
                               f'[{lower[k]:.6g}, {upper[k]:.6g}]')
        state = self.position.copy()
        if self.pose_space and q_new is not None:
            state[3:] = quat.relative_rotation(q_new, self.orientation)
        if self.have_pose and self.pose_valid:
            x = state[self.model_idx]
            inset = margin * (moved.high - moved.low)
            if not (np.all(x >= moved.low + inset) and np.all(x <= moved.high - inset)):
                within = f' with a margin of {margin:g} of its sides' if margin else ''
                return False, (f'goal {goal.tolist()} refused: the current state {x.tolist()} '
                               f'would be outside the moved workspace [{moved.low.tolist()}, '
                               f'{moved.high.tolist()}]{within}')
        self.serial += 1
        self.offset, self.goal = offset, goal
        self.goal_moved = bool(np.any(offset != 0.0))
        self._set_workspace(moved)
        self.off_goal = off_goal
        self.refresh_axis_tables()
        if q_new is not None:
            self.goal_q = q_new
            if self.pose_space:  # r is measured from the new goal orientation
                self.position[3:] = state[3:]
                self.safe_position[3:] = quat.relative_rotation(q_new, self.safe_orientation)
        return True, f'goal moved to {shown}'

    # ----------------------------------------------------------------------------- queries
    def inside_omega(self, position: FloatArray) -> bool:
        """Whether the model axes of a state lie in the (moved) Omega."""
        return self.omega.contains_values([position[i] for i in self._model_index_list])

    def refusal(self, now: float, pose_timeout: float) -> str:
        """Return why the latest pose cannot be run from ('' when it can)."""
        if not self.have_pose:
            return 'no pose received yet'
        if now - self.pose_time > pose_timeout:
            return (f'latest pose is {now - self.pose_time:.3f} s old (pose_timeout '
                    f'{pose_timeout} s)')
        if not self.pose_valid:
            return 'latest pose is not finite'
        if not self.inside_omega(self.position):
            return (f'latest state {self.position[self.model_idx].tolist()} is outside the '
                    f'workspace [{self.low.tolist()}, {self.high.tolist()}]')
        return ''

    def model_state(self) -> FloatArray:
        """Return the model axes of the latest state, shape (n_dims,) (a copy)."""
        return self.position[self.model_idx]

    def path_snapshot(self) -> PathSnapshot | None:
        """Copy the state the planned path starts from (None without a valid pose)."""
        if not (self.have_pose and self.pose_valid):
            return None
        position = self.position.copy()
        off_target = (self.off_goal.copy() if self.off_goal is not None
                      else position[self.off_idx])
        return PathSnapshot(position=position, offset=self.offset.copy(), off_target=off_target)

    def refresh_axis_tables(self) -> None:
        """Plain-float copies of goal, offset and off-axis targets for the per-tick path."""
        self.model_axes = [(int(i), float(g), float(o)) for i, g, o in
                           zip(self.model_idx, self.goal, self.offset, strict=True)]
        off_goal = self.off_goal
        self.off_axes = [] if off_goal is None else [
            (int(i), float(t)) for i, t in zip(self.off_idx, off_goal, strict=True)]

    def _set_workspace(self, omega: Workspace) -> None:
        self.omega = omega
        self.low, self.high = omega.low, omega.high
        self._model_index_list = self.model_idx.tolist()


__all__ = ['AXIS_INDEX', 'PathSnapshot', 'PoseVerdict', 'TrackedState', 'model_axis_indices']
