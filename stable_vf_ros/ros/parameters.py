"""ROS parameters declared from a settings dataclass (:mod:`stable_vf_ros.core.settings`).

Every parameter gets its default, description, allowed range and read-only flag from the
dataclass field; values are checked by the same rules as YAML and Python callers
(:func:`~stable_vf_ros.core.settings.coerce`). Dynamic typing is on for scalars so that
``-p rate_hz:=1000`` (an integer) sets a float parameter; anything else of the wrong type is
refused with a reason. List settings are typed arrays (``STRING_ARRAY`` / ``DOUBLE_ARRAY``,
static typing), an empty one too: ``ros2 param get`` and ``describe`` show their type.
"""

from __future__ import annotations

import pathlib
import sys
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from stable_vf_ros.core.settings import SettingError, SettingSpec, coerce, replaced, specs

ConfigT = TypeVar('ConfigT')
_INT_MAX = 2**63 - 1
#: The ROS array type of a list setting, by item type.
ARRAY_TYPES = {str: Parameter.Type.STRING_ARRAY, float: Parameter.Type.DOUBLE_ARRAY}


def array_type(spec: SettingSpec) -> Parameter.Type | None:
    """Return the ROS array type of a list setting (None for a scalar one)."""
    return ARRAY_TYPES[spec.item] if spec.kind is tuple and spec.item is not None else None


class ParameterError(ValueError):
    """A parameter could not be declared or has a bad value (the message names it)."""


def descriptor(spec: SettingSpec) -> ParameterDescriptor:
    """Return the ROS descriptor of one setting (description, range, read-only)."""
    allowed = spec.range_text()
    array = array_type(spec)
    result = ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                                 dynamic_typing=array is None,
                                 additional_constraints=f'allowed: {allowed}' if allowed else '')
    if array is not None:
        result.type = array.value
    if spec.kind is float and (spec.low is not None or spec.high is not None):
        result.floating_point_range = [FloatingPointRange(
            from_value=float(spec.low if spec.low is not None else -sys.float_info.max),
            to_value=float(spec.high if spec.high is not None else sys.float_info.max),
            step=0.0)]
    elif spec.kind is int and (spec.low is not None or spec.high is not None):
        result.integer_range = [IntegerRange(
            from_value=int(spec.low if spec.low is not None else -_INT_MAX),
            to_value=int(spec.high if spec.high is not None else _INT_MAX), step=1)]
    return result


def declare_settings(node: Node, config_type: type) -> dict[str, Any]:
    """Declare one parameter per setting (overrides already given are kept); return the values.

    Raises
    ------
    ParameterError
        A value that rclpy refuses (e.g. out of the declared range), naming the parameter.
    SettingError
        A list parameter given something that is not a list of its item type.
    """
    values: dict[str, Any] = {}
    for spec in specs(config_type):
        try:
            if node.has_parameter(spec.name):  # auto-declared from an override
                values[spec.name] = node.get_parameter(spec.name).value
            elif (array := array_type(spec)) is not None:
                values[spec.name] = _declare_array(node, spec, array)
            else:
                values[spec.name] = node.declare_parameter(
                    spec.name, spec.plain_default, descriptor(spec)).value
        except ParameterException as error:
            raise ParameterError(f'parameter {spec.name}: {error}') from None
    return values


def _declare_array(node: Node, spec: SettingSpec, array: Parameter.Type) -> list[Any]:
    """Declare a list setting as a typed array, also when empty; return its value.

    rclpy types a declared value by its items, so ``[]`` would become a BYTE_ARRAY, and a
    params file's ``joints: []`` arrives as NOT_SET (no items to type it by). So the override
    is taken here (an empty one as ``[]``; integers for a float list, as ``-p x:=[0, 1]``
    gives them), checked by the setting's rules and declared with its type through the call
    ``declare_parameters`` makes itself (rclpy has no public way to give the type).
    """
    override = node._parameter_overrides.get(spec.name)
    if override is None:
        given = spec.plain_default
    else:
        given = [] if override.type_ is Parameter.Type.NOT_SET else override.value
    value = list(coerce(spec, given))
    node._declare_parameter_common(
        [Parameter(spec.name, array, value)], {spec.name: descriptor(spec)})
    return value


