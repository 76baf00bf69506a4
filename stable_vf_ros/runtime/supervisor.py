"""The generator's state machine, command law and watchdogs, without ROS.

:class:`GeneratorLogic` turns poses into commands from a learned stable vector field. It works
on any object with the model interface of :func:`stable_vf_ros.fit` (``velocity_at``, ``goal``,
``workspace_low``/``workspace_high``, ``axes``, ``frame_id``, ``goal_orientation``,
``certified``) and takes its time from an injectable clock, so that every rule below is tested
without DDS. The ROS node (:mod:`stable_vf_ros.ros.generator_node`) is a thin adapter around it.

States
------
``waiting``
    No usable pose yet (after start or after ``enable``): nothing is published.
``running``
    A fresh, valid pose inside the workspace Omega: one command per :meth:`GeneratorLogic.tick`.
    Its diagnostic status is ``reached`` while the model-axis state is within ``goal_tolerance``
    of the goal; the field part of the command is then zero, the node keeps running.
``stopped``
    One zero twist (twist mode) or the last safe pose (pose mode) on the next tick, then silence
    until :meth:`GeneratorLogic.reset`. Reasons: :class:`StopReason`.

Command law
-----------
Model axes (``model.axes``, a subset of x, y, z in that order of the pose position) follow the
field: ``v = speed_scale * f(x - offset)`` where ``offset = goal_now - model.goal`` (a ``goal``
message moves the attractor and Omega with it). The other position axes follow the stable
first-order law ``v = -off_axis_gain * (p - p_goal)`` towards the goal message's value, or the
first pose's value until a goal arrives. The linear velocity is clipped to
``max_linear_speed`` by norm (direction kept). Orientation converges to the goal orientation
(``model.goal_orientation``, a goal message's orientation, else the first pose's) with
``omega = -orientation_gain * log(q q_goal^-1)`` (world frame), clipped to
``max_angular_speed``; ``orientation_gain = 0`` leaves the orientation alone. In pose mode the
target is the state after ``lookahead`` seconds of these laws: the position by ``substeps`` RK4
steps of the clipped field (kept inside Omega), the other axes and the orientation by the
closed-form solution of their first-order laws.

Joint space
-----------
A model whose ``space`` is ``'joint'`` (its axes are joint names) runs with the outputs
``joint_velocity`` and ``joint_trajectory`` only (and those need such a model). The state is
the model's joints, taken by name from each joint state (:meth:`GeneratorLogic.on_joints`);
a joint state that lacks a model joint or holds NaN stops with ``invalid_pose``, one outside
Omega with ``omega_exit``, none for ``pose_timeout`` with ``stale_pose``, as poses do. The
command is ``v = speed_scale * f(q - offset)`` clipped to ``max_joint_speed`` by norm
(``joint_velocity``), or the state one period (``1 / rate_hz``) ahead by one RK4 step of that
velocity, kept inside Omega, with the velocity there (``joint_trajectory``). Within
``goal_tolerance`` of the goal the velocity is zero. The stop command is zero velocities, or
the last safe joint positions with zero velocities. :meth:`GeneratorLogic.on_joint_goal`
moves the attractor and Omega as a goal pose does, and refuses a goal that would move Omega
beyond the joint limits the trainer stored (``model.report['joint_limits']``).

Pose space (learned orientation)
--------------------------------
A model whose ``space`` is ``'pose'`` has the position axes then ``rx, ry, rz``: the state is
``(p, r)`` with ``r = log(q_goal^-1 q)`` of each pose (``q_goal``: the model's goal
orientation, or a goal message's). Omega is the 6-D box: the orientation leaving its box
stops with ``omega_exit`` as the position does. Twist: linear = the position part of
``speed_scale * f``, angular = ``R(q) J_r(r) r_dot`` (world frame, ``J_r`` the SO(3) right
Jacobian), both scaled by one common factor so that neither exceeds its limit (a positive
scalar keeps the field's direction, hence its stability). Pose: RK4 of that field over the
look-ahead, ``q = q_goal exp(r)``. ``orientation_gain`` is unused. A goal message moves the
position part of the attractor and Omega and replaces ``q_goal`` (r is measured from it).

Hard caps and faults
--------------------
After every limit above, no command exceeds the hard cap that no parameter lifts:
``HARD_SPEED_FACTOR`` (10) times the model's fastest demonstrated speed
(``model.demonstrated_speed``, in its own units: m, mm or rad) for the velocity of the model's
space (task-space linear velocity, joint velocities, the 6-D vector of a pose-space model),
and ``HARD_ANGULAR_SPEED`` (one turn per second) for the angular velocity of the orientation
law. A limit parameter of ``0`` means "no limit of this kind"; the cap holds all the same.
Norms are ``math.hypot`` (no overflow for finite values), so nothing on the command path
raises on huge numbers; a non-finite command stops with ``invalid_command``, and any exception
in :meth:`GeneratorLogic.tick` latches the ``fault`` stop and returns the stop command.
:meth:`GeneratorLogic.reset` runs a dry tick first and refuses while it would fail again.

The command depends on the latest pose and goal only, so it is computed once per new pose or
goal (in the first tick after it) and re-published unchanged by the ticks in between.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.integrate import rollout, step
from stable_vf_ros.core.settings import specs
from stable_vf_ros.core.workspace import Workspace
from stable_vf_ros.runtime.config import (
    HARD_ANGULAR_SPEED,
    HARD_SPEED_FACTOR,
    JOINT_OUTPUTS,
    GeneratorConfig,
    GeneratorConfigError,
)

FloatArray = NDArray[np.float64]

AXIS_INDEX = {'x': 0, 'y': 1, 'z': 2}


class VectorFieldModel(Protocol):
    """What the generator needs from a learned model (see :func:`stable_vf_ros.fit`)."""

    @property
    def goal(self) -> FloatArray:
        """Attractor x*, shape (n_dims,)."""
        ...

    @property
    def workspace_low(self) -> FloatArray:
        """Lower corner of Omega, shape (n_dims,)."""
        ...

    @property
    def workspace_high(self) -> FloatArray:
        """Upper corner of Omega, shape (n_dims,)."""
        ...

    @property
    def axes(self) -> tuple[str, ...]:
        """Pose axis of each model dimension."""
        ...

    @property
    def frame_id(self) -> str:
        """Frame of the model's positions."""
        ...

    @property
    def goal_orientation(self) -> FloatArray | None:
        """Quaternion to hold at the goal, or None."""
        ...

    @property
    def certified(self) -> bool:
        """Whether the executed field is proven stable."""
        ...

    @property
    def demonstrated_speed(self) -> float:
        """Fastest demonstrated speed, model units/s (the base of the hard speed cap)."""
        ...

    def velocity(self, x: FloatArray) -> FloatArray:
        """Return the field at points of shape (n, n_dims)."""
        ...

    def certificate_statement(self) -> str:
        """Return one line on the stability guarantee."""
        ...

    def velocity_at(self, point: FloatArray) -> FloatArray:
        """Return the field at one point, shape (n_dims,) -> (n_dims,)."""
        ...


