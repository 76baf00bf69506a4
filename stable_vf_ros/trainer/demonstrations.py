"""From recorded pose tracks to demonstrations: segmentation, differentiation, goal (no rclpy).

The steps, in order, for every recording:

1. **Pieces.** With explicit ``time_windows`` (seconds from the recording's first pose) each window
   is one piece; otherwise the track is cut wherever two consecutive poses are more than
   ``split_gap`` seconds apart (a paused or restarted recorder). A position jump (rule 7 of
   :mod:`stable_vf_ros.recordings.samples`) cuts the track as well when it is a paused
   recording: the end effector rests before and after it and the stamps gap across it (more
   than :data:`PAUSE_MIN_PERIODS` sample periods); noted. A jump while moving, or one without a
   gap in the stamps, is an error naming the topic and the time.
2. **Uniform grid.** Each piece is interpolated linearly onto a uniform time grid at
   ``resample_rate`` Hz, or at the piece's own median rate when ``resample_rate`` is 0 (the
   Savitzky-Golay differentiator assumes uniform spacing).
3. **Velocities** by a Savitzky-Golay filter (``scipy.signal.savgol_filter``, ``deriv=1``) with a
   window of ``savgol_window`` seconds and polynomial order ``savgol_order``.
4. **Pauses.** A sample is at rest when its speed is below ``pause_speed`` and, when the
   recording has orientations and ``pause_angular_speed`` > 0, its angular speed is below
   ``pause_angular_speed`` (a turn in place is motion, not rest). A rest lasting at least
   ``pause_duration`` seconds separates two demonstrations; rest at the start and at the end of
   every demonstration is trimmed (the end keeps its first rest sample, the point where the
   motion stopped). Demonstrations shorter than ``min_duration`` seconds are dropped (noted).
   A run's *end point* is where it settled: the median position of the rest that follows it,
   or its last sample when the recording stops while moving.

**Runs and demonstrations** (:func:`estimate_goal`). Every motion between rests is a *run*. In a
teaching session the arm is also moved back to the next start between demonstrations; those
runs end elsewhere. The runs of all recordings, in order, are judged together:

- When every end point lies within ``goal_tolerance`` of their mean, every run is a
  demonstration and x* is that mean (recordings of demonstrations only, as before).
- Otherwise x* is the end point shared by most runs: the run whose end point has the most end
  points within ``goal_tolerance`` (ties: the later run), refined to the mean of the end points
  within ``goal_tolerance`` of it. A ``goal`` given by the user replaces this choice.
- Runs ending further than ``goal_tolerance`` from x* are dropped (listed with their times
  and why). If any is dropped and fewer than 2 demonstrations remain, that is an error
  listing every run.
- ``align_goals`` keeps every run and translates each so that its end point is exactly x*
  (the mean end point, or the given ``goal``).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from stable_vf_ros.core.quaternion import hemisphere_continuous, normalized

if TYPE_CHECKING:
    from stable_vf_ros.recordings.reader import PoseTrack
    from stable_vf_ros.recordings.samples import PositionJump

AXIS_NAMES = ('x', 'y', 'z')
#: A jump between two rests is a paused recording when its stamps are more than this many
#: median sample periods apart (at least one sample missing).
PAUSE_MIN_PERIODS = 2.0


class DemonstrationError(ValueError):
    """A recording cannot be turned into usable demonstrations (the message says why)."""


@dataclass(frozen=True)
class SegmentationOptions:
    """How a pose track is cut into demonstrations (see the module docstring).

    Attributes
    ----------
    split_gap : float
        A time gap between consecutive poses larger than this (s) starts a new piece.
    pause_speed : float
        Speed (m/s; joint space: rad/s) below which a sample counts as at rest.
    pause_duration : float
        A rest at least this long (s) separates two demonstrations.
    time_windows : tuple of (float, float)
        Explicit (start, end) windows in seconds from the recording's first pose; when given,
        they replace the gap rule (pauses inside a window still split it).
    min_duration : float
        Demonstrations shorter than this (s) after trimming are dropped.
    pause_angular_speed : float
        Angular speed (rad/s) below which a sample with an orientation counts as at rest
        (0: the orientation is not looked at).
    """

    split_gap: float = 0.5
    pause_speed: float = 0.01
    pause_duration: float = 0.5
    time_windows: tuple[tuple[float, float], ...] = ()
    min_duration: float = 0.2
    pause_angular_speed: float = 0.0

    def __post_init__(self) -> None:
        """Reject values that would make the rules meaningless."""
        for name in ('split_gap', 'pause_duration', 'min_duration'):
            if not getattr(self, name) > 0.0:
                raise DemonstrationError(f'{name} must be > 0 s, got {getattr(self, name)}')
        if not self.pause_speed >= 0.0:
            raise DemonstrationError(f'pause_speed must be >= 0, got {self.pause_speed}')
        if not self.pause_angular_speed >= 0.0:
            raise DemonstrationError(
                f'pause_angular_speed must be >= 0 rad/s, got {self.pause_angular_speed}')
        for start, end in self.time_windows:
            if not (np.isfinite(start) and np.isfinite(end) and start < end):
                raise DemonstrationError(
                    f'time window [{start}, {end}] must have finite start < end')


@dataclass(frozen=True)
class DifferentiationOptions:
    """Resampling and Savitzky-Golay differentiation settings.

    Attributes
    ----------
    savgol_window : float
        Filter window in seconds (converted to an odd number of samples at the grid rate).
    savgol_order : int
        Polynomial order of the filter (>= 1; 2 or 3 are usual).
    resample_rate : float
        Rate (Hz) of the uniform grid; 0 means each piece's own median rate.
    """

    savgol_window: float = 0.1
    savgol_order: int = 2
    resample_rate: float = 0.0

    def __post_init__(self) -> None:
        """Reject values scipy would reject later with a less helpful message."""
        if not self.savgol_window > 0.0:
            raise DemonstrationError(f'savgol_window must be > 0 s, got {self.savgol_window}')
        if self.savgol_order < 1:
            raise DemonstrationError(f'savgol_order must be >= 1, got {self.savgol_order}')
        if not self.resample_rate >= 0.0:
            raise DemonstrationError(
                f'resample_rate must be >= 0 Hz (0 = recorded rate), got {self.resample_rate}')


@dataclass(frozen=True)
class Demonstration:
    """One demonstration on a uniform time grid.

    Attributes
    ----------
    source : str
        Where it came from (``file`` and ``topic`` or TF pair), for messages and the report.
    start_time : float
        Start in seconds from the recording's first pose.
    dt : float
        Grid spacing (s).
    positions : ndarray, shape (n_samples, n_dims)
        Positions on the selected axes.
    velocities : ndarray, shape (n_samples, n_dims)
        Savitzky-Golay velocities at the same samples.
    end_point : ndarray, shape (n_dims,)
        Where the motion settled (median of the following rest, else the last sample).
    end_orientation : ndarray or None, shape (4,)
        Recorded orientation (x, y, z, w) nearest to the end, None when the recording has none.
    orientations : ndarray or None, shape (n_samples, 4)
        Recorded orientations on the grid (signs made continuous, interpolated, normalised),
        None when the recording has none.
    recording_start : float
        Stamp (s) of the recording's first pose: ``start_time`` is counted from it.
    """

    source: str
    start_time: float
    dt: float
    positions: np.ndarray
    velocities: np.ndarray
    end_point: np.ndarray
    end_orientation: np.ndarray | None
    orientations: np.ndarray | None = None
    recording_start: float = 0.0

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.positions.shape[0])

    @property
    def duration(self) -> float:
        """Duration in seconds."""
        return (self.n_samples - 1) * self.dt

    @property
    def end_time(self) -> float:
        """End (its first rest sample) in seconds from the recording's first pose."""
        return self.start_time + self.duration

    @property
    def start_stamp(self) -> float:
        """Stamp (s) of the first sample, as recorded."""
        return self.recording_start + self.start_time

    @property
    def end_stamp(self) -> float:
        """Stamp (s) of the last sample, as recorded."""
        return self.recording_start + self.end_time

    def translated(self, offset: np.ndarray) -> Demonstration:
        """Return a copy shifted by ``offset`` (array, shape (n_dims,)); velocities unchanged."""
        return replace(self, positions=self.positions + offset,
                       end_point=self.end_point + offset)


