"""A goal that moves (a TF frame on a moving object): what the generator takes of it, without ROS.

Each new pose of the goal frame moves the attractor, and Omega with it, as a goal message does,
if two rules hold; otherwise the last valid goal is held and the pose is reported as
``goal_rejected`` with the reason:

* **speed**: the goal moves no faster than ``goal_speed_fraction`` of the linear speed limit
  (``max_linear_speed``, or the hard cap when it is 0), judged from the poses' stamps;
* **margin**: the current state stays inside the moved Omega by ``goal_margin`` of its sides.

What convergence means then: the certificate holds for the field with a fixed goal, and each
accepted goal pose restarts it from a state inside its (moved) Omega, so the state tracks the
goal with a bounded lag and converges to it once it stops. A goal frame that disappears for
``tf_timeout`` stops the generator (``goal_lost``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stable_vf_ros.runtime.supervisor import GeneratorLogic

FloatArray = NDArray[np.float64]


@dataclass
class MovingGoal:
    """The rules above for one goal frame (see the module docstring).

    Parameters
    ----------
    speed_fraction : float
        Fastest goal speed, as a fraction of the linear speed limit.
    margin : float
        Fraction of Omega's sides the current state must stay inside the moved Omega.
    """

    speed_fraction: float
    margin: float
    last_position: FloatArray | None = None
    last_stamp_ns: int = -1
    #: The reason the latest goal pose was not taken ('' when it was).
    rejected: str = ''

    def offer(self, logic: GeneratorLogic, frame_id: str, position: FloatArray,
              orientation: FloatArray, stamp_ns: int) -> bool:
        """Take a goal pose if the rules hold; return whether the attractor moved."""
        if stamp_ns <= self.last_stamp_ns:
            return False  # not newer: nothing to do
        if self.last_position is not None:
            elapsed = (stamp_ns - self.last_stamp_ns) * 1e-9
            speed = math.hypot(*(position - self.last_position)) / elapsed
            bound = self.speed_fraction * logic.law.limits.linear
            if speed > bound * (1.0 + 1e-9):  # at the bound itself: round-off of the stamps
                self.rejected = (f'goal_rejected: the goal frame moves at {speed:.4g} m/s, '
                                 f'above goal_speed_fraction x the speed limit = {bound:.4g} '
                                 'm/s')
                return False
        accepted, message = logic.on_goal(frame_id, position, orientation, margin=self.margin)
        if not accepted:
            self.rejected = f'goal_rejected: {message}'
            return False
        self.last_position, self.last_stamp_ns, self.rejected = position.copy(), stamp_ns, ''
        return True


__all__ = ['MovingGoal']
