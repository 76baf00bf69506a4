"""A 7-joint arm with Franka Panda kinematics, simulated in MuJoCo (no rclpy).

The model is written here as MJCF with primitive shapes: each link is a capsule from its joint
to the next one, placed by the Panda's (modified, Craig) Denavit-Hartenberg table, with the
Panda's joint limits and joint speed limits. Each joint has a velocity actuator (``kv`` high
enough that a commanded joint velocity is tracked within a few milliseconds) and every body
is gravity-compensated, so that the commanded joint velocities are what the arm does: the
stand-in for ros2_control's forward velocity controller on a real arm.

Frames: the world is the arm's base frame (``base``); the end-effector site ``ee`` is the
Panda's TCP (flange plus 0.1034 m). Its axes are the base's when the arm is at :data:`READY`
(hand down): a hand pointing down is a half turn, w = 0, where the canonical sign of a
quaternion flips; this frame keeps recorded orientations near w = 1 instead. Poses follow
:mod:`stable_vf_ros.core.quaternion`: positions in metres, quaternions ``(x, y, z, w)``,
unit, ``w >= 0``.

As TF links (what robot_state_publisher would publish from the joint states): ``link0`` (the
base body, at the world origin) -> ``link1`` ... -> ``link7`` move with the joints,
``link7 -> ee`` is fixed (:data:`LINK_NAMES`, :data:`EE_FRAME`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core.quaternion import multiply, normalized
from stable_vf_ros.sim.errors import SimError

FloatArray = NDArray[np.float64]

JOINT_NAMES: tuple[str, ...] = tuple(f'panda_joint{index}' for index in range(1, 8))
LINK_NAMES: tuple[str, ...] = tuple(f'link{index}' for index in range(8))
"""The bodies ``link0`` (base) .. ``link7``: joint i moves ``link{i}`` in ``link{i-1}``."""
EE_FRAME = 'ee'
"""The end-effector site (the pose :meth:`SimulatedArm.ee_pose` reports), fixed on ``link7``."""
#: Panda's modified DH parameters per joint: (a_{i-1}, d_i, alpha_{i-1}), metres and radians.
PANDA_DH: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
FLANGE_OFFSET = 0.107
"""Distance from joint 7's frame to the flange along its z axis, m."""
TCP_OFFSET = 0.1034
"""Distance from the flange to the tool centre point along z, m (the Panda hand's)."""
HAND_YAW = -math.pi / 4
"""Rotation of the hand about the flange's z axis, rad (the Panda's; drawn only)."""
LOWER_LIMITS: FloatArray = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175,
                                     -2.8973])
UPPER_LIMITS: FloatArray = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
VELOCITY_LIMITS: FloatArray = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
READY: FloatArray = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2,
                              math.pi / 4])
"""The Panda's usual start configuration (hand down, in front of the base)."""

LINK_RADIUS = 0.06
ACTUATOR_GAIN = 1500.0
"""Velocity actuator gain kv, N m s/rad: tracking time constant of a few ms (see tests)."""
ARMATURE = 0.1
"""Rotor inertia per joint, kg m^2: keeps the joint space inertia well conditioned."""
LIMIT_HORIZON = 0.05
"""Joint velocities are clipped so that a joint would not pass its limit within this, s."""


def _rotation_x_quaternion(angle: float) -> tuple[float, float, float, float]:
    """MuJoCo's (w, x, y, z) of a rotation about x."""
    return math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0


def _vector(values: Sequence[float]) -> str:
    return ' '.join(f'{value:.10g}' for value in values)


