"""The ``obstacles`` topic: visualization_msgs/MarkerArray -> obstacles of the avoidance.

What a perception node (or a user) publishes is also what RViz shows: SPHERE, CUBE and
CYLINDER markers, ``pose`` and ``scale`` (RViz's meaning: full sizes; a SPHERE with unequal
scales is taken as the sphere around it, a CYLINDER's radius is the larger of x/y), the
header's ``frame_id`` (must be the model's frame) and ``stamp`` (successive stamps of one
marker give its velocity), ``lifetime`` (0: until deleted), and the actions ADD/MODIFY,
DELETE (one ``ns``/``id``) and DELETEALL. A marker that cannot be used (another type, wrong
frame, NaN, a size <= 0) is refused with a warning naming it (``ns/id``), whole: a refused
update of a known marker leaves its previous obstacle in place. The markers are kept by
``ns/id`` across messages (RViz's rule); every message hands the whole set to
:meth:`~stable_vf_ros.runtime.obstacles.ObstacleAvoidance.set_obstacles`.

No rclpy here: the node subscribes and passes each message to :meth:`ObstacleInput.take`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from visualization_msgs.msg import Marker

from stable_vf_ros.runtime.obstacles import Obstacle, ObstacleAvoidance, ObstacleError

SHAPE_OF_TYPE = {Marker.SPHERE: 'sphere', Marker.CUBE: 'box', Marker.CYLINDER: 'cylinder'}


def marker_name(marker: Any) -> str:
    """``ns/id`` of a marker (its key in RViz)."""
    return f'{marker.ns}/{marker.id}'


def stamp_seconds(stamp: Any) -> float | None:
    """Return a header stamp in seconds, None for the zero stamp (unknown)."""
    seconds = float(stamp.sec) + 1e-9 * float(stamp.nanosec)
    return seconds if seconds > 0.0 else None


def marker_obstacle(marker: Any, frame_id: str, margin: float = 0.0) -> Obstacle:
    """One ADD/MODIFY marker as a checked :class:`Obstacle`.

    Parameters
    ----------
    marker : visualization_msgs.msg.Marker
    frame_id : str
        The model's frame ('' : any).
    margin : float
        Safety margin of this obstacle (added to the avoidance's global one).

    Raises
    ------
    ObstacleError
        Another marker type, wrong frame, NaN, a degenerate size (the marker named).
    """
    name = marker_name(marker)
    shape = SHAPE_OF_TYPE.get(marker.type)
    if shape is None:
        raise ObstacleError(f'marker {name!r}: type {marker.type} is not SPHERE (2), CUBE (1) '
                            'or CYLINDER (3)')
    position, orientation, scale = marker.pose.position, marker.pose.orientation, marker.scale
    sx, sy, sz = float(scale.x), float(scale.y), float(scale.z)
    if shape == 'sphere':
        radius = 0.5 * max(sx, sy, sz)
        extents = (radius, radius, radius)
        if min(sx, sy, sz) <= 0.0 or not all(math.isfinite(v) for v in (sx, sy, sz)):
            extents = (0.5 * sx, 0.5 * sy, 0.5 * sz)  # refused by the check, named
    elif shape == 'cylinder':
        radius = 0.5 * max(sx, sy)
        extents = (radius if min(sx, sy) > 0.0 else 0.0, radius if min(sx, sy) > 0.0 else 0.0,
                   0.5 * sz)
    else:
        extents = (0.5 * sx, 0.5 * sy, 0.5 * sz)
    q = (float(orientation.x), float(orientation.y), float(orientation.z), float(orientation.w))
    if q == (0.0, 0.0, 0.0, 0.0):
        q = (0.0, 0.0, 0.0, 1.0)  # publishers that leave the quaternion zero mean "unrotated"
    lifetime = float(marker.lifetime.sec) + 1e-9 * float(marker.lifetime.nanosec)
    obstacle = Obstacle(
        name=name, shape=shape,
        center=(float(position.x), float(position.y), float(position.z)),
        half_extents=extents, orientation=q, margin=margin,
        frame_id=str(marker.header.frame_id), lifetime=lifetime)
    try:
        return obstacle.checked(frame_id)
    except ObstacleError as error:
        raise ObstacleError(str(error).replace('obstacle', 'marker', 1)) from None


class ObstacleInput:
    """The markers received so far, by ``ns/id``, fed to an :class:`ObstacleAvoidance`.

    Parameters
    ----------
    avoidance : ObstacleAvoidance
    margin : float
        Per-marker safety margin (added to the avoidance's global margin).
    static : sequence of Obstacle
        Obstacles applied besides the markers (the ``obstacles_file``).
    """

    def __init__(self, avoidance: ObstacleAvoidance, margin: float = 0.0,
                 static: Sequence[Obstacle] = ()) -> None:
        self.avoidance = avoidance
        self.margin = float(margin)
        self.static = list(static)
        self._markers: dict[str, tuple[Obstacle, float | None]] = {}

    @property
    def names(self) -> list[str]:
        """``ns/id`` of the markers held (expired ones included until the next message)."""
        return list(self._markers)

    def take(self, message: Any) -> list[str]:
        """Apply one MarkerArray; return the warnings to log (one line each, marker named).

        Parameters
        ----------
        message : visualization_msgs.msg.MarkerArray
        """
        warnings: list[str] = []
        # Forget what expired first, so an expired marker does not come back with this message.
        live = {obstacle.name for obstacle in self.avoidance.obstacles}
        self._markers = {name: entry for name, entry in self._markers.items() if name in live}
        for marker in message.markers:
            name = marker_name(marker)
            if marker.action == Marker.DELETEALL:
                self._markers.clear()
            elif marker.action == Marker.DELETE:
                self._markers.pop(name, None)
            elif marker.action == Marker.ADD:  # MODIFY is the same value
                try:
                    obstacle = marker_obstacle(marker, self.avoidance.frame_id, self.margin)
                except ObstacleError as error:
                    kept = ' (its previous obstacle stays)' if name in self._markers else ''
                    warnings.append(f'obstacle refused: {error}{kept}')
                    continue
                stamp = stamp_seconds(marker.header.stamp)
                # A zero stamp: the receive time (so an unchanged marker keeps its lifetime).
                self._markers[name] = (obstacle, stamp if stamp is not None
                                       else self.avoidance.now())
            else:
                warnings.append(f'obstacle refused: marker {name!r}: action {marker.action} is '
                                'not ADD, DELETE or DELETEALL')
        entries = list(self._markers.values())
        refusals = self.avoidance.set_obstacles(
            self.static + [obstacle for obstacle, _ in entries],
            stamps=[None] * len(self.static) + [stamp for _, stamp in entries])
        warnings.extend(f'obstacle refused: {line}' for line in refusals)
        live = {obstacle.name for obstacle in self.avoidance.obstacles}
        self._markers = {name: entry for name, entry in self._markers.items() if name in live}
        warnings.extend(self.avoidance.drain_warnings())
        return warnings


__all__ = ['SHAPE_OF_TYPE', 'ObstacleInput', 'marker_name', 'marker_obstacle', 'stamp_seconds']
