"""Compose recorded TF links into the pose of one frame in another over time.

The chain search and the composition are :mod:`stable_vf_ros.core.tf_tree`'s (the one chain
implementation, shared with the generator's live TF buffer); this module adds the timing rule
of a recording (documented for users):

* Static links (``/tf_static``) hold their latest value at every time.
* The **driving link** is the dynamic link of the chain with the most samples (ties: the one
  nearest the target frame); the track's stamps are its stamps.
* Every other dynamic link is interpolated at those stamps: translation linearly, rotation by
  slerp between its two neighbouring samples. Stamps outside such a link's recorded time span
  are dropped (counted in a note), never extrapolated.

No rclpy here: numpy only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stable_vf_ros.core.tf_tree import (
    NO_COMMON_TIME,
    ChainStep,
    TfChainError,
    chain_name,
    compose,
    find_chain,
    interpolate,
)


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
class ComposedTrack:
    """The composed pose: ``stamps`` (n,), ``positions`` (n, 3), ``orientations`` (n, 4)."""

    stamps: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    notes: tuple[str, ...]


def _evaluate(link: LinkSamples, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return translations (m, 3), rotations (m, 4), validity mask (m,) of ``link`` at times."""
    if link.static:
        m = len(times)
        return (np.tile(link.translations[-1], (m, 1)), np.tile(link.rotations[-1], (m, 1)),
                np.ones(m, dtype=bool))
    return interpolate(link.stamps, link.translations, link.rotations, times)


def compose_recorded(steps: Sequence[ChainStep],
                     links: Mapping[tuple[str, str], LinkSamples]) -> ComposedTrack:
    """Compose ``steps`` (from :func:`~stable_vf_ros.core.tf_tree.find_chain`) over time.

    Parameters
    ----------
    steps : sequence of ChainStep
        The chain.
    links : mapping
        ``(parent, child)`` -> the link's samples, for every step.

    Returns
    -------
    ComposedTrack
        By the module's timing rule, with notes saying which link drove and what was dropped.

    Raises
    ------
    TfChainError
        Every link of the chain is static (``no_common_time``: no motion recorded).
    """
    names = chain_name(steps)
    chain = [links[(step.parent, step.child)] for step in steps]
    dynamic = [(index, link) for index, link in enumerate(chain) if not link.static]
    if not dynamic:
        raise TfChainError(NO_COMMON_TIME, names,
                           f'every link of the chain {names} is static: no motion recorded')
    # Most samples wins; on ties the later step (nearer the target) wins.
    driving = max(dynamic, key=lambda item: (len(item[1].stamps), item[0]))[1]
    times = driving.stamps
    valid = np.ones(len(times), dtype=bool)
    translations, rotations = [], []
    for link in chain:
        translation, rotation, ok = _evaluate(link, times)
        valid &= ok
        translations.append(translation)
        rotations.append(rotation)
    positions, orientations = compose(np.stack(translations), np.stack(rotations),
                                      np.array([step.inverted for step in steps]))
    notes = [f'TF chain {names}: stamps from {driving.name} ({len(times)} transforms)']
    others = [link.name for _, link in dynamic if link is not driving]
    if others:
        notes.append(f'interpolated (linear / slerp) at those stamps: {", ".join(others)}')
    dropped = int(np.count_nonzero(~valid))
    if dropped:
        notes.append(f'dropped {dropped} stamps outside the recorded span of the other links')
    return ComposedTrack(times[valid], positions[valid], orientations[valid], tuple(notes))


__all__ = ['ChainStep', 'ComposedTrack', 'LinkSamples', 'TfChainError', 'compose_recorded',
           'find_chain']