def arm_mjcf(timestep: float = 0.002) -> str:
    """Return the MJCF text of the arm.

    Parameters
    ----------
    timestep : float
        Physics step, s.

    Returns
    -------
    str
        A complete ``<mujoco>`` document: bodies ``link0`` .. ``link7``, hinge joints
        :data:`JOINT_NAMES`, site ``ee``, one velocity actuator per joint.
    """
    if not (math.isfinite(timestep) and 0.0 < timestep <= 0.01):
        raise SimError(f'timestep must be in (0, 0.01] s, got {timestep!r}')
    lines = [
        '<mujoco model="panda_like_arm">',
        '  <compiler angle="radian"/>',
        # Contacts off: the capsules of neighbouring links overlap at the joints.
        f'  <option timestep="{timestep:.10g}" integrator="implicitfast">',
        '    <flag contact="disable"/>',
        '  </option>',
        '  <default>',
        f'    <joint type="hinge" axis="0 0 1" limited="true" armature="{ARMATURE:g}"/>',
        f'    <geom type="capsule" size="{LINK_RADIUS:g}" density="1000" rgba="0.9 0.9 0.9 1"/>',
        '  </default>',
        '  <worldbody>',
        f'    <body name="{LINK_NAMES[0]}">',
        '      <geom fromto="0 0 0 0 0 0.14" size="0.08" rgba="0.3 0.3 0.3 1"/>',
    ]
    offsets = [(a, -math.sin(alpha) * d, math.cos(alpha) * d) for a, d, alpha in PANDA_DH]
    indent = '      '
    for index, (_, _, alpha) in enumerate(PANDA_DH):
        position = offsets[index]
        lines.append(f'{indent}<body name="{LINK_NAMES[index + 1]}" pos="{_vector(position)}" '
                     f'quat="{_vector(_rotation_x_quaternion(alpha))}" gravcomp="1">')
        lines.append(f'{indent}  <joint name="{JOINT_NAMES[index]}" range="'
                     f'{LOWER_LIMITS[index]:.10g} {UPPER_LIMITS[index]:.10g}"/>')
        # The link's shape: a capsule from this joint to the next one (or to the flange).
        if index + 1 < len(PANDA_DH):
            a_next, d_next, alpha_next = PANDA_DH[index + 1]
            tip = (a_next, -math.sin(alpha_next) * d_next, math.cos(alpha_next) * d_next)
        else:
            tip = (0.0, 0.0, FLANGE_OFFSET)
        if math.dist(tip, (0.0, 0.0, 0.0)) > 1e-9:
            lines.append(f'{indent}  <geom fromto="0 0 0 {_vector(tip)}"/>')
        else:  # a joint right on the next one: a short cylinder about the axis
            lines.append(f'{indent}  <geom type="cylinder" fromto="0 0 -0.06 0 0 0.06"/>')
        indent += '  '
    lines += [
        f'{indent}<geom type="box" pos="0 0 {FLANGE_OFFSET + 0.03:.10g}" '
        f'size="0.02 0.1 0.03" euler="0 0 {HAND_YAW:.10g}" rgba="0.2 0.2 0.2 1"/>',
        # Oriented by SimulatedArm (base axes at READY).
        f'{indent}<site name="{EE_FRAME}" pos="0 0 {FLANGE_OFFSET + TCP_OFFSET:.10g}" '
        'size="0.01"/>',
    ]
    for _ in PANDA_DH:
        indent = indent[:-2]
        lines.append(f'{indent}</body>')
    lines += ['    </body>', '  </worldbody>', '  <actuator>']
    for index, name in enumerate(JOINT_NAMES):
        lines.append(f'    <velocity name="{name}_velocity" joint="{name}" kv="{ACTUATOR_GAIN:g}" '
                     f'ctrlrange="{-VELOCITY_LIMITS[index]:.10g} {VELOCITY_LIMITS[index]:.10g}"/>')
    lines += ['  </actuator>', '</mujoco>']
    return '\n'.join(lines) + '\n'


