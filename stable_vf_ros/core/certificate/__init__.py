"""Ex-post stability certificate and dense check of a learned field (Sec. 2.3 / Sec. 4).

The field is a one-hidden-layer sigmoid network in original units,
``v(x) = C @ sigmoid(A @ x + b)``, the Lyapunov candidate is
``L(x) = 1/2 (x - x*)^T P (x - x*)`` and Omega is the box ``[low, high]``.

:func:`certify_field` proves, with sound floating-point-safe bounds, that

1. ``dL/dt = (x - x*)^T P v(x) < 0`` on every cell of an adaptive box cover of Omega outside
   a ball ``B(x*, r)``: each cell's upper bound is the best of an interval, a mean-value and
   two Taylor bounds (:func:`_box_bounds`); undecided cells are bisected, and a cell whose
   centre violates the condition is a counterexample;
2. inside ``B(x*, r)`` the linearisation dominates: with ``J = J(x*)``,
   ``lambda = -lambda_max((P J + J^T P) / 2) > 0`` and a Hessian bound ``H`` of the network,
   ``dL/dt <= ||P v(x*)|| ||e|| - lambda ||e||^2 + 1/2 ||P|| H ||e||^3 < 0`` for
   ``rho_- < ||e|| <= r``, and ``v`` is a contraction in the P-metric for ``||e|| < r_lin``;
3. ``n . v <= 0`` on every (d-1)-dimensional cell of every face of Omega.

Together: Omega is positively invariant, every trajectory starting in Omega enters the
contracting sublevel set around x* and converges to the unique equilibrium there, which lies
within ``rho_-`` (of the order of round-off when v(x*) = 0 is imposed) of x*. The proof
holds for the network as given, in exact arithmetic; every bound carries a relative round-off
slack of :data:`ROUNDOFF_RELATIVE_SLACK`. Nothing is claimed unless every piece holds within
the cell budget (a count of bounded cells, so the verdict does not depend on the machine).

:func:`certify_candidate` does the same for any Lyapunov candidate L (e.g. the neural one of
Neumann et al. 2013, the WSAQF one of Khansari-Zadeh & Billard 2014): ``dL/dt = grad L(x) .
v(x)`` with grad L enclosed by the candidate, the ball closed with L's Hessian P at x* and a
bound of its third derivative on the ball. Since Omega is
compact and positively invariant, the conclusion needs neither L > 0 nor radially unbounded
level sets.

:func:`dense_check` is the cheap statistical companion: L-dot and n . v on 1e5 random points.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from stable_vf_ros.core.certificate.result import Certificate

if TYPE_CHECKING:
    from stable_vf_ros.core.certificate.dense import dense_check
    from stable_vf_ros.core.certificate.prove import (
        certify_candidate,
        certify_field,
        counterexample_points,
    )

_LAZY = {'certify_field': 'prove', 'certify_candidate': 'prove',
         'counterexample_points': 'prove', 'dense_check': 'dense'}

__all__ = ['Certificate', 'certify_candidate', 'certify_field', 'counterexample_points',
           'dense_check']


def __getattr__(name: str) -> Any:
    """Import the proof machinery (scipy) on first use (PEP 562): loading a model needs none."""
    if name in _LAZY:
        return getattr(importlib.import_module(f'{__name__}.{_LAZY[name]}'), name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
