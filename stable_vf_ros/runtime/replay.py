"""Offline replay: a recording's poses through the generator logic on a simulated clock.

:func:`run_offline` feeds every pose of one topic, at its receive time, to
:class:`~stable_vf_ros.runtime.supervisor.GeneratorLogic` and writes the poses and the commands
the generator would have published (at ``rate_hz``) to an MCAP file, for regression
comparisons without DDS. The live replay (:mod:`stable_vf_ros.ros.replay`) shares the reading,
the parameters and the recorder.
"""

from __future__ import annotations

import pathlib
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from stable_vf_ros.core.model import load_model
from stable_vf_ros.core.settings import SettingError, from_values, specs
from stable_vf_ros.core.signing import load_key
from stable_vf_ros.recordings.reader import PoseMessages, read_pose_messages
from stable_vf_ros.recordings.writer import McapRecorder, MessageFactory
from stable_vf_ros.runtime.config import GeneratorConfig, GeneratorConfigError
from stable_vf_ros.runtime.obstacles import (
    Obstacle,
    ObstacleAvoidance,
    ObstacleError,
    avoidance_from_config,
)
from stable_vf_ros.runtime.state_machine import GeneratorState
from stable_vf_ros.runtime.supervisor import Command, GeneratorLogic

GENERATOR_NODE_NAME = 'stable_vf_generator'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
TWIST_STAMPED = 'geometry_msgs/msg/TwistStamped'
BOOL = 'std_msgs/msg/Bool'


#: What a generator parameter name looks like (a malformed override is named, not guessed at).
_PARAMETER_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


class ReplayError(RuntimeError):
    """The replay cannot run; the message names the bag, topic, field or file."""


def open_recorder(path: str, *, overwrite: bool) -> McapRecorder:
    """Open an MCAP output, turning a refused path into a :class:`ReplayError`."""
    try:
        return McapRecorder(path, overwrite=overwrite)
    except FileExistsError:
        raise ReplayError(f'output {path!r} exists (pass --overwrite to replace it)') from None
    except FileNotFoundError:
        raise ReplayError(f'output directory of {path!r} does not exist') from None


