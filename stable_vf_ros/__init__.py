"""stable_vf_ros: stable vector fields learned from demonstrations (Lemme et al. 2014).

Layers, lowest first; a layer imports only the layers below it, and only ``ros`` imports rclpy
(``test/package/test_layers.py`` checks both):

``core``
    Learner and model: workspace, ELM, Lyapunov candidates, constraints, read-out QP, Alg. 1,
    certificate, evaluation, the one integrator, the one quaternion convention, model file.
``recordings``
    Bag readers (rosbag2 sqlite3/mcap, bare MCAP, ROS 1), TF chains, the MCAP writer.
``trainer`` and ``runtime``
    The two pipelines over one model: recordings to model file and report; model to commands
    (generator settings, command law, supervisor, offline replay).
``ros``
    The nodes and the live replay.

This top level re-exports the public API, each name imported on first use. Loading and running
a model needs numpy only; the training API (``fit``, ``FitOptions``, ``TrainingError``) pulls in
scipy and osqp.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stable_vf_ros.core.integrate import rollout
    from stable_vf_ros.core.model import ModelFileError, StableVectorField, load_model
    from stable_vf_ros.core.training import FitOptions, TrainingError, fit
    from stable_vf_ros.core.workspace import Workspace

# Imported on first access (PEP 562): ``import stable_vf_ros`` costs nothing, so that the
# console scripts install their interrupt handlers before numpy, scipy and rclpy load.
_EXPORTS = {
    'FitOptions': 'stable_vf_ros.core.training',
    'ModelFileError': 'stable_vf_ros.core.model',
    'StableVectorField': 'stable_vf_ros.core.model',
    'TrainingError': 'stable_vf_ros.core.training',
    'Workspace': 'stable_vf_ros.core.workspace',
    'fit': 'stable_vf_ros.core.training',
    'load_model': 'stable_vf_ros.core.model',
    'rollout': 'stable_vf_ros.core.integrate',
}

__all__ = ['FitOptions', 'ModelFileError', 'StableVectorField', 'TrainingError', 'Workspace',
           'fit', 'load_model', 'rollout']


def __getattr__(name: str) -> Any:
    """Import a public name's module on first access."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    return getattr(importlib.import_module(module), name)
