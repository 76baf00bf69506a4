"""Checks of the numbers a model file brings in: one place for the model and its candidate.

A hostile or damaged file must not get past the loader with values the field cannot run on:
every array is finite, free of subnormals and within :data:`MAX_MAGNITUDE`; every scale lies in
[:data:`MIN_SCALE`, :data:`MAX_SCALE`]. Errors name the field.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

MAX_MAGNITUDE = 1e12
"""Largest accepted magnitude of an array entry (far above any trained weight or position)."""
MIN_SCALE = 1e-12
MAX_SCALE = 1e12


def _holds_bool(value: Any) -> bool:
    """Tell whether nested lists hold a bool (numpy would read true as 1.0 among floats)."""
    pending = [value]
    while pending:
        item = pending.pop()
        if isinstance(item, bool):
            return True
        if isinstance(item, list | tuple):
            pending.extend(item)
    return False


def checked_array(value: Any, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    """Return ``value`` as a float array of ``shape``, or raise ValueError naming ``name``."""
    try:
        raw = np.array(value)
        # numbers only: numpy would read '0.1' and true as floats
        if raw.dtype.kind not in 'iuf' or _holds_bool(value):
            raise TypeError(f'entries of type {"bool" if raw.dtype.kind == "f" else raw.dtype}')
        array = raw.astype(float)
    except (TypeError, ValueError) as error:
        raise ValueError(f'field {name} is not a numeric array: {error}') from None
    if array.shape != shape:
        raise ValueError(f'field {name} has shape {array.shape}, expected {shape}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'field {name} has non-finite entries')
    magnitude = np.abs(array)
    if np.any(magnitude > MAX_MAGNITUDE):
        raise ValueError(f'field {name} has entries beyond +-{MAX_MAGNITUDE:g}')
    if np.any((magnitude > 0) & (magnitude < np.finfo(np.float64).tiny)):
        raise ValueError(f'field {name} has subnormal entries (corrupt?)')
    return array


def checked_scale(value: Any, name: str) -> float:
    """Return a positive scale in [MIN_SCALE, MAX_SCALE], or raise ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f'field {name} must be a number, got {value!r}')
    number = float(value)
    if not (math.isfinite(number) and MIN_SCALE <= number <= MAX_SCALE):
        raise ValueError(f'field {name} must be a positive number in [{MIN_SCALE:g}, '
                         f'{MAX_SCALE:g}], got {value!r}')
    return number


__all__ = ['MAX_MAGNITUDE', 'MAX_SCALE', 'MIN_SCALE', 'checked_array', 'checked_scale']
