"""Adaptive box cover: bound every cell, bisect the undecided ones, keep counterexamples."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

CellBound = Callable[[NDArray[np.float64], NDArray[np.float64], float],
                     tuple[NDArray[np.float64], NDArray[np.float64]] | None]
"""``bound(centres, half_widths, deadline) -> (upper, centre_value)`` over boxes, each shape
(n_boxes,), or None once the deadline passed (e.g. :func:`~.bounds.chunked_bounds` bound to a
network and coefficients)."""

MAX_LISTED_CELLS = 10


@dataclass
class CoverResult:
    """Outcome of covering one region (interior or one face) by adaptively refined boxes."""

    checked: int = 0
    failed_centres: list[NDArray[np.float64]] = field(default_factory=list)
    failed_half_widths: list[NDArray[np.float64]] = field(default_factory=list)
    failed_bounds: list[NDArray[np.float64]] = field(default_factory=list)
    failed_values: list[NDArray[np.float64]] = field(default_factory=list)
    counterexamples: int = 0
    worst_accepted: float = -math.inf
    unresolved: int = 0
    timed_out: bool = False
    stopped_early: bool = False

    @property
    def n_failed(self) -> int:
        """Cells refuted or undecided at the smallest cell size."""
        return int(sum(len(c) for c in self.failed_centres))

    def record_failures(self, centres: NDArray[np.float64], half_widths: NDArray[np.float64],
                        upper: NDArray[np.float64], values: NDArray[np.float64]) -> None:
        """Keep failing cells: their boxes, bounds and centre values."""
        if len(centres):
            self.failed_centres.append(centres)
            self.failed_half_widths.append(half_widths)
            self.failed_bounds.append(upper)
            self.failed_values.append(values)

    def listed_cells(self, face: str | None = None,
                     normal: NDArray[np.float64] | None = None) -> list[dict[str, Any]]:
        """Return the few most violating failed cells (largest value at the centre first)."""
        if not self.failed_centres:
            return []
        centres = np.concatenate(self.failed_centres)
        half_widths = np.concatenate(self.failed_half_widths)
        bounds = np.concatenate(self.failed_bounds)
        values = np.concatenate(self.failed_values)
        order = np.argsort(-values)[:MAX_LISTED_CELLS]
        cells = []
        for i in order:
            cell: dict[str, Any] = {
                'low': [float(v) for v in centres[i] - half_widths[i]],
                'high': [float(v) for v in centres[i] + half_widths[i]],
                'upper_bound': float(bounds[i]), 'centre_value': float(values[i])}
            if face is not None:
                cell['face'] = face
            if normal is not None:
                cell['normal'] = [float(v) for v in normal]
            cells.append(cell)
        return cells


def split_cells(centres: NDArray[np.float64], half_widths: NDArray[np.float64],
           free: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Bisect boxes along every free dimension at least half as wide as the widest one.

    All coordinates share one unit, so comparing widths directly keeps cells near-cubic.

    Parameters
    ----------
    centres, half_widths : ndarray, shape (n_boxes, n_dims)
    free : ndarray, shape (n_dims,)
        1 for a free coordinate, 0 for a face's fixed one.

    Returns
    -------
    centres, half_widths : ndarray, shape (n_children, n_dims)
    """
    scaled = half_widths * free
    along = (scaled >= 0.5 * scaled.max(axis=1, keepdims=True)) & (scaled > 0)
    for k in range(centres.shape[1]):
        mask = along[:, k]
        if not np.any(mask):
            continue
        keep_c, keep_h, keep_a = centres[~mask], half_widths[~mask], along[~mask]
        split_h = half_widths[mask].copy()
        split_h[:, k] *= 0.5
        lower_c, upper_c = centres[mask].copy(), centres[mask].copy()
        lower_c[:, k] -= split_h[:, k]
        upper_c[:, k] += split_h[:, k]
        centres = np.concatenate([keep_c, lower_c, upper_c])
        half_widths = np.concatenate([keep_h, split_h, split_h])
        along = np.concatenate([keep_a, along[mask], along[mask]])
    return centres, half_widths


