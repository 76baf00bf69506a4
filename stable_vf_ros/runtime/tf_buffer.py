"""A small TF buffer for the generator: ``/tf`` and ``/tf_static`` in, one chain's pose out.

No rclpy: the node hands every ``geometry_msgs/TransformStamped`` to :meth:`TfBuffer.add`
(stamps as integer nanoseconds, so a pose's stamp is exactly a message's) and asks
:meth:`TfBuffer.lookup` for ``base_frame -> ee_frame``. The chain search and the composition
are :mod:`stable_vf_ros.core.tf_tree`'s, shared with the trainer's bag reader.

Rules (as tf2's, documented for users):

* A static link (``/tf_static``) holds its latest value at every time.
* A dynamic link keeps a short history: the transforms of the last ``history`` seconds (from
  its newest stamp), at most ``max_transforms`` of them. A transform with the stamp of one
  already held replaces it; one older than the link's history (or than every transform of a
  full history) is not taken (:meth:`TfBuffer.add` returns False).
* The pose's stamp is the chain's **latest common time**: the oldest of the newest stamps of
  the chain's dynamic links. The link that sets it is used as it is; every other dynamic link is
  interpolated at that time (translation linearly, rotation by slerp), never extrapolated. A
  chain of static links only has the newest of their stamps.
* A dynamic link of the chain whose newest transform is older than ``timeout`` (by the caller's
  clock, in the stamps' time base) makes the chain stale, naming the link.

Failures raise :class:`~stable_vf_ros.core.tf_tree.TfChainError` with a ``reason`` (unknown
frame, not connected, several parents, cycle, same frame, stale, no common time) and the frame
or link it is about.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.tf_tree import (
    NO_COMMON_TIME,
    STALE,
    ChainStep,
    TfChainError,
    blend,
    compose,
    find_chain,
)

FloatArray = quat.FloatArray
Vector = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]

DEFAULT_HISTORY = 10.0
"""Seconds of transforms kept per dynamic link (tf2's default cache time)."""
DEFAULT_MAX_TRANSFORMS = 10_000
"""Most transforms kept per dynamic link, whatever their rate (bounds the memory)."""


class InvalidTransformError(ValueError):
    """A transform that cannot be used; the message names the link.

    Empty or equal frame names, non-finite values or a non-unit quaternion.
    """


@dataclass(frozen=True)
class ChainPose:
    """The pose of ``child_frame`` in ``frame_id`` at ``stamp_ns``.

    Attributes
    ----------
    frame_id, child_frame : str
        The base and the end-effector frame.
    stamp_ns : int
        The chain's latest common time, ns (the stamps' time base).
    position : array, shape (3,)
        Metres.
    orientation : array, shape (4,)
        Unit quaternion ``x, y, z, w`` with ``w >= 0``.
    """

    frame_id: str
    child_frame: str
    stamp_ns: int
    position: FloatArray
    orientation: FloatArray


class _Link:
    """One link's transforms: the latest only (static) or a bounded history (dynamic)."""

    def __init__(self, static: bool, max_transforms: int) -> None:
        self.static = static
        self.stamps: deque[int] = deque(maxlen=1 if static else max_transforms)
        self.translations: deque[Vector] = deque(maxlen=self.stamps.maxlen)
        self.rotations: deque[Quaternion] = deque(maxlen=self.stamps.maxlen)

    def add(self, stamp_ns: int, translation: Vector, rotation: Quaternion,
            history_ns: int) -> bool:
        stamps = self.stamps
        if self.static or not stamps or stamp_ns > stamps[-1]:
            stamps.append(stamp_ns)
            self.translations.append(translation)
            self.rotations.append(rotation)
        else:
            if stamp_ns < stamps[-1] - history_ns:
                return False  # older than the history the link keeps
            index = bisect.bisect_left(stamps, stamp_ns)
            if stamps[index] == stamp_ns:
                self.translations[index] = translation
                self.rotations[index] = rotation
                return True
            if len(stamps) == stamps.maxlen:
                if index == 0:
                    return False  # older than every transform of a full history
                for column in (stamps, self.translations, self.rotations):
                    column.popleft()
                index -= 1
            stamps.insert(index, stamp_ns)
            self.translations.insert(index, translation)
            self.rotations.insert(index, rotation)
        oldest_kept = stamps[-1] - history_ns
        while stamps[0] < oldest_kept:
            for column in (stamps, self.translations, self.rotations):
                column.popleft()
        return True

    def around(self, stamp_ns: int) -> tuple[int, int, float]:
        """Return the samples (lower, upper) around a stamp within the history, and the fraction.

        ``lower == upper`` when the stamp is a sample's; else the fraction is the way from
        lower to upper.
        """
        stamps = self.stamps
        upper = bisect.bisect_left(stamps, stamp_ns)
        if stamps[upper] == stamp_ns:
            return upper, upper, 0.0
        # ns differences are exact in float64.
        return upper - 1, upper, (stamp_ns - stamps[upper - 1]) / (stamps[upper]
                                                                   - stamps[upper - 1])


class TfBuffer:
    """Transforms from ``/tf`` and ``/tf_static``; the pose of one frame in another.

    Parameters
    ----------
    history : float
        Seconds of transforms kept per dynamic link, counted from its newest stamp (> 0).
    max_transforms : int
        Most transforms kept per dynamic link (>= 2).

    Raises
    ------
    ValueError
        A bound out of range.
    """

    def __init__(self, *, history: float = DEFAULT_HISTORY,
                 max_transforms: int = DEFAULT_MAX_TRANSFORMS) -> None:
        if not (math.isfinite(history) and history > 0.0):
            raise ValueError(f'history must be a positive number of seconds, got {history!r}')
        if max_transforms < 2:
            raise ValueError(f'max_transforms must be at least 2, got {max_transforms!r}')
        self._history_ns = round(history * 1e9)
        self._max_transforms = int(max_transforms)
        self._links: dict[tuple[str, str], _Link] = {}
        self._parents: dict[str, set[str]] = {}
        self._chains: dict[tuple[str, str], list[ChainStep]] = {}

    @property
    def frames(self) -> frozenset[str]:
        """Every frame named by a link."""
        return frozenset(self._parents).union(*self._parents.values())

    def transforms_held(self, parent: str, child: str) -> int:
        """Return how many transforms the link ``parent -> child`` holds (0: unknown link)."""
        link = self._links.get((parent, child))
        return len(link.stamps) if link else 0

    def add(self, parent: str, child: str, stamp_ns: int, translation: Sequence[float],
            rotation: Sequence[float], *, static: bool) -> bool:
        """Take one transform (``child``'s pose in ``parent``, as TransformStamped holds it).

        Parameters
        ----------
        parent, child : str
            ``header.frame_id`` and ``child_frame_id``.
        stamp_ns : int
            ``header.stamp`` in nanoseconds.
        translation : sequence of float, length 3
            Metres.
        rotation : sequence of float, length 4
            Quaternion ``x, y, z, w``, unit within
            :data:`~stable_vf_ros.core.quaternion.UNIT_TOLERANCE` (normalised here).
        static : bool
            From ``/tf_static``. A link that changes kind starts over as the new kind.

        Returns
        -------
        bool
            False when the transform is older than the link's history (not taken).

        Raises
        ------
        InvalidTransformError
            Empty or equal frame names, non-finite values or a non-unit quaternion.
        """
        name = f'{parent!r}->{child!r}'
        if not parent or not child or parent == child:
            raise InvalidTransformError(f'TF transform {name}: parent and child frame must be '
                                        'two non-empty names')
        if len(translation) != 3 or not all(map(math.isfinite, translation)):
            raise InvalidTransformError(f'TF transform {name}: translation {list(translation)} '
                                        'is not 3 finite values')
        t = (float(translation[0]), float(translation[1]), float(translation[2]))
        unit = quat.normalized_scalar(*rotation) if len(rotation) == 4 else None
        if unit is None:
            raise InvalidTransformError(f'TF transform {name}: rotation {list(rotation)} is not '
                                        'a unit quaternion')
        key = (parent, child)
        link = self._links.get(key)
        if link is None or link.static != static:
            link = self._links[key] = _Link(static, self._max_transforms)
            if parent not in self._parents.setdefault(child, set()):
                self._parents[child].add(parent)
                self._chains.clear()  # the tree changed
        return link.add(int(stamp_ns), t, unit, self._history_ns)

    def chain(self, base_frame: str, ee_frame: str) -> list[ChainStep]:
        """Return the steps from ``base_frame`` to ``ee_frame`` (cached until the tree changes).

        Raises
        ------
        TfChainError
            See :func:`~stable_vf_ros.core.tf_tree.find_chain`.
        """
        key = (base_frame, ee_frame)
        steps = self._chains.get(key)
        if steps is None:
            steps = self._chains[key] = find_chain(self._parents, base_frame, ee_frame)
        return steps

    def lookup(self, base_frame: str, ee_frame: str, *, now_ns: int,
               timeout: float) -> ChainPose:
        """Return the pose of ``ee_frame`` in ``base_frame`` at the chain's latest common time.

        Parameters
        ----------
        base_frame, ee_frame : str
            The frame to express the pose in and the frame whose pose is wanted.
        now_ns : int
            The caller's clock, ns, in the stamps' time base.
        timeout : float
            Largest age of a dynamic link's newest transform, s (``tf_timeout``).

        Returns
        -------
        ChainPose

        Raises
        ------
        TfChainError
            Reason ``unknown_frame`` / ``not_connected`` / ``several_parents`` / ``cycle`` /
            ``same_frame`` (the tree, naming the frame), ``stale`` (naming the link and its
            age) or ``no_common_time`` (a link's history starts after the other links' newest
            transform).
        """
        steps = self.chain(base_frame, ee_frame)
        links = [self._links[(step.parent, step.child)] for step in steps]
        dynamic = [(step, link) for step, link in zip(steps, links, strict=True)
                   if not link.static]
        timeout_ns = timeout * 1e9
        for step, link in dynamic:
            age_ns = now_ns - link.stamps[-1]
            if age_ns > timeout_ns:
                raise TfChainError(STALE, step.name, (
                    f'TF link {step.name} is stale: its newest transform is {age_ns / 1e9:.3f} s '
                    f'old (tf_timeout {timeout:g} s)'))
        if dynamic:
            newest_step, newest_link = min(dynamic, key=lambda item: item[1].stamps[-1])
            common = newest_link.stamps[-1]
            for step, link in dynamic:
                if link.stamps[0] > common:
                    raise TfChainError(NO_COMMON_TIME, step.name, (
                        f'TF link {step.name} holds no transform as old as the newest of '
                        f'{newest_step.name} (its oldest is {(link.stamps[0] - common) / 1e9:.3f}'
                        ' s newer): no common time to compose the chain at'))
        else:
            common = max(link.stamps[-1] for link in links)
        translations: list[Vector] = []
        rotations: list[Quaternion] = []
        # Links not sampled at the common time: (step index, later translation, rotation, f).
        between: list[tuple[int, Vector, Quaternion, float]] = []
        for index, link in enumerate(links):
            lower, upper, fraction = (0, 0, 0.0) if link.static else link.around(common)
            translations.append(link.translations[lower])
            rotations.append(link.rotations[lower])
            if upper != lower:
                between.append((index, link.translations[upper], link.rotations[upper],
                                fraction))
        t = np.array(translations)[:, None, :]
        q = np.array(rotations)[:, None, :]
        if between:  # blended all at once
            rows = [index for index, _, _, _ in between]
            t[rows, 0], q[rows, 0] = blend(
                (t[rows, 0], np.array([later for _, later, _, _ in between])),
                (q[rows, 0], np.array([later for _, _, later, _ in between])),
                np.array([fraction for _, _, _, fraction in between]))
        positions, orientations = compose(t, q, np.array([step.inverted for step in steps]))
        return ChainPose(base_frame, ee_frame, common, positions[0], orientations[0])


__all__ = ['DEFAULT_HISTORY', 'DEFAULT_MAX_TRANSFORMS', 'ChainPose', 'InvalidTransformError',
           'TfBuffer']
