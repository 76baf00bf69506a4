"""Numerical integration of x' = v(x) with a fixed step.

Integrators
-----------
``'rk4'`` (default)
    Classic explicit fourth-order Runge-Kutta: ``x+ = x + dt/6 (k1 + 2 k2 + 2 k3 + k4)`` with
    ``k1 = v(x)``, ``k2 = v(x + dt/2 k1)``, ``k3 = v(x + dt/2 k2)``, ``k4 = v(x + dt k3)``;
    local error O(dt^5), four field evaluations per step.
``'euler'``
    Explicit forward Euler ``x+ = x + dt v(x)``; one evaluation per step, first order.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

VelocityFunction = Callable[[NDArray[np.float64]], NDArray[np.float64]]
METHODS = ('rk4', 'euler')


def as_velocity_function(field: Any) -> VelocityFunction:
    """Return ``field.velocity`` for a model, or ``field`` itself if it is callable."""
    velocity = getattr(field, 'velocity', None)
    if callable(velocity):
        return velocity
    if callable(field):
        return field
    raise TypeError(f'expected a model with .velocity(x) or a callable, got {type(field)!r}')


def step(velocity: VelocityFunction, x: NDArray[np.float64], dt: float | NDArray[np.float64],
         method: str = 'rk4', *,
         slope: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Advance points by one step of the chosen integrator.

    Parameters
    ----------
    velocity : callable
        Maps an array of shape (n, n_dims) to velocities of the same shape.
    x : ndarray, shape (n, n_dims)
    dt : float or ndarray, shape (n, 1)
        Step, shared or one per point.
    method : {'rk4', 'euler'}
    slope : ndarray, shape (n, n_dims), optional
        ``velocity(x)`` if the caller has it already (saves one evaluation).

    Returns
    -------
    ndarray, shape (n, n_dims)
    """
    k1 = velocity(x) if slope is None else slope
    if method == 'rk4':
        k2 = velocity(x + 0.5 * dt * k1)
        k3 = velocity(x + 0.5 * dt * k2)
        k4 = velocity(x + dt * k3)
        return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if method == 'euler':
        return x + dt * k1
    raise ValueError(f'unknown integrator {method!r}; choose one of {METHODS}')


def rollout(model: Any, x0: ArrayLike, dt: float, n_steps: int, *,
            method: str = 'rk4') -> NDArray[np.float64]:
    """Integrate x' = v(x) from one or several starts with a fixed step.

    Parameters
    ----------
    model : model with ``velocity(x)`` or a callable
        The vector field, batched over points of shape (n, n_dims).
    x0 : array_like, shape (n_dims,) or (n, n_dims)
        Start point(s).
    dt : float
        Step in seconds, > 0.
    n_steps : int
        Number of steps, >= 0.
    method : {'rk4', 'euler'}
        Integrator, see the module docstring.

    Returns
    -------
    ndarray, shape (n_steps + 1, n_dims) or (n_steps + 1, n, n_dims)
        The start followed by every step.
    """
    if method not in METHODS:
        raise ValueError(f'unknown integrator {method!r}; choose one of {METHODS}')
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f'dt must be a positive number, got {dt}')
    if int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f'n_steps must be a non-negative integer, got {n_steps}')
    velocity = as_velocity_function(model)
    start = np.asarray(x0, dtype=float)
    single = start.ndim == 1
    points = start[None, :] if single else start
    if points.ndim != 2:
        raise ValueError(f'x0 must have shape (n_dims,) or (n, n_dims), got {start.shape}')
    path = np.empty((int(n_steps) + 1, *points.shape))
    path[0] = points
    for k in range(int(n_steps)):
        path[k + 1] = step(velocity, path[k], dt, method)
    return path[:, 0, :] if single else path
