"""TF trees: the chain between two frames and the composition of its links (numpy only).

The one chain implementation of the package: the trainer's reader composes TF chains recorded
in bags with it (:mod:`stable_vf_ros.recordings.tf_chain`), the generator's live TF buffer
(:mod:`stable_vf_ros.runtime.tf_buffer`) composes ``/tf`` and ``/tf_static`` with it.

A link ``parent -> child`` holds the child's pose in the parent frame (as in
geometry_msgs/TransformStamped): ``p_parent = R(q) p_child + t``. The pose of ``target`` in
``source`` is found through the frames' common ancestor in the tree, so chains of any length,
upwards or downwards, work. Between two samples of a link, translations are interpolated
linearly and rotations by slerp; nothing is extrapolated. Quaternions follow
:mod:`stable_vf_ros.core.quaternion` (``x, y, z, w``).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stable_vf_ros.core.quaternion import from_matrix, slerp, to_matrix

FloatArray = NDArray[np.float64]

#: Why a chain cannot be composed (:attr:`TfChainError.reason`).
UNKNOWN_FRAME = 'unknown_frame'
"""A requested frame is in no link (neither parent nor child)."""
NOT_CONNECTED = 'not_connected'
"""Both frames are known but lie in different trees: the chain is broken."""
SEVERAL_PARENTS = 'several_parents'
"""A frame on the path is the child of two links (TF is a tree: one parent per frame)."""
CYCLE = 'cycle'
"""Walking up from a frame comes back to it."""
SAME_FRAME = 'same_frame'
"""Source and target are one frame."""
STALE = 'stale'
"""A dynamic link's newest transform is older than the allowed age (live buffer)."""
NO_COMMON_TIME = 'no_common_time'
"""The links' histories do not overlap, or every link is static where motion is needed."""
REASONS = (UNKNOWN_FRAME, NOT_CONNECTED, SEVERAL_PARENTS, CYCLE, SAME_FRAME, STALE,
           NO_COMMON_TIME)


