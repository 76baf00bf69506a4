"""Linear constraints on the read-out: one row builder for L-dot, border and Jacobian rows.

Every condition of the method has the form ``g^T W h <= bound`` for a direction g (shape d) and a
feature vector h (shape R): ``g^T W h = kron(g, h) . vec(W)`` with ``vec`` the row-major
flattening of W (shape (d, R)). For L-dot at u, g = grad L(u) and h = h(u) (Eq. 6); on the
border, g = n(u) (Eq. 8); for the equality v(x*) = 0, g = e_i and h = h(x*); for the Jacobian
at x*, g = P e and h = dh/dz(x*) e, since ``e^T P J(x*) e`` is linear in W as well.

All rows act on the dimensionless read-out (velocities divided by the speed scale s) with
positions measured in units of the ELM's input scale l, which makes every margin below
scale-invariant:

* L-dot: ``(grad L(u) / l)^T W h(u) <= -decay_margin * 2 L(u) / l^2``, i.e. L-dot <= -2 kappa
  (s / l) L: the flow must shrink L at a rate proportional to the speed scale over the
  workspace size, which forbids the near-stagnant regions a bare ``< 0`` leaves. For a
  non-quadratic L the scale ``2 L`` is capped by ``|grad L(u)| |u - x*|`` (which is what
  ``2 L_P = e^T P e`` equals for the quadratic one along P e): a neural L may be large where
  its gradient is small, and an uncapped margin would then ask for impossible speeds.
* border: ``n(u)^T W h(u) <= -border_margin`` (a fraction of the speed scale points inwards).
* Jacobian: ``e^T P (dW h / dz)(x*) e <= -decay_margin * e^T P e``, the same decay rate as the
  L-dot margin, so the linearisation at x* closes the excluded ball.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stable_vf_ros.core.elm import ExtremeLearningMachine
from stable_vf_ros.core.lyapunov import LyapunovCandidate


def constraint_rows(directions: NDArray[np.float64],
                    features: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows ``kron(g_k, h_k)`` so that ``rows @ vec(W) = g_k^T W h_k``.

    Parameters
    ----------
    directions : ndarray, shape (m, n_dims)
    features : ndarray, shape (m, n_hidden)

    Returns
    -------
    ndarray, shape (m, n_dims * n_hidden)
    """
    n_rows = directions.shape[0]
    return (directions[:, :, None] * features[:, None, :]).reshape(
        n_rows, directions.shape[1] * features.shape[1])


@dataclass(frozen=True)
class ConstraintSet:
    """Directions, features and bounds of ``g_k^T W h_k <= bound_k`` (or ``==`` if equality).

    Keeping g and h apart (instead of the rows) lets the solver transform h once per point.

    Attributes
    ----------
    directions : ndarray, shape (m, n_dims)
    features : ndarray, shape (m, n_hidden)
    bounds : ndarray, shape (m,)
    """

    directions: NDArray[np.float64]
    features: NDArray[np.float64]
    bounds: NDArray[np.float64]

    @classmethod
    def empty(cls, n_dims: int, n_hidden: int) -> ConstraintSet:
        """Return a set with no rows."""
        return cls(np.zeros((0, n_dims)), np.zeros((0, n_hidden)), np.zeros(0))

    def __len__(self) -> int:
        """Return the number of rows."""
        return int(self.bounds.size)

    def concatenate(self, other: ConstraintSet) -> ConstraintSet:
        """Rows of ``self`` followed by rows of ``other``."""
        return ConstraintSet(np.vstack([self.directions, other.directions]),
                             np.vstack([self.features, other.features]),
                             np.concatenate([self.bounds, other.bounds]))

    def values(self, output_weights: NDArray[np.float64]) -> NDArray[np.float64]:
        """``g_k^T W h_k`` for a read-out W of shape (n_dims, n_hidden); returns shape (m,)."""
        return np.sum((self.features @ output_weights.T) * self.directions, axis=1)

    def slack(self, output_weights: NDArray[np.float64]) -> NDArray[np.float64]:
        """``bound_k - g_k^T W h_k``: >= 0 where the constraint holds, shape (m,)."""
        return self.bounds - self.values(output_weights)


