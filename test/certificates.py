"""A hand-made :class:`Certificate` for tests of what carries a certificate (not of the proof)."""

from __future__ import annotations

import dataclasses
from typing import Any

from stable_vf_ros.core.certificate import Certificate

_NUMBERS = {'n_dims': 2, 'hidden_neurons': 10, 'decay_rate': 1.0, 'goal_velocity_norm': 0.0,
            'hessian_bound': 1.0, 'linearisation_radius': 0.1, 'ball_radius': 1e-3,
            'equilibrium_radius': 0.0, 'min_cell_size': 1e-6, 'time_s': 0.01,
            'time_budget_s': 10.0}


def make_certificate(*, certified: bool = True, statement: str = 'certified: by hand',
                     **overrides: Any) -> Certificate:
    values: dict[str, Any] = {}
    for spec in dataclasses.fields(Certificate):
        if spec.default is not dataclasses.MISSING:
            values[spec.name] = spec.default
        elif spec.name in _NUMBERS:
            values[spec.name] = _NUMBERS[spec.name]
        elif spec.type in ('int', int):
            values[spec.name] = 0
        elif 'list' in str(spec.type):
            values[spec.name] = []
        elif 'dict' in str(spec.type):
            values[spec.name] = {}
        elif 'bool' in str(spec.type):
            values[spec.name] = False
        elif 'str' in str(spec.type):
            values[spec.name] = ''
        else:
            values[spec.name] = None
    values.update(certified=certified, statement=statement, **overrides)
    return Certificate(**values)