class TfChainError(ValueError):
    """The requested chain cannot be composed; the message names the frame or link.

    Parameters
    ----------
    reason : str
        One of :data:`REASONS`.
    frame : str
        The frame (or link ``'parent->child'``) the problem is about.
    message : str
        The full explanation.
    """

    def __init__(self, reason: str, frame: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason
        self.frame = frame


@dataclass(frozen=True)
class ChainStep:
    """One link of a chain and whether it is walked child-to-parent (inverted)."""

    parent: str
    child: str
    inverted: bool

    @property
    def name(self) -> str:
        """Return ``'parent->child'`` (the link's name, whichever way it is walked)."""
        return f'{self.parent}->{self.child}'


def chain_name(steps: Sequence[ChainStep]) -> str:
    """Return the chain as a product, e.g. ``'inv(a->b) * a->c'``."""
    return ' * '.join(f'inv({step.name})' if step.inverted else step.name for step in steps)


def _describe_frames(frames: Collection[str]) -> str:
    names = sorted(frames)
    shown = ', '.join(repr(name) for name in names[:20])
    return shown + (f' and {len(names) - 20} more' if len(names) > 20 else '') or 'none'


def find_chain(parents: Mapping[str, Collection[str]], source: str,
               target: str) -> list[ChainStep]:
    """Return the steps from ``source`` to ``target`` through their common ancestor.

    Parameters
    ----------
    parents : mapping
        Child frame -> the parent frames of the links that have it as child (more than one is
        an error once the frame lies on the path).
    source, target : str
        The frame to express the pose in and the frame whose pose is wanted.

    Returns
    -------
    list of ChainStep
        In multiplication order: ``T_source_target = step_1 * step_2 * ...``.

    Raises
    ------
    TfChainError
        Same frame, an unknown frame, frames not connected, several parents or a cycle on the
        path (:attr:`TfChainError.reason` says which; the message names the frame).
    """
    if source == target:
        raise TfChainError(SAME_FRAME, source,
                           f'tf_parent and tf_child are the same frame {source!r}')
    known = set(parents).union(*parents.values())
    for frame in (source, target):
        if frame not in known:
            raise TfChainError(UNKNOWN_FRAME, frame,
                               f'frame {frame!r} is not in TF (frames: {_describe_frames(known)})')

    def ancestry(frame: str) -> list[ChainStep]:
        path: list[ChainStep] = []
        seen = {frame}
        while frame in parents:
            candidates = parents[frame]
            if len(candidates) > 1:
                raise TfChainError(SEVERAL_PARENTS, frame,
                                   f'frame {frame!r} has several parents in TF: '
                                   f'{sorted(candidates)}')
            parent = next(iter(candidates))
            if parent in seen:
                raise TfChainError(CYCLE, parent, f'TF has a cycle through frame {parent!r}')
            seen.add(parent)
            path.append(ChainStep(parent, frame, False))
            frame = parent
        return path

    up_source = ancestry(source)
    up_target = ancestry(target)
    frames_above_source = [source, *[step.parent for step in up_source]]
    frames_above_target = [target, *[step.parent for step in up_target]]
    common = next((f for f in frames_above_target if f in frames_above_source), None)
    if common is None:
        raise TfChainError(
            NOT_CONNECTED, target,
            f'frames {source!r} and {target!r} are not connected in TF (roots '
            f'{frames_above_source[-1]!r} and {frames_above_target[-1]!r})')
    # T_source_target = inv(T_common_source) * T_common_target
    source_steps = up_source[:frames_above_source.index(common)]
    target_steps = up_target[:frames_above_target.index(common)]
    return ([ChainStep(step.parent, step.child, True) for step in source_steps]
            + list(reversed(target_steps)))


def blend(translations: tuple[np.ndarray, np.ndarray], rotations: tuple[np.ndarray, np.ndarray],
          fraction: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Return transforms between pairs of samples: translation linear, rotation by slerp.

    Parameters
    ----------
    translations : pair of arrays, shape (m, 3)
        The earlier and the later sample of each pair.
    rotations : pair of arrays, shape (m, 4)
        Unit quaternions ``x, y, z, w``, likewise.
    fraction : array, shape (m,)
        0 gives the earlier sample, 1 the later.

    Returns
    -------
    translations : array, shape (m, 3)
    rotations : array, shape (m, 4)
    """
    translation = (translations[0] * (1.0 - fraction)[:, None]
                   + translations[1] * fraction[:, None])
    return translation, slerp(rotations[0], rotations[1], fraction)


def interpolate(stamps: np.ndarray, translations: np.ndarray, rotations: np.ndarray,
                times: np.ndarray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Return one link's transforms at ``times`` (:func:`blend`), never extrapolated.

    Parameters
    ----------
    stamps : array, shape (n,)
        The link's sample times, strictly increasing (any unit, the same as ``times``).
    translations : array, shape (n, 3)
    rotations : array, shape (n, 4)
        Unit quaternions ``x, y, z, w``.
    times : array, shape (m,)
        Where the link is wanted.

    Returns
    -------
    translations : array, shape (m, 3)
    rotations : array, shape (m, 4)
    valid : array of bool, shape (m,)
        Whether each time lies within ``[stamps[0], stamps[-1]]``; outside, the nearest end
        sample is returned and must not be used.
    """
    m = len(times)
    valid = (times >= stamps[0]) & (times <= stamps[-1])
    if len(stamps) == 1:
        return np.tile(translations[0], (m, 1)), np.tile(rotations[0], (m, 1)), valid
    upper = np.clip(np.searchsorted(stamps, times, side='right'), 1, len(stamps) - 1)
    lower = upper - 1
    fraction = np.clip((times - stamps[lower]) / (stamps[upper] - stamps[lower]), 0.0, 1.0)
    translation, rotation = blend((translations[lower], translations[upper]),
                                  (rotations[lower], rotations[upper]), fraction)
    return translation, rotation, valid


COMPOSE_CHUNK = 4096
"""Times composed at once: bounds the temporaries of long recordings (k x 4096 matrices)."""


def compose(translations: np.ndarray, rotations: np.ndarray, inverted: np.ndarray
            ) -> tuple[FloatArray, FloatArray]:
    """Multiply the links of a chain, time by time.

    All links are turned into rotation matrices at once and multiplied in chain order, so a
    single time (the live TF buffer) costs a few array operations, not a few per link.

    Parameters
    ----------
    translations : array, shape (k, m, 3)
        Per step of :func:`find_chain`, in its order: the link's translation at the m times.
    rotations : array, shape (k, m, 4)
        Likewise, unit quaternions ``x, y, z, w``.
    inverted : array of bool, shape (k,)
        Whether each step is walked child-to-parent.

    Returns
    -------
    positions : array, shape (m, 3)
    orientations : array, shape (m, 4)
        The target's pose in the source frame at each time (canonical quaternions).
    """
    t_all = np.asarray(translations, dtype=float)
    q_all = np.asarray(rotations, dtype=float)
    flip = np.asarray(inverted, dtype=bool)
    m = t_all.shape[1]
    positions = np.empty((m, 3))
    orientations = np.empty((m, 4))
    for start in range(0, m, COMPOSE_CHUNK):
        span = slice(start, start + COMPOSE_CHUNK)
        rotation = to_matrix(q_all[:, span])  # (k, c, 3, 3)
        t = t_all[:, span]
        if flip.any():
            # inv(R, t) = (R^T, -R^T t)
            back = np.swapaxes(rotation[flip], -1, -2)
            rotation[flip] = back
            t = t.copy()
            t[flip] = -(back @ t[flip][..., None])[..., 0]
        # Homogeneous 4x4 transforms: one matrix product per link.
        link = np.zeros((*rotation.shape[:2], 4, 4))
        link[..., :3, :3] = rotation
        link[..., :3, 3] = t
        link[..., 3, 3] = 1.0
        product = link[0]
        for step in range(1, len(link)):
            product = product @ link[step]
        positions[span] = product[:, :3, 3]
        orientations[span] = from_matrix(product[:, :3, :3])
    return positions, orientations


__all__ = ['COMPOSE_CHUNK', 'CYCLE', 'NOT_CONNECTED', 'NO_COMMON_TIME', 'REASONS', 'SAME_FRAME',
           'SEVERAL_PARENTS', 'STALE', 'UNKNOWN_FRAME', 'ChainStep', 'TfChainError', 'blend',
           'chain_name', 'compose', 'find_chain', 'interpolate']