@dataclass(frozen=True)
class DroppedRun:
    """A run between rests that is not a demonstration (it ends away from the goal).

    Attributes
    ----------
    run : Demonstration
        The run as found (times, positions, end point).
    number : int
        Its number among all runs (time order, recordings in the order given).
    distance : float
        Distance of its end point from the goal.
    reason : str
        Why it was dropped, for the report and the log.
    """

    run: Demonstration
    number: int
    distance: float
    reason: str


@dataclass(frozen=True)
class GoalEstimate:
    """The goal, the demonstrations that reach it and the runs dropped.

    Attributes
    ----------
    goal : ndarray, shape (n_dims,)
        Mean of the demonstrations' end points, or the ``goal`` the user gave.
    end_points : ndarray, shape (n_demos, n_dims)
        End point of each demonstration as recorded (before any alignment).
    spread : float
        Largest distance of a demonstration's end point from the goal.
    aligned : bool
        Whether the demonstrations were translated to end at the goal.
    demonstrations : tuple of Demonstration
        The demonstrations used for training (translated when ``aligned``).
    dropped : tuple of DroppedRun
        Runs that end elsewhere (moves back to a start), in time order.
    chosen_by : str
        How the goal was found, for the report.
    """

    goal: np.ndarray
    end_points: np.ndarray
    spread: float
    aligned: bool
    demonstrations: tuple[Demonstration, ...]
    dropped: tuple[DroppedRun, ...] = ()
    chosen_by: str = 'mean of the end points'


