"""Obstacle avoidance by modulation of the executed field, with what it still guarantees.

Obstacles are spheres, boxes and cylinders in the model's frame (the frame of its positions;
a goal message moves the field, not the obstacles), each inflated by a safety margin: the
*inflated obstacle* is the set of points closer than ``margin`` to the shape (a rounded, still
convex shape; the geometry is :mod:`stable_vf_ros.core.obstacles`). :class:`ObstacleAvoidance`
is a :class:`~stable_vf_ros.runtime.modifiers.FieldModifier`: it changes the executed field
``v`` (learned field, safety filter, ``speed_scale``) at the position part ``x`` of the state
(task-space models, and the position part of pose-space models; joint-space models refused)
by the modulation of Khansari-Zadeh & Billard (Autonomous Robots 2012), in the form of Huber,
Billard & Slotine (RA-L 2019) for moving ones::

    v_out = v_o + M(x) (v - v_o),   M = M_1 ... M_n,   M_i = E_i D_i E_i^-1,

with ``E_i = [r_i, t_1 .. t_{d-1}]`` (``r_i`` the direction from the obstacle's centre, the
``t`` orthogonal to the surface normal ``n_i``), ``D_i = diag(1 - w_i eta_i, 1 + w_i eta_i, ...)``,
``eta_i = (1 - d_i / D_i)^2`` for the distance ``d_i`` to the inflated surface within the
influence distance ``D_i`` (0 beyond: far from every obstacle the field is left exactly alone),
the weights ``w_i = prod_{j != i} d_j / (d_i + d_j)`` of Khansari-Zadeh & Billard (1 at obstacle
i's surface, 0 there for the others), and ``v_o = sum_i w_i v_o,i`` the obstacles' weighted
velocity. ``M v`` is computed without E: with ``a = (v . n) / (r . n)``, ``M_i v = (1 - w eta) a r
+ (1 + w eta) (v - a r)``. Then Omega's face rows of the safety filter (``-gamma (x_k - low_k)
<= u_k <= gamma (high_k - x_k)``, gamma the model filter's ``barrier_rate``, else
:data:`DEFAULT_BARRIER_RATE` x demonstrated speed / size of Omega) are re-imposed on the
position part by the exact projection of :mod:`stable_vf_ros.core.safety` onto these rows and
one more, ``n . (u - v_o) >= min(0, n . (v_out - v_o))`` of the nearest obstacle, so the clip
cannot turn the motion into it.

What still holds (the statement :meth:`ObstacleAvoidance.describe` and ``doc/obstacles.md``
give), for the commands the generator sends (each held for one command period ``T``):

* **Omega stays positively invariant** and the speed limits and hard cap still hold (the face
  rows are re-imposed last in the modifier; the limits scale the result by a positive factor).
* **Never inside an inflated obstacle**, for a start outside every inflated obstacle: at obstacle
  i's surface ``w_i = 1`` and ``1 - eta_i = 0``, so the velocity relative to the obstacle has no
  component along ``n_i``, and the re-imposed rows keep it so; and a command held for ``T``
  closes at most :data:`STEP_FRACTION` of the distance to each inflated surface (the step
  rule: the distance to a convex set is convex, so ``d(x + T u) >= d(x) + T n.u``), so this
  holds for the sampled commands, not only for the continuous flow. For a static obstacle it
  holds whatever the faces (``u = 0`` meets all rows). For a moving one it holds while the
  rows are feasible: the obstacle moves slower than :data:`SPEED_FRACTION` of the speed limit,
  its inflated surface stays at least :data:`FACE_CLEARANCE` x its influence distance from
  every face of Omega (an obstacle pushing the robot into a face cannot be avoided; the face
  wins and the case is counted, :attr:`ObstacleAvoidance.violations`), and its motion between
  updates is predicted by its velocity within the buffer kept from it
  (:data:`PREDICTION_FACTOR` x the velocity change seen between its last two updates x their
  interval) and its delays by :data:`LATENCY_HORIZON` x its speed (the pose's age, the update's
  transport, the command's execution: a pose that is up to that much late is still outside).
  The speed limits scale the whole command (in pose space the angular limit can bind too),
  which would leave the motion slower along a moving obstacle's normal than the obstacle: its
  rows are re-imposed after the limits (:meth:`ObstacleAvoidance.after_limits`), the rest of
  the motion shortened to stay within the linear limit.
* **Convergence** to x*: as the anchors prove it (isolated, convex or star-shaped obstacles,
  not containing x*, not touching each other; every start except a set of measure zero, the
  saddle trajectories that meet the obstacle head-on), for our cut-off weighting ``eta`` (which
  keeps their sign and boundary properties); otherwise as measured by
  ``test/benchmarks/benchmark_obstacles.py``. The learned field's certificate (``L`` decreasing)
  holds only where the field is left alone: beyond every influence distance.
* **Obstacle over x*** (x* inside an inflated obstacle): the motion goes to its surface and the
  generator stops there with ``goal_blocked`` (within :attr:`ObstacleAvoidance.contact_distance`
  of the surface, or 10 % of the obstacle's influence distance, whichever is larger).
  **Obstacle over the current position**: stop with ``inside_obstacle``.
* **Touching obstacles** (inflated obstacles closer than the sum of their margins: a gap the
  motion could only crawl through): accepted (refusing a real obstacle would be worse) and
  named in :meth:`describe` with a warning. Each is still kept out of (the step rule holds for
  every obstacle at once, by cyclic projections and, if need be, a slower command), but the
  union is not convex: convergence is not covered, the motion may stall in the notch.

A moving obstacle's position is extrapolated from its last update with its velocity (given, or
from the last two updates' stamps) for at most :data:`EXTRAPOLATION_LIMIT` s. Only translations
are modelled (a turning obstacle is treated as translating). A model with fewer than three
position axes sees the slice of each obstacle through its centre in the missing axes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stable_vf_ros.core.obstacles import (
    SHAPES,
    Obstacle,
    ObstacleError,
    obstacles_from_yaml,
    read_obstacles_file,
    shape_distance,
)
from stable_vf_ros.core.quaternion import rotate
from stable_vf_ros.core.safety import _project
from stable_vf_ros.runtime.tracking import AXIS_INDEX

FloatArray = NDArray[np.float64]

DEFAULT_BARRIER_RATE = 1.0
"""gamma of the face rows for a model without a safety filter, x demonstrated speed / size."""
DEFAULT_INFLUENCE = 1.0
"""Default influence distance, x the inflated obstacle's largest half-extent."""
STEP_FRACTION = 0.5
"""Within one command period the motion closes at most this fraction of the distance to an
inflated surface (the discrete-time form of "never inside": the distance to a convex set is
convex, so ``d(x + T u) >= d(x) + T n.u >= (1 - STEP_FRACTION) d(x)``)."""
PREDICTION_FACTOR = 2.0
"""A moving obstacle is kept this many times ``|dv| x interval`` further away (module doc)."""
CONTACT_ROUNDING = 1e-9
"""``inside_obstacle`` needs the state deeper than this x the influence distance (round-off of
a state that converged onto the surface is not a contact)."""
BLOCKED_FRACTION = 0.1
"""``goal_blocked`` stops within this fraction of the blocking obstacle's influence distance."""
STEP_PASSES = 8
"""Cyclic projections onto the step rows before the fallback scaling."""
SPEED_FRACTION = 0.25
"""Moving obstacles faster than this fraction of the speed limit break the guarantee."""
FACE_CLEARANCE = 1.0
"""An inflated obstacle closer to a face of Omega than this x its influence distance breaks
the guarantee for moving obstacles (and is counted by the benchmark)."""
EXTRAPOLATION_LIMIT = 1.0
"""Seconds a moving obstacle is extrapolated after its last update (then it stands still)."""
LATENCY_HORIZON = 0.1
"""Seconds of delay between the world and the generator's view of it that a moving obstacle's
buffer covers: the pose is judged when it arrives (it was measured earlier), the obstacle is
placed at its message's position on arrival, and the command acts after the tick. Without this
``|v_o| x horizon`` buffer a robot pushed along by a moving obstacle rides its surface, and any
such delay puts the pose a hair inside it."""
_Near = tuple[float, float, float, float, float, float, float, '_Compiled']
"""d, normal (x, y, z), reference direction (x, y, z), the obstacle."""