def load_generator_parameters(params_file: str | None, overrides: Sequence[str], *,
                              warn: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Read generator parameters from a ROS params file and ``NAME:=VALUE`` overrides.

    Parameters
    ----------
    params_file : str or None
        YAML with ``stable_vf_generator: ros__parameters:`` (like ``config/generator.yaml``).
    overrides : sequence of str
        ``NAME:=VALUE`` pairs as ``ros2 run ... -p`` takes them, values parsed as YAML
        (``rate_hz:=200``, ``output:=pose``). The old ``NAME=VALUE`` still works, with a
        deprecation message passed to ``warn``.
    warn : callable, optional
        Receives one line per deprecated override.

    Returns
    -------
    dict
        Parameter values by name (only those given).

    Raises
    ------
    ReplayError
        An unreadable params file, a malformed override (naming it) or one naming a parameter
        the generator does not have.
    """
    values: dict[str, Any] = {}
    if params_file:
        try:
            document = yaml.safe_load(pathlib.Path(params_file).read_text()) or {}
        except (OSError, yaml.YAMLError) as error:
            raise ReplayError(f'cannot read params file {params_file!r}: {error}') from error
        section = None
        for key in (GENERATOR_NODE_NAME, f'/{GENERATOR_NODE_NAME}', '/**'):
            if isinstance(document, dict) and isinstance(document.get(key), dict):
                section = document[key].get('ros__parameters')
                break
        if not isinstance(section, dict):
            raise ReplayError(f'params file {params_file!r} has no '
                              f'{GENERATOR_NODE_NAME}: ros__parameters: section')
        values.update(section)
    known = [spec.name for spec in specs(GeneratorConfig)]
    for item in overrides:
        name, text, deprecated = _split_override(item)
        if name not in known:
            raise ReplayError(f'-p {item}: the generator has no parameter {name!r}; it takes '
                              f'{", ".join(known)}')
        if deprecated and warn is not None:
            warn(f'-p {item} is deprecated: write -p {name}:={text} (NAME:=VALUE, as every '
                 'ROS tool takes it)')
        try:
            values[name] = yaml.safe_load(text) if text else ''
        except yaml.YAMLError as error:
            raise ReplayError(f'-p {item}: the value {text!r} is not YAML: {error}') from None
    return values


def _split_override(item: str) -> tuple[str, str, bool]:
    """Split ``NAME:=VALUE`` (or the deprecated ``NAME=VALUE``); return name, text, deprecated."""
    name, separator, text = item.partition(':=')
    deprecated = not separator
    if deprecated:
        name, separator, text = item.partition('=')
    if not separator or not _PARAMETER_NAME.fullmatch(name):
        raise ReplayError(f'-p {item!r}: expected NAME:=VALUE, e.g. -p rate_hz:=200')
    return name, text, deprecated


def config_from_parameters(values: dict[str, Any]) -> GeneratorConfig:
    """Build a :class:`GeneratorConfig` from generator parameter values (others ignored)."""
    try:
        return from_values(GeneratorConfig, values, ignore_unknown=True)
    except (GeneratorConfigError, SettingError) as error:
        raise ReplayError(str(error)) from error


def _command_message(factory: MessageFactory, ns: int, frame_id: str,
                     command: Command) -> tuple[str, str, Any]:
    if command.kind == 'twist':
        twist = factory.types['geometry_msgs/msg/Twist'](
            linear=factory.vector3(command.linear), angular=factory.vector3(command.angular))
        return '/cmd_twist', TWIST_STAMPED, factory.types[TWIST_STAMPED](
            header=factory.header(ns, frame_id), twist=twist)
    return '/cmd_pose', POSE_STAMPED, factory.pose_stamped(ns, frame_id, command.position,
                                                           command.orientation)


def simulate(logic_factory: Callable[[Callable[[], float]], GeneratorLogic],
             poses: PoseMessages, rate_hz: float, *, tail_s: float
             ) -> Iterator[tuple[str, int, Any]]:
    """Run the logic on the bag's receive times; yield what the node would publish.

    Poses are delivered at their receive times, ticks happen every ``1 / rate_hz`` from the
    first pose on, until ``tail_s`` after the last pose (so the stale-pose stop shows).

    Parameters
    ----------
    logic_factory : callable
        Builds the logic from the simulated clock.
    poses : PoseMessages
        Input poses.
    rate_hz : float
        Tick rate.
    tail_s : float
        Simulated time after the last pose.

    Yields
    ------
    (kind, time_ns, payload)
        ``('pose', t, index)``, ``('command', t, Command copy)`` or ``('omega_exit', t, bool)``.
    """
    now = [0.0]
    logic = logic_factory(lambda: now[0])
    start_ns = int(poses.receive_ns[0])
    period_ns = round(1e9 / rate_hz)
    end_ns = int(poses.receive_ns[-1]) + round(tail_s * 1e9)
    tick_ns = start_ns
    index = 0
    n_poses = len(poses)

    def drain(t_ns: int) -> Iterator[tuple[str, int, Any]]:
        for event in logic.drain_events():
            if event.omega_exit is not None:
                yield 'omega_exit', t_ns, event.omega_exit

    yield from drain(start_ns)
    while tick_ns <= end_ns:
        # Poses received up to (and at) this tick come first, as in the node's executor.
        while index < n_poses and poses.receive_ns[index] <= tick_ns:
            t_ns = int(poses.receive_ns[index])
            now[0] = (t_ns - start_ns) * 1e-9
            logic.on_pose(poses.frame_ids[index], poses.positions[index],
                          poses.orientations[index])
            yield 'pose', t_ns, index
            yield from drain(t_ns)
            index += 1
        now[0] = (tick_ns - start_ns) * 1e-9
        command = logic.tick()
        if command is not None:
            yield 'command', tick_ns, Command(
                kind=command.kind, linear=command.linear.copy(), angular=command.angular.copy(),
                position=command.position.copy(), orientation=command.orientation.copy(),
                is_stop=command.is_stop)
        yield from drain(tick_ns)
        tick_ns += period_ns


@dataclass
class ClosedLoopRun:
    """One closed-loop rollout of the generator (see :func:`closed_loop_rollout`).

    Attributes
    ----------
    positions : ndarray, shape (n + 1, n_pos)
        The model's position axes at every step.
    times : ndarray, shape (n + 1,)
        Simulated time, s.
    outcome : str
        ``'reached'``, ``'timeout'`` or the stop reason (``goal_blocked``, ...).
    violations : int
        Steps where an assumption of the avoidance guarantee was broken (the face won).
    avoidance : ObstacleAvoidance or None
        The modifier used (its obstacles at the end).
    """

    positions: np.ndarray
    times: np.ndarray
    outcome: str
    violations: int
    avoidance: ObstacleAvoidance | None


def closed_loop_rollout(model: Any, config: GeneratorConfig, start: Sequence[float], *,
                        dt: float, duration: float,
                        obstacles: Sequence[Obstacle] | Callable[[float], Sequence[Obstacle]]
                        = (), update_period: float = 0.1, margin: float = 0.0,
                        avoid: bool = True) -> ClosedLoopRun:
    """Run the generator (:class:`GeneratorLogic`, twist output) on an ideal robot.

    Each step hands the robot's pose to the logic, takes its twist and moves the robot by
    ``dt`` times it (what runs in the node, on a simulated clock). Moving obstacles are given
    as a function of time, sampled every ``update_period`` s like a perception node (their
    velocity then comes from the stamps), from one period before the start on.

    Parameters
    ----------
    model : VectorFieldModel
        A task-space model.
    config : GeneratorConfig
        Generator settings (``output`` must be ``'twist'``).
    start : sequence of float, shape (n_pos,)
        Start in the model's position axes.
    dt, duration : float
        Step and longest simulated time, s.
    obstacles : sequence of Obstacle, or callable time -> sequence of Obstacle
        Static obstacles, or moving ones.
    update_period : float
        Period of the obstacle updates of moving obstacles, s.
    margin : float
        Global safety margin of the avoidance.
    avoid : bool
        False: no modifier (the learned field alone, for comparisons).

    Returns
    -------
    ClosedLoopRun
    """
    if config.output != 'twist' or getattr(model, 'space', 'task') != 'task':
        raise ReplayError('closed_loop_rollout runs task-space models with output twist')
    now = [0.0]

    def clock() -> float:
        return now[0]

    moving = callable(obstacles)
    avoidance = None
    if avoid:
        avoidance = ObstacleAvoidance(model, clock=clock, margin=margin, period=dt)
        if callable(obstacles):
            # The obstacle topic ran before the motion: its velocity is known from the start.
            avoidance.set_obstacles(obstacles(-update_period), stamp=-update_period)
            avoidance.set_obstacles(obstacles(0.0), stamp=0.0)
        else:
            avoidance.set_obstacles(obstacles, stamp=0.0)
    logic = GeneratorLogic(model, config, clock=clock,
                           modifiers=[avoidance] if avoidance is not None else [])
    axes = logic.tracked.pos_idx
    pose = np.zeros(3)
    pose[axes] = np.asarray(start, dtype=float)
    identity = (0.0, 0.0, 0.0, 1.0)
    n_steps = int(np.ceil(duration / dt))
    positions = np.empty((n_steps + 1, axes.size))
    positions[0] = pose[axes]
    outcome = 'timeout'
    next_update = update_period
    k = 0
    for k in range(1, n_steps + 1):
        logic.on_pose(logic.frame_id, pose, identity)
        command = logic.tick()
        if logic.state is GeneratorState.STOPPED:
            outcome = logic.stop_reason.value if logic.stop_reason else 'stopped'
            k -= 1
            break
        if logic.reached:
            outcome = 'reached'
            k -= 1
            break
        if command is not None:
            pose += dt * command.linear
        now[0] = k * dt
        positions[k] = pose[axes]
        if moving and avoidance is not None and now[0] + 1e-12 >= next_update:
            assert callable(obstacles)
            avoidance.set_obstacles(obstacles(now[0]), stamp=now[0])
            next_update += update_period
    return ClosedLoopRun(positions=positions[:k + 1], times=dt * np.arange(k + 1),
                         outcome=outcome,
                         violations=avoidance.violations if avoidance is not None else 0,
                         avoidance=avoidance)


def run_offline(bag: str, topic: str, model_path: str, output: str, *,
                parameters: dict[str, Any], overwrite: bool = False) -> dict[str, int]:
    """Write the commands the generator logic would publish for a bag's poses to MCAP.

    Parameters
    ----------
    bag, topic : str
        Recording and its pose topic.
    model_path : str
        Model file.
    output : str
        MCAP file to write.
    parameters : dict
        Generator parameters (see ``config/generator.yaml``).
    overwrite : bool
        Replace an existing output.

    Returns
    -------
    dict of str to int
        Messages written per topic.
    """
    config = config_from_parameters(parameters)
    try:
        key = (load_key(config.require_signature_key_file)
               if config.require_signature_key_file else None)
        model = load_model(model_path, signature_key=key)
    except (OSError, ValueError) as error:
        raise ReplayError(f'cannot load model {model_path!r}: {error}') from error
    poses = read_pose_messages(bag, topic)
    try:
        frame_probe = GeneratorLogic(model, config)
    except GeneratorConfigError as error:
        raise ReplayError(f'{error} (model {model_path!r})') from error
    frame_id = frame_probe.frame_id
    recorder = open_recorder(output, overwrite=overwrite)
    factory = recorder.messages
    try:
        def logic_factory(clock: Callable[[], float]) -> GeneratorLogic:
            # The parameters obstacles_file, obstacle_margin, obstacle_influence, as the node.
            try:
                avoidance, _, _ = avoidance_from_config(model, config, clock)
            except ObstacleError as error:
                raise ReplayError(str(error)) from None
            return GeneratorLogic(model, config, clock=clock,
                                  modifiers=[avoidance] if avoidance is not None else [])

        events = simulate(logic_factory, poses,
                          config.rate_hz, tail_s=config.pose_timeout + 3.0 / config.rate_hz)
        for kind, t_ns, payload in events:
            if kind == 'pose':
                recorder.write_message('/current_pose', POSE_STAMPED, t_ns, factory.pose_stamped(
                    int(poses.stamp_ns[payload]), poses.frame_ids[payload],
                    poses.positions[payload], poses.orientations[payload]))
            elif kind == 'command':
                name, msgtype, message = _command_message(factory, t_ns, frame_id, payload)
                recorder.write_message(name, msgtype, t_ns, message)
            else:
                recorder.write_message('/omega_exit', BOOL, t_ns,
                                       factory.types[BOOL](data=bool(payload)))
        recorder.close()
    except BaseException:
        recorder.abort()
        raise
    return dict(recorder.counts)


__all__ = [
    'ClosedLoopRun',
    'ReplayError',
    'closed_loop_rollout',
    'config_from_parameters',
    'load_generator_parameters',
        'open_recorder',
    'run_offline',
    'simulate',
]