def limit_joint_velocities(positions: ArrayLike, velocities: ArrayLike, *,
                           horizon: float = LIMIT_HORIZON) -> FloatArray:
    """Clip joint velocities to the speed limits and so that no joint passes its range.

    Parameters
    ----------
    positions : array, shape (7,)
        Joint positions, rad.
    velocities : array, shape (7,)
        Wanted joint velocities, rad/s.
    horizon : float
        A joint moving at the returned speed stays inside its range for this long, s: it slows
        down as it nears a limit and stops there.

    Returns
    -------
    array, shape (7,)
        The velocities the arm may run, rad/s.
    """
    q = np.asarray(positions, dtype=float)
    towards_upper = np.maximum(UPPER_LIMITS - q, 0.0) / horizon
    towards_lower = np.minimum(LOWER_LIMITS - q, 0.0) / horizon
    high = np.minimum(VELOCITY_LIMITS, towards_upper)
    low = np.maximum(-VELOCITY_LIMITS, towards_lower)
    return np.clip(np.asarray(velocities, dtype=float), low, high)


def damped_least_squares(jacobian: ArrayLike, twist: ArrayLike, positions: ArrayLike, *,
                         damping: float = 0.05, posture: ArrayLike | None = None,
                         posture_gain: float = 0.0, horizon: float = LIMIT_HORIZON
                         ) -> FloatArray:
    """Map a twist to joint velocities by damped least squares, within the joint limits.

    ``qdot = J^T (J J^T + lambda^2 I)^-1 t`` (Wampler's damped pseudo-inverse, well behaved
    near singularities), plus an optional pull towards ``posture`` projected onto the
    Jacobian's null space. A joint that the result would drive into its limit is held there
    and the twist is re-solved with the others; if the speed limits are exceeded the whole
    vector is scaled down, so that the end effector keeps the commanded direction.

    Parameters
    ----------
    jacobian : array, shape (6, 7)
        Linear (rows 0-2) and angular (rows 3-5) velocity Jacobian in the base frame.
    twist : array, shape (6,)
        Wanted linear (m/s) and angular (rad/s) velocity of the end effector, base frame.
    positions : array, shape (7,)
        Joint positions, rad.
    damping : float
        lambda, in the twist's units (m/s and rad/s): larger is smoother near singularities
        and less exact elsewhere.
    posture : array, shape (7,), optional
        Preferred joint positions for the redundant degree of freedom (default none).
    posture_gain : float
        Gain of the null-space pull towards ``posture``, 1/s.
    horizon : float
        See :func:`limit_joint_velocities`.

    Returns
    -------
    array, shape (7,)
        Joint velocities, rad/s.
    """
    j = np.asarray(jacobian, dtype=float)
    t = np.asarray(twist, dtype=float)
    q = np.asarray(positions, dtype=float)
    if j.shape != (6, len(q)) or t.shape != (6,):
        raise SimError(f'expected a (6, {len(q)}) Jacobian and a (6,) twist, got {j.shape} and '
                       f'{t.shape}')
    free = np.ones(len(q), dtype=bool)
    velocities = np.zeros(len(q))
    for _ in range(len(q)):
        jf = j[:, free]
        inverse = jf.T @ np.linalg.inv(jf @ jf.T + damping**2 * np.eye(6))
        velocities = np.zeros(len(q))
        velocities[free] = inverse @ t
        if posture is not None and posture_gain > 0.0:
            pull = posture_gain * (np.asarray(posture, dtype=float)[free] - q[free])
            velocities[free] += pull - inverse @ (jf @ pull)
        allowed = limit_joint_velocities(q, velocities, horizon=horizon)
        # Joints the range (not the speed) stops are held and the rest re-solved.
        at_range = free & ~np.isclose(allowed, velocities) & (
            np.abs(allowed) < VELOCITY_LIMITS - 1e-12)
        if not at_range.any():
            break
        free &= ~at_range
        if not free.any():
            return np.zeros(len(q))
    scale = np.max(np.abs(velocities) / VELOCITY_LIMITS)
    if scale > 1.0:
        velocities = velocities / scale
    return limit_joint_velocities(q, velocities, horizon=horizon)


