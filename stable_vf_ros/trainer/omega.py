"""The workspace Omega the trainer learns on: from the data, from the user, inside joint limits.

Rules, in order:

1. ``workspace_low`` / ``workspace_high`` given (both, one value per model axis): Omega is that
   box. Otherwise Omega is the bounding box of the demonstrations and the goal grown by
   ``workspace_margin`` (:meth:`~stable_vf_ros.core.workspace.Workspace.around`).
2. ``joint_lower`` / ``joint_upper`` given (joint space; both, one value per model joint): every
   demonstration sample must lie within the limits, an explicit Omega must lie inside them,
   and a data-derived Omega is clipped to them (its margin shrinks at a limit).
3. Every demonstration sample must lie in Omega and the goal strictly inside it; the error
   names the first sample outside (demonstration, recording, sample index, time, axis, value).

No rclpy here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stable_vf_ros.core.workspace import Workspace
from stable_vf_ros.trainer.demonstrations import Demonstration, DemonstrationError


@dataclass(frozen=True)
class OmegaChoice:
    """Omega and where it came from (for the log and the report).

    Attributes
    ----------
    workspace : Workspace
        The box, in the model's axes.
    source : str
        ``'data'``, ``'data, clipped to the joint limits'`` or ``'workspace_low/high'``.
    """

    workspace: Workspace
    source: str


def _pair(low: Sequence[float], high: Sequence[float], names: tuple[str, str],
          axes: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray] | None:
    """Return the two corners as arrays, or None when both are empty."""
    if not low and not high:
        return None
    for values, name in ((low, names[0]), (high, names[1])):
        if len(values) != len(axes):
            raise DemonstrationError(
                f'parameter {name} has {len(values)} value(s); give one per model axis '
                f'{list(axes)} (and set {names[0]} and {names[1]} together)')
    lower, upper = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    bad = np.flatnonzero(~(np.isfinite(lower) & np.isfinite(upper) & (lower < upper)))
    if bad.size:
        k = int(bad[0])
        raise DemonstrationError(
            f'parameters {names[0]}/{names[1]}: axis {axes[k]!r} has {names[0]} {lower[k]} and '
            f'{names[1]} {upper[k]}; need finite values with {names[0]} < {names[1]}')
    return lower, upper


def require_inside(demonstrations: Sequence[Demonstration], low: np.ndarray, high: np.ndarray,
                   axes: tuple[str, ...], what: str) -> None:
    """Raise naming the first demonstration sample outside ``[low, high]``.

    Parameters
    ----------
    demonstrations : sequence of Demonstration
        Positions of shape (n_samples, n_dims) each.
    low, high : ndarray, shape (n_dims,)
        The box.
    axes : tuple of str
        Axis names, for the message.
    what : str
        What the box is (the parameter names), for the message.
    """
    for number, demo in enumerate(demonstrations):
        outside = (demo.positions < low) | (demo.positions > high)
        if outside.any():
            index, axis = (int(k) for k in np.argwhere(outside)[0])
            value = float(demo.positions[index, axis])
            raise DemonstrationError(
                f'demonstration #{number} ({demo.source}) sample #{index} at '
                f'{demo.start_time + index * demo.dt:.3f} s from the recording\'s start has '
                f'{axes[axis]} = {value:.6g}, outside {what} [{low[axis]:.6g}, '
                f'{high[axis]:.6g}] ({int(outside.any(axis=1).sum())} sample(s) of this '
                'demonstration are outside)')


def choose_omega(demonstrations: Sequence[Demonstration], goal: np.ndarray,
                 axes: tuple[str, ...], *, margin: float,
                 workspace_low: Sequence[float] = (), workspace_high: Sequence[float] = (),
                 joint_lower: Sequence[float] = (),
                 joint_upper: Sequence[float] = ()) -> OmegaChoice:
    """Return Omega by the module's rules.

    Parameters
    ----------
    demonstrations : sequence of Demonstration
        As trained on (after goal alignment).
    goal : ndarray, shape (n_dims,)
        The attractor.
    axes : tuple of str
        Model axis names (joint names in joint space).
    margin : float
        ``workspace_margin`` for a data-derived Omega.
    workspace_low, workspace_high, joint_lower, joint_upper : sequence of float
        The trainer parameters of those names (empty: not given).

    Returns
    -------
    OmegaChoice

    Raises
    ------
    DemonstrationError
        Bad parameter lengths or values, a sample outside the limits or Omega, the goal not
        strictly inside Omega, an explicit Omega that exceeds the joint limits.
    """
    explicit = _pair(workspace_low, workspace_high, ('workspace_low', 'workspace_high'), axes)
    limits = _pair(joint_lower, joint_upper, ('joint_lower', 'joint_upper'), axes)
    if limits is not None:
        require_inside(demonstrations, *limits, axes, 'the joint limits joint_lower/joint_upper')
    if explicit is not None:
        if limits is not None:
            beyond = np.flatnonzero((explicit[0] < limits[0]) | (explicit[1] > limits[1]))
            if beyond.size:
                k = int(beyond[0])
                raise DemonstrationError(
                    f'workspace_low/high [{explicit[0][k]:.6g}, {explicit[1][k]:.6g}] of joint '
                    f'{axes[k]!r} exceeds its limits [{limits[0][k]:.6g}, {limits[1][k]:.6g}]: '
                    'Omega must lie inside joint_lower/joint_upper')
        choice = OmegaChoice(Workspace(*explicit), 'workspace_low/high')
        require_inside(demonstrations, choice.workspace.low, choice.workspace.high, axes,
                       'workspace_low/high')
    else:
        x = np.concatenate([demo.positions for demo in demonstrations])
        around = Workspace.around(x, goal, margin)
        if limits is None:
            choice = OmegaChoice(around, 'data')
        else:
            choice = OmegaChoice(Workspace(np.maximum(around.low, limits[0]),
                                           np.minimum(around.high, limits[1])),
                                 'data, clipped to the joint limits')
    try:
        choice.workspace.require_inside(goal, 'goal')
    except ValueError as error:
        raise DemonstrationError(f'{error} (Omega from {choice.source})') from None
    return choice


__all__ = ['OmegaChoice', 'choose_omega', 'require_inside']
