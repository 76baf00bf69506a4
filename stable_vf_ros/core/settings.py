"""One source for every setting: a frozen dataclass field with its default, type, range and text.

The trainer's and the generator's configurations (:class:`~stable_vf_ros.trainer.config.
TrainerConfig`, :class:`~stable_vf_ros.runtime.config.GeneratorConfig`) declare each setting
once with :func:`setting`. The ROS parameters (names, defaults, descriptors with ranges,
read-only flags), ``config/*.yaml``, the README tables and the validation of loosely typed
values (ROS parameters, YAML, ``name=value``) are all derived from those fields here.

Coercion rules (:func:`coerce`), the same everywhere: an integer is accepted for a float
setting (``-p rate_hz:=1000``), a single string or number for a list setting, and a float
with an integral value for an integer setting; booleans are never numbers.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

ConfigT = TypeVar('ConfigT')


class SettingError(ValueError):
    """A setting has a value of the wrong type or outside its range (the message names it)."""


def setting(default: Any, description: str, *, low: float | None = None,
            high: float | None = None, low_inclusive: bool = True,
            choices: Sequence[str] = (), read_only: bool = False) -> Any:
    """Declare a configuration field with everything the parameter interface needs.

    Parameters
    ----------
    default : Any
        Default value (a tuple for list settings).
    description : str
        One sentence with the unit; the ROS parameter description.
    low, high : float, optional
        Allowed range (numbers); ``low_inclusive=False`` makes the lower bound strict.
    choices : sequence of str
        Allowed values (strings).
    read_only : bool
        The value cannot change while a node runs (ROS ``read_only`` descriptor).

    Returns
    -------
    dataclasses.Field
        For a field of a frozen dataclass.
    """
    return dataclasses.field(default=default, metadata={
        'description': description, 'low': low, 'high': high, 'low_inclusive': low_inclusive,
        'choices': tuple(choices), 'read_only': read_only})


@dataclass(frozen=True)
class SettingSpec:
    """What one setting is: derived from its dataclass field.

    Attributes
    ----------
    name : str
        Field and parameter name.
    kind : type
        ``bool``, ``int``, ``float``, ``str``, or ``tuple`` (a list setting).
    item : type or None
        Item type of a list setting (``str`` or ``float``).
    default : Any
        Default value.
    description : str
        Human-readable text.
    low, high : float or None
        Range of a number.
    low_inclusive : bool
        Whether ``low`` itself is allowed.
    choices : tuple of str
        Allowed strings (empty: any).
    read_only : bool
        Fixed while a node runs.
    """

    name: str
    kind: type
    item: type | None
    default: Any
    description: str
    low: float | None
    high: float | None
    low_inclusive: bool
    choices: tuple[str, ...]
    read_only: bool

    @property
    def plain_default(self) -> Any:
        """The default as ROS and YAML write it (lists for tuples)."""
        return list(self.default) if isinstance(self.default, tuple) else self.default

    def range_text(self) -> str:
        """Return the allowed values as text (``> 0``, ``0 to 1``, ``'a' or 'b'``; '' if any)."""
        if self.choices:
            return ' or '.join(repr(choice) for choice in self.choices)
        if self.low is not None and self.high is not None:
            if not self.low_inclusive:
                return f'> {self.low:g} and <= {self.high:g}'
            return f'{self.low:g} to {self.high:g}'
        if self.low is not None:
            return f'{">=" if self.low_inclusive else ">"} {self.low:g}'
        if self.high is not None:
            return f'<= {self.high:g}'
        return ''

    def check(self, value: Any) -> Any:
        """Return ``value`` coerced to this setting's type, or raise :class:`SettingError`."""
        value = coerce(self, value)
        if self.choices and value not in self.choices:
            raise SettingError(f'parameter {self.name} must be {self.range_text()}, got {value!r}')
        if self.kind in (int, float):
            number = float(value)
            below = self.low is not None and (number < self.low or (
                number == self.low and not self.low_inclusive))
            above = self.high is not None and number > self.high
            if not math.isfinite(number) or below or above:
                raise SettingError(f'parameter {self.name} must be {self.range_text() or "finite"}'
                                   f', got {value!r}')
        return value


def _spec(spec_field: dataclasses.Field[Any], hint: Any) -> SettingSpec:
    metadata = spec_field.metadata
    origin = typing.get_origin(hint)
    kind: type = tuple if origin is tuple else hint
    item = typing.get_args(hint)[0] if origin is tuple else None
    return SettingSpec(
        name=spec_field.name, kind=kind, item=item, default=spec_field.default,
        description=str(metadata.get('description', '')), low=metadata.get('low'),
        high=metadata.get('high'), low_inclusive=bool(metadata.get('low_inclusive', True)),
        choices=tuple(metadata.get('choices', ())), read_only=bool(metadata.get('read_only')))


def specs(config_type: type) -> tuple[SettingSpec, ...]:
    """Return the :class:`SettingSpec` of every field of a settings dataclass, in order."""
    hints = typing.get_type_hints(config_type)
    return tuple(_spec(spec_field, hints[spec_field.name])
                 for spec_field in dataclasses.fields(config_type))