class SimulatedArm:
    """The arm in MuJoCo: command joint velocities or twists, step, read joints and pose.

    Parameters
    ----------
    initial_positions : array, shape (7,), optional
        Joint positions at the start, rad (default :data:`READY`); must lie within the limits.
    timestep : float
        Physics step, s.

    Raises
    ------
    SimError
        Initial positions of the wrong length, non-finite or outside the joint limits.
    """

    joint_names: tuple[str, ...] = JOINT_NAMES

    def __init__(self, initial_positions: ArrayLike | None = None, *,
                 timestep: float = 0.002) -> None:
        import mujoco

        self._mujoco = mujoco
        self.model: Any = mujoco.MjModel.from_xml_string(arm_mjcf(timestep))
        self.data: Any = mujoco.MjData(self.model)
        self.timestep = float(timestep)
        self._site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, EE_FRAME)
        self._link_bodies = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
                             for name in LINK_NAMES[1:]]
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))
        self._quat = np.zeros(4)
        # The ee frame: the base's axes at READY (see the module docstring).
        self.data.qpos[:] = READY
        mujoco.mj_kinematics(self.model, self.data)
        flange = self.model.site_bodyid[self._site]
        mujoco.mju_negQuat(self.model.site_quat[self._site], self.data.xquat[flange])
        self.model.site_sameframe[self._site] = 0  # compiled as "same as the body's frame"
        self.reset(READY if initial_positions is None else initial_positions)

    @property
    def dof(self) -> int:
        """Number of joints (7)."""
        return int(self.model.nq)

    @property
    def time(self) -> float:
        """Simulated time since the last :meth:`reset`, s."""
        return float(self.data.time)

    def reset(self, positions: ArrayLike) -> None:
        """Put the arm at rest at ``positions`` (shape (7,), rad) and zero the command."""
        q = check_joint_positions(positions)
        self._mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q
        self.data.ctrl[:] = 0.0
        self._mujoco.mj_forward(self.model, self.data)

    def joint_positions(self) -> FloatArray:
        """Return the joint positions, shape (7,), rad."""
        return np.array(self.data.qpos, dtype=float)

    def joint_velocities(self) -> FloatArray:
        """Return the joint velocities, shape (7,), rad/s."""
        return np.array(self.data.qvel, dtype=float)

    def ee_pose(self) -> tuple[FloatArray, FloatArray]:
        """Return the end-effector position, shape (3,) m, and quaternion, shape (4,).

        The quaternion is ``(x, y, z, w)``, unit, ``w >= 0`` (:mod:`~stable_vf_ros.core.
        quaternion`).
        """
        position = np.array(self.data.site_xpos[self._site], dtype=float)
        self._mujoco.mju_mat2Quat(self._quat, self.data.site_xmat[self._site])
        w, x, y, z = self._quat
        return position, normalized(np.array([x, y, z, w]))

    def joint_links(self) -> tuple[FloatArray, FloatArray]:
        """Return the moving TF links at the current joints: ``link{i}`` in ``link{i-1}``.

        Computed from the joint positions and the model's body placements, as
        robot_state_publisher computes them from joint states (each joint turns its body about
        the body's z axis); composed with :meth:`ee_link` they give :meth:`ee_pose`.

        Returns
        -------
        translations : array, shape (7, 3)
            m, for ``link1`` .. ``link7``.
        rotations : array, shape (7, 4)
            Unit quaternions ``x, y, z, w`` (``w >= 0``).
        """
        bodies = self._link_bodies
        placements = np.asarray(self.model.body_quat[bodies], dtype=float)[:, [1, 2, 3, 0]]
        half = 0.5 * np.asarray(self.data.qpos, dtype=float)
        turns = np.column_stack([np.zeros(7), np.zeros(7), np.sin(half), np.cos(half)])
        return (np.array(self.model.body_pos[bodies], dtype=float),
                normalized(multiply(placements, turns)))

    def ee_link(self) -> tuple[FloatArray, FloatArray]:
        """Return the fixed TF link ``link7 -> ee``: translation (3,) m, quaternion (4,)."""
        w, x, y, z = np.asarray(self.model.site_quat[self._site], dtype=float)
        return (np.array(self.model.site_pos[self._site], dtype=float),
                normalized(np.array([x, y, z, w])))

    def jacobian(self) -> FloatArray:
        """Return MuJoCo's end-effector Jacobian, shape (6, 7): linear rows, then angular."""
        self._mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self._site)
        return np.vstack([self._jacp, self._jacr])

    def command_joint_velocities(self, velocities: ArrayLike) -> FloatArray:
        """Set the joint velocity command, clipped by :func:`limit_joint_velocities`.

        Parameters
        ----------
        velocities : array, shape (7,)
            rad/s.

        Returns
        -------
        array, shape (7,)
            The command in force.

        Raises
        ------
        SimError
            Wrong length or a non-finite value.
        """
        v = np.asarray(velocities, dtype=float)
        if v.shape != (self.dof,) or not np.all(np.isfinite(v)):
            raise SimError(f'expected {self.dof} finite joint velocities, got {v.tolist()}')
        command = limit_joint_velocities(self.data.qpos, v)
        self.data.ctrl[:] = command
        return command

    def command_twist(self, linear: ArrayLike, angular: ArrayLike, *, damping: float = 0.05,
                      posture: ArrayLike | None = None, posture_gain: float = 0.0
                      ) -> FloatArray:
        """Set the joint velocities that give this end-effector twist (damped least squares).

        Parameters
        ----------
        linear : array, shape (3,)
            m/s, base frame.
        angular : array, shape (3,)
            rad/s, base frame.
        damping, posture, posture_gain
            See :func:`damped_least_squares`.

        Returns
        -------
        array, shape (7,)
            The joint velocity command in force, rad/s.
        """
        twist = np.concatenate([np.asarray(linear, dtype=float), np.asarray(angular, dtype=float)])
        if twist.shape != (6,) or not np.all(np.isfinite(twist)):
            raise SimError(f'expected a finite linear and angular velocity, got {twist.tolist()}')
        velocities = damped_least_squares(self.jacobian(), twist, self.data.qpos,
                                          damping=damping, posture=posture,
                                          posture_gain=posture_gain)
        return self.command_joint_velocities(velocities)

    def stop(self) -> None:
        """Command zero joint velocities."""
        self.data.ctrl[:] = 0.0

    def step(self, steps: int = 1) -> None:
        """Advance the simulation by ``steps`` physics steps; the command is held."""
        for _ in range(steps):
            self._mujoco.mj_step(self.model, self.data)
        # Poses and Jacobians read after a step belong to the new state.
        self._mujoco.mj_kinematics(self.model, self.data)
        self._mujoco.mj_comPos(self.model, self.data)


