"""The training pipeline: recordings in, certified model file and report out (no rclpy).

Builds on :mod:`stable_vf_ros.core` and :mod:`stable_vf_ros.recordings`; the ROS node
(:mod:`stable_vf_ros.ros.trainer_node`) is a thin adapter around :func:`train_from_recordings`.
"""

from stable_vf_ros.trainer.pipeline import (
    CertificateError,
    ConfigError,
    TrainerConfig,
    train_from_recordings,
)

__all__ = ['CertificateError', 'ConfigError', 'TrainerConfig', 'train_from_recordings']
