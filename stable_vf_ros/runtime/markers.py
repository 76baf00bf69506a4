"""What the generator shows in RViz / Foxglove, as plain data (the node turns it into markers).

:func:`scene` describes, for a task-space model (position axes, and the position part of a
pose-space model): the workspace Omega as a translucent box, the goal as a sphere, a sparse
arrow field of the executed field on the plane of the first two model axes through the current
position, and the state as the colour of the box and a text over the goal. Axes outside the
model are drawn at the current position (or the goal's value before a pose arrived). Joint-space
models have no Cartesian picture: only the state text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stable_vf_ros.runtime.supervisor import GeneratorLogic

FloatArray = NDArray[np.float64]

#: RGBA of each status (the box, the text).
STATUS_COLOURS = {
    'waiting': (1.0, 0.8, 0.0, 1.0),
    'running': (0.1, 0.8, 0.2, 1.0),
    'reached': (0.2, 0.4, 1.0, 1.0),
    'stopped': (0.9, 0.1, 0.1, 1.0),
}
BOX_ALPHA = 0.15


@dataclass(frozen=True)
class Shape:
    """One marker, ROS-free.

    Attributes
    ----------
    namespace : str
        Marker namespace (``omega``, ``goal``, ``field``, ``state``).
    kind : str
        ``'cube'``, ``'sphere'``, ``'arrows'`` (a list of line segments) or ``'text'``.
    position : array, shape (3,)
        Centre (cube, sphere, text).
    scale : array, shape (3,)
        Size (cube, sphere), shaft width (arrows, first entry), text height (third entry).
    colour : tuple of 4 float
        RGBA in [0, 1].
    segments : array, shape (n, 2, 3)
        Start and end of each arrow (arrows only).
    text : str
        The text (text only).
    """

    namespace: str
    kind: str
    position: FloatArray
    scale: FloatArray
    colour: tuple[float, float, float, float]
    segments: FloatArray
    text: str = ''


def _shape(namespace: str, kind: str, position: FloatArray, scale: FloatArray,
           colour: tuple[float, float, float, float], *, segments: FloatArray | None = None,
           text: str = '') -> Shape:
    return Shape(namespace, kind, position, scale, colour,
                 np.zeros((0, 2, 3)) if segments is None else segments, text)


def scene(logic: GeneratorLogic, arrows_per_side: int = 7) -> list[Shape]:
    """Describe Omega, the goal, a sparse arrow field and the state (module docstring).

    Parameters
    ----------
    logic : GeneratorLogic
        The running generator (read only; call under the node's lock or on a quiet logic).
    arrows_per_side : int
        Arrows along each of the two plane axes.

    Returns
    -------
    list of Shape
    """
    status = logic.status()
    colour = STATUS_COLOURS.get(status, STATUS_COLOURS['stopped'])
    label = status if logic.stop_reason is None else f'{status}: {logic.stop_reason.value}'
    tracked = logic.tracked
    if logic.joint_space:
        return [_shape('state', 'text', np.zeros(3), np.array([0.0, 0.0, 0.05]), colour,
                       text=label)]
    pos_idx = tracked.pos_idx
    n_pos = pos_idx.size
    low, high = tracked.low[:n_pos], tracked.high[:n_pos]
    # Axes outside the model: at the current position, else at the goal message's value.
    here = tracked.position[:3].copy() if tracked.have_pose and tracked.pose_valid \
        else np.zeros(3)
    if tracked.off_goal is not None and not (tracked.have_pose and tracked.pose_valid):
        here[tracked.off_idx] = tracked.off_goal
    centre, size = here.copy(), np.full(3, 1e-3)
    centre[pos_idx] = 0.5 * (low + high)
    size[pos_idx] = high - low
    goal = here.copy()
    goal[pos_idx] = tracked.goal[:n_pos]
    extent = float(np.max(high - low))
    shapes = [
        _shape('omega', 'cube', centre, size, (*colour[:3], BOX_ALPHA)),
        _shape('goal', 'sphere', goal, np.full(3, 0.03 * extent), (1.0, 1.0, 1.0, 0.9)),
        _shape('state', 'text', goal + np.array([0.0, 0.0, 0.06 * extent]),
               np.array([0.0, 0.0, 0.04 * extent]), colour, text=label),
    ]
    if n_pos >= 2 and arrows_per_side > 0:
        shapes.append(_shape('field', 'arrows', centre, np.array([0.004 * extent, 0.0, 0.0]),
                             (0.6, 0.6, 0.6, 0.9),
                             segments=_arrow_field(logic, here, arrows_per_side)))
    return shapes


def _arrow_field(logic: GeneratorLogic, here: FloatArray, per_side: int) -> FloatArray:
    """Arrows of the executed field on the plane of the first two model axes through ``here``.

    Each arrow starts at a grid point inside Omega; its length is 0.8 grid cells at the
    fastest speed drawn (direction true, lengths to scale with each other).
    """
    tracked = logic.tracked
    pos_idx = tracked.pos_idx
    low, high = tracked.low, tracked.high
    state = tracked.model_state() if tracked.have_pose and tracked.pose_valid else tracked.goal
    fractions = (np.arange(per_side) + 0.5) / per_side
    a, b = np.meshgrid(low[0] + fractions * (high[0] - low[0]),
                       low[1] + fractions * (high[1] - low[1]), indexing='ij')
    points = np.repeat(state[None, :], a.size, axis=0)
    points[:, 0], points[:, 1] = a.ravel(), b.ravel()
    velocity = logic.config.speed_scale * np.asarray(
        logic.model.velocity(points - tracked.offset), dtype=float)
    planar = velocity[:, :2]
    speed = np.hypot(planar[:, 0], planar[:, 1])
    fastest = float(speed.max()) if speed.size else 0.0
    cell = 0.8 * min(float(high[0] - low[0]), float(high[1] - low[1])) / per_side
    length = cell / fastest if fastest > 0.0 and math.isfinite(fastest) else 0.0
    segments = np.repeat(here[None, None, :], points.shape[0], axis=0).repeat(2, axis=1)
    for k in (0, 1):
        segments[:, 0, pos_idx[k]] = points[:, k]
        segments[:, 1, pos_idx[k]] = points[:, k] + length * planar[:, k]
    return segments


__all__ = ['STATUS_COLOURS', 'Shape', 'scene']
