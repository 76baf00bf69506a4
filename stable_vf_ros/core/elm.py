"""Extreme learning machine (Eq. 3): random sigmoid hidden layer, linear trained read-out.

Inputs are normalised isotropically to the workspace, ``z = (x - input_offset) / input_scale``,
so the paper's U[-1, 1] initialisation means the same in millimetres and in metres; outputs are
dimensionless velocities times ``output_scale`` (the data's speed scale).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core.workspace import Workspace


@dataclass(eq=False)
class ExtremeLearningMachine:
    """Single-hidden-layer network ``v(x) = s * W_out @ sigmoid(W_in @ z + b)``.

    Attributes
    ----------
    input_offset : ndarray, shape (n_dims,)
        Centre of the workspace.
    input_scale : float
        Half of the workspace's largest side, so z of every point of Omega is in [-1, 1]^d.
    input_weights : ndarray, shape (n_hidden, n_dims)
        W_in acting on z, input gain already folded in.
    biases : ndarray, shape (n_hidden,)
    output_weights : ndarray, shape (n_dims, n_hidden)
        Dimensionless read-out W_out (the trained part).
    output_scale : float
        Speed scale s of the data (units per second).
    """

    input_offset: NDArray[np.float64]
    input_scale: float
    input_weights: NDArray[np.float64]
    biases: NDArray[np.float64]
    output_weights: NDArray[np.float64]
    output_scale: float

    @classmethod
    def initialize(cls, workspace: Workspace, n_hidden: int, rng: np.random.Generator, *,
                   input_gain: float, output_scale: float) -> ExtremeLearningMachine:
        """Draw W_in and b from ``input_gain * U[-1, 1]``; W_out starts at zero.

        Scaling the biases with the weights keeps the sigmoids' transition hyperplanes spread
        over Omega as in the paper's gain-1 setting while making them ``input_gain`` times
        steeper (gain 1 leaves the sigmoids nearly linear on [-1, 1]).
        """
        n_dims = workspace.n_dims
        weights = input_gain * rng.uniform(-1.0, 1.0, size=(n_hidden, n_dims))
        biases = input_gain * rng.uniform(-1.0, 1.0, size=n_hidden)
        return cls(input_offset=workspace.center.copy(),
                   input_scale=float(0.5 * np.max(workspace.extent)),
                   input_weights=weights, biases=biases,
                   output_weights=np.zeros((n_dims, n_hidden)),
                   output_scale=float(output_scale))

    @property
    def n_dims(self) -> int:
        """Input and output dimension d."""
        return int(self.input_weights.shape[1])

    @property
    def n_hidden(self) -> int:
        """Number of hidden neurons R."""
        return int(self.input_weights.shape[0])

    def normalise(self, x: ArrayLike) -> NDArray[np.float64]:
        """Map positions to network inputs z, shape (n, n_dims)."""
        return (np.asarray(x, dtype=float) - self.input_offset) / self.input_scale

    def hidden(self, x: ArrayLike) -> NDArray[np.float64]:
        """Hidden activations h(x).

        Parameters
        ----------
        x : array_like, shape (n, n_dims)

        Returns
        -------
        ndarray, shape (n, n_hidden)
        """
        # sigmoid(a) = (1 + tanh(a / 2)) / 2: identical values, several times faster than expit.
        activation = self.normalise(x) @ (0.5 * self.input_weights.T) + 0.5 * self.biases
        np.tanh(activation, out=activation)
        activation *= 0.5
        activation += 0.5
        return activation

    def hidden_jacobian(self, x: ArrayLike) -> NDArray[np.float64]:
        """Differentiate h with respect to x (original units).

        Parameters
        ----------
        x : array_like, shape (n, n_dims)

        Returns
        -------
        ndarray, shape (n, n_hidden, n_dims)
        """
        h = self.hidden(x)
        slope = h * (1.0 - h)
        return slope[:, :, None] * (self.input_weights / self.input_scale)[None, :, :]

    def velocity(self, x: ArrayLike) -> NDArray[np.float64]:
        """Network output v(x) in data units.

        Parameters
        ----------
        x : array_like, shape (n, n_dims)

        Returns
        -------
        ndarray, shape (n, n_dims)
        """
        return self.output_scale * (self.hidden(x) @ self.output_weights.T)

    def jacobian(self, x: ArrayLike) -> NDArray[np.float64]:
        """Jacobian dv/dx.

        Parameters
        ----------
        x : array_like, shape (n, n_dims)

        Returns
        -------
        ndarray, shape (n, n_dims, n_dims)
            ``J[k, i, j] = d v_i / d x_j`` at point k.
        """
        return self.output_scale * np.einsum('ir,nrj->nij', self.output_weights,
                                             self.hidden_jacobian(x))

    def affine_form(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Return (A, b, C) with ``v(x) = C @ sigmoid(A @ x + b)`` in original units.

        Returns
        -------
        A : ndarray, shape (n_hidden, n_dims)
        b : ndarray, shape (n_hidden,)
        C : ndarray, shape (n_dims, n_hidden)
        """
        a_matrix = self.input_weights / self.input_scale
        b_vector = self.biases - a_matrix @ self.input_offset
        c_matrix = self.output_scale * self.output_weights
        return a_matrix, b_vector, c_matrix


def ridge_readout(hidden: NDArray[np.float64], targets: NDArray[np.float64],
                  regularization: float) -> NDArray[np.float64]:
    """Unconstrained ridge regression of the read-out (Eq. 4).

    Parameters
    ----------
    hidden : ndarray, shape (n_samples, n_hidden)
        Hidden states H^T of the training inputs.
    targets : ndarray, shape (n_samples, n_dims)
        Dimensionless target velocities V^T.
    regularization : float
        epsilon > 0.

    Returns
    -------
    ndarray, shape (n_dims, n_hidden)
        W_out = V H^T (H H^T + eps I)^-1.
    """
    gram = hidden.T @ hidden + regularization * np.eye(hidden.shape[1])
    # numpy only (no scipy), so that loading and running a model stays cheap to import.
    return np.asarray(np.linalg.solve(gram, hidden.T @ targets).T, dtype=np.float64)
