"""Field modifiers: changes of the executed field between the learned field and the limits.

A modifier (the obstacle avoidance of a later issue is one) takes the model-axis state in the
moved frame (the goal message's: where the robot is) and the executed field there (the learned
field, through the model's safety filter, times ``speed_scale``) and returns the velocity to
use instead. The command law applies the modifiers in order, then the speed limits and the
hard cap (:mod:`~stable_vf_ros.runtime.limits`), then the finite check, so whatever a modifier
does, the command stays bounded and finite or the generator stops. A modifier changes the
field the certificate is about: the proof then holds only where it leaves the field alone,
which is what its own guarantee statement (:meth:`FieldModifier.describe`) must say.

Optional hooks the coordinator (:class:`~stable_vf_ros.runtime.supervisor.GeneratorLogic`)
calls when a modifier has them (the obstacle avoidance,
:class:`~stable_vf_ros.runtime.obstacles.ObstacleAvoidance`, has all three):

* ``attach(tracked)`` once: the goal and Omega as goal messages move them;
* ``stop_condition(x) -> (reason, detail) | None`` before each command is computed (and in the
  dry tick of a reset): a :class:`~stable_vf_ros.runtime.state_machine.StopReason` value to
  stop with (``goal_blocked``, ``inside_obstacle``);
* ``needs_recompute() -> bool`` each tick: compute the command anew without a new pose (the
  obstacles changed, or move).

And one the command law calls, :meth:`CommandLaw.field` and the twist laws, after the limits:

* ``after_limits(x, v, budget) -> v``: the limits scale the whole command by one factor, which
  may break what a modifier needs the motion to do (keep ahead of a moving obstacle); the hook
  re-imposes it with the position part within ``budget`` (the linear speed the limits allow).
  Called while its ``needs_after_limits`` attribute is true (read on every tick: keep it cheap).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class FieldModifier(Protocol):
    """What the command law needs from a field modifier."""

    def modify(self, x: FloatArray, v: FloatArray) -> FloatArray:
        """Return the velocity to use at model-axis state ``x`` (shape (d,)) instead of ``v``.

        ``v`` (shape (d,)) may be changed in place and returned.
        """
        ...

    def describe(self) -> str:
        """One line for the certificate statement of the running generator."""
        ...

    def brief(self) -> str:
        """Return a few words naming the modifier, for the start-up log."""
        ...


__all__ = ['FieldModifier']
