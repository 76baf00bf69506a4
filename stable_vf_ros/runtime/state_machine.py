"""The generator's states, stops and events, without any field or ROS.

States: ``waiting`` (no usable pose yet: nothing is published), ``running`` (one command per
tick) and ``stopped`` (one stop command on the next tick, then silence until a reset). Every
stop has a :class:`StopReason` and a detail, and is logged once through an :class:`Event`;
events also carry the value to publish on ``omega_exit``. What counts as a usable pose and
what the stop command is are the coordinator's (:mod:`~stable_vf_ros.runtime.supervisor`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum


class GeneratorState(StrEnum):
    """Top-level state of the generator."""

    WAITING = 'waiting'
    RUNNING = 'running'
    STOPPED = 'stopped'


class StopReason(StrEnum):
    """Why the generator stopped."""

    OMEGA_EXIT = 'omega_exit'
    WATCHDOG = 'watchdog'
    STALE_POSE = 'stale_pose'
    INVALID_POSE = 'invalid_pose'
    DISABLED = 'disabled'
    SHUTDOWN = 'shutdown'
    FAULT = 'fault'
    INVALID_COMMAND = 'invalid_command'
    INACTIVE = 'inactive'
    CANCELED = 'canceled'
    SKILL_SWITCH = 'skill_switch'
    GOAL_LOST = 'goal_lost'
    GOAL_BLOCKED = 'goal_blocked'
    INSIDE_OBSTACLE = 'inside_obstacle'


#: Stops somebody asked for (logged as warnings, not errors).
REQUESTED_STOPS = (StopReason.DISABLED, StopReason.INACTIVE, StopReason.CANCELED,
                   StopReason.SKILL_SWITCH)


@dataclass(frozen=True)
class Event:
    """Something the adapter must act on: log it, and publish ``omega_exit`` when set.

    Attributes
    ----------
    level : str
        ``'info'``, ``'warn'`` or ``'error'``.
    message : str
        Human-readable text (one line).
    omega_exit : bool or None
        Value to publish on ``omega_exit`` (None: publish nothing).
    """

    level: str
    message: str
    omega_exit: bool | None = None


class StateMachine:
    """States, stop reasons, ``enable`` and the ``omega_exit`` watchdog (module docstring).

    Parameters
    ----------
    clock : callable returning float
        Monotonic time, s (the release time of a reset is judged against it).
    """

    def __init__(self, clock: Callable[[], float]) -> None:
        self._clock = clock
        self.state = GeneratorState.WAITING
        self.stop_reason: StopReason | None = None
        self.stop_detail = ''
        self.enabled = True
        #: A stop happened and its stop command has not been handed out yet.
        self.stop_command_pending = False
        self.released_at = -math.inf
        self.events: list[Event] = []

    def emit(self, level: str, message: str, omega_exit: bool | None = None) -> None:
        """Queue an event for the adapter."""
        self.events.append(Event(level, message, omega_exit=omega_exit))

    def stop(self, reason: StopReason, detail: str, *, omega_exit: bool | None = None) -> None:
        """Enter ``stopped`` with a reason; the stop command becomes pending; logged once."""
        self.state = GeneratorState.STOPPED
        self.stop_reason = reason
        self.stop_detail = detail
        self.stop_command_pending = True
        level = 'warn' if reason in REQUESTED_STOPS else 'error'
        self.emit(level, f'stopped ({reason.value}): {detail}', omega_exit=omega_exit)

    def stop_unless_stopped(self, reason: StopReason, detail: str, *,
                            omega_exit: bool | None = None) -> None:
        """:meth:`stop`, unless already stopped (the first reason is the one reported)."""
        if self.state is not GeneratorState.STOPPED:
            self.stop(reason, detail, omega_exit=omega_exit)

    def release(self, state: GeneratorState) -> None:
        """Leave ``stopped`` for ``state`` (a reset or an enable)."""
        self.state = state
        self.stop_reason = None
        self.stop_detail = ''
        self.stop_command_pending = False
        self.released_at = self._clock()

    def reason_text(self) -> str:
        """``reason: detail`` of the current stop (``none`` when not stopped)."""
        reason = self.stop_reason.value if self.stop_reason else 'none'
        return f'{reason}: {self.stop_detail}' if self.stop_detail else reason

    def on_omega_exit(self, value: bool, sent_at: float | None) -> None:
        """Stop on a ``true`` (``watchdog``), except our own sent before the last release."""
        if not value or self.state is GeneratorState.STOPPED:
            return
        if sent_at is not None and sent_at < self.released_at:
            return
        self.stop(StopReason.WATCHDOG, 'a true arrived on omega_exit')

    def set_enabled(self, enabled: bool) -> tuple[bool, str]:
        """``~/enable``: false stops (``disabled``); true lifts that stop (to ``waiting``)."""
        if not enabled:
            self.enabled = False
            if self.state is not GeneratorState.STOPPED:
                self.stop(StopReason.DISABLED, 'disabled through ~/enable')
                return True, 'disabled'
            return True, f'disabled (already stopped: {self.reason_text()})'
        self.enabled = True
        if self.state is GeneratorState.STOPPED and self.stop_reason is StopReason.DISABLED:
            self.release(GeneratorState.WAITING)
            self.emit('info', 'enabled: waiting for a fresh pose inside Omega')
            return True, 'enabled'
        if self.state is GeneratorState.STOPPED:
            return True, f'enabled, but still stopped ({self.reason_text()}): call ~/reset'
        return True, 'already enabled'

    def drain_events(self) -> list[Event]:
        """Return and forget the events since the last call, in order."""
        if not self.events:
            return []
        events, self.events = self.events, []
        return events


__all__ = ['REQUESTED_STOPS', 'Event', 'GeneratorState', 'StateMachine', 'StopReason']
