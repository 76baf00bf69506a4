"""Pose samples as read from a recording, and the rules that turn them into a clean track.

Rules (applied in this order):

1. **Time source**: the header stamps, unless any of them is zero; then the bag's receive times
   for every message (noted). Zero header stamps with zero receive times is an error.
2. **Finite values**: NaN / inf in a position or orientation is an error naming the message
   index (in receive order), its time and the field.
3. **Order**: messages are sorted by the chosen time (stable, so ties keep receive order).
4. **Duplicates**: messages at the same time as an earlier one are dropped; exact repeats
   silently (counted in a note), different poses at a repeated time keep the first (noted).
   Duplicates are decided on the float64 seconds, so the stamps returned strictly increase.
5. At least two poses must remain.

No rclpy here: numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NS_PER_S = 1_000_000_000
AXES_XYZ = ('x', 'y', 'z')
AXES_XYZW = ('x', 'y', 'z', 'w')


class RecordingError(ValueError):
    """A recording cannot be used; the message names the file and the topic or field."""


@dataclass(frozen=True)
class RawPoses:
    """Poses of one topic (or one TF link) in receive order, before any cleaning.

    Attributes
    ----------
    header_ns : array, shape (n,)
        Header stamps, int64 nanoseconds (0 where the stamp is unset).
    receive_ns : array, shape (n,)
        The bag's receive (log) times, int64 nanoseconds.
    positions : array, shape (n, 3)
        Positions as recorded (float64).
    orientations : array, shape (n, 4)
        Quaternions x, y, z, w as recorded (float64).
    frame_id : str
        The header frame (one for the whole topic).
    child_frame_id : str
        Odometry / TransformStamped child frame, else ''.
    """

    header_ns: np.ndarray
    receive_ns: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    frame_id: str
    child_frame_id: str = ''

    def __len__(self) -> int:
        """Return the number of messages."""
        return len(self.header_ns)

    def reordered(self, order: np.ndarray) -> RawPoses:
        """Return the samples taken in ``order`` (index array, shape (m,))."""
        return RawPoses(self.header_ns[order], self.receive_ns[order], self.positions[order],
                        self.orientations[order], self.frame_id, self.child_frame_id)


@dataclass(frozen=True)
class CleanPoses:
    """Sorted, de-duplicated, finite poses: ``stamps`` (n,) s strictly increasing, n >= 1.

    ``stamps_ns`` (n,) int64 holds the same times exactly (float64 seconds of epoch times resolve
    only ~0.2 us), for arithmetic on time differences.
    """

    stamps: np.ndarray
    stamps_ns: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    notes: tuple[str, ...]


@dataclass(frozen=True)
class FieldNames:
    """Message field paths used in error messages, e.g. ``pose.position`` / ``pose.orientation``."""

    position: str
    orientation: str


def concatenate(parts: list[RawPoses], frame_id: str, child_frame_id: str = '') -> RawPoses:
    """Join several :class:`RawPoses` blocks (e.g. one per MCAP chunk) into one."""
    if not parts:
        empty = np.zeros(0, dtype=np.int64)
        return RawPoses(empty, empty.copy(), np.zeros((0, 3)), np.zeros((0, 4)), frame_id,
                        child_frame_id)
    return RawPoses(np.concatenate([p.header_ns for p in parts]),
                    np.concatenate([p.receive_ns for p in parts]),
                    np.concatenate([p.positions for p in parts]),
                    np.concatenate([p.orientations for p in parts]), frame_id, child_frame_id)


def choose_time_source(blocks: list[RawPoses], where: str) -> tuple[str, tuple[str, ...]]:
    """Return ``('header' | 'receive', notes)`` for samples that must share one clock.

    Raises
    ------
    RecordingError
        If header stamps are zero and receive times are missing (zero) as well.
    """
    total = sum(len(b) for b in blocks)
    zero_stamps = sum(int(np.count_nonzero(b.header_ns == 0)) for b in blocks)
    if zero_stamps == 0:
        return 'header', ()
    zero_receive = sum(int(np.count_nonzero(b.receive_ns == 0)) for b in blocks)
    if zero_receive:
        raise RecordingError(
            f'{where}: {zero_stamps} of {total} header stamps are zero and {zero_receive} '
            'messages have no receive time either: no usable timestamps')
    return 'receive', (f'{zero_stamps} of {total} header stamps are zero: using the bag\'s '
                       'receive times for all messages',)


def _check_finite(raw: RawPoses, times_s: np.ndarray, where: str, fields: FieldNames) -> None:
    for values, field, axes in ((raw.positions, fields.position, AXES_XYZ),
                                (raw.orientations, fields.orientation, AXES_XYZW)):
        bad = ~np.isfinite(values)
        if bad.any():
            rows = np.flatnonzero(bad.any(axis=1))
            index = int(rows[0])
            axis = int(np.flatnonzero(bad[index])[0])
            raise RecordingError(
                f'{where}: message #{index} (t = {times_s[index]:.6f} s) has '
                f'{field}.{axes[axis]} = {values[index, axis]}; {len(rows)} of {len(raw)} '
                'messages have non-finite values')


def clean(raw: RawPoses, time_source: str, where: str, fields: FieldNames,
          *, min_poses: int = 2) -> CleanPoses:
    """Apply the module's rules 2-5 to ``raw`` with the given time source.

    Parameters
    ----------
    raw : RawPoses
        Samples in receive order.
    time_source : {'header', 'receive'}
        Which clock gives the stamps.
    where : str
        Prefix for error messages: the file and topic.
    fields : FieldNames
        Field paths for non-finite value errors.
    min_poses : int
        Fewest poses accepted after de-duplication.

    Returns
    -------
    CleanPoses
        Sorted, de-duplicated poses.
    """
    times_ns = raw.header_ns if time_source == 'header' else raw.receive_ns
    times_s = times_ns.astype(np.float64) / NS_PER_S
    _check_finite(raw, times_s, where, fields)
    notes: list[str] = []
    positions, orientations = raw.positions, raw.orientations
    if np.any(times_s[1:] < times_s[:-1]):
        order = np.argsort(times_s, kind='stable')
        notes.append('messages were not in time order: sorted by time')
        times_s, positions, orientations = times_s[order], positions[order], orientations[order]
        times_ns = times_ns[order]
    keep = np.ones(len(times_s), dtype=bool)
    keep[1:] = times_s[1:] != times_s[:-1]
    if not keep.all():
        # Compare each dropped message with the kept one that opens its group of equal times.
        first_of_group = np.maximum.accumulate(np.where(keep, np.arange(len(keep)), 0))
        dropped = np.flatnonzero(~keep)
        same = (np.all(positions[dropped] == positions[first_of_group[dropped]], axis=1)
                & np.all(orientations[dropped] == orientations[first_of_group[dropped]], axis=1))
        if same.any():
            notes.append(f'dropped {int(same.sum())} exact duplicate messages')
        if (~same).any():
            notes.append(f'{int((~same).sum())} messages repeat an earlier timestamp with a '
                         'different pose: kept the first')
        times_s, positions, orientations = times_s[keep], positions[keep], orientations[keep]
        times_ns = times_ns[keep]
    if len(times_s) < min_poses:
        raise RecordingError(
            f'{where}: only {len(times_s)} distinct pose(s) ({len(raw)} messages); '
            f'need at least {min_poses}')
    norms = np.linalg.norm(orientations, axis=1)
    off_unit = int(np.count_nonzero(np.abs(norms - 1.0) > 1e-3))
    if off_unit:
        notes.append(f'{off_unit} orientations are not unit quaternions: kept as recorded')
    return CleanPoses(times_s, times_ns, positions, orientations, tuple(notes))
