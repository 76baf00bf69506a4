"""What the shipped launch files start, as plain data, and the decisions they take at launch time.

Each launch file (``stable_vf_ros/ros/launch/*.launch.py``) is a :class:`LaunchTable`: its
arguments (name, default, description, allowed values) and its processes (executable, node
name, parameters file, parameters and remaps taken from arguments, a condition, and the
process that must have exited with 0 first). :func:`plan` evaluates a table against the
arguments' values at launch time and returns the concrete :class:`Step` list;
``launch_actions.launch_description`` turns that into ``launch``/``launch_ros`` actions, and the
tests run the same steps without ``launch`` (``test/launch_runner.py``). Nothing here imports
``launch``, so every decision (the training skip, parameter values, remaps) is testable.

Rules of every table:

- an argument without a default is required;
- a parameter whose argument is ``''`` is left to the parameters file;
- a remap to the topic's own name is not passed;
- a process with ``after`` starts when that process exited with 0; another exit code ends the
  launch. When ``after`` names a process whose condition was false, it starts at once.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import yaml

from stable_vf_ros.core.settings import SettingError, SettingSpec, specs
from stable_vf_ros.ros.topics import JOINT_TRAJECTORY_TOPIC, JOINT_VELOCITY_TOPIC
from stable_vf_ros.runtime.config import OUTPUT_MODES, GeneratorConfig
from stable_vf_ros.sim.config import SimArmConfig
from stable_vf_ros.trainer.config import TrainerConfig

PACKAGE = 'stable_vf_ros'
#: Values of the ``train`` argument of train_and_run.
TRAIN_MODES = ('auto', 'always', 'never')


class LaunchTableError(ValueError):
    """A launch argument has a value the launch cannot run with (the message names it)."""


@dataclass(frozen=True)
class PackageFile:
    """A file of the installed package: ``<share>/stable_vf_ros/<path>``.

    Attributes
    ----------
    path : str
        Relative to the package's share directory, ``/``-separated (``config/trainer.yaml``).
    """

    path: str


@dataclass(frozen=True)
class Argument:
    """A launch argument (``name:=value`` on the ``ros2 launch`` command line).

    Attributes
    ----------
    name : str
        Argument name.
    description : str
        What it sets (``ros2 launch ... --show-args``).
    default : str or PackageFile or None
        Default value; None: required.
    choices : tuple of str
        Allowed values (empty: any).
    """

    name: str
    description: str
    default: str | PackageFile | None = None
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Parameter:
    """A node parameter set from a launch argument (``''`` leaves it to the parameters file).

    Attributes
    ----------
    name : str
        Parameter of the node (a field of the process's ``config``).
    argument : str
        Launch argument that holds its value.
    """

    name: str
    argument: str


@dataclass(frozen=True)
class Remap:
    """A topic of the node renamed by a launch argument, or wired to a fixed name.

    Attributes
    ----------
    topic : str
        The node's own name of the topic (relative, or absolute for the ros2_control ones).
    argument : str
        Launch argument that holds the new name ('': the name is ``to``).
    to : str
        The fixed new name when ``argument`` is ''.
    """

    topic: str
    argument: str = ''
    to: str = ''


Values = Mapping[str, str]
"""Launch argument values by name, as text (what ``LaunchConfiguration.perform`` returns)."""


@dataclass(frozen=True)
class Process:
    """One process of a launch table.

    Attributes
    ----------
    executable : str
        Console script of the package (``ros2 run stable_vf_ros <executable>``).
    node : str
        Node name (``-r __node:=``; the top key of its parameters file).
    config : type
        Settings dataclass of the node's parameters (types and ranges of ``parameters``).
    params_file : str
        Launch argument naming the parameters file.
    parameters : tuple of Parameter
        Parameters set from arguments, on top of the file.
    remaps : tuple of Remap
        Topics renamed by arguments.
    condition : callable or None
        ``condition(values) -> bool``: the process runs only when true (None: always).
    after : str or None
        Node name of a process of this table that must exit with 0 first (None: at once).
    """

    executable: str
    node: str
    config: type
    params_file: str
    parameters: tuple[Parameter, ...] = ()
    remaps: tuple[Remap, ...] = ()
    condition: Callable[[Values], bool] | None = None
    after: str | None = None


@dataclass(frozen=True)
class LaunchTable:
    """A launch file as data.

    Attributes
    ----------
    file : str
        Name of the launch file (``train_and_run.launch.py``).
    arguments : tuple of Argument
        Its arguments, in ``--show-args`` order.
    processes : tuple of Process
        Its processes, in start order.
    """

    file: str
    arguments: tuple[Argument, ...]
    processes: tuple[Process, ...]


@dataclass(frozen=True)
class Step:
    """A process as it is started: every value concrete.

    Attributes
    ----------
    executable, node : str
        As in :class:`Process`.
    params_file : str
        Path of the parameters file.
    parameters : dict
        Parameter values in ROS form (str, bool, float, list of str or float), applied after
        the file.
    remaps : tuple of (str, str)
        ``(from, to)`` topic names.
    after : str or None
        Node name of the step that must exit with 0 first (None: start at once).
    """

    executable: str
    node: str
    params_file: str
    parameters: Mapping[str, Any]
    remaps: tuple[tuple[str, str], ...]
    after: str | None


def _spec(config: type, name: str) -> SettingSpec:
    for spec in specs(config):
        if spec.name == name:
            return spec
    raise LaunchTableError(f'{config.__name__} has no parameter {name}')


def parameter_value(config: type, name: str, text: str, argument: str) -> Any:
    """Return argument text as the value of parameter ``name`` of ``config``, checked.

    Text parameters take the text as it is; the others read it as YAML, as ``-p name:=text``
    does (``true``, ``[a, b]``, ``0.5``).

    Returns
    -------
    Any
        str, bool, int, float, or a list of str or float (ROS form).

    Raises
    ------
    LaunchTableError
        Naming the argument and the parameter.
    """
    spec = _spec(config, name)
    try:
        value = text if spec.kind is str else yaml.safe_load(text)
        checked = spec.check(value)
    except (yaml.YAMLError, SettingError) as error:
        raise LaunchTableError(f'launch argument {argument}:={text!r}: {error}') from None
    return list(checked) if isinstance(checked, tuple) else checked


def newest_mtime(path: pathlib.Path) -> int:
    """Modification time (ns) of a file, or of the newest file under a directory (a bag).

    Raises
    ------
    LaunchTableError
        The path does not exist or a directory holds no file.
    """
    if path.is_file():
        return path.stat().st_mtime_ns
    if not path.is_dir():
        raise LaunchTableError(f'recording {path} does not exist')
    times = [entry.stat().st_mtime_ns for entry in path.rglob('*') if entry.is_file()]
    if not times:
        raise LaunchTableError(f'recording {path} is an empty directory')
    return max(times)


def should_train(mode: str, model: pathlib.Path, bags: Sequence[pathlib.Path], *,
                 overwrite: bool) -> bool:
    """Decide whether train_and_run trains before it runs the generator.

    ``never``: no. ``always``: yes. ``auto``: yes unless the model exists and is newer than
    every recording (a bag directory counts by its newest file). Replacing an existing model
    needs ``overwrite``: without it the launch fails here, before any process starts, and the
    model stays as it is.

    Parameters
    ----------
    mode : str
        ``auto``, ``always`` or ``never``.
    model : pathlib.Path
        Model file the trainer writes and the generator runs.
    bags : sequence of pathlib.Path
        Recordings to learn from.
    overwrite : bool
        Whether the trainer may replace an existing model.

    Returns
    -------
    bool
        Whether the trainer runs.

    Raises
    ------
    LaunchTableError
        Unknown mode, a model path that is a directory, a missing recording, nothing to train
        from, or a model to replace without ``overwrite``.
    """
    if mode not in TRAIN_MODES:
        raise LaunchTableError(f'launch argument train:={mode!r}: expected one of '
                               f'{", ".join(TRAIN_MODES)}')
    if mode == 'never':
        return False
    if model.is_dir():
        raise LaunchTableError(f'launch argument model:={str(model)!r} is a directory, not a '
                               'model file')
    if not model.exists():
        if not bags:
            raise LaunchTableError(f'no model at {model} and bags is empty: give the '
                                   'recordings to train from, e.g. bags:="[/path/to/bag]"')
        return True
    if mode == 'auto':
        newest = max((newest_mtime(bag) for bag in bags), default=None)
        if newest is None or model.stat().st_mtime_ns > newest:
            return False
        why = f'{model} is older than a recording of bags'
    else:
        why = f'train:=always and {model} exists'
    if not overwrite:
        raise LaunchTableError(f'{why}: add overwrite:=true to replace it, or train:=never to '
                               'run it as it is')
    return True


def training_needed(values: Values) -> bool:
    """Return :func:`should_train` of the arguments: the trainer's condition in train_and_run."""
    if not values['model']:
        raise LaunchTableError('launch argument model is empty: give the model file to write '
                               'and run')
    bags = parameter_value(TrainerConfig, 'bags', values['bags'], 'bags')
    overwrite = parameter_value(TrainerConfig, 'overwrite', values['overwrite'], 'overwrite')
    return should_train(values['train'], pathlib.Path(values['model']),
                        [pathlib.Path(bag) for bag in bags], overwrite=overwrite)


def _check_values(table: LaunchTable, values: Values) -> None:
    names = [argument.name for argument in table.arguments]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise LaunchTableError(f'{table.file}: unknown argument(s) {", ".join(unknown)}; it takes '
                               f'{", ".join(names)}')
    for argument in table.arguments:
        if argument.name not in values:
            raise LaunchTableError(f'{table.file}: argument {argument.name} is required '
                                   f'({argument.description})')
        value = values[argument.name]
        if argument.choices and value not in argument.choices:
            raise LaunchTableError(f'launch argument {argument.name}:={value!r}: expected one of '
                                   f'{", ".join(repr(c) for c in argument.choices)}')


def plan(table: LaunchTable, values: Values) -> tuple[Step, ...]:
    """Evaluate a table at launch time: the processes to start, with every value concrete.

    Parameters
    ----------
    table : LaunchTable
        The launch file's table.
    values : mapping of str to str
        Every argument's value (defaults filled in).

    Returns
    -------
    tuple of Step
        In table order, without the processes whose condition is false.

    Raises
    ------
    LaunchTableError
        An argument is unknown, missing, not one of its choices, not a valid value of its
        parameter, an empty topic name, or a condition refuses the values.
    """
    _check_values(table, values)
    steps: list[Step] = []
    skipped: set[str] = set()
    for process in table.processes:
        if process.condition is not None and not process.condition(values):
            skipped.add(process.node)
            continue
        parameters = {parameter.name: parameter_value(process.config, parameter.name,
                                                      values[parameter.argument],
                                                      parameter.argument)
                      for parameter in process.parameters if values[parameter.argument] != ''}
        remaps = []
        for remap in process.remaps:
            target = values[remap.argument] if remap.argument else remap.to
            if not target:
                raise LaunchTableError(f'launch argument {remap.argument}: empty topic name '
                                       f'for {remap.topic}')
            if target != remap.topic:
                remaps.append((remap.topic, target))
        after = process.after
        if after is not None and after in skipped:
            after = None
        elif after is not None and after not in {step.node for step in steps}:
            raise LaunchTableError(f'{table.file}: {process.node} starts after {after}, which '
                                   'is not an earlier process of the table')
        steps.append(Step(process.executable, process.node, values[process.params_file],
                          parameters, tuple(remaps), after))
    return tuple(steps)


def _params_file_argument(name: str, node: str, path: str) -> Argument:
    return Argument(name, f'Parameters file of {node} (its top key is the node name).',
                    PackageFile(path))


#: Every topic of the generator, with the launch argument that renames it.
GENERATOR_REMAPS = (
    Remap('current_pose', 'pose_topic'),
    Remap('goal', 'goal_topic'),
    Remap('omega_exit', 'omega_exit_topic'),
    Remap('cmd_twist', 'cmd_twist_topic'),
    Remap('cmd_pose', 'cmd_pose_topic'),
    Remap('joint_states', 'joint_states_topic'),
    Remap('joint_goal', 'joint_goal_topic'),
    Remap('obstacles', 'obstacles_topic'),
    Remap(JOINT_VELOCITY_TOPIC, 'joint_velocity_topic'),
    Remap(JOINT_TRAJECTORY_TOPIC, 'joint_trajectory_topic'),
)
_REMAP_USE = {
    'current_pose': 'input: end-effector pose (geometry_msgs/PoseStamped)',
    'goal': 'input: new goal pose',
    'obstacles': 'input: obstacles as visualization_msgs/MarkerArray',
    'omega_exit': 'input and output: the latched Omega-exit flag',
    'cmd_twist': 'output twist: TwistStamped commands',
    'cmd_pose': 'output pose: PoseStamped commands',
    'joint_states': 'input of joint-space models (sensor_msgs/JointState)',
    'joint_goal': 'input of joint-space models: new joint goal',
    JOINT_VELOCITY_TOPIC: 'output joint_velocity: Float64MultiArray commands',
    JOINT_TRAJECTORY_TOPIC: 'output joint_trajectory: JointTrajectory commands',
}

TRAIN_AND_RUN = LaunchTable(
    file='train_and_run.launch.py',
    arguments=(
        Argument('bags', 'Recordings to learn from (YAML list).', '[]'),
        Argument('model', 'Model file the trainer writes and the generator runs.'),
        Argument('train', 'auto: train unless the model exists and is newer than every '
                 'recording; always: train; never: run the existing model.', 'auto',
                 TRAIN_MODES),
        Argument('overwrite', 'Let the trainer replace an existing model (needed when auto or '
                 'always retrains one).', 'false', ('true', 'false')),
        Argument('output', "The generator's output ('': its parameters file's).", '',
                 ('', *OUTPUT_MODES)),
        _params_file_argument('trainer_params', 'stable_vf_trainer', 'config/trainer.yaml'),
        _params_file_argument('generator_params', 'stable_vf_generator',
                              'config/generator.yaml'),
        *(Argument(remap.argument, f'Topic for the generator\'s {remap.topic} '
                   f'({_REMAP_USE[remap.topic]}).', remap.topic) for remap in GENERATOR_REMAPS),
    ),
    processes=(
        Process('trainer', 'stable_vf_trainer', TrainerConfig, 'trainer_params',
                parameters=(Parameter('bags', 'bags'), Parameter('output', 'model'),
                            Parameter('overwrite', 'overwrite')),
                condition=training_needed),
        Process('generator', 'stable_vf_generator', GeneratorConfig, 'generator_params',
                parameters=(Parameter('model_path', 'model'), Parameter('output', 'output')),
                remaps=GENERATOR_REMAPS, after='stable_vf_trainer'),
    ),
)
"""Train from recordings (unless the model is up to date), then run the generator on it."""

#: Outputs the simulated arm takes.
SIM_OUTPUTS = ('twist', 'joint_velocity')

SIM_LOOP = LaunchTable(
    file='sim_loop.launch.py',
    arguments=(
        Argument('model', 'Model file the generator runs (trained on record_sim_demos).'),
        Argument('output', "The generator's output: twist (cmd_twist) or joint_velocity "
                 "(task- or joint-space model; '': its parameters file's).", '',
                 ('', *SIM_OUTPUTS)),
        Argument('initial_positions', "Joint positions the arm starts at, rad (YAML list of 7; "
                 "'': its parameters file's).", ''),
        _params_file_argument('sim_arm_params', 'stable_vf_sim_arm', 'config/sim_arm.yaml'),
        _params_file_argument('generator_params', 'stable_vf_generator',
                              'config/generator.yaml'),
    ),
    processes=(
        Process('sim_arm', 'stable_vf_sim_arm', SimArmConfig, 'sim_arm_params',
                parameters=(Parameter('initial_positions', 'initial_positions'),)),
        # The arm's ee_pose is the generator's pose input; cmd_twist, joint_states and the
        # forward velocity controller's topic have the same names on both sides.
        Process('generator', 'stable_vf_generator', GeneratorConfig, 'generator_params',
                parameters=(Parameter('model_path', 'model'), Parameter('output', 'output')),
                remaps=(Remap('current_pose', to='ee_pose'),)),
    ),
)
"""The simulated arm and the generator driving it."""

TABLES = {table.file: table for table in (TRAIN_AND_RUN, SIM_LOOP)}
"""Every shipped launch file's table, by file name."""

__all__ = ['GENERATOR_REMAPS', 'PACKAGE', 'SIM_LOOP', 'TABLES', 'TRAIN_AND_RUN', 'TRAIN_MODES',
           'Argument', 'LaunchTable', 'LaunchTableError', 'PackageFile', 'Parameter', 'Process',
           'Remap', 'Step', 'newest_mtime', 'parameter_value', 'plan', 'should_train',
           'training_needed']
