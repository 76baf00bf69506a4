"""Regression samples in a tube around the demonstrations (numpy only).

The read-out fits the field at the demonstrated points only; between two close branches of a
demonstration (the S of Snake, the loops of the spirals) the network extrapolates, and a start
a little off the demonstrations can slip onto the wrong branch. Tube samples say what a user
expects there: follow the nearest demonstrated point's velocity and drift back towards it.
At a point q, offset from a demonstrated point perpendicular to its velocity by at most
``radius l`` (l: half the largest side of Omega), the target is

    v(q) = v_p + pull |v_p| (p - q) / (radius l),   p = the demonstrated point nearest to q,

so the return speed at the full offset is ``pull`` times the speed there. They are extra rows
of the regression only (weighted less than the demonstrations); the Lyapunov candidate, the
constraints and the certificate are unchanged, so a model with them is proven the same way.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stable_vf_ros.core.workspace import Workspace

MOVING_FRACTION = 1e-3
"""Demonstrated points slower than this fraction of the top speed get no tube samples."""


def pairwise_distances(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Euclidean distances between the rows of a (n, d) and b (m, d), shape (n, m).

    Accumulated per axis, so the memory is one (n, m) array, never (n, m, d).
    """
    squared = np.zeros((a.shape[0], b.shape[0]))
    for k in range(a.shape[1]):
        squared += (a[:, k, None] - b[None, :, k]) ** 2
    return np.sqrt(squared)


NEAREST_CHUNK_ENTRIES = 4_000_000
"""Distances held at once by :func:`nearest_points` (32 MB): recordings can be long."""


def nearest_points(a: NDArray[np.float64], b: NDArray[np.float64]
                   ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Index in b of the point nearest to each row of a (the first on ties) and its distance.

    Parameters
    ----------
    a : ndarray, shape (n, d)
    b : ndarray, shape (m, d), m >= 1

    Returns
    -------
    index : ndarray of int, shape (n,)
    distance : ndarray, shape (n,)
    """
    chunk = max(1, NEAREST_CHUNK_ENTRIES // max(b.shape[0], 1))
    index = np.empty(a.shape[0], dtype=np.int64)
    distance = np.empty(a.shape[0])
    for begin in range(0, a.shape[0], chunk):
        block = pairwise_distances(a[begin:begin + chunk], b)
        index[begin:begin + chunk] = np.argmin(block, axis=1)
        distance[begin:begin + chunk] = block[np.arange(block.shape[0]),
                                              index[begin:begin + chunk]]
    return index, distance


def tube_samples(positions: NDArray[np.float64], velocities: NDArray[np.float64],
                 workspace: Workspace, n_samples: int,
                 radius: float, pull: float, rng: np.random.Generator
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Draw tube samples and their target velocities (see the module docstring).

    Parameters
    ----------
    positions, velocities : ndarray, shape (n, d)
        The demonstrations.
    workspace : Workspace
        Samples outside Omega are dropped (so fewer than ``n_samples`` may return; the
        report's ``n_tube_samples`` is the number kept). In 1-D there is no direction across
        a demonstration, and none return.
    n_samples : int
        Samples drawn, each around a uniformly chosen moving demonstrated point.
    radius, pull : float
        Largest offset (fraction of l) and return speed at that offset (fraction of |v_p|).
    rng : numpy.random.Generator

    Returns
    -------
    points, targets : ndarray, shape (m, d), m <= n_samples
    """
    scale = 0.5 * float(np.max(workspace.extent))
    speed = np.linalg.norm(velocities, axis=1)
    moving = np.flatnonzero(speed > MOVING_FRACTION * max(float(speed.max(initial=0.0)), 1e-300))
    n_dims = positions.shape[1]
    if moving.size == 0 or n_samples <= 0 or n_dims < 2:  # 1-D: no direction across
        return np.zeros((0, n_dims)), np.zeros((0, n_dims))
    anchor = moving[rng.integers(0, moving.size, n_samples)]
    direction = velocities[anchor] / speed[anchor, None]
    offset = rng.normal(size=(n_samples, n_dims))
    offset -= np.sum(offset * direction, axis=1, keepdims=True) * direction
    offset /= np.maximum(np.linalg.norm(offset, axis=1, keepdims=True), 1e-300)
    offset *= radius * scale * rng.random((n_samples, 1))
    points = positions[anchor] + offset
    points = points[np.asarray(workspace.contains(points), dtype=bool)]
    nearest, _ = nearest_points(points, positions)
    targets = (velocities[nearest] + pull * speed[nearest, None]
               * (positions[nearest] - points) / (radius * scale))
    return points, targets