def coerce(spec: SettingSpec, value: Any) -> Any:
    """Convert a loosely typed value to the setting's type (rules in the module docstring).

    Raises
    ------
    SettingError
        Naming the parameter, the expected type and the value received.
    """
    name, kind = spec.name, spec.kind
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise SettingError(f'parameter {name}: expected true or false, got {value!r}')
    is_number = isinstance(value, int | float) and not isinstance(value, bool)
    if kind is int:
        if is_number and float(value).is_integer():
            return int(value)
        raise SettingError(f'parameter {name}: expected an integer, got {value!r}')
    if kind is float:
        if is_number:
            return float(value)
        raise SettingError(f'parameter {name}: expected a number, got {value!r}')
    if kind is str:
        if isinstance(value, str):
            return value
        raise SettingError(f'parameter {name}: expected a string, got {value!r}')
    if isinstance(value, str) or is_number:
        value = [value]
    if isinstance(value, Mapping | bool) or not hasattr(value, '__iter__'):
        raise SettingError(f'parameter {name}: expected a list, got {value!r}')
    items = list(value)  # list, tuple, array.array (rclpy arrays) or numpy array
    if spec.item is str and all(isinstance(entry, str) for entry in items):
        return tuple(items)
    if spec.item is float and all(isinstance(entry, int | float) and not isinstance(entry, bool)
                                  for entry in items):
        return tuple(float(entry) for entry in items)
    kind_text = 'strings' if spec.item is str else 'numbers'
    raise SettingError(f'parameter {name}: expected a list of {kind_text}, got {value!r}')


def from_values(config_type: type[ConfigT], values: Mapping[str, Any], *,
                ignore_unknown: bool = False) -> ConfigT:
    """Build a settings dataclass from loosely typed values, checking each one.

    Parameters
    ----------
    config_type : type
        A frozen dataclass whose fields were declared with :func:`setting`.
    values : mapping
        Values by name; ``None`` means the default.
    ignore_unknown : bool
        Skip names that are not settings (else they are an error).

    Returns
    -------
    ConfigT
        The checked configuration (its ``__post_init__`` checks combinations).

    Raises
    ------
    SettingError
        Naming the unknown, mistyped or out-of-range parameter.
    """
    by_name = {spec.name: spec for spec in specs(config_type)}
    unknown = sorted(set(values) - set(by_name))
    if unknown and not ignore_unknown:
        raise SettingError(f'unknown parameter(s): {", ".join(unknown)}; known: '
                           f'{", ".join(by_name)}')
    checked = {name: by_name[name].check(value) for name, value in values.items()
               if name in by_name and value is not None}
    return config_type(**checked)


def replaced(config: ConfigT, values: Mapping[str, Any]) -> ConfigT:
    """Return ``config`` with some settings changed, each checked (raises SettingError)."""
    by_name = {spec.name: spec for spec in specs(type(config))}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise SettingError(f'unknown parameter(s): {", ".join(unknown)}')
    checked = {name: by_name[name].check(value) for name, value in values.items()}
    return dataclasses.replace(config, **checked)  # type: ignore[type-var]


def defaults(config_type: type) -> dict[str, Any]:
    """Return ``{name: default}`` in ROS/YAML form (lists for tuples)."""
    return {spec.name: spec.plain_default for spec in specs(config_type)}


def descriptions(config_type: type) -> dict[str, str]:
    """Return ``{name: description}``."""
    return {spec.name: spec.description for spec in specs(config_type)}


def params_file_text(config_type: type, node_name: str, header: Sequence[str]) -> str:
    """Render a ROS params file listing every setting with its default and description.

    Parameters
    ----------
    config_type : type
        The settings dataclass.
    node_name : str
        Node the ``ros__parameters`` section is for.
    header : sequence of str
        Comment lines put first (without ``#``).

    Returns
    -------
    str
        YAML text; ``config/*.yaml`` is this text (a test keeps them equal).
    """
    lines = [f'# {line}' if line else '#' for line in header]
    lines += [f'{node_name}:', '  ros__parameters:']
    for spec in specs(config_type):
        allowed = spec.range_text()
        lines.append(f'    # {spec.description}' + (f' Allowed: {allowed}.' if allowed else ''))
        lines.append(f'    {spec.name}: {_yaml_literal(spec.plain_default)}')
    return '\n'.join(lines) + '\n'


def _yaml_literal(value: Any) -> str:
    """YAML for a default; strings always quoted (a bare ``y`` is a boolean in ROS YAML)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, list):
        return '[' + ', '.join(_yaml_literal(item) for item in value) + ']'
    return repr(value)


def check_all(config: Any) -> None:
    """Check every field of a settings dataclass against its spec (for ``__post_init__``)."""
    for spec in specs(type(config)):
        spec.check(getattr(config, spec.name))


__all__ = ['SettingError', 'SettingSpec', 'check_all', 'coerce', 'defaults', 'descriptions',
           'from_values', 'params_file_text', 'replaced', 'setting', 'specs']
