"""The error type of the simulation layer."""

from __future__ import annotations


class SimError(ValueError):
    """A bad value given to the simulated arm (the message names it)."""


__all__ = ['SimError']
