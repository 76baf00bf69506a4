"""The training pipeline: recordings in, certified model file and report out (no rclpy).

Builds on :mod:`stable_vf_ros.core` and :mod:`stable_vf_ros.recordings`; the ROS node
(:mod:`stable_vf_ros.ros.trainer_node`) is a thin adapter around :func:`train_from_recordings`.

The names below are imported on first access (PEP 562), so that importing a light module of
this package (:mod:`~stable_vf_ros.trainer.interrupts`) does not load numpy and scipy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stable_vf_ros.trainer.pipeline import (
        CertificateError,
        ConfigError,
        TrainerConfig,
        train_from_recordings,
    )

__all__ = ['CertificateError', 'ConfigError', 'TrainerConfig', 'train_from_recordings']


def __getattr__(name: str) -> Any:
    """Import a public name from the pipeline on first access."""
    if name not in __all__:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    return getattr(importlib.import_module('stable_vf_ros.trainer.pipeline'), name)