@dataclass
class _Compiled:
    """One obstacle as plain floats for the per-tick path."""

    obstacle: Obstacle
    code: int  # index into SHAPES
    center: list[float]  # at base_time
    rotation: list[float]  # row-major 3x3, local -> model frame
    extents: list[float]
    margin: float
    influence: float
    velocity: list[float]
    base_time: float  # logic clock of the update
    expires_at: float
    moving: bool = False
    prediction: float = 0.0  # extra distance kept from a moving obstacle (its prediction error)
    slice_axes: list[int] = field(default_factory=list)  # model position axes (0..2)


class ObstacleAvoidance:
    """The modulation modifier (see the module docstring).

    Parameters
    ----------
    model : VectorFieldModel
        The learned model: frame, axes, goal, Omega, ``demonstrated_speed``, safety filter.
    clock : callable returning float, optional
        The generator's clock (moving obstacles are extrapolated with it, lifetimes judged).
    margin : float, optional
        Default safety margin, model units (an obstacle's own margin is added to it).
    influence : float, optional
        Influence distance, x the inflated obstacle's largest half-extent.
    contact_distance : float, optional
        ``goal_blocked`` stops within this distance of the surface of an inflated obstacle
        holding x* (default 1e-3 x the size of Omega), or within :data:`BLOCKED_FRACTION` of
        that obstacle's influence distance, whichever is larger: the modulated field slows
        the normal approach to zero at the surface, so a fixed small distance may take
        arbitrarily long to reach.
    barrier_rate : float, optional
        gamma of the face rows (default: the model filter's, else
        :data:`DEFAULT_BARRIER_RATE` x demonstrated speed / size of Omega).
    period : float, optional
        The command period, s (``1 / rate_hz``): a command held for one period closes at most
        :data:`STEP_FRACTION` of the distance to any inflated surface.

    Raises
    ------
    ObstacleError
        A joint-space model (obstacles are positions).
    """

    def __init__(self, model: Any, *, clock: Callable[[], float] = time.monotonic,
                 margin: float = 0.0, influence: float = DEFAULT_INFLUENCE,
                 contact_distance: float | None = None,
                 barrier_rate: float | None = None, period: float = 0.01) -> None:
        space = getattr(model, 'space', 'task')
        if space == 'joint':
            raise ObstacleError('obstacles refused: the model is a joint-space model (its axes '
                                f'{list(model.axes)} are joints, obstacles are positions)')
        if not (math.isfinite(margin) and margin >= 0.0 and math.isfinite(influence)
                and influence > 0.0 and math.isfinite(period) and period > 0.0):
            raise ObstacleError(f'obstacle margin {margin} must be >= 0, influence '
                                f'{influence} and period {period} > 0')
        self.period = float(period)
        axes = tuple(model.axes)
        position_axes = axes[:-3] if space == 'pose' else axes
        self.frame_id = str(getattr(model, 'frame_id', '') or '')
        self.units = str(getattr(model, 'units', 'm'))  # of the positions, for messages
        #: Pose index (0..2) of each position dimension of the model state.
        self.position_axes = [AXIS_INDEX[name] for name in position_axes]
        self.n_pos = len(self.position_axes)
        self._full = self.position_axes == [0, 1, 2]
        mask = [1.0 if axis in self.position_axes else 0.0 for axis in range(3)]
        self._mask = (mask[0], mask[1], mask[2])
        self.margin = float(margin)
        self.influence = float(influence)
        self._clock = clock
        self._goal_source: Any = model
        low = np.asarray(model.workspace_low, dtype=float)
        high = np.asarray(model.workspace_high, dtype=float)
        size = float(np.max(high[:self.n_pos] - low[:self.n_pos]))
        safety = getattr(model, 'safety_filter', None)
        if barrier_rate is None:
            barrier_rate = (float(safety.barrier_rate) if safety is not None else
                            DEFAULT_BARRIER_RATE * float(model.demonstrated_speed) / size)
        self.barrier_rate = float(barrier_rate)
        self.contact_distance = float(1e-3 * size if contact_distance is None
                                      else contact_distance)
        self._compiled: list[_Compiled] = []
        # name -> (stamp, centre, velocity) of its last update
        self._previous: dict[str, tuple[float, tuple[float, float, float],
                                        tuple[float, float, float]]] = {}
        self._next_expiry = math.inf
        self._geometry_key: tuple[int, int, int] = (0, 0, 0)
        self._low_ref: Any = None
        self._high_ref: Any = None
        self._goal_ref: Any = None
        self._low: list[float] = []
        self._high: list[float] = []
        self._goal: list[float] = []
        self._version = 0  # bumped by every change of the obstacles
        self._any_moving = False
        self._cache_key: tuple[float, ...] = ()
        self._cache: list[_Near] = []
        self._modified_at = 0.0  # the clock's time of the latest modify()
        self._goal_key: tuple[Any, ...] = ()
        self._goal_holders: list[bool] = []
        #: Set when the obstacles change; the coordinator recomputes the command then.
        self.changed = False
        #: Ticks where the re-imposed face rows could not also keep the motion out of a moving
        #: obstacle (an assumption of the guarantee broken; the face won).
        self.violations = 0
        #: Warnings not yet logged (touching obstacles, refusals, expiries).
        self.warnings: list[str] = []
        self._touching_reported: set[str] = set()

    # ----------------------------------------------------------------------------- wiring
    def attach(self, tracked: Any) -> None:
        """Take the goal and Omega from the generator's tracked state (goal messages move them)."""
        self._goal_source = tracked

    def _refresh_geometry(self) -> None:
        """Plain-float copies of x* and Omega, renewed when a goal message replaced them."""
        source = self._goal_source
        tracked = hasattr(source, 'low')
        low = source.low if tracked else source.workspace_low
        high = source.high if tracked else source.workspace_high
        goal = source.goal
        if (low is self._low_ref and high is self._high_ref and goal is self._goal_ref):
            return
        self._low_ref, self._high_ref, self._goal_ref = low, high, goal
        self._geometry_key = (self._geometry_key[0] + 1, 0, 0)
        n = self.n_pos
        self._low = [float(value) for value in low[:n]]
        self._high = [float(value) for value in high[:n]]
        self._goal = [float(value) for value in goal[:n]]

    def drain_warnings(self) -> list[str]:
        """Return and forget the warnings since the last call (expiries, touching, refusals)."""
        warnings, self.warnings = self.warnings, []
        return warnings

    def now(self) -> float:
        """Return the time of the avoidance's clock (the generator's), s."""
        return self._clock()

    # ----------------------------------------------------------------------------- obstacles
    @property
    def obstacles(self) -> list[Obstacle]:
        """The obstacles applied now (expired ones dropped)."""
        self._expire(self._clock())
        return [entry.obstacle for entry in self._compiled]

    def set_obstacles(self, obstacles: Iterable[Obstacle], *, stamp: float | None = None,
                      stamps: Sequence[float | None] | None = None) -> list[str]:
        """Replace the obstacle set; return the refusals (one line each, naming the obstacle).

        A refused obstacle is left out whole; the others are applied. An obstacle named as one
        before gets its velocity from the two updates' stamps (unless it has its own).

        Parameters
        ----------
        obstacles : iterable of Obstacle
        stamp : float, optional
            Source stamp of this update, s (default: the clock).
        stamps : sequence of float or None, optional
            One stamp per obstacle (a MarkerArray's markers each have one); overrides ``stamp``.
        """
        now = self._clock()
        items = list(obstacles)
        refusals: list[str] = []
        compiled: list[_Compiled] = []
        seen: dict[str, tuple[float, tuple[float, float, float],
                              tuple[float, float, float]]] = {}
        kept = {entry.obstacle.name: entry for entry in self._compiled}
        for k, obstacle in enumerate(items):
            own = stamps[k] if stamps is not None else None
            when = own if own is not None else (stamp if stamp is not None else now)
            previous = self._previous.get(obstacle.name)
            old = kept.get(obstacle.name)
            if old is not None and previous is not None and when == previous[0]:
                # Not updated since (same stamp): keep its lifetime, base time and velocity.
                seen[obstacle.name] = previous
                compiled.append(old)
                continue
            try:
                entry = self._compile(obstacle.checked(self.frame_id), now, when)
            except ObstacleError as error:
                refusals.append(str(error))
                continue
            velocity = entry.velocity
            seen[entry.obstacle.name] = (when, entry.obstacle.center,
                                         (velocity[0], velocity[1], velocity[2]))
            compiled.append(entry)
        self._previous = seen
        self._compiled = compiled
        self._next_expiry = min((entry.expires_at for entry in compiled), default=math.inf)
        self.changed = True
        self._version += 1
        self._any_moving = any(entry.moving for entry in compiled)
        self.warnings.extend(refusals)
        touching = self._touching()
        if set(touching) != self._touching_reported:  # warn on a change, not every update
            self._touching_reported = set(touching)
            self.warnings.extend(touching)
        return refusals

    def _compile(self, obstacle: Obstacle, now: float, when: float) -> _Compiled:
        velocity = obstacle.velocity
        previous = self._previous.get(obstacle.name)
        prediction = 0.0
        if velocity is None:
            velocity = (0.0, 0.0, 0.0)
            if previous is not None and when > previous[0]:
                elapsed = when - previous[0]
                velocity = (
                    (obstacle.center[0] - previous[1][0]) / elapsed,
                    (obstacle.center[1] - previous[1][1]) / elapsed,
                    (obstacle.center[2] - previous[1][2]) / elapsed)
                # The velocity is the mean over the last interval: with the acceleration seen
                # between updates, the extrapolation errs by up to |dv| x interval (twice
                # that is kept, so that a late update is covered too).
                change = math.dist(velocity, previous[2])
                prediction = PREDICTION_FACTOR * change * elapsed
        prediction += LATENCY_HORIZON * math.hypot(*velocity)
        # Columns: the local axes in the model frame (row-major local -> model).
        rotation = rotate(np.asarray(obstacle.orientation, dtype=float), np.eye(3)).T
        extents = [float(value) for value in obstacle.half_extents]
        margin = self.margin + obstacle.margin
        influence = self.influence * (max(extents) + margin)
        return _Compiled(
            obstacle=replace(obstacle, velocity=velocity, margin=margin),
            code=SHAPES.index(obstacle.shape), center=list(obstacle.center),
            rotation=[float(value) for value in rotation.ravel()], extents=extents,
            margin=margin, influence=influence, velocity=[float(value) for value in velocity],
            base_time=now, expires_at=now + obstacle.lifetime if obstacle.lifetime > 0.0
            else math.inf, moving=any(value != 0.0 for value in velocity), prediction=prediction,
            slice_axes=self.position_axes)

    def _expire(self, now: float) -> None:
        if now < self._next_expiry:
            return
        kept = [entry for entry in self._compiled if entry.expires_at > now]
        for entry in self._compiled:
            if entry.expires_at <= now:
                self.warnings.append(f'obstacle {entry.obstacle.name!r} expired (lifetime '
                                     f'{entry.obstacle.lifetime:g} s)')
        self._compiled = kept
        self._next_expiry = min((entry.expires_at for entry in kept), default=math.inf)
        self.changed = True
        self._version += 1

    def _touching(self) -> list[str]:
        """Warnings for inflated obstacles that overlap (checked on a sample of the surface)."""
        lines = []
        for i, first in enumerate(self._compiled):
            for second in self._compiled[i + 1:]:
                if self._overlap(first, second):
                    lines.append(f'obstacles {first.obstacle.name!r} and '
                                 f'{second.obstacle.name!r} touch: each is still kept out of, '
                                 'but convergence is not covered (the motion may stall '
                                 'between them)')
        return lines

    def _overlap(self, first: _Compiled, second: _Compiled) -> bool:
        """Whether two inflated obstacles touch: closer than the sum of their margins (3-D).

        A gap narrower than the margins themselves is one the motion cannot use (it would
        crawl through it), so it counts as touching. Projecting in turn onto two convex sets
        (each inflated by its margin once more) converges to a common point when there is one,
        else to the closest pair: the gap left tells (1e-6 of the smaller influence distance).
        """
        reach = [math.sqrt(sum(e * e for e in entry.extents)) + 2.0 * entry.margin
                 for entry in (first, second)]
        if math.dist(first.center, second.center) > reach[0] + reach[1]:
            return False  # their bounding spheres are apart: the common case, cheap
        point = list(second.center)
        tolerance = 1e-6 * min(first.influence, second.influence)
        previous = math.inf
        for _ in range(200):
            moved = 0.0
            for entry in (first, second):
                d, normal = self._distance_3d(entry, point, 0.0)
                d -= entry.margin
                if d > 0.0:
                    point = [point[k] - d * normal[k] for k in range(3)]
                    moved = max(moved, d)
            if moved <= tolerance:
                return True
            if moved > 0.999 * previous:
                return False  # the projections settled on a gap: apart
            previous = moved
        return False

    def _distance_3d(self, entry: _Compiled, point: Sequence[float],
                     elapsed: float) -> tuple[float, list[float]]:
        """Distance to the inflated surface and the unit normal, 3-D model frame."""
        c = entry.center
        if entry.moving and elapsed > 0.0:
            shift = min(elapsed, EXTRAPOLATION_LIMIT)
            c = [c[k] + entry.velocity[k] * shift for k in range(3)]
        r = entry.rotation
        dx, dy, dz = point[0] - c[0], point[1] - c[1], point[2] - c[2]
        local = (r[0] * dx + r[3] * dy + r[6] * dz, r[1] * dx + r[4] * dy + r[7] * dz,
                 r[2] * dx + r[5] * dy + r[8] * dz)
        d, gx, gy, gz = shape_distance(entry.code, local, entry.extents)
        normal = [r[0] * gx + r[1] * gy + r[2] * gz, r[3] * gx + r[4] * gy + r[5] * gz,
                  r[6] * gx + r[7] * gy + r[8] * gz]
        return d - entry.margin, normal

    # ----------------------------------------------------------------------------- per point
    def _geometry(self, x: Sequence[float], now: float) -> list[_Near]:
        """Per obstacle: distance d to its inflated surface, normal n and direction r there.

        Plain floats in the 3-D model frame (a model's missing axes: the slice through the
        obstacle's centre, their components zero): a handful of numpy calls per obstacle would
        cost more than this arithmetic.
        """
        key = (*x, now if self._any_moving else 0.0, self._version)
        if key == self._cache_key:
            return self._cache  # the stop check and the field at the same state
        axes = self.position_axes
        full = self._full
        mx, my, mz = self._mask
        result: list[_Near] = []
        for entry in self._compiled:
            cx, cy, cz = entry.center
            if entry.moving:
                elapsed = now - entry.base_time
                if elapsed > 0.0:
                    shift = min(elapsed, EXTRAPOLATION_LIMIT)
                    vx, vy, vz = entry.velocity
                    cx, cy, cz = cx + vx * shift, cy + vy * shift, cz + vz * shift
            if full:
                px, py, pz = x[0], x[1], x[2]
            else:
                point = [cx, cy, cz]
                for k, axis in enumerate(axes):
                    point[axis] = x[k]
                px, py, pz = point
            dx, dy, dz = px - cx, py - cy, pz - cz
            r = entry.rotation
            d, gx, gy, gz = shape_distance(
                entry.code, (r[0] * dx + r[3] * dy + r[6] * dz, r[1] * dx + r[4] * dy
                             + r[7] * dz, r[2] * dx + r[5] * dy + r[8] * dz), entry.extents)
            nx = (r[0] * gx + r[1] * gy + r[2] * gz) * mx
            ny = (r[3] * gx + r[4] * gy + r[5] * gz) * my
            nz = (r[6] * gx + r[7] * gy + r[8] * gz) * mz
            if not full:
                length = math.sqrt(nx * nx + ny * ny + nz * nz)
                if length > 0.0:
                    nx, ny, nz = nx / length, ny / length, nz / length
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
            if length > 0.0:
                rx, ry, rz = dx / length, dy / length, dz / length
            else:
                rx, ry, rz = nx, ny, nz
            result.append((d - entry.margin - entry.prediction, nx, ny, nz, rx, ry, rz, entry))
        self._cache_key, self._cache = key, result
        return result

    def distances(self, x: Sequence[float]) -> list[float]:
        """Distance of position x (the model's position axes) to each inflated surface, now."""
        return [item[0] + item[7].prediction for item in self._geometry(x, self._clock())]

    def modify(self, x: FloatArray, v: FloatArray) -> FloatArray:
        """Return the modulated velocity at model state x (shape (d,)); v (shape (d,)) in place."""
        if not self._compiled:
            return v
        now = self._modified_at = self._clock()
        if now >= self._next_expiry:
            self._expire(now)
        n = self.n_pos
        position = x[:n].tolist()
        # Cheap exit: far from every obstacle (beyond its influence) the field is untouched.
        active = [item for item in self._geometry(position, now)
                  if item[0] < item[7].influence]
        if not active:
            return v
        if self._full:
            out = self._modulate(v[:3].tolist(), active)
            v[:3] = self._reimpose_faces(position, out, active)
            return v
        velocity = [0.0, 0.0, 0.0]
        for k, axis in enumerate(self.position_axes):
            velocity[axis] = float(v[k])
        out = self._modulate(velocity, active)
        v[:n] = self._reimpose_faces(position, [out[axis] for axis in self.position_axes],
                                     active)
        return v

    @property
    def needs_after_limits(self) -> bool:
        """Whether :meth:`after_limits` has work: only moving obstacles' rows need it."""
        return self._any_moving

    def after_limits(self, x: FloatArray, v: FloatArray, budget: float) -> FloatArray:
        """Re-impose moving obstacles' rows on the limited velocity v (shape (d,)), in place.

        The limits scale the whole command by one factor (in pose space the angular limit can
        bind): that keeps every static row (their floors are <= 0) but can leave the motion
        slower along a moving obstacle's normal than the obstacle, so it would be overrun.
        The rows are projected again and the position part is kept within ``budget`` (the
        linear speed the limits allow it) by shortening what the rows do not need.
        """
        n = self.n_pos
        position = x[:n].tolist()
        # The instant modify() judged this state at: its geometry is cached, not recomputed.
        active = [item for item in self._geometry(position, self._modified_at)
                  if item[0] < item[7].influence]
        if not any(item[7].moving for item in active):
            return v
        velocity = [0.0, 0.0, 0.0]
        for k, axis in enumerate(self.position_axes):
            velocity[axis] = float(v[k])
        out = self._within(self._step_rule(velocity[0], velocity[1], velocity[2], active),
                           budget, active)
        v[:n] = self._reimpose_faces(position, [out[axis] for axis in self.position_axes],
                                     active)
        return v

    def _within(self, u: list[float], budget: float, active: list[_Near]) -> list[float]:
        """Shorten u (3-D) to ``budget``, keeping the normal speed the nearest moving row needs."""
        speed = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        if not speed > budget:
            return u
        nearest = min((item for item in active if item[7].moving), key=lambda item: item[0])
        nx, ny, nz = nearest[1], nearest[2], nearest[3]
        along = u[0] * nx + u[1] * ny + u[2] * nz
        kept = min(along, budget)
        vx, vy, vz = nearest[7].velocity
        if vx * nx + vy * ny + vz * nz > budget:  # the obstacle outruns the limit: counted
            self.violations += 1
        # (a grown buffer asks for more than the budget too: then it is left more slowly)
        tx, ty, tz = u[0] - along * nx, u[1] - along * ny, u[2] - along * nz
        tangential = math.sqrt(tx * tx + ty * ty + tz * tz)
        room = math.sqrt(max(budget * budget - kept * kept, 0.0))
        shrink = room / tangential if tangential > room else 1.0
        return [kept * nx + shrink * tx, kept * ny + shrink * ty, kept * nz + shrink * tz]

    def _modulate(self, velocity: list[float], active: list[_Near]) -> list[float]:
        """``v_o + M_1 ... M_n (v - v_o)`` in the 3-D model frame (module docstring)."""
        relative = [max(item[0], 0.0) / item[7].influence for item in active]
        weights = [1.0] if len(active) == 1 else []
        for i, s_i in enumerate(relative if len(active) > 1 else ()):
            weight = 1.0
            for j, s_j in enumerate(relative):
                if j != i:
                    total = s_i + s_j
                    if total > 0.0:  # 0/0 on the contact set of touching obstacles: 1
                        weight *= s_j / total
            weights.append(weight)
        ox = oy = oz = 0.0
        for weight, item in zip(weights, active, strict=True):
            entry = item[7]
            if entry.moving:
                ox += weight * entry.velocity[0]
                oy += weight * entry.velocity[1]
                oz += weight * entry.velocity[2]
        ux, uy, uz = velocity[0] - ox, velocity[1] - oy, velocity[2] - oz
        for weight, s, item in zip(weights, relative, active, strict=True):
            if s >= 1.0:
                continue
            eta = weight * (1.0 - s) * (1.0 - s)
            if eta == 0.0:
                continue
            _, nx, ny, nz, rx, ry, rz, _ = item
            along = rx * nx + ry * ny + rz * nz
            if along <= 1e-12:  # reference tangent to the surface: use the normal itself
                rx, ry, rz, along = nx, ny, nz, 1.0
            a = (ux * nx + uy * ny + uz * nz) / along
            radial, tangential = (1.0 - eta) * a, 1.0 + eta
            ux = radial * rx + tangential * (ux - a * rx)
            uy = radial * ry + tangential * (uy - a * ry)
            uz = radial * rz + tangential * (uz - a * rz)
        return self._step_rule(ux + ox, uy + oy, uz + oz, active)

    def _step_rule(self, ux: float, uy: float, uz: float, active: list[_Near]) -> list[float]:
        """Make the command held one period close at most STEP_FRACTION of each distance.

        Rows ``n_i . u >= n_i . v_i - rate d_i`` (``rate = STEP_FRACTION / period``; inside a
        moving obstacle's prediction buffer, ``d_i < 0``, the motion leaves it at that rate).
        Cyclic projections onto the rows (they converge where the rows meet: for static
        obstacles ``u = 0`` meets them all), then, if a row is still broken (two obstacles
        close together), the command is scaled down until it holds.
        """
        rate = STEP_FRACTION / self.period
        rows = []
        for item in active:
            d, nx, ny, nz = item[0], item[1], item[2], item[3]
            entry = item[7]
            floor = -rate * d
            if entry.moving:
                vx, vy, vz = entry.velocity
                floor += vx * nx + vy * ny + vz * nz
            rows.append((nx, ny, nz, floor))
        for _ in range(STEP_PASSES):
            pushed = False
            for nx, ny, nz, floor in rows:
                short = floor - (ux * nx + uy * ny + uz * nz)
                if short > 0.0:
                    ux, uy, uz = ux + short * nx, uy + short * ny, uz + short * nz
                    pushed = True
            if not pushed:
                return [ux, uy, uz]
        scale = 1.0
        for nx, ny, nz, floor in rows:
            along = ux * nx + uy * ny + uz * nz
            if along < floor - 1e-12 * (abs(floor) + 1.0):
                if floor > 0.0:  # a moving obstacle closing faster than allowed: counted
                    self.violations += 1
                    continue
                scale = min(scale, floor / along)  # along < floor <= 0
        return [scale * ux, scale * uy, scale * uz]

    def _reimpose_faces(self, position: list[float], u: list[float],
                        active: list[_Near]) -> list[float]:
        """Omega's face rows on the position axes, keeping the nearest obstacle's row."""
        self._refresh_geometry()
        gamma = self.barrier_rate
        n = len(u)
        low, high = self._low, self._high
        for k in range(n):  # the common case: every row holds, nothing to build
            if not -gamma * (position[k] - low[k]) <= u[k] <= gamma * (high[k] - position[k]):
                break
        else:
            return u
        lower = [-gamma * (position[k] - low[k]) for k in range(n)]
        upper = [gamma * (high[k] - position[k]) for k in range(n)]
        clipped = [min(max(u[k], lower[k]), upper[k]) for k in range(n)]
        # The clip changed the motion: keep the nearest obstacle's normal component too.
        nearest = min(active, key=lambda item: item[0])
        entry = nearest[7]
        axes = self.position_axes
        normal3 = (nearest[1], nearest[2], nearest[3])
        normal = [normal3[axis] for axis in axes]
        moving = [entry.velocity[axis] if entry.moving else 0.0 for axis in axes]
        relative = sum(normal[k] * (u[k] - moving[k]) for k in range(n))
        # Row g.u <= c with g = -n: n.u >= n.v_o + min(0, n.(u - v_o)).
        bound = -(sum(normal[k] * moving[k] for k in range(n)) + min(0.0, relative))
        best = sum(min(-normal[k] * lower[k], -normal[k] * upper[k]) for k in range(n))
        if best > bound:
            self.violations += 1
            return clipped
        projected = _project(np.array([u]), np.array([[-value for value in normal]]),
                             np.array([bound]), np.array([lower]), np.array([upper]))
        return [float(value) for value in projected[0]]

    # ----------------------------------------------------------------------------- stops
    def stop_condition(self, x: FloatArray) -> tuple[str, str] | None:
        """Return ``(reason, detail)`` when the generator must stop at model state x, else None.

        ``inside_obstacle``: x inside an inflated obstacle; ``goal_blocked``: x* inside one
        and x within :attr:`contact_distance` of its surface.
        """
        if not self._compiled:
            return None
        now = self._clock()
        self._expire(now)
        position = x[:self.n_pos].tolist()
        self._refresh_geometry()
        for item in self._geometry(position, now):
            entry = item[7]
            d = item[0] + entry.prediction  # the inflated surface itself
            if d < -CONTACT_ROUNDING * entry.influence:
                return 'inside_obstacle', (
                    f'the state {position} is inside obstacle {entry.obstacle.summary()} '
                    f'({-d:.4g} {self.units} inside its inflated surface)')
        goal_key = (self._geometry_key, self._version, now if self._any_moving else 0.0)
        if goal_key != self._goal_key:  # x* inside an obstacle: only when either changes
            self._goal_key = goal_key
            self._goal_holders = [d < 0.0 for d in self._goal_distances(now)]
        for holds, item in zip(self._goal_holders, self._geometry(position, now), strict=True):
            if holds:
                entry = item[7]
                d = item[0] + entry.prediction
                if d <= max(self.contact_distance, BLOCKED_FRACTION * entry.influence):
                    return 'goal_blocked', (
                        f'the goal {self._goal} is inside obstacle {entry.obstacle.summary()}: '
                        f'stopped at its surface ({d:.4g} {self.units} away)')
        return None

    def _goal_distances(self, now: float) -> list[float]:
        saved = self._cache_key, self._cache
        distances = [item[0] + item[7].prediction for item in self._geometry(self._goal, now)]
        self._cache_key, self._cache = saved
        return distances

    def needs_recompute(self) -> bool:
        """Whether the command must be computed anew although no pose came (obstacles)."""
        if self.changed:
            self.changed = False
            return True
        return self._any_moving

    def brief(self) -> str:
        """Return a few words for the start-up log (obstacles come and go: not counted)."""
        return 'obstacle avoidance'

    def describe(self) -> str:
        """One line for the certificate statement: the obstacles and what still holds."""
        obstacles = self.obstacles
        if not obstacles:
            return 'obstacle avoidance: no obstacles'
        names = '; '.join(obstacle.summary() for obstacle in obstacles)
        touching = [line for line in self._touching()]
        extra = f' ({len(touching)} touching pair(s): convergence not covered)' if touching \
            else ''
        return (f'obstacle avoidance (modulation, Khansari-Zadeh & Billard 2012) with '
                f'{len(obstacles)} obstacle(s): {names}{extra}; Omega stays invariant and the '
                'motion never enters an inflated obstacle (moving ones: slower than '
                f'{SPEED_FRACTION:g} x the speed limit, >= {FACE_CLEARANCE:g} x influence from '
                "Omega's faces); convergence as the anchors prove it for isolated convex "
                'obstacles not holding x*, measured otherwise; the certificate covers the '
                'field beyond every influence distance')