@dataclass
class CellBudget:
    """Cells the whole proof may still bound, shared by the faces and the interior.

    Counting cells instead of seconds makes the verdict independent of the machine and of
    its load: the same field, options and budget always give the same certificate.
    """

    remaining: int
    exhausted: bool = False

    def take(self, n_cells: int) -> bool:
        """Spend ``n_cells`` if that many are left; else mark the budget exhausted."""
        if n_cells > self.remaining:
            self.exhausted = True
            return False
        self.remaining -= n_cells
        return True


@dataclass(frozen=True)
class CoverSettings:
    """How a region is covered: refinement floor, budget and acceptance rule."""

    min_half_width: float
    deadline: float
    max_cells: int
    strict: bool  # dL/dt < 0 (interior) or n . v <= 0 (faces)
    budget: CellBudget | None = None


def cover(bound: CellBound, centres: NDArray[np.float64],
           half_widths: NDArray[np.float64], free: NDArray[np.float64],
           settings: CoverSettings, *, skip_centre: NDArray[np.float64] | None = None,
           skip_radius: float = 0.0) -> CoverResult:
    """Decide every box: accept (bound below 0), refute (centre value violates) or bisect.

    ``bound`` gives a sound upper bound of the function over each box and its centre value.

    Boxes entirely inside ``B(skip_centre, skip_radius)`` are dropped. Boxes that reach the
    minimum half-width undecided count as failed. After a round that found a counterexample
    the remaining undecided boxes are reported as unresolved instead of refined further:
    the region already cannot be certified.
    """
    result = CoverResult()
    while len(centres):
        if skip_centre is not None and skip_radius > 0:
            farthest = np.linalg.norm(np.abs(centres - skip_centre) + half_widths, axis=1)
            outside = farthest > skip_radius
            centres, half_widths = centres[outside], half_widths[outside]
            if not len(centres):
                break
        if (result.checked + len(centres) > settings.max_cells
                or (settings.budget is not None and not settings.budget.take(len(centres)))):
            result.unresolved += len(centres)
            result.stopped_early = True
            break
        evaluated = bound(centres, half_widths, settings.deadline)
        if evaluated is None:
            result.unresolved += len(centres)
            result.timed_out = True
            break
        upper, values = evaluated
        result.checked += len(centres)
        accepted = upper < 0.0 if settings.strict else upper <= 0.0
        if np.any(accepted):
            result.worst_accepted = max(result.worst_accepted, float(upper[accepted].max()))
        violated = ~accepted & (values >= 0.0 if settings.strict else values > 0.0)
        if skip_centre is not None:
            # inside the ball dL/dt >= 0 only happens within rho_- of x*: no counterexample
            violated &= np.linalg.norm(centres - skip_centre, axis=1) > skip_radius
        at_floor = np.all((half_widths * free) <= settings.min_half_width, axis=1)
        failed = violated | (~accepted & at_floor)
        result.counterexamples += int(np.count_nonzero(violated))
        result.record_failures(centres[failed], half_widths[failed], upper[failed],
                               values[failed])
        refine = ~accepted & ~failed
        if result.counterexamples and np.any(refine):
            result.unresolved += int(np.count_nonzero(refine))
            result.stopped_early = True
            break
        centres, half_widths = split_cells(centres[refine], half_widths[refine], free)
    return result


def grid(low: NDArray[np.float64], high: NDArray[np.float64], free: NDArray[np.float64],
          n_cells: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Near-cubic cells covering the box [low, high] (fixed coordinates where free == 0).

    Returns
    -------
    centres, half_widths : ndarray, shape (n_boxes, n_dims)
    """
    extent = high - low
    n_free = int(np.count_nonzero(free))
    if n_free == 0:
        return low[None, :].copy(), np.zeros((1, low.size))
    side = (np.prod(extent[free > 0]) / n_cells) ** (1.0 / n_free)
    counts = np.where(free > 0, np.maximum(1, np.round(extent / side)), 1).astype(int)
    axes = [low[k] + (np.arange(counts[k]) + 0.5) * extent[k] / counts[k] if free[k] > 0
            else np.array([low[k]]) for k in range(low.size)]
    centres = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, low.size)
    half_widths = np.broadcast_to(0.5 * extent / counts * free, centres.shape).copy()
    return centres, half_widths
