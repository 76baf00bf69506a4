"""Executing a model, without ROS.

Generator settings, command law, supervisor (states, watchdogs, events) and the offline replay.
Builds on :mod:`stable_vf_ros.core` and :mod:`stable_vf_ros.recordings`;
:mod:`stable_vf_ros.ros.generator_node` is its ROS adapter.
"""

from stable_vf_ros.runtime.config import GeneratorConfig, GeneratorConfigError
from stable_vf_ros.runtime.supervisor import GeneratorLogic, StopReason

__all__ = ['GeneratorConfig', 'GeneratorConfigError', 'GeneratorLogic', 'StopReason']
