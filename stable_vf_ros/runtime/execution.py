"""What an ``execute`` goal comes to, without ROS: reached, stopped, canceled or preempted.

A goal runs the generator until its state is within ``goal_tolerance`` of the goal (reached),
or until the generator stops for any reason (the result names it). Cancelling stops the
generator (reason ``canceled``: the stop command goes out); a newer goal preempts the running
one, whose result then says ``preempted`` while the motion goes on toward the new goal.
"""

from __future__ import annotations

from dataclasses import dataclass

from stable_vf_ros.runtime.state_machine import GeneratorState
from stable_vf_ros.runtime.supervisor import GeneratorLogic

#: The stop_reason of a goal that a newer goal replaced.
PREEMPTED = 'preempted'


@dataclass(frozen=True)
class Outcome:
    """How a goal ended (the action's result).

    Attributes
    ----------
    reached : bool
        The state came within ``goal_tolerance`` of the goal.
    stop_reason : str
        Why not: the generator's stop reason, or ``preempted`` ('' when reached).
    message : str
        One line for the user.
    final_distance : float
        Distance of the state to the goal at the end, model units.
    """

    reached: bool
    stop_reason: str
    message: str
    final_distance: float


def outcome(logic: GeneratorLogic, since: int) -> Outcome | None:
    """Return how the goal has ended by now, or None while it runs.

    "Reached" is judged only on a command computed from inputs after ``since`` (the input
    serial when the goal was applied), so a goal that has just moved the attractor is not
    judged on the command for the old one.
    """
    distance = logic.progress()[1]
    if logic.state is GeneratorState.STOPPED:
        reason = logic.stop_reason.value if logic.stop_reason else 'stopped'
        return Outcome(False, reason, f'stopped ({reason}): {logic.stop_detail}', distance)
    if logic.commanded_serial >= since and logic.status() == 'reached':
        # The distance "reached" was judged on: the state of the latest command.
        return Outcome(True, '', f'reached the goal within goal_tolerance '
                                 f'{logic.config.goal_tolerance:g}', logic.law.distance)
    return None


def preempted(logic: GeneratorLogic) -> Outcome:
    """Return the outcome of a goal that a newer goal replaced."""
    return Outcome(False, PREEMPTED, 'preempted by a newer goal', logic.progress()[1])


__all__ = ['PREEMPTED', 'Outcome', 'outcome', 'preempted']
