"""Compose TF links into the pose of one frame in another over time.

A link ``parent -> child`` holds the child's pose in the parent frame (as in
geometry_msgs/TransformStamped): ``p_parent = R(q) p_child + t``. The pose of ``target`` in
``source`` is found through the frames' common ancestor in the tree, so chains of any length,
upwards or downwards, work.

Timing rule (documented for users):

* Static links (``/tf_static``) hold their latest value at every time.
* The **driving link** is the dynamic link of the chain with the most samples (ties: the one
  nearest the target frame); the track's stamps are its stamps.
* Every other dynamic link is interpolated at those stamps: translation linearly, rotation by
  slerp between its two neighbouring samples. Stamps outside such a link's recorded time span
  are dropped (counted in a note), never extrapolated.

No rclpy here: numpy only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from stable_vf_ros.core.quaternion import conjugate, multiply, normalized, rotate, slerp


class TfChainError(ValueError):
    """The requested frames are not connected, or the tree is ambiguous."""


@dataclass(frozen=True)
class LinkSamples:
    """One TF link over time.

    Attributes
    ----------
    parent, child : str
        Frame names.
    static : bool
        From ``/tf_static``: constant, the last sample is used.
    stamps : array, shape (n,)
        Seconds, strictly increasing.
    translations : array, shape (n, 3)
    rotations : array, shape (n, 4)
        Unit quaternions x, y, z, w.
    """

    parent: str
    child: str
    static: bool
    stamps: np.ndarray
    translations: np.ndarray
    rotations: np.ndarray

    @property
    def name(self) -> str:
        """Return ``'parent->child'``."""
        return f'{self.parent}->{self.child}'


@dataclass(frozen=True)
class ChainStep:
    """A link of the chain and whether it is walked child-to-parent (inverted)."""

    link: LinkSamples
    inverted: bool


@dataclass(frozen=True)
class ComposedTrack:
    """The composed pose: ``stamps`` (n,), ``positions`` (n, 3), ``orientations`` (n, 4)."""

    stamps: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    notes: tuple[str, ...]


def find_chain(links: Mapping[str, list[LinkSamples]], source: str,
               target: str) -> list[ChainStep]:
    """Return the steps from ``source`` to ``target`` through their common ancestor.

    Parameters
    ----------
    links : mapping
        Child frame -> the links that have it as child (more than one parent is an error once
        the frame lies on the path).
    source, target : str
        The frame to express the pose in and the frame whose pose is wanted.

    Returns
    -------
    list of ChainStep
        In multiplication order: ``T_source_target = step_1 * step_2 * ...``.
    """
    if source == target:
        raise TfChainError(f'tf_parent and tf_child are the same frame {source!r}')

    def ancestry(frame: str) -> list[LinkSamples]:
        path: list[LinkSamples] = []
        seen = {frame}
        while frame in links:
            candidates = links[frame]
            if len({link.parent for link in candidates}) > 1:
                parents = sorted({link.parent for link in candidates})
                raise TfChainError(f'frame {frame!r} has several parents in TF: {parents}')
            link = candidates[0]
            if link.parent in seen:
                raise TfChainError(f'TF has a cycle through frame {link.parent!r}')
            seen.add(link.parent)
            path.append(link)
            frame = link.parent
        return path

    up_source = ancestry(source)
    up_target = ancestry(target)
    frames_above_source = [source, *[link.parent for link in up_source]]
    frames_above_target = [target, *[link.parent for link in up_target]]
    common = next((f for f in frames_above_target if f in frames_above_source), None)
    if common is None:
        raise TfChainError(
            f'frames {source!r} and {target!r} are not connected in TF (roots '
            f'{frames_above_source[-1]!r} and {frames_above_target[-1]!r})')
    # T_source_target = inv(T_common_source) * T_common_target
    source_steps = up_source[:frames_above_source.index(common)]
    target_steps = up_target[:frames_above_target.index(common)]
    return ([ChainStep(link, True) for link in source_steps]
            + [ChainStep(link, False) for link in reversed(target_steps)])


def _evaluate(link: LinkSamples, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return translations (m, 3), rotations (m, 4), validity mask (m,) of ``link`` at times."""
    m = len(times)
    if link.static:
        return (np.tile(link.translations[-1], (m, 1)), np.tile(link.rotations[-1], (m, 1)),
                np.ones(m, dtype=bool))
    stamps = link.stamps
    valid = (times >= stamps[0]) & (times <= stamps[-1])
    if len(stamps) == 1:
        return (np.tile(link.translations[0], (m, 1)), np.tile(link.rotations[0], (m, 1)), valid)
    upper = np.clip(np.searchsorted(stamps, times, side='right'), 1, len(stamps) - 1)
    lower = upper - 1
    fraction = np.clip((times - stamps[lower]) / (stamps[upper] - stamps[lower]), 0.0, 1.0)
    translations = (link.translations[lower] * (1.0 - fraction)[:, None]
                    + link.translations[upper] * fraction[:, None])
    rotations = slerp(link.rotations[lower], link.rotations[upper], fraction)
    return translations, rotations, valid


def compose(steps: list[ChainStep]) -> ComposedTrack:
    """Compose ``steps`` (from :func:`find_chain`) over time by the module's timing rule."""
    dynamic = [(index, step) for index, step in enumerate(steps) if not step.link.static]
    names = ' * '.join(f'inv({s.link.name})' if s.inverted else s.link.name for s in steps)
    if not dynamic:
        raise TfChainError(f'every link of the chain {names} is static: no motion recorded')
    # Most samples wins; on ties the later step (nearer the target) wins.
    driving = max(dynamic, key=lambda item: (len(item[1].link.stamps), item[0]))[1].link
    times = driving.stamps
    translation = np.zeros((len(times), 3))
    rotation = np.tile([0.0, 0.0, 0.0, 1.0], (len(times), 1))
    valid = np.ones(len(times), dtype=bool)
    for step in steps:
        t_link, q_link, ok = _evaluate(step.link, times)
        valid &= ok
        if step.inverted:
            q_link = conjugate(q_link)
            t_link = -rotate(q_link, t_link)
        # (R, t) * (R_link, t_link) = (R R_link, t + R t_link)
        translation = translation + rotate(rotation, t_link)
        rotation = normalized(multiply(rotation, q_link))
    notes = [f'TF chain {names}: stamps from {driving.name} ({len(times)} transforms)']
    others = [s.link.name for _, s in dynamic if s.link is not driving]
    if others:
        notes.append(f'interpolated (linear / slerp) at those stamps: {", ".join(others)}')
    dropped = int(np.count_nonzero(~valid))
    if dropped:
        notes.append(f'dropped {dropped} stamps outside the recorded span of the other links')
    return ComposedTrack(times[valid], translation[valid], rotation[valid], tuple(notes))