class ConstraintBuilder:
    """Builds the constraint sets of one ELM and one Lyapunov candidate.

    Parameters
    ----------
    elm : ExtremeLearningMachine
        Supplies h(u), dh/dz and the length scale l (``elm.input_scale``).
    lyapunov : LyapunovCandidate
        Supplies L(u) and grad L(u).
    decay_margin : float
        kappa of the L-dot and Jacobian margins (see module docstring).
    border_margin : float
        Inward speed on the border, as a fraction of the speed scale.
    """

    def __init__(self, elm: ExtremeLearningMachine, lyapunov: LyapunovCandidate, *,
                 decay_margin: float, border_margin: float) -> None:
        self.elm = elm
        self.lyapunov = lyapunov
        self.decay_margin = float(decay_margin)
        self.border_margin = float(border_margin)

    def lyapunov_decrease(self, points: NDArray[np.float64]) -> ConstraintSet:
        """L-dot rows at points u, shape (m, n_dims)."""
        scale = self.elm.input_scale
        gradient = self.lyapunov.gradient(points)
        directions = gradient / scale
        size = 2.0 * self.lyapunov.value(points)
        if getattr(self.lyapunov, 'kind', 'quadratic') != 'quadratic':
            offset = np.linalg.norm(points - self.lyapunov.goal, axis=1)
            size = np.minimum(size, np.linalg.norm(gradient, axis=1) * offset)
        bounds = -self.decay_margin * size / scale**2
        return ConstraintSet(directions, self.elm.hidden(points), bounds)

    def border(self, points: NDArray[np.float64],
               normals: NDArray[np.float64]) -> ConstraintSet:
        """Border rows at points u on the faces with outward normals n(u), shape (m, n_dims)."""
        return ConstraintSet(normals, self.elm.hidden(points),
                             np.full(points.shape[0], -self.border_margin))

    def goal_equilibrium(self) -> ConstraintSet:
        """Return the d equality rows of v(x*) = 0."""
        n_dims = self.elm.n_dims
        features = np.repeat(self.elm.hidden(self.lyapunov.goal[None, :]), n_dims, axis=0)
        return ConstraintSet(np.eye(n_dims), features, np.zeros(n_dims))

    def goal_jacobian(self, unit_directions: NDArray[np.float64]) -> ConstraintSet:
        """Rows ``e^T P (dWh/dz)(x*) e <= -kappa e^T P e`` for unit vectors e, shape (m, n_dims).

        P is taken as the Hessian of L at x* (exact for the quadratic candidate).
        """
        metric = self._goal_hessian()
        # dh/dz at the goal, shape (n_hidden, n_dims); input_scale converts dh/dx to dh/dz.
        hidden_slope = self.elm.hidden_jacobian(self.lyapunov.goal[None, :])[0]
        hidden_slope = hidden_slope * self.elm.input_scale
        directions = unit_directions @ metric
        features = unit_directions @ hidden_slope.T
        bounds = -self.decay_margin * np.einsum('ki,ij,kj->k', unit_directions, metric,
                                                unit_directions)
        return ConstraintSet(directions, features, bounds)

    def goal_jacobian_worst(self, output_weights: NDArray[np.float64],
                            margin_fraction: float) -> tuple[float, NDArray[np.float64]]:
        """Largest ``e^T (sym(P J~) + f kappa P) e`` over unit e, and its maximiser.

        ``J~ = W dh/dz(x*)`` is the dimensionless Jacobian at the goal; the value is <= 0 iff
        the Jacobian condition holds with the fraction ``f`` of its margin for every e.
        """
        eigenvalues, eigenvectors = self._goal_jacobian_form(output_weights, margin_fraction)
        return float(eigenvalues[-1]), eigenvectors[:, -1]

    def goal_jacobian_violating(self, output_weights: NDArray[np.float64],
                                margin_fraction: float) -> NDArray[np.float64]:
        """Every eigenvector of the form of :meth:`goal_jacobian_worst` with a positive value.

        In d dimensions up to d directions can fail at once; adding them all in one iteration
        instead of the worst alone saves up to d - 1 re-solves. Returns shape (m, n_dims).
        """
        eigenvalues, eigenvectors = self._goal_jacobian_form(output_weights, margin_fraction)
        return np.asarray(eigenvectors[:, eigenvalues > 0].T)

    def _goal_jacobian_form(self, output_weights: NDArray[np.float64], margin_fraction: float
                            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        metric = self._goal_hessian()
        hidden_slope = self.elm.hidden_jacobian(self.lyapunov.goal[None, :])[0]
        jacobian = output_weights @ (hidden_slope * self.elm.input_scale)
        product = metric @ jacobian
        form = 0.5 * (product + product.T) + margin_fraction * self.decay_margin * metric
        eigenvalues, eigenvectors = np.linalg.eigh(form)
        return eigenvalues, eigenvectors

    def _goal_hessian(self) -> NDArray[np.float64]:
        metric = getattr(self.lyapunov, 'P', None)
        if metric is None:
            raise TypeError('goal Jacobian rows need a candidate with a metric P at the goal')
        return np.asarray(metric, dtype=float)


def initial_jacobian_directions(n_dims: int) -> NDArray[np.float64]:
    """Coordinate axes and the normalised sums of pairs of axes, shape (m, n_dims)."""
    axes = np.eye(n_dims)
    pairs = [(axes[i] + axes[j]) / np.sqrt(2.0) for i in range(n_dims) for j in range(i + 1,
                                                                                       n_dims)]
    pairs += [(axes[i] - axes[j]) / np.sqrt(2.0) for i in range(n_dims) for j in range(i + 1,
                                                                                       n_dims)]
    return np.vstack([axes, *pairs]) if pairs else axes