class GeneratorState(StrEnum):
    """Top-level state of the generator."""

    WAITING = 'waiting'
    RUNNING = 'running'
    STOPPED = 'stopped'


class StopReason(StrEnum):
    """Why the generator stopped."""

    OMEGA_EXIT = 'omega_exit'
    WATCHDOG = 'watchdog'
    STALE_POSE = 'stale_pose'
    INVALID_POSE = 'invalid_pose'
    DISABLED = 'disabled'
    SHUTDOWN = 'shutdown'
    FAULT = 'fault'
    INVALID_COMMAND = 'invalid_command'


class PoseVerdict(StrEnum):
    """What :meth:`GeneratorLogic.on_pose` did with a pose."""

    ACCEPTED = 'accepted'
    WRONG_FRAME = 'wrong_frame'
    INVALID = 'invalid'
    OUTSIDE_OMEGA = 'outside_omega'


@dataclass
class Command:
    """One command; twist fields in twist mode, pose fields in pose mode.

    Attributes
    ----------
    kind : str
        ``'twist'`` or ``'pose'``.
    linear : array, shape (3,)
        Linear velocity (twist mode).
    angular : array, shape (3,)
        Angular velocity, rad/s, world frame (twist mode).
    position : array, shape (3,)
        Target position (pose mode).
    orientation : array, shape (4,)
        Target orientation ``(x, y, z, w)`` (pose mode).
    joint_positions : array, shape (n_joints,)
        Target joint positions one period ahead (``joint_trajectory``), in the model's order.
    joint_velocities : array, shape (n_joints,)
        Joint velocities (``joint_velocity``, ``joint_trajectory``), in the model's order.
    is_stop : bool
        True for the single command published when stopping.
    """

    kind: str
    linear: FloatArray = field(default_factory=lambda: np.zeros(3))
    angular: FloatArray = field(default_factory=lambda: np.zeros(3))
    position: FloatArray = field(default_factory=lambda: np.zeros(3))
    orientation: FloatArray = field(default_factory=lambda: quat.IDENTITY_QUATERNION.copy())
    joint_positions: FloatArray = field(default_factory=lambda: np.zeros(0))
    joint_velocities: FloatArray = field(default_factory=lambda: np.zeros(0))
    is_stop: bool = False


@dataclass(frozen=True)
class Event:
    """Something the adapter must act on: log it, and publish ``omega_exit`` when set.

    Attributes
    ----------
    level : str
        ``'info'``, ``'warn'`` or ``'error'``.
    message : str
        Human-readable text (one line).
    omega_exit : bool or None
        Value to publish on ``omega_exit`` (None: publish nothing).
    """

    level: str
    message: str
    omega_exit: bool | None = None


