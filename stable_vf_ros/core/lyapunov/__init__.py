"""Lyapunov candidates (quadratic L_P, Eq. 11; neural; WSAQF) and their fits.

Neural: Neumann et al. 2013; WSAQF: Khansari-Zadeh & Billard 2014.

Any candidate that offers ``value(x)`` and ``gradient(x)`` (the :class:`LyapunovCandidate`
protocol) plugs into the constraint builder: L-dot is linear in W_out for every L (Sec. 2.4).
The certificate needs more (:class:`CertifiableCandidate`, see
:mod:`stable_vf_ros.core.lyapunov.candidates`).

The candidates themselves need numpy only (loading a model imports them); the fits
(:func:`fit_quadratic_lyapunov`, :func:`fit_neural_lyapunov`, :func:`fit_wsaqf_lyapunov`)
import scipy on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from stable_vf_ros.core.lyapunov.candidates import (
    KINDS,
    CertifiableCandidate,
    LyapunovCandidate,
    NeuralLyapunov,
    QuadraticLyapunov,
    WsaqfLyapunov,
    candidate_from_content,
)

if TYPE_CHECKING:
    from stable_vf_ros.core.lyapunov.neural import fit_neural_lyapunov
    from stable_vf_ros.core.lyapunov.quadratic import fit_quadratic_lyapunov, violation
    from stable_vf_ros.core.lyapunov.wsaqf import fit_wsaqf_lyapunov

_LAZY = {'fit_quadratic_lyapunov': 'quadratic', 'violation': 'quadratic',
         'fit_neural_lyapunov': 'neural', 'fit_wsaqf_lyapunov': 'wsaqf'}

__all__ = ['KINDS', 'CertifiableCandidate', 'LyapunovCandidate', 'NeuralLyapunov',
           'QuadraticLyapunov', 'WsaqfLyapunov', 'candidate_from_content',
           'fit_neural_lyapunov', 'fit_quadratic_lyapunov', 'fit_wsaqf_lyapunov', 'violation']


def __getattr__(name: str) -> Any:
    """Import the fits (scipy) on first use (PEP 562)."""
    if name in _LAZY:
        return getattr(importlib.import_module(f'{__name__}.{_LAZY[name]}'), name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
