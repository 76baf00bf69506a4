"""stable_vf_ros: stable vector fields learned from demonstrations (Lemme et al. 2014).

The learner layer (this package's top level) imports no rclpy. Loading and running a model
needs numpy only; the training API (``fit``, ``FitOptions``, ``TrainingError``) pulls in scipy
and osqp on first use, so ``import stable_vf_ros`` stays cheap for the generator.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from stable_vf_ros.model import ModelFileError, StableVectorField, load_model
from stable_vf_ros.rollout import rollout
from stable_vf_ros.workspace import Workspace

if TYPE_CHECKING:
    from stable_vf_ros.training import FitOptions, TrainingError, fit

_TRAINING_NAMES = ('FitOptions', 'TrainingError', 'fit')

__all__ = [
    'FitOptions',
    'ModelFileError',
    'StableVectorField',
    'TrainingError',
    'Workspace',
    'fit',
    'load_model',
    'rollout',
]


def __getattr__(name: str) -> Any:
    """Import the training API on first access (PEP 562)."""
    if name in _TRAINING_NAMES:
        return getattr(importlib.import_module('stable_vf_ros.training'), name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
