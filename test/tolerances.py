"""The measure behind the tolerances of tests that compare fitted numbers (issue 17).

Fitted numbers move with the CPU's BLAS kernels and thread count (numpy's bundled OpenBLAS picks
its kernels per CPU), so no test compares them bit for bit. A test compares them within a
tolerance set from the spread test/benchmarks/numeric_spread.py measures with this function
across ``OPENBLAS_CORETYPE`` and ``OPENBLAS_NUM_THREADS``; the measured spread and the reason
for the margin stand next to each tolerance.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def relative_difference(values: Any, reference: Any) -> float:
    """max |values - reference| / max |reference| (the plain max difference if reference is 0).

    Parameters
    ----------
    values, reference : array_like, the same shape
    """
    values, reference = np.asarray(values, dtype=float), np.asarray(reference, dtype=float)
    scale = float(np.max(np.abs(reference)))
    difference = float(np.max(np.abs(values - reference)))
    return difference / scale if scale > 0 else difference