@dataclass
class SegmentationResult:
    """Demonstrations found in one track and what happened on the way (for the report)."""

    demonstrations: list[Demonstration] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def parse_axes(axes: str | Sequence[str]) -> tuple[int, ...]:
    """Return the column indices of the named axes.

    Parameters
    ----------
    axes : str or sequence of str
        Two or three distinct names out of ``'x'``, ``'y'``, ``'z'``, in the model's order:
        ``['x', 'y']``, ``'xy'`` or ``'x,y'`` (a bare ``y`` in ROS YAML is a boolean, so the
        string forms save quoting).

    Returns
    -------
    tuple of int
        Indices into a position array of shape (n, 3).
    """
    names: list[str] = []
    for item in [axes] if isinstance(axes, str) else axes:
        token = str(item).strip().lower()
        if ',' in token:
            names.extend(part.strip() for part in token.split(','))
        elif len(token) > 1 and set(token) <= set(AXIS_NAMES):
            names.extend(token)
        else:
            names.append(token)
    unknown = [name for name in names if name not in AXIS_NAMES]
    if unknown:
        raise DemonstrationError(f'axes: unknown axis {unknown}; use names out of x, y, z')
    if len(set(names)) != len(names):
        raise DemonstrationError(f'axes: {names} names an axis twice')
    if len(names) not in (2, 3):
        raise DemonstrationError(f'axes: {names} selects {len(names)} axes; the model needs 2 or 3')
    return tuple(AXIS_NAMES.index(name) for name in names)


def time_windows_from_flat(values: Sequence[float]) -> tuple[tuple[float, float], ...]:
    """Pair a flat list ``[t0, t1, t2, t3, ...]`` into windows ``((t0, t1), (t2, t3), ...)``."""
    flat = [float(value) for value in values]
    if len(flat) % 2:
        raise DemonstrationError(
            f'time_windows needs pairs [start, end, start, end, ...]; got {len(flat)} values')
    return tuple((flat[i], flat[i + 1]) for i in range(0, len(flat), 2))


