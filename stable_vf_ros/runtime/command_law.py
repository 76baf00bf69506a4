"""The command law of each output kind: from the tracked state to one command, bounded.

Model axes follow the executed field ``speed_scale * f(x - offset)`` (``offset = goal_now -
model.goal``: a goal message moves the attractor and Omega), changed by the field modifiers
(:mod:`~stable_vf_ros.runtime.modifiers`), then limited (:mod:`~stable_vf_ros.runtime.limits`).

* ``twist`` (task-space models): the model axes' velocity; the other position axes follow the
  stable first-order law ``v = -off_axis_gain (p - p_goal)``; the linear velocity is clipped by
  norm (direction kept). The orientation converges to the goal orientation with ``omega =
  -orientation_gain log(q q_goal^-1)`` (world frame), clipped by norm; gain 0 leaves it alone.
* ``pose``: the state after ``lookahead`` seconds of these laws: the position by ``substeps``
  RK4 steps of the limited field (kept inside Omega), the other axes and the orientation by the
  closed-form solution of their first-order laws (the orientation turning no faster than the
  angular limit over the look-ahead).
* ``joint_velocity``: the limited field in joint space; ``joint_trajectory``: the state one
  period (``1 / rate_hz``) ahead by one RK4 step of that velocity, kept inside Omega, with the
  velocity there.
* pose-space models (learned orientation, state ``(p, r)``): twist linear = the position part,
  angular = ``R(q) J_r(r) r_dot`` (``J_r`` the SO(3) right Jacobian), one common factor so that
  neither part exceeds its limit and the whole vector not the hard cap (a positive scalar keeps
  the field's direction, hence its stability); pose = RK4 of that field, ``q = q_goal exp(r)``.

Within ``goal_tolerance`` of the goal the field part is zero (``reached``). The stop command is
a zero twist, zero joint velocities, or the last safe pose / joint positions.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.integrate import rollout, step
from stable_vf_ros.runtime.config import GeneratorConfig
from stable_vf_ros.runtime.limits import SpeedLimits, finite, limit_factor, norm
from stable_vf_ros.runtime.modifiers import FieldModifier
from stable_vf_ros.runtime.tracking import PathSnapshot, TrackedState

FloatArray = NDArray[np.float64]


@dataclass
class Command:
    """One command; twist fields in twist mode, pose fields in pose mode.

    Attributes
    ----------
    kind : str
        The output: ``'twist'``, ``'pose'``, ``'joint_velocity'`` or ``'joint_trajectory'``.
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


