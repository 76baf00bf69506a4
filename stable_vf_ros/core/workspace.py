"""The workspace Omega: an axis-aligned hypercube with outward face normals."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

DEFAULT_MARGIN = 0.1
"""Relative margin added around the data bounding box (fraction of its largest extent)."""


@dataclass(frozen=True, eq=False)
class Workspace:
    """Axis-aligned box ``low <= x <= high`` in which stability is enforced.

    Parameters
    ----------
    low : array_like, shape (n_dims,)
        Lower corner.
    high : array_like, shape (n_dims,)
        Upper corner; every component strictly greater than ``low``.

    Raises
    ------
    ValueError
        If the corners are not finite 1-D arrays of one length with ``low < high``.
    """

    low: NDArray[np.float64]
    high: NDArray[np.float64]
    _bounds: tuple[tuple[float, float], ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        low = np.array(self.low, dtype=float).reshape(-1) if np.ndim(self.low) <= 1 else None
        high = np.array(self.high, dtype=float).reshape(-1) if np.ndim(self.high) <= 1 else None
        if low is None or high is None or low.shape != high.shape or low.size == 0:
            raise ValueError(
                f'workspace low/high must be 1-D arrays of one length, got shapes '
                f'{np.shape(self.low)} and {np.shape(self.high)}')
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(f'workspace bounds must be finite, got low={low} high={high}')
        if np.any(high <= low):
            raise ValueError(f'workspace needs low < high in every dimension, got '
                             f'low={low.tolist()} high={high.tolist()}')
        low.setflags(write=False)
        high.setflags(write=False)
        object.__setattr__(self, 'low', low)
        object.__setattr__(self, 'high', high)
        # Plain floats for the per-pose check of the generator (numpy scalars cost more).
        object.__setattr__(self, '_bounds', tuple(zip(low.tolist(), high.tolist(), strict=True)))

    @classmethod
    def around(cls, x: ArrayLike, goal: ArrayLike, margin: float = DEFAULT_MARGIN) -> Workspace:
        """Return the bounding box of the data and the goal, grown by a relative margin.

        Every side is padded by ``margin`` times the largest extent of the box, so a flat
        dimension (e.g. planar data in 3-D) still gets a non-degenerate, scale-invariant width.

        Parameters
        ----------
        x : array_like, shape (n_samples, n_dims)
            Data positions.
        goal : array_like, shape (n_dims,)
            Attractor; always inside the result.
        margin : float
            Relative padding, > 0.

        Returns
        -------
        Workspace
        """
        points = np.asarray(x, dtype=float)
        target = np.asarray(goal, dtype=float).reshape(1, -1)
        if points.ndim != 2 or points.shape[1] != target.shape[1]:
            raise ValueError(f'x must have shape (n_samples, {target.shape[1]}), '
                             f'got {points.shape}')
        if not margin > 0:
            raise ValueError(f'workspace margin must be > 0, got {margin}')
        both = np.vstack([points, target])
        low, high = both.min(axis=0), both.max(axis=0)
        extent = float(np.max(high - low))
        if not extent > 0:
            raise ValueError('data and goal are a single point: cannot size a workspace')
        pad = margin * extent
        return cls(low - pad, high + pad)

    @property
    def n_dims(self) -> int:
        """Number of dimensions d."""
        return int(self.low.size)

    @property
    def extent(self) -> NDArray[np.float64]:
        """Side lengths, shape (n_dims,)."""
        return self.high - self.low

    @property
    def center(self) -> NDArray[np.float64]:
        """Centre of the box, shape (n_dims,)."""
        return 0.5 * (self.low + self.high)

    @property
    def diagonal(self) -> float:
        """Length of the main diagonal."""
        return float(np.linalg.norm(self.extent))

    def contains(self, x: ArrayLike, tolerance: float = 0.0) -> NDArray[np.bool_] | bool:
        """Tell whether points lie in the box (grown by ``tolerance`` on each side).

        Parameters
        ----------
        x : array_like, shape (n, n_dims) or (n_dims,)
            Points.
        tolerance : float
            Absolute slack in the box's units.

        Returns
        -------
        ndarray of bool, shape (n,), or bool for a single point
        """
        points = np.asarray(x, dtype=float)
        inside = np.all((points >= self.low - tolerance) & (points <= self.high + tolerance),
                        axis=-1)
        return bool(inside) if points.ndim == 1 else inside

    def contains_values(self, values: Iterable[float]) -> bool:
        """:meth:`contains` for one point given as plain floats, without numpy (hot paths).

        Parameters
        ----------
        values : iterable of float
            The point's coordinates, ``n_dims`` of them.
        """
        for value, (low, high) in zip(values, self._bounds, strict=True):
            if not low <= value <= high:
                return False
        return True

    def translated(self, offset: ArrayLike) -> Workspace:
        """Return the box moved by ``offset``, shape (n_dims,) (e.g. with a moved goal)."""
        shift = np.asarray(offset, dtype=float)
        return Workspace(self.low + shift, self.high + shift)

    def require_inside(self, point: ArrayLike, what: str = 'goal') -> None:
        """Raise ValueError naming ``what`` unless ``point`` is strictly inside the box.

        The goal must not lie on the border: there v(x*) = 0 contradicts n . v < 0.
        """
        p = np.asarray(point, dtype=float)
        if p.shape != self.low.shape:
            raise ValueError(f'{what} has shape {p.shape}, the workspace is {self.n_dims}-D')
        if not (np.all(p > self.low) and np.all(p < self.high)):
            raise ValueError(f'{what} {p.tolist()} is not strictly inside the workspace '
                             f'[{self.low.tolist()}, {self.high.tolist()}]')

    def sample_interior(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """Draw points uniformly in the box.

        Returns
        -------
        ndarray, shape (n, n_dims)
        """
        return self.low + rng.random((n, self.n_dims)) * self.extent

    def face_areas(self) -> NDArray[np.float64]:
        """Areas of the 2 d faces, ordered (dim 0 low, dim 0 high, dim 1 low, ...)."""
        extent = self.extent
        per_dim = np.array([np.prod(np.delete(extent, i)) for i in range(self.n_dims)])
        return np.repeat(per_dim, 2)

    def sample_border(self, rng: np.random.Generator,
                      n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Draw points uniformly over the surface of the box, with their outward normals.

        Returns
        -------
        points : ndarray, shape (n, n_dims)
        outward_normals : ndarray, shape (n, n_dims)
            Unit vectors +-e_i of the face each point lies on.
        """
        areas = self.face_areas()
        faces = rng.choice(areas.size, size=n, p=areas / areas.sum())
        dims, upper = faces // 2, faces % 2 == 1
        points = self.sample_interior(rng, n)
        rows = np.arange(n)
        points[rows, dims] = np.where(upper, self.high[dims], self.low[dims])
        normals = np.zeros((n, self.n_dims))
        normals[rows, dims] = np.where(upper, 1.0, -1.0)
        return points, normals

    def to_dict(self) -> dict[str, list[float]]:
        """Return ``{'low': [...], 'high': [...]}`` with plain floats."""
        return {'low': self.low.tolist(), 'high': self.high.tolist()}