def check_joint_positions(positions: ArrayLike, what: str = 'joint positions') -> FloatArray:
    """Return ``positions`` as an array, or raise :class:`SimError` naming the bad joint.

    Parameters
    ----------
    positions : array, shape (7,)
        Joint positions, rad, within :data:`LOWER_LIMITS` .. :data:`UPPER_LIMITS`.
    what : str
        What the values are, for the message (e.g. a parameter name).

    Returns
    -------
    array, shape (7,)
    """
    q = np.asarray(positions, dtype=float)
    if q.shape != (len(JOINT_NAMES),) or not np.all(np.isfinite(q)):
        raise SimError(f'{what}: expected {len(JOINT_NAMES)} finite values, got '
                       f'{np.asarray(positions).tolist()}')
    outside = np.flatnonzero((q < LOWER_LIMITS) | (q > UPPER_LIMITS))
    if outside.size:
        index = int(outside[0])
        raise SimError(f'{what}: {JOINT_NAMES[index]} = {q[index]:g} rad is outside its limits '
                       f'[{LOWER_LIMITS[index]:g}, {UPPER_LIMITS[index]:g}]')
    return q


__all__ = ['EE_FRAME', 'JOINT_NAMES', 'LINK_NAMES', 'LOWER_LIMITS', 'PANDA_DH', 'READY',
           'UPPER_LIMITS', 'VELOCITY_LIMITS',
           'SimulatedArm', 'arm_mjcf', 'check_joint_positions', 'damped_least_squares',
           'limit_joint_velocities']
