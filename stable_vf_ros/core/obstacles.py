"""Obstacle geometry: spheres, boxes and cylinders, their distance function and outline.

Shared by the run-time avoidance (:mod:`stable_vf_ros.runtime.obstacles`, which states what
it guarantees) and the training report (which draws an obstacle set over the streamlines).
An obstacle is in the model's frame; its *inflated* form is every point closer than its
``margin`` to the shape (convex, with rounded edges).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from stable_vf_ros.core.quaternion import rotate

FloatArray = NDArray[np.float64]

SHAPES = ('sphere', 'box', 'cylinder')
"""The obstacle shapes (visualization_msgs SPHERE, CUBE, CYLINDER)."""
SIZE_FLOOR = 1e-9
"""Half-extents below this (model units) are degenerate."""


class ObstacleError(ValueError):
    """An obstacle cannot be used; the message names it and the field."""


@dataclass(frozen=True)
class Obstacle:
    """One obstacle in the model's frame.

    Attributes
    ----------
    name : str
        Names it in warnings and the certificate statement (a marker: ``ns/id``).
    shape : str
        ``'sphere'``, ``'box'`` or ``'cylinder'`` (axis along the local z).
    center : tuple of 3 float
        Position of its centre, model units.
    half_extents : tuple of 3 float
        Sphere ``(r, r, r)``; box half edge lengths; cylinder ``(r, r, h / 2)``.
    orientation : tuple of 4 float
        Quaternion ``(x, y, z, w)`` of its local axes.
    margin : float
        Safety margin added all round, model units (>= 0).
    velocity : tuple of 3 float or None
        Its velocity, model units/s; None: from successive updates.
    frame_id : str
        Frame of ``center`` ('' : the model's).
    lifetime : float
        Seconds it lives after its update (0: until deleted).
    """

    name: str
    shape: str
    center: tuple[float, float, float]
    half_extents: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    margin: float = 0.0
    velocity: tuple[float, float, float] | None = None
    frame_id: str = ''
    lifetime: float = 0.0

    def checked(self, frame_id: str) -> Obstacle:
        """Return it with a normalised quaternion, or raise naming what is wrong.

        Parameters
        ----------
        frame_id : str
            The model's frame ('' : any).

        Raises
        ------
        ObstacleError
            Unknown shape, wrong frame, NaN/inf, a size <= :data:`SIZE_FLOOR`, negative margin.
        """
        where = f'obstacle {self.name!r}'
        if self.shape not in SHAPES:
            raise ObstacleError(f'{where}: shape {self.shape!r} is not one of {SHAPES}')
        if frame_id and self.frame_id and self.frame_id != frame_id:
            raise ObstacleError(f'{where}: frame {self.frame_id!r}, expected the model frame '
                                f'{frame_id!r}')
        values = {'center': self.center, 'half_extents': self.half_extents,
                  'orientation': self.orientation, 'margin': (self.margin,),
                  'lifetime': (self.lifetime,), 'velocity': self.velocity or (0.0, 0.0, 0.0)}
        for name, numbers in values.items():
            if not all(math.isfinite(float(value)) for value in numbers):
                raise ObstacleError(f'{where}: {name} {list(numbers)} is not finite')
        if len(self.center) != 3 or len(self.half_extents) != 3 or len(self.orientation) != 4:
            raise ObstacleError(f'{where}: center and half_extents need 3 values, orientation 4')
        if min(self.half_extents) <= SIZE_FLOOR:
            raise ObstacleError(f'{where}: degenerate size {list(self.half_extents)} (every '
                                f'half-extent must exceed {SIZE_FLOOR:g})')
        if self.margin < 0.0 or self.lifetime < 0.0:
            raise ObstacleError(f'{where}: margin {self.margin} and lifetime {self.lifetime} '
                                'must be >= 0')
        q = np.asarray(self.orientation, dtype=float)
        length = float(np.linalg.norm(q))
        if not length > 0.5:
            raise ObstacleError(f'{where}: orientation {list(self.orientation)} is not a '
                                'rotation (norm far from 1)')
        unit = tuple(float(value) for value in q / length)
        return replace(self, orientation=(unit[0], unit[1], unit[2], unit[3]),
                       center=(float(self.center[0]), float(self.center[1]),
                               float(self.center[2])))

    def summary(self) -> str:
        """``name (shape at [..], half-extents [..], margin m)`` for statements."""
        center = ', '.join(f'{value:.4g}' for value in self.center)
        extents = ', '.join(f'{value:.4g}' for value in self.half_extents)
        moving = '' if not self.velocity or not any(self.velocity) else ', moving'
        return (f'{self.name!r} ({self.shape} at [{center}], half-extents [{extents}], margin '
                f'{self.margin:.4g}{moving})')


def shape_distance(code: int, local: Sequence[float],
                   extents: Sequence[float]) -> tuple[float, float, float, float]:
    """Signed distance to a shape's surface and its gradient, in the shape's local frame.

    Parameters
    ----------
    code : int
        Index into :data:`SHAPES`.
    local : sequence of 3 float
        The point in the local frame (centre at the origin).
    extents : sequence of 3 float
        Half-extents.

    Returns
    -------
    (d, gx, gy, gz)
        d < 0 inside; the gradient has unit length (outside: the direction from the nearest
        surface point).
    """
    px, py, pz = local
    if code == 0:
        rho = math.sqrt(px * px + py * py + pz * pz)
        if rho == 0.0:
            return -extents[0], 1.0, 0.0, 0.0
        return rho - extents[0], px / rho, py / rho, pz / rho
    if code == 1:
        qx, qy, qz = abs(px) - extents[0], abs(py) - extents[1], abs(pz) - extents[2]
        ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
        outside = math.sqrt(ox * ox + oy * oy + oz * oz)
        if outside > 0.0:
            return (outside, math.copysign(ox, px) / outside, math.copysign(oy, py) / outside,
                    math.copysign(oz, pz) / outside)
        if qx >= qy and qx >= qz:
            return qx, math.copysign(1.0, px), 0.0, 0.0
        if qy >= qz:
            return qy, 0.0, math.copysign(1.0, py), 0.0
        return qz, 0.0, 0.0, math.copysign(1.0, pz)
    rho = math.hypot(px, py)
    ux, uy = (px / rho, py / rho) if rho > 0.0 else (1.0, 0.0)
    qr, qz = rho - extents[0], abs(pz) - extents[2]
    orr, oz = max(qr, 0.0), max(qz, 0.0)
    outside = math.hypot(orr, oz)
    if outside > 0.0:
        radial = orr / outside
        return outside, ux * radial, uy * radial, math.copysign(oz, pz) / outside
    if qr >= qz:
        return qr, ux, uy, 0.0
    return qz, 0.0, 0.0, math.copysign(1.0, pz)


def outline(obstacle: Obstacle, axes: tuple[int, int], count: int = 96) -> FloatArray:
    """Return the projection of the inflated obstacle onto a plane of two pose axes (a polygon).

    Convex, so its boundary is traced by the support points in the plane's directions.

    Parameters
    ----------
    obstacle : Obstacle
    axes : (int, int)
        Pose indices (0 x, 1 y, 2 z) of the plane.
    count : int
        Vertices.

    Returns
    -------
    ndarray, shape (count, 2)
    """
    rotation = rotate(np.asarray(obstacle.orientation, dtype=float), np.eye(3)).T
    extents = np.asarray(obstacle.half_extents, dtype=float)
    center = np.asarray(obstacle.center, dtype=float)
    result = np.empty((count, 2))
    for k, angle in enumerate(np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)):
        direction = np.zeros(3)
        direction[axes[0]], direction[axes[1]] = math.cos(angle), math.sin(angle)
        local = rotation.T @ direction
        if obstacle.shape == 'sphere':
            support = extents[0] * local
        elif obstacle.shape == 'box':
            support = np.sign(local) * extents
        else:
            radial = math.hypot(local[0], local[1])
            support = np.array([extents[0] * local[0] / radial if radial else 0.0,
                                extents[0] * local[1] / radial if radial else 0.0,
                                extents[2] * np.sign(local[2])])
        point = center + rotation @ support + obstacle.margin * direction
        result[k] = point[axes[0]], point[axes[1]]
    return result


def obstacles_from_yaml(document: Any, source: str) -> list[Obstacle]:
    """Obstacles from a YAML document: ``obstacles: [{name, shape, center, size, ...}]``.

    Each entry: ``name``, ``shape`` (sphere/box/cylinder), ``center`` (3 values), ``size``
    (sphere: ``radius``; box: 3 half-extents; cylinder: ``[radius, half_height]``),
    optional ``orientation`` (x, y, z, w), ``margin``, ``velocity``, ``frame_id``.

    Raises
    ------
    ObstacleError
        Malformed entry, naming the file and the entry.
    """
    entries = document.get('obstacles') if isinstance(document, dict) else None
    if not isinstance(entries, list):
        raise ObstacleError(f'{source}: expected a top-level "obstacles:" list')
    result = []
    for k, entry in enumerate(entries):
        where = f'{source}: obstacles[{k}]'
        if not isinstance(entry, dict):
            raise ObstacleError(f'{where} is not a mapping')
        where += f" ({entry.get('name', f'obstacle_{k}')!r})"
        if entry.get('shape') not in SHAPES:
            raise ObstacleError(f'{where}: shape {entry.get("shape")!r} is not one of {SHAPES}')
        try:
            shape = str(entry['shape'])
            size = entry['size']
            sizes = [float(size)] if not isinstance(size, list) else [float(v) for v in size]
            if shape == 'sphere':
                extents = (sizes[0], sizes[0], sizes[0])
            elif shape == 'cylinder':
                extents = (sizes[0], sizes[0], sizes[1])
            else:
                extents = (sizes[0], sizes[1], sizes[2])
            center = [float(value) for value in entry['center']]
            orientation = [float(value) for value in entry.get('orientation', [0, 0, 0, 1])]
            velocity = entry.get('velocity')
            obstacle = Obstacle(
                name=str(entry.get('name', f'obstacle_{k}')), shape=shape,
                center=(center[0], center[1], center[2]), half_extents=extents,
                orientation=(orientation[0], orientation[1], orientation[2], orientation[3]),
                margin=float(entry.get('margin', 0.0)),
                velocity=None if velocity is None else (float(velocity[0]), float(velocity[1]),
                                                        float(velocity[2])),
                frame_id=str(entry.get('frame_id', '')))
        except (KeyError, IndexError, TypeError, ValueError) as error:
            raise ObstacleError(f'{where}: {type(error).__name__}: {error}') from None
        result.append(obstacle.checked(''))
    return result


def read_obstacles_file(path: str) -> list[Obstacle]:
    """Read an obstacles YAML file (:func:`obstacles_from_yaml`).

    Raises
    ------
    ObstacleError
        Unreadable file, bad YAML or a malformed obstacle (the file and entry named).
    """
    try:
        document = yaml.safe_load(pathlib.Path(path).read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ObstacleError(f'cannot read obstacles file {path!r}: {error}') from None
    return obstacles_from_yaml(document, path)


__all__ = ['SHAPES', 'SIZE_FLOOR', 'Obstacle', 'ObstacleError', 'obstacles_from_yaml', 'outline',
           'read_obstacles_file',
           'shape_distance']