def live_update_callback(get_config: Callable[[], ConfigT], apply: Callable[[ConfigT], None]
                         ) -> Callable[[list[Parameter]], SetParametersResult]:
    """Return an on-set callback that checks a change against the settings and applies it.

    Parameters
    ----------
    get_config : callable
        Returns the configuration in force.
    apply : callable
        Takes the changed configuration (called only when every value is valid).

    Returns
    -------
    callable
        For :meth:`rclpy.node.Node.add_on_set_parameters_callback`: refuses a bad value with
        the reason (the parameter keeps its value) or applies all changes together.
    """
    def on_set(parameters: list[Parameter]) -> SetParametersResult:
        current = get_config()
        known = {spec.name for spec in specs(type(current))}
        changes = {p.name: p.value for p in parameters if p.name in known}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            changed = replaced(current, changes)
        except SettingError as error:
            return SetParametersResult(successful=False, reason=str(error))
        try:
            apply(changed)
        except SettingError as error:  # refused by the node (e.g. an unknown skill)
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    return on_set


def command_line_parameters(argv: Sequence[str], node_name: str) -> dict[str, Any]:
    """Return the parameters the command line sets for ``node_name``, the way rcl reads them.

    ``--params-file`` sections that apply to the node (``/**``, then its name or ``/name``),
    in order, then ``-p name:=value`` / ``--param`` (also ``node:name:=value``), later ones
    winning; values are YAML, as ``ros2 run`` parses them. Used by the one-shot trainer,
    which reads its parameters without joining the DDS graph (and by the unknown-name check).

    Raises
    ------
    ParameterError
        A params file that cannot be read, or a malformed ``-p`` assignment.
    """
    from_files: dict[str, Any] = {}
    from_arguments: dict[str, Any] = {}
    in_ros_args = False
    items = list(argv)
    for index, item in enumerate(items):
        if item == '--ros-args':
            in_ros_args = True
        elif item == '--':
            in_ros_args = False
        elif in_ros_args and item in ('-p', '--param') and index + 1 < len(items):
            assignment, separator, text = items[index + 1].partition(':=')
            if not separator:
                raise ParameterError(f'-p {items[index + 1]!r}: expected name:=value')
            target, _, name = assignment.rpartition(':')
            if target in ('', node_name, f'/{node_name}'):
                try:
                    from_arguments[name] = yaml.safe_load(text) if text else ''
                except yaml.YAMLError as error:
                    raise ParameterError(f'-p {name}: value {text!r} is not YAML: '
                                         f'{error}') from None
        elif in_ros_args and item == '--params-file' and index + 1 < len(items):
            from_files.update(_file_parameters(items[index + 1], node_name))
    return {**from_files, **from_arguments}


def _file_parameters(path: str, node_name: str) -> dict[str, Any]:
    try:
        document = yaml.safe_load(pathlib.Path(path).read_text(encoding='utf-8')) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise ParameterError(f'cannot read params file {path}: {error}') from None
    values: dict[str, Any] = {}
    if not isinstance(document, dict):
        raise ParameterError(f'params file {path} is not a map of node names')
    for key in ('/**', node_name, f'/{node_name}'):
        section = document.get(key)
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            values.update(_flat_parameters(section['ros__parameters']))
    return values


def _flat_parameters(section: dict[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested YAML maps are dotted parameter names (``qos_overrides./topic...``)."""
    values: dict[str, Any] = {}
    for key, value in section.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            values.update(_flat_parameters(value, f'{name}.'))
        else:
            values[name] = value
    return values


__all__ = ['ARRAY_TYPES', 'ParameterError', 'array_type', 'command_line_parameters',
           'declare_settings', 'descriptor', 'live_update_callback']