def avoidance_from_config(model: Any, config: Any, clock: Callable[[], float]
                          ) -> tuple[ObstacleAvoidance | None, list[Obstacle], list[str]]:
    """Build the avoidance a generator runs with; return it, its static obstacles, warnings.

    Parameters
    ----------
    model : VectorFieldModel
    config : GeneratorConfig
        ``obstacles_file``, ``obstacle_margin``, ``obstacle_influence``, ``rate_hz``.
    clock : callable returning float
        The generator's clock.

    Returns
    -------
    (ObstacleAvoidance or None, list of Obstacle, list of str)
        None for a joint-space model (obstacles refused: a warning when a file was given).

    Raises
    ------
    ObstacleError
        The obstacles file cannot be read or holds a bad obstacle (file and entry named).
    """
    static = read_obstacles_file(config.obstacles_file) if config.obstacles_file else []
    if getattr(model, 'space', 'task') == 'joint':
        warnings = ([f'obstacles refused: the model is a joint-space model (joints '
                     f'{list(model.axes)}); obstacles_file {config.obstacles_file!r} ignored']
                    if static else [])
        return None, [], warnings
    avoidance = ObstacleAvoidance(model, clock=clock, margin=config.obstacle_margin,
                                  influence=config.obstacle_influence,
                                  period=1.0 / config.rate_hz)
    refusals = avoidance.set_obstacles(static)
    if refusals:
        raise ObstacleError(f'obstacles_file {config.obstacles_file!r}: ' + '; '.join(refusals))
    return avoidance, static, avoidance.drain_warnings()


__all__ = [
    'DEFAULT_BARRIER_RATE',
    'DEFAULT_INFLUENCE',
    'EXTRAPOLATION_LIMIT',
    'FACE_CLEARANCE',
    'LATENCY_HORIZON',
    'SHAPES',
    'SPEED_FRACTION',
    'Obstacle',
    'ObstacleAvoidance',
    'ObstacleError',
    'avoidance_from_config',
    'obstacles_from_yaml',
    'shape_distance',
]