def split_indices(stamps: np.ndarray, options: SegmentationOptions) -> list[tuple[int, int]]:
    """Cut a track into pieces by time windows or by time gaps.

    Parameters
    ----------
    stamps : ndarray, shape (n_poses,)
        Sorted pose times (s).
    options : SegmentationOptions
        ``time_windows`` (relative to ``stamps[0]``) or ``split_gap``.

    Returns
    -------
    list of (int, int)
        Half-open index ranges ``[start, stop)``; pieces with fewer than 2 poses are omitted.
    """
    if options.time_windows:
        relative = stamps - stamps[0]
        ranges = [(int(np.searchsorted(relative, start, side='left')),
                   int(np.searchsorted(relative, end, side='right')))
                  for start, end in options.time_windows]
    else:
        cuts = np.flatnonzero(np.diff(stamps) > options.split_gap) + 1
        bounds = [0, *cuts.tolist(), len(stamps)]
        ranges = list(itertools.pairwise(bounds))
    return [(start, stop) for start, stop in ranges if stop - start >= 2]


def resample_uniform(stamps: np.ndarray, positions: np.ndarray,
                     rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate positions linearly onto a uniform grid starting at ``stamps[0]``.

    Parameters
    ----------
    stamps : ndarray, shape (n_poses,)
        Sorted, unique times (s).
    positions : ndarray, shape (n_poses, n_dims)
        Positions at ``stamps``.
    rate : float
        Grid rate (Hz); 0 uses the median rate of ``stamps``.

    Returns
    -------
    times : ndarray, shape (n_samples,)
        Uniform grid, ``times[0] == stamps[0]``, last point not after ``stamps[-1]``.
    resampled : ndarray, shape (n_samples, n_dims)
        Positions on the grid.
    """
    dt = 1.0 / rate if rate > 0.0 else float(np.median(np.diff(stamps)))
    n_samples = int(np.floor((stamps[-1] - stamps[0]) / dt + 1e-9)) + 1
    times = stamps[0] + dt * np.arange(n_samples)
    resampled = np.column_stack(
        [np.interp(times, stamps, positions[:, axis]) for axis in range(positions.shape[1])])
    return times, resampled


def savgol_window_samples(window: float, dt: float, order: int, n_samples: int) -> int:
    """Odd window length in samples for a window in seconds, clipped to what the data allow."""
    length = max(round(window / dt), order + 1)
    length += 1 - length % 2
    if length > n_samples:
        length = n_samples - (1 - n_samples % 2)
    return length


def savgol_velocity(positions: np.ndarray, dt: float,
                    options: DifferentiationOptions) -> np.ndarray:
    """Differentiate uniformly sampled positions with a Savitzky-Golay filter.

    Parameters
    ----------
    positions : ndarray, shape (n_samples, n_dims)
        Positions on a uniform grid.
    dt : float
        Grid spacing (s).
    options : DifferentiationOptions
        Window (s) and polynomial order.

    Returns
    -------
    ndarray, shape (n_samples, n_dims)
        Velocities (units of ``positions`` per second).
    """
    # scipy.signal takes 0.4 s to import: only pay for it when there is data to differentiate.
    from scipy.signal import savgol_filter

    length = savgol_window_samples(options.savgol_window, dt, options.savgol_order,
                                   positions.shape[0])
    if length <= options.savgol_order:
        raise DemonstrationError(
            f'{positions.shape[0]} samples are too few for a Savitzky-Golay filter of order '
            f'{options.savgol_order}')
    return savgol_filter(positions, length, options.savgol_order, deriv=1, delta=dt, axis=0,
                         mode='interp')


def motion_ranges(speed: np.ndarray, dt: float,
                  options: SegmentationOptions) -> list[tuple[int, int, int]]:
    """Index ranges of motion between long rests, with rest at both ends trimmed.

    Parameters
    ----------
    speed : ndarray, shape (n_samples,)
        Speed on a uniform grid.
    dt : float
        Grid spacing (s).
    options : SegmentationOptions
        ``pause_speed`` and ``pause_duration``.

    Returns
    -------
    list of (int, int, int)
        ``(start, stop, rest_stop)``: ``[start, stop)`` is the demonstration (``start`` the first
        moving sample, ``stop - 1`` the first rest sample after the last moving one, or the last
        sample), ``[stop - 1, rest_stop)`` the rest that follows it (empty when none does).
    """
    moving = speed >= options.pause_speed
    if not moving.any():
        return []
    # Runs of rest as [start, stop) pairs.
    edges = np.diff(np.concatenate(([0], (~moving).astype(np.int8), [0])))
    rest_starts, rest_stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    min_rest = int(np.ceil(options.pause_duration / dt - 1e-9))
    ranges = []
    start = int(np.argmax(moving))
    for rest_start, rest_stop in zip(rest_starts, rest_stops, strict=True):
        if rest_start <= start:
            continue
        if rest_stop == len(speed) or rest_stop - rest_start >= min_rest:
            ranges.append((start, int(rest_start) + 1, int(rest_stop)))
            if rest_stop == len(speed):
                break
            start = int(rest_stop)
    else:
        ranges.append((start, len(speed), len(speed)))
    return ranges


def segment_track(track: PoseTrack, axes: Sequence[int], segmentation: SegmentationOptions,
                  differentiation: DifferentiationOptions) -> SegmentationResult:
    """Find the demonstrations in one pose track.

    Parameters
    ----------
    track : PoseTrack
        Sorted, unique stamps with positions (n, 3) and orientations (n, 4).
    axes : sequence of int
        Position columns to keep (from :func:`parse_axes`).
    segmentation, differentiation : SegmentationOptions, DifferentiationOptions
        The rules described in the module docstring.

    Returns
    -------
    SegmentationResult
        The runs between rests (demonstrations until :func:`estimate_goal` judges them), in
        time order, and notes on dropped pieces and on splits at paused recordings.

    Raises
    ------
    DemonstrationError
        Too few poses, non-finite positions, no motion, or a position jump that is not a
        paused recording (while moving, or without a gap in the stamps).
    """
    source = f'{track.source} ({track.topic})'
    unit = track.units
    stamps = np.asarray(track.stamps, dtype=np.float64)
    positions = np.asarray(track.positions, dtype=np.float64)
    if stamps.shape[0] < 2:
        raise DemonstrationError(
            f'{source}: only {stamps.shape[0]} pose(s); a demonstration needs a trajectory')
    if not np.isfinite(positions).all():
        bad = int(np.count_nonzero(~np.isfinite(positions).all(axis=1)))
        raise DemonstrationError(f'{source}: {bad} pose(s) with NaN or infinite positions')
    orientations = _valid_orientations(np.asarray(track.orientations, dtype=np.float64))
    # q and -q are one rotation: one continuous sign before interpolating between samples.
    continuous = None if orientations is None else hemisphere_continuous(orientations)
    columns = list(axes)
    result = SegmentationResult()
    pieces = split_indices(stamps, segmentation)
    if not pieces:
        raise DemonstrationError(
            f'{source}: no time window / gap-free piece holds 2 poses or more '
            f'(recording spans {stamps[-1] - stamps[0]:.3f} s)')
    # Index of the pose each jump lands on; the pieces are cut there too.
    jumps = {int(np.searchsorted(stamps, jump.stamp)): jump
             for jump in track.jumps}
    period = float(np.median(np.diff(stamps)))
    for piece_start, piece_stop, jump_before, jump_after in _cut_at_jumps(pieces, jumps):
        piece_stamps = stamps[piece_start:piece_stop]
        times, grid = resample_uniform(piece_stamps, positions[piece_start:piece_stop, columns],
                                       differentiation.resample_rate)
        if times.shape[0] < 3 and (jump_before or jump_after):
            jump = jump_before or jump_after
            assert jump is not None
            raise _jump_error(source, jump, stamps[0], unit, f'only {piece_stop - piece_start} '
                              'pose(s) lie between it and the next jump, no rest')
        if times.shape[0] < 3:
            result.notes.append(
                f'{source}: piece at {piece_stamps[0] - stamps[0]:.3f} s has {times.shape[0]} '
                'samples on the grid; dropped')
            continue
        dt = float(times[1] - times[0])
        grid_q = None
        velocities = savgol_velocity(grid, dt, differentiation)
        speed = np.linalg.norm(velocities, axis=1)
        if continuous is not None:
            smooth_q = resample_uniform(piece_stamps, continuous[piece_start:piece_stop],
                                        differentiation.resample_rate)[1]
            smooth_q /= np.linalg.norm(smooth_q, axis=1, keepdims=True)
            grid_q = normalized(smooth_q)
            if segmentation.pause_angular_speed > 0.0:
                # |omega| = 2 |dq/dt| for unit q (sign-continuous, so differentiable); scaled
                # so that pause_angular_speed maps onto pause_speed.
                angular = 2.0 * np.linalg.norm(savgol_velocity(smooth_q, dt, differentiation),
                                               axis=1)
                speed = np.maximum(speed, angular * (segmentation.pause_speed
                                                     / segmentation.pause_angular_speed))
        edge = max(1, round(differentiation.savgol_window / dt))
        for jump, side, speeds in ((jump_before, 'after', speed[:edge]),
                                   (jump_after, 'before', speed[-edge:])):
            if jump is None:
                continue
            if not float(speeds.max()) < segmentation.pause_speed:
                raise _jump_error(source, jump, stamps[0], unit, (
                    f'the end effector moves {side} it ({float(speeds.max()):.3g} {unit}/s >= '
                    f'pause_speed {segmentation.pause_speed:g} {unit}/s): a jump inside a '
                    'motion'))
            if side == 'after':
                if not jump.duration > PAUSE_MIN_PERIODS * period:
                    raise _jump_error(source, jump, stamps[0], unit, (
                        f'between two rests but without a gap in the stamps ({jump.duration:.4g}'
                        f' s, median period {period:.4g} s): not a paused recording'))
                result.notes.append(
                    f'{source}: the position jumps {jump.length:.4g} {unit} across a '
                    f'{jump.duration:.4g} s gap in the stamps at t = '
                    f'{jump.stamp - stamps[0]:.3f} s (stamp {jump.stamp:.6f} s), between two '
                    'rests: a paused recording, split there')
        for start, stop, rest_stop in motion_ranges(speed, dt, segmentation):
            relative_start = float(times[start] - stamps[0])
            duration = (stop - start - 1) * dt
            if duration < segmentation.min_duration:
                result.notes.append(
                    f'{source}: motion at {relative_start:.3f} s lasts {duration:.3f} s '
                    f'< min_duration {segmentation.min_duration} s; dropped')
                continue
            end_orientation = None
            if orientations is not None:
                nearest = int(np.argmin(np.abs(stamps - times[stop - 1])))
                end_orientation = orientations[nearest]
            result.demonstrations.append(Demonstration(
                source=source, start_time=relative_start, dt=dt,
                positions=grid[start:stop].copy(), velocities=velocities[start:stop].copy(),
                end_point=np.median(grid[stop - 1:max(rest_stop, stop)], axis=0),
                end_orientation=end_orientation,
                orientations=None if grid_q is None else grid_q[start:stop].copy(),
                recording_start=float(stamps[0])))
    if not result.demonstrations:
        raise DemonstrationError(
            f'{source}: no motion found: the speed never stays above pause_speed '
            f'{segmentation.pause_speed} {unit}/s for min_duration {segmentation.min_duration} s')
    return result


def _cut_at_jumps(pieces: list[tuple[int, int]], jumps: dict[int, PositionJump],
                  ) -> list[tuple[int, int, PositionJump | None, PositionJump | None]]:
    """Cut ``[start, stop)`` pieces at the poses jumps land on.

    Returns ``(start, stop, jump_before, jump_after)``: the jump (if any) that the sub-piece
    starts with and the one that follows it.
    """
    cut = []
    for piece_start, piece_stop in pieces:
        inner = sorted(index for index in jumps if piece_start < index < piece_stop)
        bounds = [piece_start, *inner, piece_stop]
        for start, stop in itertools.pairwise(bounds):
            cut.append((start, stop, jumps.get(start) if start in inner else None,
                        jumps.get(stop) if stop in inner else None))
    return cut


def _jump_error(source: str, jump: PositionJump, origin: float, unit: str,
                why: str) -> DemonstrationError:
    """Return the error for a position jump (``unit``: the positions') that is not a pause."""
    return DemonstrationError(
        f'{source}: the position jumps {jump.length:.4g} {unit} in {jump.duration:.4g} s at t = '
        f'{jump.stamp - origin:.3f} s (stamp {jump.stamp:.6f} s); {why}. Only a jump between '
        'two rests with a gap in the stamps (a paused recording) splits demonstrations; a '
        'tracking glitch or a clock jump? Leave it out with time_windows or repair the '
        'recording')


def estimate_goal(runs: Sequence[Demonstration], tolerance: float, align: bool,
                  goal: Sequence[float] | np.ndarray | None = None, *,
                  units: str = 'm') -> GoalEstimate:
    """Find the goal x*, keep the runs that end there as demonstrations, drop the others.

    The rules are in the module docstring (*Runs and demonstrations*).

    Parameters
    ----------
    runs : sequence of Demonstration
        Every run between rests, recordings in the order given, each in time order; all with
        the same number of dimensions.
    tolerance : float
        Largest allowed distance of a demonstration's end point from x* (``goal_tolerance``).
    align : bool
        Keep every run and translate each to end at x* (``align_goals``).
    goal : array, shape (n_dims,), optional
        x* given by the user (``goal``); None or empty: decided from the end points.
    units : str
        Unit of the positions, for the messages (``m``; ``rad`` in joint space).

    Returns
    -------
    GoalEstimate
        Goal, the demonstrations (translated when ``align``) with their end points, the
        spread, and the dropped runs with the reason.

    Raises
    ------
    DemonstrationError
        No runs; a ``goal`` of the wrong length; runs dropped and fewer than 2 demonstrations
        left (the message lists every run with its times and end point).
    """
    if not runs:
        raise DemonstrationError('no demonstrations to estimate a goal from')
    end_points = np.stack([run.end_point for run in runs])
    given = None if goal is None or len(goal) == 0 else np.asarray(goal, dtype=np.float64)
    if given is not None and not np.isfinite(given).all():
        raise DemonstrationError(f'goal {_fmt(given)}: every value must be finite')
    if given is not None and given.shape != end_points.shape[1:]:
        raise DemonstrationError(
            f'goal {_fmt(given)} has {given.size} value(s); the model has '
            f'{end_points.shape[1]} axes: give one value per axis, or [] to find the goal in '
            'the data')
    mean = end_points.mean(axis=0)
    if align:
        target = mean if given is None else given
        distances = np.linalg.norm(end_points - target, axis=1)
        return GoalEstimate(
            goal=target, end_points=end_points, spread=float(distances.max()), aligned=True,
            demonstrations=tuple(run.translated(target - end)
                                 for run, end in zip(runs, end_points, strict=True)),
            chosen_by='the goal parameter' if given is not None else 'mean of the end points')
    if given is not None:
        target, chosen_by = given, 'the goal parameter'
        members = np.linalg.norm(end_points - target, axis=1) <= tolerance
    elif float(np.linalg.norm(end_points - mean, axis=1).max()) <= tolerance:
        target, chosen_by = mean, 'mean of the end points'
        members = np.ones(len(runs), dtype=bool)
    else:
        target, members = _most_shared_end_point(end_points, tolerance)
        chosen_by = (f'the end point shared by most runs: {int(members.sum())} of {len(runs)} '
                     f'within goal_tolerance {tolerance:g} {units}')
    distances = np.linalg.norm(end_points - target, axis=1)
    dropped = tuple(DroppedRun(
        run=run, number=number, distance=float(distances[number]),
        reason=(f'ends {distances[number]:.4g} {units} from the goal {_fmt(target)} (more '
                f'than goal_tolerance {tolerance:g} {units}): not a demonstration (a move back '
                'to a start?)'))
        for number, run in enumerate(runs) if not members[number])
    if not members.any() or (dropped and int(members.sum()) < 2):
        listing = '; '.join(describe_run(number, run) for number, run in enumerate(runs))
        raise DemonstrationError(
            f'the runs end at different places: fewer than 2 demonstrations left: '
            f'{int(members.sum())} of the {len(runs)} runs between rests end within '
            f'goal_tolerance {tolerance:g} {units} of the goal {_fmt(target)} ({chosen_by}); runs: '
            f'{listing}. Record more demonstrations to one goal, give the goal (goal:=[...]), '
            'raise goal_tolerance, or set align_goals:=true to translate every run onto the '
            'mean goal')
    kept = tuple(run for run, member in zip(runs, members, strict=True) if member)
    spread = float(distances[members].max())
    if spread > tolerance:
        worst = int(np.flatnonzero(members)[np.argmax(distances[members])])
        listing = '; '.join(describe_run(number, run) for number, run in enumerate(runs)
                            if members[number])
        raise DemonstrationError(
            f'the demonstrations end at different places: spread {spread:.4g} {units} > '
            f'goal_tolerance {tolerance:.4g} {units} (worst #{worst}); goal {_fmt(target)}; '
            f'{listing}. '
            'Set align_goals:=true to translate them onto the mean goal, or raise goal_tolerance')
    return GoalEstimate(goal=target, end_points=end_points[members], spread=spread,
                        aligned=False, demonstrations=kept, dropped=dropped,
                        chosen_by=chosen_by)


def _most_shared_end_point(end_points: np.ndarray,
                           tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the end point most runs share within ``tolerance`` and which runs share it.

    The run with the most end points within ``tolerance`` of its own wins (ties: the later
    run); the goal is then moved to the mean of the end points within ``tolerance`` of it
    until that set no longer changes.

    Parameters
    ----------
    end_points : ndarray, shape (n_runs, n_dims)
        In run order.
    tolerance : float
        ``goal_tolerance``.

    Returns
    -------
    goal : ndarray, shape (n_dims,)
    members : ndarray of bool, shape (n_runs,)
    """
    apart = np.linalg.norm(end_points[:, None, :] - end_points[None, :, :], axis=2)
    shared = np.count_nonzero(apart <= tolerance, axis=1)
    best = int(np.flatnonzero(shared == shared.max())[-1])
    members = apart[best] <= tolerance
    for _ in range(len(end_points)):
        goal = end_points[members].mean(axis=0)
        moved = np.linalg.norm(end_points - goal, axis=1) <= tolerance
        if not moved.any() or np.array_equal(moved, members):
            break
        members = moved
    return end_points[members].mean(axis=0), members


def describe_run(number: int, run: Demonstration) -> str:
    """One run for a message: number, source, stamps, times and end point."""
    return (f'#{number} {run.source} {run.start_stamp:.3f}-{run.end_stamp:.3f} s '
            f'(t = {run.start_time:.2f}-{run.end_time:.2f} s) ends at {_fmt(run.end_point)}')


def average_quaternion(quaternions: np.ndarray) -> np.ndarray:
    """Average unit quaternions (Markley et al. 2007: principal eigenvector of sum q qᵀ).

    Parameters
    ----------
    quaternions : ndarray, shape (n, 4)
        Quaternions (x, y, z, w); q and -q are the same rotation and average correctly.

    Returns
    -------
    ndarray, shape (4,)
        Unit quaternion (x, y, z, w) with w >= 0.
    """
    unit = normalized(quaternions)
    _, vectors = np.linalg.eigh(unit.T @ unit)
    return normalized(vectors[:, -1])


def stack_training_data(demonstrations: Sequence[Demonstration]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate demonstrations into training arrays.

    Returns
    -------
    x : ndarray, shape (n_samples, n_dims)
        Positions of all demonstrations.
    v : ndarray, shape (n_samples, n_dims)
        Velocities at those positions.
    """
    return (np.concatenate([demo.positions for demo in demonstrations]),
            np.concatenate([demo.velocities for demo in demonstrations]))


def _valid_orientations(orientations: np.ndarray) -> np.ndarray | None:
    """Return orientations (n, 4) if every one is a finite non-zero quaternion, else None."""
    if orientations.ndim != 2 or orientations.shape[1] != 4 or orientations.shape[0] == 0:
        return None
    norms = np.linalg.norm(orientations, axis=1)
    if not (np.isfinite(norms).all() and (norms > 1e-6).all()):
        return None
    return orientations


def _fmt(vector: np.ndarray) -> str:
    """Format a short vector for a message."""
    return '[' + ', '.join(f'{value:.4g}' for value in vector) + ']'