@dataclass(frozen=True)
class PathSnapshot:
    """State the planned path starts from (see :meth:`GeneratorLogic.path_snapshot`).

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


def _joint_space(model: VectorFieldModel, config: GeneratorConfig) -> bool:
    """Return whether the model runs in joint space; refuse model/output/joints mismatches."""
    joint_model = getattr(model, 'space', 'task') == 'joint'
    if joint_model and config.output not in JOINT_OUTPUTS:
        raise GeneratorConfigError(
            f'the model is a joint-space model (joints {list(model.axes)}): set output to one '
            f'of {", ".join(JOINT_OUTPUTS)}, not {config.output!r}')
    if not joint_model and config.output in JOINT_OUTPUTS:
        raise GeneratorConfigError(
            f'output {config.output!r} needs a joint-space model (trainer space:=joint); this '
            f'model is in task space (axes {list(model.axes)})')
    if joint_model and config.joints and tuple(config.joints) != tuple(model.axes):
        raise GeneratorConfigError(
            f'parameter joints {list(config.joints)} does not match the model joints '
            f'{list(model.axes)} (names and order must agree)')
    return joint_model


def _joint_limits(model: VectorFieldModel, n_dims: int) -> tuple[FloatArray, FloatArray] | None:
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


def norm(values: Iterable[float]) -> float:
    """Euclidean norm that never raises: inf only when the norm itself overflows, nan for nan.

    ``math.hypot`` scales internally, so finite huge components give their finite norm;
    ``math.fsum`` or ``sqrt(v @ v)`` would raise or overflow instead.
    """
    return math.hypot(*values)


def limit_factor(speed: float, limit: float) -> float:
    """Return the factor (<= 1) that brings ``speed`` down to ``limit`` (1 when within it).

    An infinite speed gives 0, and ``0 * inf`` is nan: the finite check of the command then
    stops, as it does for a nan speed (every comparison with nan is false, so factor 1).
    """
    return limit / speed if speed > limit else 1.0


def failure_text(stage: str, error: BaseException) -> str:
    """One line on an exception: the stage, its type and text, where it was raised."""
    trace = error.__traceback__
    where = ''
    while trace is not None:
        frame = trace.tb_frame
        where = f' (in {frame.f_code.co_name}, {frame.f_code.co_filename}:{trace.tb_lineno})'
        trace = trace.tb_next
    return f'{stage} failed: {type(error).__name__}: {error}{where}'


def finite(values: list[float]) -> bool:
    """Whether every value is finite: their plain-float sum is (overflow gives inf, no error)."""
    return math.isfinite(sum(values))


class GeneratorLogic:
    """State machine, command law and watchdogs of the generator (see the module docstring).

    Parameters
    ----------
    model : VectorFieldModel
        The learned field.
    config : GeneratorConfig
        Settings.
    clock : callable returning float, optional
        Monotonic time in seconds (default :func:`time.monotonic`); tests inject their own.

    Raises
    ------
    GeneratorConfigError
        Uncertified model without ``allow_uncertified``, frame mismatch, or a model the
        generator cannot drive.
    """

    def __init__(self, model: VectorFieldModel, config: GeneratorConfig,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.model = model
        self.config = config
        self._clock = clock
        # Checked once: verifying a certificate hashes the field, no work for the 1 Hz path.
        self.certified = bool(model.certified)
        if not self.certified and not config.allow_uncertified:
            raise GeneratorConfigError(
                'the model has no stability certificate: refusing to run it (set '
                'allow_uncertified:=true to run it anyway, without the stability guarantee)')
        self.frame_id = self._resolve_frame(str(model.frame_id or ''), config.frame_id)
        self.joint_space = _joint_space(model, config)
        #: Whether the model learned the orientation (state (p, r), see the module docstring).
        self.pose_space = getattr(model, 'space', 'task') == 'pose'
        #: The model's joints in its order (joint space), else ().
        self.joint_names: tuple[str, ...] = tuple(model.axes) if self.joint_space else ()
        self._joint_columns: dict[tuple[str, ...], list[int] | list[str]] = {}
        if self.joint_space:
            self._model_idx = np.arange(len(self.joint_names))
            self._off_idx = np.zeros(0, dtype=int)
        else:
            position_axes = tuple(model.axes)[:-3] if self.pose_space else tuple(model.axes)
            self._model_idx = np.array(model_axis_indices(position_axes), dtype=int)
            self._off_idx = np.array(
                [i for i in range(3) if i not in set(self._model_idx.tolist())], dtype=int)
        #: Pose-position indices of the model's position axes.
        self._pos_idx = self._model_idx.copy()
        if self.pose_space:
            if tuple(model.axes)[-3:] != ('rx', 'ry', 'rz'):
                raise GeneratorConfigError(f'a pose-space model ends with the axes rx, ry, rz; '
                                           f'got {list(model.axes)}')
            if getattr(model, 'goal_orientation', None) is None:
                raise GeneratorConfigError('a pose-space model needs a goal orientation')
            # The state holds the pose position then r: model axes index into it.
            self._model_idx = np.concatenate([self._pos_idx, [3, 4, 5]])
        state_dims = self._model_idx.size if self.joint_space else 6 if self.pose_space else 3
        self._model_goal = np.asarray(model.goal, dtype=float).copy()
        n_dims = self._model_idx.size
        try:
            self._omega0 = Workspace(model.workspace_low, model.workspace_high)
        except ValueError as error:
            raise GeneratorConfigError(f'model workspace: {error}') from None
        if self._model_goal.shape != (n_dims,) or self._omega0.n_dims != n_dims:
            raise GeneratorConfigError(
                f'model goal/workspace shapes {self._model_goal.shape}/{self._omega0.low.shape} '
                f'do not match its {n_dims} axes')
        self._limits = _joint_limits(model, n_dims) if self.joint_space else None
        demonstrated = float(getattr(model, 'demonstrated_speed', math.nan))
        if not (math.isfinite(demonstrated) and demonstrated > 0.0):
            raise GeneratorConfigError(f'model demonstrated_speed {demonstrated!r} is not a '
                                       'positive number: the hard speed cap needs it')
        #: The cap no parameter lifts (model units/s), applied after every other limit.
        self.hard_speed = HARD_SPEED_FACTOR * demonstrated
        self._offset = np.zeros(n_dims)
        self._goal_moved = False
        self._set_workspace(self._omega0)
        self._goal = self._model_goal.copy()
        self._off_goal: FloatArray | None = None
        goal_q = getattr(model, 'goal_orientation', None)
        self._goal_q: FloatArray | None = (
            quat.normalized(goal_q) if goal_q is not None else None)

        self.state = GeneratorState.WAITING
        self.stop_reason: StopReason | None = None
        self.stop_detail = ''
        self.enabled = True
        self.reached = False
        self._stop_command_pending = False
        self._released_at = -math.inf
        self._events: list[Event] = []

        # Latest pose in the expected frame (valid or not) and the last one that was safe.
        self._pose_time = -math.inf
        self._pose_valid = False
        self._position = np.zeros(state_dims)
        self._orientation = quat.IDENTITY_QUATERNION.copy()
        self._have_pose = False
        self._safe_position = np.zeros(state_dims)
        self._safe_orientation = quat.IDENTITY_QUATERNION.copy()
        self._have_safe_pose = False
        self._wrong_frame_count = 0
        self._last_wrong_frame_warning = -math.inf

        self._input_serial = 0  # bumped by every new pose or goal
        self._computed_serial = -1  # input serial the current command was computed from
        self._field_input = np.zeros(n_dims)
        self._refresh_axis_tables()
        self._derive_settings()
        self._command = Command(kind=config.output)
        if self.joint_space:
            self._command.joint_positions = np.zeros(n_dims)
            self._command.joint_velocities = np.zeros(n_dims)
        if self.pose_space:
            self._events.append(Event('info', (
                'pose-space model: the orientation follows the learned field (rx, ry, rz '
                f'relative to the goal orientation); orientation_gain {config.orientation_gain:g} '
                'is unused')))
        if not config.start_enabled:
            self.enabled = False
            self._stop(StopReason.DISABLED, 'start_enabled is false')

    def update_config(self, config: GeneratorConfig) -> None:
        """Use new settings from the next command on (a live parameter change).

        Parameters
        ----------
        config : GeneratorConfig
            Must agree with the current settings in every read-only field (they shape the
            node's topics and timers, and the frame and model checked at start-up).

        Raises
        ------
        GeneratorConfigError
            A read-only setting differs.
        """
        fixed = [spec.name for spec in specs(GeneratorConfig) if spec.read_only
                 and getattr(config, spec.name) != getattr(self.config, spec.name)]
        if fixed:
            raise GeneratorConfigError(f'parameter(s) {", ".join(fixed)} cannot change while '
                                       'the generator runs')
        self.config = config
        self._derive_settings()
        self._computed_serial = -1  # recompute the command with the new settings

    def _derive_settings(self) -> None:
        config = self.config
        self._dt_sub = config.lookahead / config.substeps
        self._goal_tolerance_sq = config.goal_tolerance * config.goal_tolerance
        limit = config.max_joint_speed if self.joint_space else config.max_linear_speed
        # 0 means "no limit of this kind"; the hard caps hold all the same.
        self._user_max_v = limit if limit > 0.0 else math.inf
        self._user_max_w = config.max_angular_speed if config.max_angular_speed > 0 else math.inf
        self._max_v = min(self._user_max_v, self.hard_speed)
        self._max_w = min(self._user_max_w, HARD_ANGULAR_SPEED)
        self._period = 1.0 / config.rate_hz

    # ----------------------------------------------------------------------------- inputs
    def on_pose(self, frame_id: str, position: Iterable[float], orientation: Iterable[float], *,
                received_at: float | None = None) -> PoseVerdict:
        """Take a pose from ``current_pose``.

        A pose in another frame is rejected (a warning at most once per second) and does not
        refresh the pose watchdog; if only such poses arrive, the stale-pose stop follows.
        A NaN/inf pose or a non-unit quaternion stops with ``invalid_pose``; a state outside
        Omega stops with ``omega_exit`` at once (its event asks to publish ``true``).

        Parameters
        ----------
        frame_id : str
            ``header.frame_id`` of the pose.
        position : array, shape (3,)
            Position x, y, z.
        orientation : array, shape (4,)
            Quaternion x, y, z, w.
        received_at : float, optional
            Arrival time in this logic's clock when the pose is handed over later (default:
            now); the pose watchdog counts from it.

        Returns
        -------
        PoseVerdict
            What was done with the pose.
        """
        now = self._clock() if received_at is None else min(received_at, self._clock())
        if self.frame_id and frame_id != self.frame_id:
            self._wrong_frame_count += 1
            if now - self._last_wrong_frame_warning >= 1.0:
                self._last_wrong_frame_warning = now
                self._events.append(Event('warn', (
                    f'rejected pose in frame {frame_id!r}: expected {self.frame_id!r} '
                    f'({self._wrong_frame_count} rejected so far)')))
            return PoseVerdict.WRONG_FRAME
        self._pose_time = now
        self._have_pose = True
        self._input_serial += 1
        px, py, pz = (float(value) for value in position)
        qx, qy, qz, qw = (float(value) for value in orientation)
        p = self._position
        p[0], p[1], p[2] = px, py, pz
        if qx == qy == qz == qw == 0.0 and self.config.orientation_gain == 0.0 \
                and not self.pose_space:
            # Position-only publishers leave the quaternion zero: with orientation free
            # it is not used, so read it as the identity instead of an invalid pose.
            qw = 1.0
        unit = quat.normalized_scalar(qx, qy, qz, qw)
        # math.isfinite on the sum: one NaN/inf anywhere makes it non-finite.
        self._pose_valid = unit is not None and math.isfinite(px + py + pz)
        if unit is None or not self._pose_valid:
            if self.state is not GeneratorState.STOPPED:
                self._stop(StopReason.INVALID_POSE,
                           f'pose position {[px, py, pz]} orientation {[qx, qy, qz, qw]} is '
                           f'not finite or not a unit quaternion')
            return PoseVerdict.INVALID
        q = self._orientation
        q[0], q[1], q[2], q[3] = unit
        if self._goal_q is None:
            self._goal_q = q.copy()
        if self._off_goal is None:
            self._off_goal = p[self._off_idx].copy()
            self._refresh_axis_tables()
        if self.pose_space:
            p[3:] = quat.relative_rotation(self._goal_q, q)
        if not self._inside_omega(p):
            if self.state is not GeneratorState.STOPPED:
                self._stop(StopReason.OMEGA_EXIT, (
                    f'state {p[self._model_idx].tolist()} left the workspace '
                    f'[{self._low.tolist()}, {self._high.tolist()}]'), omega_exit=True)
            return PoseVerdict.OUTSIDE_OMEGA
        self._safe_position[:] = p
        self._safe_orientation[:] = q
        self._have_safe_pose = True
        return PoseVerdict.ACCEPTED

    def on_joints(self, names: Iterable[str], positions: Iterable[float], *,
                  received_at: float | None = None) -> PoseVerdict:
        """Take a joint state from ``joint_states`` (joint space; the watchdogs of poses).

        The model's joints are picked by name (other joints are ignored). A joint state that
        lacks one of them, has fewer positions than names, or a NaN/inf position stops with
        ``invalid_pose``; a state outside Omega stops with ``omega_exit``.

        Parameters
        ----------
        names : sequence of str
            ``name`` of the message.
        positions : sequence of float
            ``position`` of the message, one per name.
        received_at : float, optional
            As in :meth:`on_pose`.

        Returns
        -------
        PoseVerdict
            What was done with the joint state.
        """
        now = self._clock() if received_at is None else min(received_at, self._clock())
        self._pose_time = now
        self._have_pose = True
        self._input_serial += 1
        picked = self._pick_joints(tuple(names), list(positions))
        if isinstance(picked, str):
            self._pose_valid = False
            if self.state is not GeneratorState.STOPPED:
                self._stop(StopReason.INVALID_POSE, picked)
            return PoseVerdict.INVALID
        self._position[:] = picked
        self._pose_valid = finite(picked.tolist())
        if not self._pose_valid:
            if self.state is not GeneratorState.STOPPED:
                self._stop(StopReason.INVALID_POSE, (
                    f'joint positions {dict(zip(self.joint_names, picked.tolist(), strict=True))}'
                    ' are not finite'))
            return PoseVerdict.INVALID
        if not self._inside_omega(self._position):
            if self.state is not GeneratorState.STOPPED:
                self._stop(StopReason.OMEGA_EXIT, (
                    f'joint state {self._position.tolist()} ({list(self.joint_names)}) left '
                    f'the workspace [{self._low.tolist()}, {self._high.tolist()}]'),
                    omega_exit=True)
            return PoseVerdict.OUTSIDE_OMEGA
        self._safe_position[:] = self._position
        self._have_safe_pose = True
        return PoseVerdict.ACCEPTED

    def _pick_joints(self, names: tuple[str, ...], positions: list[float]) -> FloatArray | str:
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

    def on_goal(self, frame_id: str, position: ArrayLike,
                orientation: ArrayLike | None = None) -> tuple[bool, str]:
        """Move the attractor (and Omega with it) to a new goal pose.

        Parameters
        ----------
        frame_id : str
            ``header.frame_id`` of the goal.
        position : array, shape (3,)
            Goal position; the model axes move the attractor, the others set the off-axis goal.
        orientation : array, shape (4,) or None
            Goal orientation; None or an all-zero quaternion keeps the current goal orientation.

        Returns
        -------
        (bool, str)
            Whether the goal was accepted, and why (the adapter logs refusals as warnings).
        """
        if self.frame_id and frame_id != self.frame_id:
            return False, f'goal refused: frame {frame_id!r}, expected {self.frame_id!r}'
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
        goal = (np.concatenate([p[self._pos_idx], np.zeros(3)]) if self.pose_space
                else p[self._model_idx])
        return self._move_goal(goal, p[self._off_idx].copy(), q_new, p.tolist())

    def on_joint_goal(self, names: Iterable[str], positions: Iterable[float]) -> tuple[bool, str]:
        """Move the attractor (and Omega with it) to new goal joint positions (joint space).

        Parameters
        ----------
        names : sequence of str
            ``name`` of the joint state; must contain every model joint.
        positions : sequence of float
            ``position``, one per name.

        Returns
        -------
        (bool, str)
            Whether the goal was accepted, and why.
        """
        picked = self._pick_joints(tuple(names), list(positions))
        if isinstance(picked, str):
            return False, f'goal refused: {picked}'
        if not np.isfinite(picked).all():
            return False, f'goal refused: joint positions {picked.tolist()} are not finite'
        return self._move_goal(picked, np.zeros(0), None, dict(zip(self.joint_names,
                                                                   picked.tolist(),
                                                                   strict=True)))

    def _move_goal(self, goal: FloatArray, off_goal: FloatArray, q_new: FloatArray | None,
                   shown: object) -> tuple[bool, str]:
        """Shift the attractor to ``goal`` (model axes) unless the state would leave Omega."""
        offset = goal - self._model_goal
        moved = self._omega0.translated(offset)
        if self._limits is not None:
            beyond = np.flatnonzero((moved.low < self._limits[0]) | (moved.high > self._limits[1]))
            if beyond.size:
                k = int(beyond[0])
                return False, (f'goal {goal.tolist()} refused: the moved workspace '
                               f'[{moved.low[k]:.6g}, {moved.high[k]:.6g}] of joint '
                               f'{self.joint_names[k]!r} would exceed its limits '
                               f'[{self._limits[0][k]:.6g}, {self._limits[1][k]:.6g}]')
        state = self._position.copy()
        if self.pose_space and q_new is not None:
            state[3:] = quat.relative_rotation(q_new, self._orientation)
        if self._have_pose and self._pose_valid:
            x = state[self._model_idx]
            if not moved.contains(x):
                return False, (f'goal {goal.tolist()} refused: the current state {x.tolist()} '
                               f'would be outside the moved workspace [{moved.low.tolist()}, '
                               f'{moved.high.tolist()}]')
        self._input_serial += 1
        self._offset, self._goal = offset, goal
        self._goal_moved = bool(np.any(offset != 0.0))
        self._set_workspace(moved)
        self._off_goal = off_goal
        self._refresh_axis_tables()
        if q_new is not None:
            self._goal_q = q_new
            if self.pose_space:  # r is measured from the new goal orientation
                self._position[3:] = state[3:]
                self._safe_position[3:] = quat.relative_rotation(q_new, self._safe_orientation)
        return True, f'goal moved to {shown}'

    def on_omega_exit(self, value: bool, sent_at: float | None = None) -> None:
        """Take a message from the ``omega_exit`` topic (anyone's, including our own).

        ``true`` stops a generator that is not stopped yet (reason ``watchdog``), except our
        own ``true`` sent before the last reset/enable: the reset acknowledged it, so its
        late arrival must not stop us again. The node passes ``sent_at`` only for its own
        samples; another node's ``true`` always stops.

        Parameters
        ----------
        value : bool
            The message's data.
        sent_at : float or None
            Send time in this logic's clock, given only for this generator's own samples.
        """
        if not value or self.state is GeneratorState.STOPPED:
            return
        if sent_at is not None and sent_at < self._released_at:
            return
        self._stop(StopReason.WATCHDOG, 'a true arrived on omega_exit')

    def set_enabled(self, enabled: bool) -> tuple[bool, str]:
        """Serve ``~/enable``: false stops (reason ``disabled``); true lifts that stop.

        After ``true`` the generator waits for a fresh pose inside Omega; a stop for another
        reason still needs ``~/reset``.

        Parameters
        ----------
        enabled : bool
            Requested state.

        Returns
        -------
        (bool, str)
            Success and a message for the service response.
        """
        if not enabled:
            self.enabled = False
            if self.state is not GeneratorState.STOPPED:
                self._stop(StopReason.DISABLED, 'disabled through ~/enable')
                return True, 'disabled'
            return True, f'disabled (already stopped: {self._reason_text()})'
        self.enabled = True
        if self.state is GeneratorState.STOPPED and self.stop_reason is StopReason.DISABLED:
            self._release(GeneratorState.WAITING)
            self._events.append(Event('info', 'enabled: waiting for a fresh pose inside Omega'))
            return True, 'enabled'
        if self.state is GeneratorState.STOPPED:
            return True, f'enabled, but still stopped ({self._reason_text()}): call ~/reset'
        return True, 'already enabled'

    def reset(self, check: Callable[[Command], object] | None = None) -> tuple[bool, str]:
        """Serve ``~/reset``: leave the stopped state if the latest pose is fresh and in Omega.

        A dry tick runs first: the command is computed (and handed to ``check``, the node's
        message build) without being published; if it raises or is not finite, the reset is
        refused with the reason, so a fault does not come straight back. On success the event
        asks to publish ``false`` on ``omega_exit``.

        Parameters
        ----------
        check : callable, optional
            Called with the dry command; an exception refuses the reset.

        Returns
        -------
        (bool, str)
            Success and the reason (the service response).
        """
        if self.state is not GeneratorState.STOPPED:
            return True, f'not stopped (state {self.state.value}): nothing to reset'
        if not self.enabled:
            return False, 'disabled: call ~/enable first'
        refusal = self._pose_refusal(self._clock()) or self._dry_tick(check)
        if refusal:
            return False, f'reset refused: {refusal}'
        previous = self._reason_text()
        self._release(GeneratorState.RUNNING)
        self._events.append(Event('info', f'reset: running again (was stopped: {previous})',
                                  omega_exit=False))
        return True, 'running'

    # ----------------------------------------------------------------------------- output
    def stop(self, reason: StopReason, detail: str) -> Command | None:
        """Stop now (shutdown, an internal fault) and return the stop command to publish.

        Parameters
        ----------
        reason : StopReason
            Why.
        detail : str
            For the log.

        Returns
        -------
        Command or None
            One zero twist, or the last safe pose; None when already stopped (the stop
            command went out then) or when pose mode never had a safe pose.
        """
        if self.state is GeneratorState.STOPPED and not self._stop_command_pending:
            return None
        if self.state is not GeneratorState.STOPPED:
            self._stop(reason, detail)
        return self._stop_command()

    def fault(self, detail: str) -> Command | None:
        """Latch the ``fault`` stop (a failure anywhere in a tick) and return the stop command.

        The stop command goes out again when stopped for another reason (whatever failed may
        have kept that stop command from being sent); a fault while the fault stop is latched
        changes nothing (silence, as in every stop). Logged once per fault.

        Parameters
        ----------
        detail : str
            What failed (:func:`failure_text`).

        Returns
        -------
        Command or None
            As :meth:`stop`.
        """
        if self.stop_reason is StopReason.FAULT:
            return None
        self._stop(StopReason.FAULT, detail)
        return self._stop_command()

    def tick(self) -> Command | None:
        """Advance the watchdogs and return the command to publish now, or None for silence.

        Never raises: an exception in the command law latches the ``fault`` stop and returns
        the stop command; a non-finite command stops with ``invalid_command``.

        Returns
        -------
        Command or None
            The command (the same object every tick: copy what you keep), or None.
        """
        try:
            return self._tick()
        except Exception as error:  # every failure ends in the stop command
            return self.fault(failure_text('command computation', error))

    def _tick(self) -> Command | None:
        now = self._clock()
        state = self.state
        if state is GeneratorState.RUNNING:
            if now - self._pose_time > self.config.pose_timeout:
                self._stop(StopReason.STALE_POSE, (
                    f'no pose for {now - self._pose_time:.3f} s '
                    f'(pose_timeout {self.config.pose_timeout} s)'))
                return self._stop_command()
            return self._field_command()
        if state is GeneratorState.WAITING:
            if self._have_pose and not self._pose_refusal(now):
                self.state = GeneratorState.RUNNING
                self._events.append(Event('info', 'running: fresh pose inside Omega'))
                return self._field_command()
            return None
        if self._stop_command_pending:
            self._stop_command_pending = False
            return self._stop_command()
        return None

    def drain_events(self) -> list[Event]:
        """Return and forget the events since the last call (logs, ``omega_exit`` values).

        Returns
        -------
        list of Event
            In the order they happened.
        """
        if not self._events:
            return []
        events, self._events = self._events, []
        return events

    def planned_path(self) -> FloatArray | None:
        """Return the path the field would take from the latest pose (for display).

        Equivalent to ``planned_path_from(self.path_snapshot())``; the node takes the snapshot
        under its lock and integrates outside it, so the command loop never waits for this.

        Returns
        -------
        array, shape (path_points + 1, 3) or None
            Positions, or None when there is no valid pose.
        """
        snapshot = self.path_snapshot()
        return None if snapshot is None else self.planned_path_from(snapshot)

    def path_snapshot(self) -> PathSnapshot | None:
        """Copy the state the planned path starts from (None without a valid pose)."""
        if not (self._have_pose and self._pose_valid):
            return None
        position = self._position.copy()
        off_target = (self._off_goal.copy() if self._off_goal is not None
                      else position[self._off_idx])
        return PathSnapshot(position=position, offset=self._offset.copy(),
                            off_target=off_target)

    def planned_path_from(self, snapshot: PathSnapshot) -> FloatArray:
        """Integrate the planned path from a snapshot (thread-safe: uses ``model.velocity``).

        Uses :func:`stable_vf_ros.rollout` on ``speed_scale * f`` (RK4; speed clipping is not
        applied), with ``path_points`` steps over ``path_horizon`` seconds; the other axes
        follow their first-order law.

        Parameters
        ----------
        snapshot : PathSnapshot
            From :meth:`path_snapshot`.

        Returns
        -------
        array, shape (path_points + 1, 3)
            Positions.
        """
        cfg = self.config
        dt = cfg.path_horizon / cfg.path_points
        x0 = snapshot.position[self._model_idx] - snapshot.offset
        model_path = np.asarray(rollout(self.model, x0, dt * cfg.speed_scale, cfg.path_points),
                                dtype=float) + snapshot.offset
        path = np.empty((cfg.path_points + 1, 3))
        path[:, self._pos_idx] = model_path[:, :self._pos_idx.size]
        if self._off_idx.size:
            start = snapshot.position[self._off_idx]
            decay = np.exp(-cfg.off_axis_gain * dt * np.arange(cfg.path_points + 1))[:, None]
            path[:, self._off_idx] = snapshot.off_target + (start - snapshot.off_target) * decay
        return path

    def status(self) -> str:
        """Return ``waiting``, ``running``, ``reached`` or ``stopped``."""
        if self.state is GeneratorState.RUNNING and self.reached:
            return 'reached'
        return self.state.value

    def diagnostics(self) -> dict[str, str]:
        """Return key/value pairs for the diagnostics message.

        Returns
        -------
        dict of str to str
            State, stop reason, goal, workspace and pose age.
        """
        age = self._clock() - self._pose_time
        return {
            'state': self.status(),
            'stop_reason': self.stop_reason.value if self.stop_reason else '',
            'stop_detail': self.stop_detail,
            'enabled': str(self.enabled).lower(),
            'output': self.config.output,
            'frame_id': self.frame_id,
            'goal': str(self._goal.tolist()),
            'workspace_low': str(self._low.tolist()),
            'workspace_high': str(self._high.tolist()),
            'pose_age_s': f'{age:.3f}' if math.isfinite(age) else 'never',
            'rejected_wrong_frame': str(self._wrong_frame_count),
            'certified': str(self.certified).lower(),
        }

    @property
    def goal(self) -> FloatArray:
        """Current attractor in model axes, shape (n_dims,)."""
        return self._goal.copy()

    @property
    def workspace(self) -> tuple[FloatArray, FloatArray]:
        """Current (moved) workspace Omega as (low, high), each shape (n_dims,)."""
        return self._low.copy(), self._high.copy()

    # ----------------------------------------------------------------------------- internals
    @staticmethod
    def _resolve_frame(model_frame: str, parameter_frame: str) -> str:
        if model_frame and parameter_frame and model_frame != parameter_frame:
            raise GeneratorConfigError(
                f'parameter frame_id {parameter_frame!r} does not match the model frame '
                f'{model_frame!r}')
        return parameter_frame or model_frame

    def _inside_omega(self, position: FloatArray) -> bool:
        return self._omega.contains_values([position[i] for i in self._model_index_list])

    def _set_workspace(self, omega: Workspace) -> None:
        self._omega = omega
        self._low, self._high = omega.low, omega.high
        self._model_index_list = self._model_idx.tolist()

    def _pose_refusal(self, now: float) -> str:
        """Return why the latest pose cannot be run from ('' when it can)."""
        if not self._have_pose:
            return 'no pose received yet'
        if now - self._pose_time > self.config.pose_timeout:
            return f'latest pose is {now - self._pose_time:.3f} s old (pose_timeout ' \
                   f'{self.config.pose_timeout} s)'
        if not self._pose_valid:
            return 'latest pose is not finite'
        if not self._inside_omega(self._position):
            return (f'latest state {self._position[self._model_idx].tolist()} is outside the '
                    f'workspace [{self._low.tolist()}, {self._high.tolist()}]')
        return ''

    def _reason_text(self) -> str:
        reason = self.stop_reason.value if self.stop_reason else 'none'
        return f'{reason}: {self.stop_detail}' if self.stop_detail else reason

    def _stop(self, reason: StopReason, detail: str, *, omega_exit: bool | None = None) -> None:
        self.state = GeneratorState.STOPPED
        self.stop_reason = reason
        self.stop_detail = detail
        self.reached = False
        self._stop_command_pending = True
        level = 'warn' if reason is StopReason.DISABLED else 'error'
        self._events.append(Event(level, f'stopped ({reason.value}): {detail}',
                                  omega_exit=omega_exit))

    def _release(self, state: GeneratorState) -> None:
        self.state = state
        self.stop_reason = None
        self.stop_detail = ''
        self._stop_command_pending = False
        self._released_at = self._clock()

    def _stop_command(self) -> Command | None:
        self._stop_command_pending = False
        self._computed_serial = -1  # the shared command object now holds the stop command
        command = self._command
        command.is_stop = True
        if self.joint_space:
            command.joint_velocities.fill(0.0)
            if self.config.output == 'joint_velocity':
                return command
            if not self._have_safe_pose:
                return None
            command.joint_positions[:] = self._safe_position
            return command
        if self.config.output == 'twist':
            command.linear.fill(0.0)
            command.angular.fill(0.0)
            return command
        if not self._have_safe_pose:
            return None
        command.position[:] = self._safe_position[:3]
        command.orientation[:] = self._safe_orientation
        return command

    def _clipped_field(self, x: FloatArray) -> FloatArray:
        """Return ``speed_scale * f(x - offset)`` for model-axis state x, clipped by norm."""
        v = self.model.velocity_at(x - self._offset if self._goal_moved else x)
        v *= self.config.speed_scale
        v *= limit_factor(norm(v), self._max_v)  # always: a nan factor must reach the check
        return v

    def _field_command(self) -> Command | None:
        # The command is a function of the latest pose and goal only: compute it once per new
        # input, not once per tick (poses often arrive slower than the command rate).
        if self._computed_serial != self._input_serial:
            command, values = self._compute_command()
            if not finite(values):
                # Never publish what the field cannot vouch for: stop with the reason.
                self._stop(StopReason.INVALID_COMMAND, (
                    f'the model gave a non-finite {command.kind} command {values} at '
                    f'state {self._position[self._model_idx].tolist()}'))
                return self._stop_command()
            self._computed_serial = self._input_serial
        return self._command

    def _compute_command(self) -> tuple[Command, list[float]]:
        """Fill the command from the latest pose and goal; return it and its values."""
        if self.joint_space:
            command = self._joint_command()
            return command, command.joint_positions.tolist() + command.joint_velocities.tolist()
        if self.pose_space:
            command = self._pose_space_command()
            return command, (command.linear.tolist() + command.angular.tolist()
                             + command.position.tolist() + command.orientation.tolist())
        if self.config.output == 'twist':
            command = self._twist_command()
            return command, command.linear.tolist() + command.angular.tolist()
        command = self._pose_command()
        return command, command.position.tolist() + command.orientation.tolist()

    def _dry_tick(self, check: Callable[[Command], object] | None) -> str:
        """Compute the command the next tick would publish; return why it fails ('' if not)."""
        try:
            command, values = self._compute_command()
            if not finite(values):
                return f'the command would not be finite: {command.kind} {values}'
            if check is not None:
                check(command)
        except Exception as error:  # the reason is the answer
            return f'the command would fail again: {failure_text("dry tick", error)}'
        finally:
            self._computed_serial = -1  # the dry command is never published: compute anew
        return ''

    def _refresh_axis_tables(self) -> None:
        """Plain-float copies of goal, offset and off-axis targets for the per-tick path."""
        self._model_axes = [(int(i), float(g), float(o)) for i, g, o in
                            zip(self._model_idx, self._goal, self._offset, strict=True)]
        off_goal = self._off_goal
        self._off_axes = [] if off_goal is None else [
            (int(i), float(t)) for i, t in zip(self._off_idx, off_goal, strict=True)]

    def _twist_command(self) -> Command:
        """Twist from the field (model axes), first-order laws (other axes, orientation).

        Plain floats except the field itself: a handful of numpy calls costs more than the
        arithmetic on three numbers.
        """
        cfg = self.config
        command = self._command
        command.is_stop = False
        p = self._position
        x_field = self._field_input
        distance_sq = 0.0
        for k, (index, goal, offset) in enumerate(self._model_axes):
            value = float(p[index])
            distance_sq += (value - goal) * (value - goal)
            x_field[k] = value - offset
        self.reached = distance_sq <= self._goal_tolerance_sq
        linear = [0.0, 0.0, 0.0]
        if not self.reached:
            velocity = self.model.velocity_at(x_field).tolist()
            scale = cfg.speed_scale
            for k, (index, _, _) in enumerate(self._model_axes):
                linear[index] = scale * velocity[k]
        gain = cfg.off_axis_gain
        for index, target in self._off_axes:
            linear[index] = -gain * (float(p[index]) - target)
        vx, vy, vz = linear
        ratio = limit_factor(math.hypot(vx, vy, vz), self._max_v)
        vx, vy, vz = vx * ratio, vy * ratio, vz * ratio
        out = command.linear
        out[0], out[1], out[2] = vx, vy, vz
        angular = command.angular
        if cfg.orientation_gain > 0.0:
            q = self._orientation
            g = self._goal_q if self._goal_q is not None else q
            ex, ey, ez = quat.world_error_scalar(float(q[0]), float(q[1]), float(q[2]),
                                                 float(q[3]), float(g[0]), float(g[1]),
                                                 float(g[2]), float(g[3]))
            gain = -cfg.orientation_gain
            gain *= limit_factor(-gain * math.hypot(ex, ey, ez), self._max_w)
            angular[0], angular[1], angular[2] = gain * ex, gain * ey, gain * ez
        else:
            angular.fill(0.0)
        return command

    def _joint_command(self) -> Command:
        """Joint velocities, and for ``joint_trajectory`` the state one period ahead."""
        command, _, x = self._model_state()  # in joint space the model axes are the state
        if self.reached:
            command.joint_positions[:] = x
            command.joint_velocities.fill(0.0)
            return command
        if self.config.output == 'joint_velocity':
            command.joint_velocities[:] = self._clipped_field(x)
            return command
        target = self._kept_inside(step(self._clipped_field, x, self._period))
        command.joint_positions[:] = target
        command.joint_velocities[:] = self._clipped_field(target)
        return command

    def _model_state(self) -> tuple[Command, FloatArray, FloatArray]:
        """Return the command to fill, the pose state and its model axes; set ``reached``."""
        command = self._command
        command.is_stop = False
        p = self._position
        x = p[self._model_idx]
        distance = x - self._goal
        self.reached = float(distance @ distance) <= self._goal_tolerance_sq
        return command, p, x

    def _pose_command(self) -> Command:
        """Target pose: the state after ``lookahead`` s of the twist-mode laws."""
        cfg = self.config
        command, p, x = self._model_state()
        position = command.position
        position[self._model_idx] = x if self.reached else self._integrate(x)
        if self._off_idx.size:
            off_target = self._off_goal if self._off_goal is not None else p[self._off_idx]
            decay = math.exp(-cfg.off_axis_gain * cfg.lookahead)
            position[self._off_idx] = off_target + (p[self._off_idx] - off_target) * decay
        q_goal = self._goal_q if self._goal_q is not None else self._orientation
        if cfg.orientation_gain > 0.0:
            # The target turns by (1 - decay) of the error angle: at most the angular limit's
            # worth over the look-ahead.
            turned = (1.0 - math.exp(-cfg.orientation_gain * cfg.lookahead)) * norm(
                quat.world_error(self._orientation, q_goal))
            command.orientation[:] = quat.converge(
                self._orientation, q_goal,
                1.0 - (1.0 - math.exp(-cfg.orientation_gain * cfg.lookahead))
                * limit_factor(turned, self._max_w * cfg.lookahead))
        else:
            command.orientation[:] = self._orientation
        return command

    def _pose_space_field(self, x: FloatArray) -> FloatArray:
        """``speed_scale * f(x - offset)`` of a pose model, scaled to the speed limits."""
        return self._pose_space_motion(x)[0]

    def _pose_space_motion(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return the limited field at x and its body angular velocity ``J_r(r) r_dot``.

        One positive factor for the whole 6-D vector: separate clipping of the linear and
        the angular part would turn the field away from its (stable) direction.
        """
        cfg = self.config
        v = self.model.velocity_at(x - self._offset if self._goal_moved else x)
        v *= cfg.speed_scale
        n_pos = self._pos_idx.size
        angular_velocity = quat.right_jacobian(x[-3:]) @ v[-3:]
        # The user's limits on each part, then the hard cap on the whole model-space vector
        # (its demonstrated speed is a 6-D norm too). The smallest factor meets them all.
        factor = min(limit_factor(norm(v[:n_pos]), self._user_max_v),
                     limit_factor(norm(angular_velocity), self._user_max_w),
                     limit_factor(norm(v), self.hard_speed))
        v *= factor
        angular_velocity *= factor
        return v, angular_velocity

    def _pose_space_command(self) -> Command:
        """Twist or pose of a pose-space model (see the module docstring)."""
        cfg = self.config
        command, p, x = self._model_state()
        off_target = self._off_goal if self._off_goal is not None else p[self._off_idx]
        q_goal = self._goal_q if self._goal_q is not None else self._orientation
        if cfg.output == 'twist':
            command.linear.fill(0.0)
            command.angular.fill(0.0)
            if not self.reached:
                v, angular_velocity = self._pose_space_motion(x)
                command.linear[self._pos_idx] = v[:self._pos_idx.size]
                # omega_world = R(q) J_r(r) r_dot for q = q_goal exp(r).
                command.angular[:] = quat.rotate(self._orientation, angular_velocity)
            if self._off_idx.size:
                # The first-order law of the axes outside the model, clipped on its own (the
                # field's part keeps its direction).
                off = -cfg.off_axis_gain * (p[self._off_idx] - off_target)
                off *= limit_factor(norm(off), self._max_v)
                command.linear[self._off_idx] = off
            return command
        target = x if self.reached else self._integrate(x, self._pose_space_field)
        command.position[self._pos_idx] = target[:self._pos_idx.size]
        if self._off_idx.size:
            decay = math.exp(-cfg.off_axis_gain * cfg.lookahead)
            command.position[self._off_idx] = off_target + (p[self._off_idx] - off_target) * decay
        command.orientation[:] = (self._orientation if self.reached else quat.normalized(
            quat.multiply(q_goal, quat.exp_map(target[-3:]))))
        return command

    def _integrate(self, x: FloatArray,
                   field: Callable[[FloatArray], FloatArray] | None = None) -> FloatArray:
        """RK4 over the look-ahead on the clipped field, kept inside Omega."""
        state = x.copy()
        velocity = self._clipped_field if field is None else field
        for _ in range(self.config.substeps):
            state = step(velocity, state, self._dt_sub)
        return self._kept_inside(state)

    def _kept_inside(self, state: FloatArray) -> FloatArray:
        """Clip an integrated state into Omega; a non-finite one stays so (the check stops it).

        n.v <= 0 on the border keeps the exact flow inside; clipping removes RK4's overshoot.
        An infinity must not be clipped onto the border as if it were a target.
        """
        if not finite(state.tolist()):
            return state * math.nan
        return np.clip(state, self._low, self._high, out=state)