class CommandLaw:
    """Computes the command of the configured output from a :class:`TrackedState`.

    Parameters
    ----------
    model : VectorFieldModel
        ``velocity_at`` (one point) and ``velocity`` (batched, for the planned path).
    config : GeneratorConfig
    tracked : TrackedState
        The state the commands are computed from (shared with the coordinator).
    demonstrated_speed : float
        The model's fastest demonstrated speed (the hard cap's base).
    modifiers : sequence of FieldModifier
        Applied in order to the executed field before the limits.
    """

    def __init__(self, model: Any, config: GeneratorConfig, tracked: TrackedState,
                 demonstrated_speed: float, modifiers: Sequence[FieldModifier] = ()) -> None:
        self.model = model
        self.tracked = tracked
        self.demonstrated_speed = demonstrated_speed
        self.modifiers = list(modifiers)
        # Optional hook: what the limits' common factor broke, re-imposed within a budget.
        self._after_limits: list[Any] = [modifier for modifier in self.modifiers
                                         if hasattr(modifier, 'after_limits')]
        #: Whether the latest computed state was within ``goal_tolerance`` of the goal.
        self.reached = False
        #: Distance of that state to the goal (what ``reached`` was judged on).
        self.distance = math.inf
        n_dims = tracked.model_idx.size
        self.command = Command(kind=config.output)
        if tracked.joint_space:
            self.command.joint_positions = np.zeros(n_dims)
            self.command.joint_velocities = np.zeros(n_dims)
        self._field_input = np.zeros(n_dims)
        self.update_config(config)

    def update_config(self, config: GeneratorConfig) -> None:
        """Take new settings (the next computed command uses them)."""
        self.config = config
        self.limits = SpeedLimits(config, self.demonstrated_speed,
                                  joint_space=self.tracked.joint_space)
        self._dt_sub = config.lookahead / config.substeps
        self._goal_tolerance_sq = config.goal_tolerance * config.goal_tolerance
        self._period = 1.0 / config.rate_hz

    # ----------------------------------------------------------------------------- commands
    def compute(self) -> tuple[Command, list[float]]:
        """Fill the command from the latest state and goal; return it and all its values."""
        if self.tracked.joint_space:
            command = self._joint_command()
            return command, command.joint_positions.tolist() + command.joint_velocities.tolist()
        if self.tracked.pose_space:
            command = self._pose_space_command()
            return command, (command.linear.tolist() + command.angular.tolist()
                             + command.position.tolist() + command.orientation.tolist())
        if self.config.output == 'twist':
            command = self._twist_command()
            return command, command.linear.tolist() + command.angular.tolist()
        command = self._pose_command()
        return command, command.position.tolist() + command.orientation.tolist()

    def stop_command(self) -> Command | None:
        """Return the stop command: zero velocities or the last safe pose (None: there is none)."""
        tracked = self.tracked
        command = self.command
        command.is_stop = True
        if tracked.joint_space:
            command.joint_velocities.fill(0.0)
            if self.config.output == 'joint_velocity':
                return command
            if not tracked.have_safe_pose:
                return None
            command.joint_positions[:] = tracked.safe_position
            return command
        if self.config.output == 'twist':
            command.linear.fill(0.0)
            command.angular.fill(0.0)
            return command
        if not tracked.have_safe_pose:
            return None
        command.position[:] = tracked.safe_position[:3]
        command.orientation[:] = tracked.safe_orientation
        return command

    def field(self, x: FloatArray) -> FloatArray:
        """Return the executed field at model-axis state x (moved frame), modified, limited."""
        v = self._unlimited_field(x)
        v *= limit_factor(norm(v), self.limits.linear)  # always: a nan factor reaches the check
        if self._after_limits_needed():
            for modifier in self._after_limits:
                v = modifier.after_limits(x, v, self.limits.linear)
        return v

    def _after_limits_needed(self) -> bool:
        """Whether a modifier's after-limits hook has work now (a cheap check on every tick)."""
        for modifier in self._after_limits:
            if modifier.needs_after_limits:
                return True
        return False

    def _model_state(self) -> tuple[Command, FloatArray, FloatArray]:
        """Return the command to fill, the pose state and its model axes; set ``reached``."""
        command = self.command
        command.is_stop = False
        p = self.tracked.position
        x = p[self.tracked.model_idx]
        distance = x - self.tracked.goal
        distance_sq = float(distance @ distance)
        self.reached = distance_sq <= self._goal_tolerance_sq
        self.distance = math.sqrt(distance_sq)
        return command, p, x

    def _twist_command(self) -> Command:
        """Twist from the field (model axes), first-order laws (other axes, orientation).

        Plain floats except the field itself: a handful of numpy calls costs more than the
        arithmetic on three numbers.
        """
        cfg = self.config
        tracked = self.tracked
        command = self.command
        command.is_stop = False
        p = tracked.position
        x_field = self._field_input
        distance_sq = 0.0
        for k, (index, goal, _) in enumerate(tracked.model_axes):
            value = float(p[index])
            distance_sq += (value - goal) * (value - goal)
            x_field[k] = value
        self.reached = distance_sq <= self._goal_tolerance_sq
        self.distance = math.sqrt(distance_sq)
        linear = [0.0, 0.0, 0.0]
        if not self.reached:
            velocity = self._unlimited_field(x_field).tolist()
            for k, (index, _, _) in enumerate(tracked.model_axes):
                linear[index] = velocity[k]
        gain = cfg.off_axis_gain
        for index, target in tracked.off_axes:
            linear[index] = -gain * (float(p[index]) - target)
        vx, vy, vz = linear
        ratio = limit_factor(math.hypot(vx, vy, vz), self.limits.linear)
        out = command.linear
        out[0], out[1], out[2] = vx * ratio, vy * ratio, vz * ratio
        if not self.reached and self._after_limits_needed():
            self._after_limits_of_twist(x_field, out)
        angular = command.angular
        if cfg.orientation_gain > 0.0:
            q = tracked.orientation
            g = tracked.goal_q if tracked.goal_q is not None else q
            ex, ey, ez = quat.world_error_scalar(float(q[0]), float(q[1]), float(q[2]),
                                                 float(q[3]), float(g[0]), float(g[1]),
                                                 float(g[2]), float(g[3]))
            gain = -cfg.orientation_gain
            gain *= limit_factor(-gain * math.hypot(ex, ey, ez), self.limits.angular)
            angular[0], angular[1], angular[2] = gain * ex, gain * ey, gain * ez
        else:
            angular.fill(0.0)
        return command

    def _after_limits_of_twist(self, x: FloatArray, linear: FloatArray) -> None:
        """Run the after-limits hooks on the model axes of a task-space twist (linear in place)."""
        model_axes = self.tracked.model_axes
        v = np.array([linear[index] for index, _, _ in model_axes])
        off = sum(float(linear[index]) ** 2 for index, _ in self.tracked.off_axes)
        budget = math.sqrt(max(self.limits.linear ** 2 - off, 0.0))
        for modifier in self._after_limits:
            v = modifier.after_limits(x, v, budget)
        for k, (index, _, _) in enumerate(model_axes):
            linear[index] = v[k]

    def _unlimited_field(self, x: FloatArray) -> FloatArray:
        """``speed_scale * f(x - offset)``, modified (the twist law limits the whole vector)."""
        tracked = self.tracked
        v = self.model.velocity_at(x - tracked.offset if tracked.goal_moved else x)
        v *= self.config.speed_scale
        for modifier in self.modifiers:
            v = modifier.modify(x, v)
        return v

    def _joint_command(self) -> Command:
        """Joint velocities, and for ``joint_trajectory`` the state one period ahead."""
        command, _, x = self._model_state()  # in joint space the model axes are the state
        if self.reached:
            command.joint_positions[:] = x
            command.joint_velocities.fill(0.0)
            return command
        if self.config.output == 'joint_velocity':
            command.joint_velocities[:] = self.field(x)
            return command
        target = self._kept_inside(step(self.field, x, self._period))
        command.joint_positions[:] = target
        command.joint_velocities[:] = self.field(target)
        return command

    def _pose_command(self) -> Command:
        """Target pose: the state after ``lookahead`` s of the twist-mode laws."""
        cfg = self.config
        tracked = self.tracked
        command, p, x = self._model_state()
        position = command.position
        position[tracked.model_idx] = x if self.reached else self._integrate(x, self.field)
        off_idx = tracked.off_idx
        if off_idx.size:
            off_target = tracked.off_goal if tracked.off_goal is not None else p[off_idx]
            decay = math.exp(-cfg.off_axis_gain * cfg.lookahead)
            position[off_idx] = off_target + (p[off_idx] - off_target) * decay
        q_goal = tracked.goal_q if tracked.goal_q is not None else tracked.orientation
        if cfg.orientation_gain > 0.0:
            # The target turns by (1 - decay) of the error angle: at most the angular limit's
            # worth over the look-ahead.
            turning = 1.0 - math.exp(-cfg.orientation_gain * cfg.lookahead)
            turned = turning * norm(quat.world_error(tracked.orientation, q_goal))
            command.orientation[:] = quat.converge(
                tracked.orientation, q_goal,
                1.0 - turning * limit_factor(turned, self.limits.angular * cfg.lookahead))
        else:
            command.orientation[:] = tracked.orientation
        return command

    def _pose_space_motion(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return the limited field at x and its body angular velocity ``J_r(r) r_dot``.

        One positive factor for the whole 6-D vector: separate clipping of the linear and
        the angular part would turn the field away from its (stable) direction.
        """
        v = self._unlimited_field(x)
        n_pos = self.tracked.pos_idx.size
        angular_velocity = quat.right_jacobian(x[-3:]) @ v[-3:]
        # The user's limits on each part, then the hard cap on the whole model-space vector
        # (its demonstrated speed is a 6-D norm too). The smallest factor meets them all.
        limits = self.limits
        factor = min(limit_factor(norm(v[:n_pos]), limits.user_linear),
                     limit_factor(norm(angular_velocity), limits.user_angular),
                     limit_factor(norm(v), limits.hard))
        v *= factor
        angular_velocity *= factor
        if self._after_limits_needed():
            rotation = norm(v[n_pos:])
            budget = min(limits.user_linear,
                         math.sqrt(max(limits.hard * limits.hard - rotation * rotation, 0.0)))
            for modifier in self._after_limits:
                v = modifier.after_limits(x, v, budget)
        return v, angular_velocity

    def _pose_space_command(self) -> Command:
        """Twist or pose of a pose-space model (see the module docstring)."""
        cfg = self.config
        tracked = self.tracked
        command, p, x = self._model_state()
        off_idx, pos_idx = tracked.off_idx, tracked.pos_idx
        off_target = tracked.off_goal if tracked.off_goal is not None else p[off_idx]
        q_goal = tracked.goal_q if tracked.goal_q is not None else tracked.orientation
        if cfg.output == 'twist':
            command.linear.fill(0.0)
            command.angular.fill(0.0)
            if not self.reached:
                v, angular_velocity = self._pose_space_motion(x)
                command.linear[pos_idx] = v[:pos_idx.size]
                # omega_world = R(q) J_r(r) r_dot for q = q_goal exp(r).
                command.angular[:] = quat.rotate(tracked.orientation, angular_velocity)
            if off_idx.size:
                # The first-order law of the axes outside the model, clipped on its own (the
                # field's part keeps its direction).
                off = -cfg.off_axis_gain * (p[off_idx] - off_target)
                off *= limit_factor(norm(off), self.limits.linear)
                command.linear[off_idx] = off
            return command
        target = x if self.reached else self._integrate(
            x, lambda state: self._pose_space_motion(state)[0])
        command.position[pos_idx] = target[:pos_idx.size]
        if off_idx.size:
            decay = math.exp(-cfg.off_axis_gain * cfg.lookahead)
            command.position[off_idx] = off_target + (p[off_idx] - off_target) * decay
        command.orientation[:] = (tracked.orientation if self.reached else quat.normalized(
            quat.multiply(q_goal, quat.exp_map(target[-3:]))))
        return command

    def _integrate(self, x: FloatArray,
                   velocity: Callable[[FloatArray], FloatArray]) -> FloatArray:
        """RK4 over the look-ahead on the limited field, kept inside Omega."""
        state = x.copy()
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
        return np.clip(state, self.tracked.low, self.tracked.high, out=state)

    # ----------------------------------------------------------------------------- display
    def planned_path(self, snapshot: PathSnapshot) -> FloatArray:
        """Integrate the planned path from a snapshot (thread-safe: uses ``model.velocity``).

        Uses :func:`stable_vf_ros.rollout` on ``speed_scale * f`` (RK4; neither the limits nor
        the modifiers are applied), with ``path_points`` steps over ``path_horizon`` seconds;
        the other axes follow their first-order law.

        Returns
        -------
        array, shape (path_points + 1, 3)
            Positions.
        """
        cfg = self.config
        tracked = self.tracked
        dt = cfg.path_horizon / cfg.path_points
        x0 = snapshot.position[tracked.model_idx] - snapshot.offset
        model_path = np.asarray(rollout(self.model, x0, dt * cfg.speed_scale, cfg.path_points),
                                dtype=float) + snapshot.offset
        path = np.empty((cfg.path_points + 1, 3))
        path[:, tracked.pos_idx] = model_path[:, :tracked.pos_idx.size]
        off_idx = tracked.off_idx
        if off_idx.size:
            start = snapshot.position[off_idx]
            decay = np.exp(-cfg.off_axis_gain * dt * np.arange(cfg.path_points + 1))[:, None]
            path[:, off_idx] = snapshot.off_target + (start - snapshot.off_target) * decay
        return path


__all__ = ['Command', 'CommandLaw']
