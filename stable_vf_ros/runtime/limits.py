"""Speed limits of the command law: the user's parameters and the hard caps no parameter lifts.

After every other limit no command exceeds ``HARD_SPEED_FACTOR`` (10) times the model's fastest
demonstrated speed (``model.demonstrated_speed``, in its own units) for the velocity of the
model's space, nor ``HARD_ANGULAR_SPEED`` for the angular velocity of the orientation law. A
limit parameter of ``0`` means "no limit of this kind"; the caps hold all the same.

Nothing here raises on huge numbers: norms are ``math.hypot`` (which scales, so finite values
give their finite norm), the finite check sums plain floats (overflow gives inf), and a limit
factor is applied by multiplication, so a NaN reaches the finite check instead of being skipped
by a comparison.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from stable_vf_ros.runtime.config import HARD_ANGULAR_SPEED, HARD_SPEED_FACTOR, GeneratorConfig


def norm(values: Iterable[float]) -> float:
    """Euclidean norm that never raises: inf only when the norm itself overflows, nan for nan."""
    return math.hypot(*values)


def limit_factor(speed: float, limit: float) -> float:
    """Return the factor (<= 1) that brings ``speed`` down to ``limit`` (1 when within it).

    An infinite speed gives 0, and ``0 * inf`` is nan: the finite check of the command then
    stops, as it does for a nan speed (every comparison with nan is false, so factor 1).
    """
    return limit / speed if speed > limit else 1.0


def finite(values: list[float]) -> bool:
    """Whether every value is finite: their plain-float sum is (overflow gives inf, no error)."""
    return math.isfinite(sum(values))


class SpeedLimits:
    """The limits in force: the user's (``inf`` where a parameter is 0) and the hard caps.

    Parameters
    ----------
    config : GeneratorConfig
        ``max_linear_speed`` (or ``max_joint_speed`` in joint space) and ``max_angular_speed``.
    demonstrated_speed : float
        The model's fastest demonstrated speed, model units/s (> 0).
    joint_space : bool
        Whether the model's velocity is a joint velocity.

    Attributes
    ----------
    hard : float
        The hard cap of the model-space velocity.
    user_linear, user_angular : float
        The user's limits (``inf``: none).
    linear, angular : float
        What the command law applies: ``min(user, hard cap)`` of each.
    """

    __slots__ = ('angular', 'hard', 'linear', 'user_angular', 'user_linear')

    def __init__(self, config: GeneratorConfig, demonstrated_speed: float, *,
                 joint_space: bool) -> None:
        limit = config.max_joint_speed if joint_space else config.max_linear_speed
        self.hard = HARD_SPEED_FACTOR * demonstrated_speed
        self.user_linear = limit if limit > 0.0 else math.inf
        self.user_angular = (config.max_angular_speed if config.max_angular_speed > 0.0
                             else math.inf)
        self.linear = min(self.user_linear, self.hard)
        self.angular = min(self.user_angular, HARD_ANGULAR_SPEED)


__all__ = ['SpeedLimits', 'finite', 'limit_factor', 'norm']
