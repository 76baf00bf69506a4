"""The simulated arm run against the clock, with command time-outs (no rclpy).

:class:`ArmRunner` is all the ``sim_arm`` node does apart from messages: it keeps the
simulation level with a clock, holds the last joint-velocity or twist command until it is
older than ``command_timeout``, and checks every command (length, finite values, frame).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from stable_vf_ros.sim.arm import FloatArray, SimulatedArm
from stable_vf_ros.sim.config import SimArmConfig

REFUSAL_LOG_PERIOD = 1.0
"""Refusals of one kind are logged at most once per this, s (with the count since the last)."""
#: Most physics steps one :meth:`ArmRunner.advance` takes: after a longer stall (a suspended
#: process) the simulation skips time rather than running a burst.
MAX_CATCH_UP_STEPS = 50


class ArmRunner:
    """A :class:`SimulatedArm` stepped to a clock, with the latest command held.

    Parameters
    ----------
    config : SimArmConfig
        Settings (rate, timestep, time-out, initial positions, frame, damping).
    clock : callable
        Monotonic time, s.
    log : callable
        ``log(level, message)`` for time-outs and refused commands (level 'info' or 'warn');
        refusals of one kind at most once per :data:`REFUSAL_LOG_PERIOD`.
    """

    def __init__(self, config: SimArmConfig, clock: Callable[[], float],
                 log: Callable[[str, str], None]) -> None:
        self.config = config
        self.arm = SimulatedArm(config.initial_positions, timestep=config.timestep)
        self._clock = clock
        self._log = log
        self._posture = np.array(config.initial_positions)
        self._start = clock()
        self._steps = 0
        self._mode = 'none'  # 'joints', 'twist' or 'none'
        self._joint_command = np.zeros(self.arm.dof)
        self._twist_command = np.zeros(6)
        self._commanded_at = -math.inf
        self.refused = 0
        self._refusals: dict[str, tuple[float, int]] = {}  # kind -> (last logged, unlogged)

    @property
    def mode(self) -> str:
        """The command in force: ``'joints'``, ``'twist'`` or ``'none'`` (stopped)."""
        return self._mode

    def on_joint_velocities(self, values: Sequence[float]) -> bool:
        """Take a joint velocity command; refuse (and log) a wrong length or a non-finite value.

        Parameters
        ----------
        values : sequence of float, length 7
            rad/s, in :data:`~stable_vf_ros.sim.arm.JOINT_NAMES` order.

        Returns
        -------
        bool
            Whether the command was taken.
        """
        v = np.asarray(values, dtype=float)
        if v.shape != (self.arm.dof,) or not np.all(np.isfinite(v)):
            return self._refuse(
                'joints', f'joint velocity command refused: expected {self.arm.dof} finite '
                f'values ({", ".join(self.arm.joint_names)}), got {len(values)}: {list(values)}')
        self._joint_command = v
        self._take('joints')
        return True

    def on_twist(self, frame_id: str, linear: Sequence[float], angular: Sequence[float]
                 ) -> bool:
        """Take a twist command; refuse (and log) another frame or a non-finite value.

        Parameters
        ----------
        frame_id : str
            Header frame: the base frame (``''`` counts as it).
        linear, angular : sequence of float, length 3
            m/s and rad/s.

        Returns
        -------
        bool
            Whether the command was taken.
        """
        twist = np.array([*linear, *angular], dtype=float)
        if frame_id not in ('', self.config.frame_id):
            return self._refuse('frame', f'twist command refused: frame {frame_id!r}, '
                                f'expected {self.config.frame_id!r}')
        if not np.all(np.isfinite(twist)):
            return self._refuse('twist',
                                f'twist command refused: non-finite values {twist.tolist()}')
        self._twist_command = twist
        self._take('twist')
        return True

    def _take(self, mode: str) -> None:
        if mode != self._mode:
            self._log('info', f'following {mode} commands')
        self._mode = mode
        self._commanded_at = self._clock()

    def _refuse(self, kind: str, message: str) -> bool:
        """Count a refused command; log it unless one of its kind was logged just before."""
        self.refused += 1
        now = self._clock()
        last, unlogged = self._refusals.get(kind, (-math.inf, 0))
        if now - last < REFUSAL_LOG_PERIOD:
            self._refusals[kind] = (last, unlogged + 1)
            return False
        if unlogged:
            message += f' ({unlogged} more like it refused in the last {now - last:.1f} s)'
        self._refusals[kind] = (now, 0)
        self._log('warn', message)
        return False

    def advance(self) -> None:
        """Step the simulation up to the clock, applying the command in force."""
        now = self._clock()
        if self._mode != 'none' and now - self._commanded_at > self.config.command_timeout:
            self._log('info', f'no command for {self.config.command_timeout:g} s: stopping')
            self._mode = 'none'
            self.arm.stop()
        due = int((now - self._start) / self.config.timestep) - self._steps
        if due > MAX_CATCH_UP_STEPS:
            self._steps += due - MAX_CATCH_UP_STEPS
            due = MAX_CATCH_UP_STEPS
        for _ in range(max(due, 0)):
            self._apply_command()
            self.arm.step()
            self._steps += 1

    def _apply_command(self) -> None:
        if self._mode == 'joints':
            self.arm.command_joint_velocities(self._joint_command)
        elif self._mode == 'twist':
            # Re-solved every physics step: the Jacobian changes as the arm moves.
            self.arm.command_twist(self._twist_command[:3], self._twist_command[3:],
                                   damping=self.config.damping, posture=self._posture,
                                   posture_gain=self.config.posture_gain)

    def state(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return joint positions (7,), joint velocities (7,), ee position (3,), quaternion (4,)."""
        position, orientation = self.arm.ee_pose()
        return self.arm.joint_positions(), self.arm.joint_velocities(), position, orientation


__all__ = ['MAX_CATCH_UP_STEPS', 'REFUSAL_LOG_PERIOD', 'ArmRunner']
