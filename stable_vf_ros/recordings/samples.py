"""Pose samples as read from a recording, and the rules that turn them into a clean track.

Rules (applied in this order):

1. **Time source**: with ``sample_rate`` > 0 (Hz), the i-th message in receive order gets the
   time ``i / sample_rate`` (for recordings without usable stamps). Otherwise the header
   stamps, unless any of them is zero; then the bag's receive times for every message (noted).
   Zero header stamps with zero receive times is an error.
2. **Clock jumps**: header stamps that step backwards (in receive order) by more than
   :data:`CLOCK_JUMP_S` or ten median sample periods, whichever is larger, are a clock jump:
   the bag's receive times are used for every message instead (noted, with the message index
   and stamp), or, if the receive times are missing or jump too, the recording is refused.
3. **Degenerate stamps**: poses whose times average less than :data:`MIN_PERIOD_S` apart
   (e.g. a script wrote them with zero stamps in a few ms) are refused, naming the
   ``sample_rate`` parameter.
4. **Finite values**: NaN / inf in a position or orientation is an error naming the message
   index (in receive order), its time and the field.
5. **Order**: messages are sorted by the chosen time (stable, so ties keep receive order).
6. **Duplicates**: messages at the same time as an earlier one are dropped; exact repeats
   silently (counted in a note), different poses at a repeated time keep the first (noted).
   Duplicates are decided on the float64 seconds, so the stamps returned strictly increase.
7. **Position jumps**: a step between consecutive poses is a jump when both its speed and its
   length exceed :data:`JUMP_FACTOR` times those of the recording's fast steps (the k-th
   largest, k = max(:data:`JUMP_REFERENCE_RANK`, 1 % of the steps)) and its length exceeds
   :data:`MIN_JUMP`. A single pose that jumps away and back (a tracking glitch) is dropped
   (noted, with its index and stamp); any other jump is an error naming the pose and stamp,
   unless the caller keeps the jumps (``keep_jumps``): the trainer then judges each one
   (a jump between two rests is a paused recording, see
   :mod:`stable_vf_ros.trainer.demonstrations`).
8. At least two poses must remain.

No rclpy here: numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NS_PER_S = 1_000_000_000
#: A backwards step of the header stamps larger than this (s) is a clock jump.
CLOCK_JUMP_S = 0.1
#: Times closer together than this on average (s) are not real sample times.
MIN_PERIOD_S = 1e-4
#: Position jump rule (rule 7): factor over the fast steps, their rank, least jump (m).
JUMP_FACTOR = 10.0
JUMP_REFERENCE_RANK = 5
MIN_JUMP = 1e-3
#: Fewest poses the jump rule needs to judge what is typical.
JUMP_MIN_POSES = 10
AXES_XYZ = ('x', 'y', 'z')
AXES_XYZW = ('x', 'y', 'z', 'w')


class RecordingError(ValueError):
    """A recording cannot be used; the message names the file and the topic or field."""


@dataclass(frozen=True)
class PositionJump:
    """A step between two consecutive poses that rule 7 calls a jump (kept with ``keep_jumps``).

    Attributes
    ----------
    stamp : float
        Time (s) of the pose the jump lands on.
    previous_stamp : float
        Time (s) of the pose before it.
    length : float
        Distance jumped (the position's units).
    """

    stamp: float
    previous_stamp: float
    length: float

    @property
    def duration(self) -> float:
        """Time between the two poses, s."""
        return self.stamp - self.previous_stamp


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
    jumps: tuple[PositionJump, ...] = ()


@dataclass(frozen=True)
class FieldNames:
    """Message field paths used in error messages, e.g. ``pose.position`` / ``pose.orientation``.

    ``position_labels`` name the position columns after the field (``.x``; for JointState
    ``[2] (joint_3)``); ``unit`` is the positions' unit (``rad`` for joints: a JointState does
    not say which are prismatic).
    """

    position: str
    orientation: str
    position_labels: tuple[str, ...] = ('.x', '.y', '.z')
    unit: str = 'm'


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


def choose_time_source(blocks: list[RawPoses], where: str, *,
                       sample_rate: float = 0.0) -> tuple[str, tuple[str, ...]]:
    """Return ``('header' | 'receive' | 'sample_rate', notes)`` for samples sharing one clock.

    Rules 1 and 2 of the module docstring.

    Raises
    ------
    RecordingError
        If header stamps are zero and receive times are missing (zero) as well, or the header
        clock jumps backwards and the receive times cannot replace it.
    """
    if sample_rate > 0.0:
        return 'sample_rate', (f'times from sample_rate {sample_rate:g} Hz: message #i is at '
                               f'i / {sample_rate:g} s (stamps in the recording ignored)',)
    total = sum(len(b) for b in blocks)
    zero_stamps = sum(int(np.count_nonzero(b.header_ns == 0)) for b in blocks)
    zero_receive = sum(int(np.count_nonzero(b.receive_ns == 0)) for b in blocks)
    if zero_stamps == 0:
        jump = next((found for b in blocks if (found := _clock_jump(b.header_ns))), None)
        if jump is None:
            return 'header', ()
        index, step, stamp = jump
        what = (f'header stamps jump back {step:.6g} s at message #{index} (stamp '
                f'{stamp:.6f} s, in receive order): a clock jump')
        receive_jump = next((found for b in blocks if (found := _clock_jump(b.receive_ns))),
                            None)
        if zero_receive or receive_jump is not None:
            raise RecordingError(f'{where}: {what}, and the receive times cannot replace them '
                                 f'({"missing" if zero_receive else "they jump too"}); '
                                 'set sample_rate if the poses were taken at a fixed rate')
        return 'receive', (f'{what}: using the bag\'s receive times for all messages',)
    if zero_receive:
        raise RecordingError(
            f'{where}: {zero_stamps} of {total} header stamps are zero and {zero_receive} '
            'messages have no receive time either: no usable timestamps; set sample_rate '
            '(Hz) if the poses were taken at a fixed rate')
    return 'receive', (f'{zero_stamps} of {total} header stamps are zero: using the bag\'s '
                       'receive times for all messages',)


def _clock_jump(times_ns: np.ndarray) -> tuple[int, float, float] | None:
    """Return ``(index, seconds back, stamp)`` of the first clock jump in ``times_ns``."""
    if len(times_ns) < 2:
        return None
    steps = np.diff(times_ns).astype(np.float64) / NS_PER_S
    forward = steps[steps > 0]
    period = float(np.median(forward)) if len(forward) else 0.0
    back = np.flatnonzero(steps < -max(CLOCK_JUMP_S, 10.0 * period))
    if not len(back):
        return None
    index = int(back[0]) + 1
    return index, float(-steps[back[0]]), float(times_ns[index]) / NS_PER_S


def _check_finite(raw: RawPoses, times_s: np.ndarray, where: str, fields: FieldNames) -> None:
    for values, field, axes in ((raw.positions, fields.position, fields.position_labels),
                                (raw.orientations, fields.orientation,
                                 tuple(f'.{axis}' for axis in AXES_XYZW))):
        bad = ~np.isfinite(values)
        if bad.any():
            rows = np.flatnonzero(bad.any(axis=1))
            index = int(rows[0])
            axis = int(np.flatnonzero(bad[index])[0])
            raise RecordingError(
                f'{where}: message #{index} (t = {times_s[index]:.6f} s) has '
                f'{field}{axes[axis]} = {values[index, axis]}; {len(rows)} of {len(raw)} '
                'messages have non-finite values')


def _check_degenerate(times_s: np.ndarray, time_source: str, where: str) -> None:
    """Rule 3: refuse times that cannot be sample times (all within a tiny span)."""
    if len(times_s) < 3:
        return
    span = float(np.max(times_s) - np.min(times_s))
    if span / (len(times_s) - 1) < MIN_PERIOD_S:
        clock = {'header': 'header stamps', 'receive': 'receive times'}.get(time_source,
                                                                          time_source)
        raise RecordingError(
            f'{where}: the {len(times_s)} poses\' {clock} span only {span * 1e3:.3f} ms '
            f'(less than {MIN_PERIOD_S * 1e6:.0f} us apart on average): no usable time stamps '
            '(poses written by a script?); set the parameter sample_rate (Hz) to the rate the '
            'poses were taken at')


def _drop_glitches(times_s: np.ndarray, times_ns: np.ndarray, positions: np.ndarray,
                   orientations: np.ndarray, where: str, unit: str,
                   keep_jumps: bool = False) -> tuple[
                       np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str],
                       tuple[PositionJump, ...]]:
    """Rule 7: drop single-pose glitches, refuse (or, ``keep_jumps``, return) other jumps."""
    n = len(times_s)
    if n < JUMP_MIN_POSES:
        return times_s, times_ns, positions, orientations, [], ()
    with np.errstate(all='ignore'):
        lengths = np.linalg.norm(np.diff(positions, axis=0), axis=1)
        speeds = lengths / np.diff(times_s)
    rank = max(JUMP_REFERENCE_RANK, (n - 1) // 100)
    jumps = _jump_steps(lengths, speeds, rank)
    if not jumps.any():
        return times_s, times_ns, positions, orientations, [], ()
    # A pose i + 1 reached by a jump and left by one, with i and i + 2 close: a glitch.
    glitch = np.zeros(n, dtype=bool)
    candidates = np.flatnonzero(jumps[:-1] & jumps[1:])
    if len(candidates):
        across = np.linalg.norm(positions[candidates + 2] - positions[candidates], axis=1)
        reference = np.sort(lengths)[-rank - 1] if len(lengths) > rank else 0.0
        glitches = candidates[across <= JUMP_FACTOR * max(reference, MIN_JUMP)]
        glitch[glitches + 1] = True
        jumps[glitches] = jumps[glitches + 1] = False
    kept: tuple[PositionJump, ...] = ()
    if jumps.any() and keep_jumps:
        kept = tuple(PositionJump(float(times_s[step + 1]), float(times_s[step]),
                                  float(lengths[step])) for step in np.flatnonzero(jumps))
    elif jumps.any():
        step = int(np.flatnonzero(jumps)[0])
        duration = times_s[step + 1] - times_s[step]
        raise RecordingError(
            f'{where}: the position jumps {lengths[step]:.4g} {unit} in {duration:.4g} s at '
            f'pose #{step + 1} (t = {times_s[step + 1]:.6f} s; {speeds[step]:.4g} {unit}/s, over '
            f"{JUMP_FACTOR:g} times the recording's fast steps); {int(jumps.sum())} such "
            'jump(s): a tracking glitch or a clock jump? Leave it out with time_windows or '
            'repair the recording')
    dropped = np.flatnonzero(glitch)
    listing = ', '.join(f'#{i} (t = {times_s[i]:.6f} s)' for i in dropped[:5])
    notes = [f'dropped {len(dropped)} pose(s) that jump away and straight back (tracking '
             f'glitches): {listing}{", ..." if len(dropped) > 5 else ""}'] if len(dropped) else []
    keep = ~glitch
    return times_s[keep], times_ns[keep], positions[keep], orientations[keep], notes, kept


def _jump_steps(lengths: np.ndarray, speeds: np.ndarray, rank: int) -> np.ndarray:
    """Return which steps are position jumps (rule 7), shape (n - 1,)."""
    if len(lengths) <= rank:
        return np.zeros(len(lengths), dtype=bool)
    fast_length = np.sort(lengths)[-rank - 1]
    fast_speed = np.sort(speeds)[-rank - 1]
    return ((lengths > MIN_JUMP) & (lengths > JUMP_FACTOR * fast_length)
            & (speeds > JUMP_FACTOR * fast_speed))


def clean(raw: RawPoses, time_source: str, where: str, fields: FieldNames,
          *, min_poses: int = 2, sample_rate: float = 0.0,
          keep_jumps: bool = False) -> CleanPoses:
    """Apply the module's rules 3-8 to ``raw`` with the given time source.

    Parameters
    ----------
    raw : RawPoses
        Samples in receive order.
    time_source : {'header', 'receive', 'sample_rate'}
        Which clock gives the stamps.
    where : str
        Prefix for error messages: the file and topic.
    fields : FieldNames
        Field paths for non-finite value errors.
    min_poses : int
        Fewest poses accepted after de-duplication.
    sample_rate : float
        Rate (Hz) giving the times when ``time_source`` is ``'sample_rate'``.
    keep_jumps : bool
        Return the position jumps that are not glitches (``CleanPoses.jumps``) instead of
        refusing them (rule 7).

    Returns
    -------
    CleanPoses
        Sorted, de-duplicated poses.
    """
    if time_source == 'sample_rate':
        times_ns = np.round(np.arange(len(raw)) * (NS_PER_S / sample_rate)).astype(np.int64)
    else:
        times_ns = raw.header_ns if time_source == 'header' else raw.receive_ns
    times_s = times_ns.astype(np.float64) / NS_PER_S
    _check_degenerate(times_s, time_source, where)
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
    times_s, times_ns, positions, orientations, jump_notes, jumps = _drop_glitches(
        times_s, times_ns, positions, orientations, where, fields.unit, keep_jumps)
    notes.extend(jump_notes)
    if len(times_s) < min_poses:
        raise RecordingError(
            f'{where}: only {len(times_s)} distinct pose(s) ({len(raw)} messages); '
            f'need at least {min_poses}')
    norms = np.linalg.norm(orientations, axis=1)
    off_unit = int(np.count_nonzero(np.abs(norms - 1.0) > 1e-3))
    if off_unit:
        notes.append(f'{off_unit} orientations are not unit quaternions: kept as recorded')
    return CleanPoses(times_s, times_ns, positions, orientations, tuple(notes), jumps)
