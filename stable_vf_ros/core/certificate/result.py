"""What a certificate says, as a typed record that loads and saves without scipy."""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import asdict, dataclass
from typing import Any

from stable_vf_ros.core.files import to_plain

PROOFS = ('grid', 'filter')
"""What a certificate's proof can be."""


@dataclass(frozen=True)
class Certificate:
    """Outcome of :func:`certify_field`; ``certified`` only when every piece was proven.

    Attributes
    ----------
    certified : bool
    statement : str
        One line for humans: the claim, or what failed.
    n_dims, hidden_neurons : int
    decay_rate : float
        ``lambda = -lambda_max((P J + J^T P) / 2)`` at x* (NaN-free: may be <= 0).
    goal_velocity_norm : float
        ``||v(x*)||``.
    hessian_bound : float or None
    linearisation_radius : float
        Contraction radius r_lin of the linearisation.
    ball_radius : float
        Radius r of the ball around x* excluded from the cell cover.
    equilibrium_radius : float or None
        rho_-: the equilibrium lies within this distance of x*.
    cells_checked, cells_failed, counterexample_cells, cells_unresolved : int
        Interior cover (cells bounded, undecided at the floor or refuted, refuted, unchecked).
    failing_cells : list of dict
        A few failing interior cells (low, high, upper_bound, centre_value).
    worst_interior_bound : float or None
        Largest upper bound of dL/dt among accepted cells.
    border_cells_checked, border_cells_failed, border_cells_unresolved : int
    failing_border_cells : list of dict
    worst_border_bound : float or None
        Largest upper bound of n . v among accepted face cells.
    faces : dict
        Per face: cells checked, failed, worst bound.
    min_cell_size : float
        Smallest half-width a cell may be bisected to (original units).
    time_s : float
    time_budget_s : float
        The optional wall-clock limit (0: none, the default since the cell budget).
    timed_out : bool
    lyapunov : str
        Kind of the Lyapunov candidate the proof uses ('quadratic', 'neural' or 'wsaqf';
        files written before candidates had kinds are quadratic).
    field_digest : str
        :meth:`~stable_vf_ros.core.model.StableVectorField.field_digest` of the field the
        proof is about ('' until the model is assembled): a proof of another field proves
        nothing about this one.
    cell_budget : int
        Cells the proof was allowed to bound (0 in files from before the cell budget).
    cell_budget_exhausted : bool
        The budget ran out before every cell was decided (never certified then).
    proof : str
        What proves the executed field: 'grid' (this cover of the learned field) or 'filter'
        (the run-time safety filter, :mod:`~stable_vf_ros.core.safety`; the grid figures
        above are then those of the grid attempt on the learned field, if any).
    """

    certified: bool
    statement: str
    n_dims: int
    hidden_neurons: int
    decay_rate: float
    goal_velocity_norm: float
    hessian_bound: float | None
    linearisation_radius: float
    ball_radius: float
    equilibrium_radius: float | None
    cells_checked: int
    cells_failed: int
    counterexample_cells: int
    cells_unresolved: int
    failing_cells: list[dict[str, Any]]
    worst_interior_bound: float | None
    border_cells_checked: int
    border_cells_failed: int
    border_cells_unresolved: int
    failing_border_cells: list[dict[str, Any]]
    worst_border_bound: float | None
    faces: dict[str, dict[str, Any]]
    min_cell_size: float
    time_s: float
    time_budget_s: float
    timed_out: bool
    lyapunov: str = 'quadratic'
    field_digest: str = ''
    cell_budget: int = 0
    cell_budget_exhausted: bool = False
    proof: str = 'grid'

    def __post_init__(self) -> None:
        if self.proof not in PROOFS:
            raise ValueError(f'certificate.proof must be one of {PROOFS}, got {self.proof!r}')

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python (JSON-ready) copy: floats, ints, bools, str, lists, dicts, None."""
        return dict(to_plain(asdict(self)))

    @classmethod
    def from_dict(cls, content: Any) -> Certificate:
        """Rebuild a certificate from :meth:`to_dict` output (a model file's ``certificate``).

        Raises
        ------
        ValueError
            Not an object, a field missing, or a field of the wrong type (named).
        """
        if not isinstance(content, dict):
            raise ValueError(f'certificate must be an object, got {type(content).__name__}')
        hints = typing.get_type_hints(cls)
        values: dict[str, Any] = {}
        for spec in dataclasses.fields(cls):
            if spec.name not in content:
                if spec.default is not dataclasses.MISSING:
                    continue
                raise ValueError(f'certificate.{spec.name} is missing')
            values[spec.name] = _checked(spec.name, hints[spec.name], content[spec.name])
        return cls(**values)

    def with_verdict(self, certified: bool, statement: str) -> Certificate:
        """Return a copy with another verdict (e.g. refused after a failed dense check)."""
        return dataclasses.replace(self, certified=bool(certified), statement=str(statement))

    def brief(self, units: str = 'm') -> str:
        """Return one short line for logs: the verdict, the proof and its key figures.

        The full claim stays in :attr:`statement` (the training report, diagnostics).

        Parameters
        ----------
        units : str
            Units of the positions the ball radius is in (``m`` is shown in mm).

        Returns
        -------
        str
            E.g. ``proven (interval grid, neural L, ball radius 26.5 mm, 0.04 s)``.
        """
        if self.proof == 'filter':
            return f'proven (run-time safety filter, {self.lyapunov} L)' if self.certified \
                else f'NOT proven (run-time safety filter, {self.lyapunov} L)'
        if self.certified:
            radius = (f'{1e3 * self.ball_radius:.3g} mm' if units == 'm'
                      else f'{self.ball_radius:.3g} {units}')
            return (f'proven (interval grid, {self.lyapunov} L, ball radius {radius}, '
                    f'{self.time_s:.2f} s)')
        unchecked = self.cells_unresolved + self.border_cells_unresolved
        reasons = [text for count, text in (
            (self.cells_failed, f'{self.cells_failed} interior cells fail'),
            (self.border_cells_failed, f'{self.border_cells_failed} face cells fail'),
            (unchecked, f'{unchecked} cells unchecked'),
            (self.cell_budget_exhausted, 'cell budget ran out'),
            (self.timed_out, 'time budget ran out')) if count]
        # Other failures (the ball around x*, the dense check) are spelt out in the statement.
        why = ', '.join(reasons) or 'the report has the reason'
        return f'NOT proven (interval grid, {self.lyapunov} L: {why}; {self.time_s:.2f} s)'

    def summary(self) -> dict[str, Any]:
        """Return the figures a training report shows (plain types)."""
        keys = ('certified', 'statement', 'proof', 'lyapunov', 'ball_radius', 'equilibrium_radius',
                'linearisation_radius', 'decay_rate', 'cells_checked', 'cells_failed',
                'cells_unresolved', 'border_cells_checked', 'border_cells_failed',
                'worst_interior_bound', 'worst_border_bound', 'failing_cells',
                'failing_border_cells', 'time_s', 'timed_out')
        content = self.to_dict()
        return {key: content[key] for key in keys}


_SCALARS: dict[Any, tuple[type, ...]] = {
    bool: (bool,), str: (str,), int: (int,), float: (int, float),
}


def _checked(name: str, hint: Any, value: Any) -> Any:
    """Check one loaded field against its annotation (None where the annotation allows it)."""
    is_union = typing.get_origin(hint) in (typing.Union, types.UnionType)
    members = typing.get_args(hint) if is_union else (hint,)
    if value is None and type(None) in members:
        return None
    base = next(member for member in members if member is not type(None))
    origin = typing.get_origin(base) or base
    if value is None and origin is float:
        return math.nan  # to_dict writes a non-finite float as null
    if origin in _SCALARS:
        ok = isinstance(value, _SCALARS[origin]) and (origin is bool
                                                     or not isinstance(value, bool))
        if ok and origin is float and not math.isfinite(float(value)):
            ok = False
        if ok:
            return float(value) if origin is float else value
    elif origin in (list, dict) and isinstance(value, origin):
        return value
    raise ValueError(f'certificate.{name} has the wrong type: {type(value).__name__}')


def finite_or_none(value: float) -> float | None:
    """Return ``value`` as a float, or None when it is not finite (JSON has no inf)."""
    return float(value) if math.isfinite(value) else None
