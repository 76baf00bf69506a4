"""Synthetic demonstrations shared by the generator tests and the generator benchmark."""

from __future__ import annotations

import numpy as np

SPIRAL_GOAL = np.array([0.4, 0.3])
SPIRAL_WORKSPACE = (np.array([-0.5, -0.5]), np.array([1.2, 1.2]))


def spiral_demonstrations(goal: np.ndarray = SPIRAL_GOAL) -> tuple[np.ndarray, np.ndarray]:
    """Three demonstrations of a stable linear spiral towards ``goal``.

    Returns
    -------
    positions, velocities : ndarray, shape (900, 2) each
    """
    gain = np.array([[-1.0, -2.0], [2.0, -1.0]])
    positions, velocities = [], []
    for start in ((-0.2, 0.8), (0.9, -0.1), (0.0, -0.2)):
        x = np.array(start, dtype=float)
        for _ in range(300):
            v = gain @ (x - goal)
            positions.append(x.copy())
            velocities.append(v)
            x = x + 0.005 * v
    return np.array(positions), np.array(velocities)
