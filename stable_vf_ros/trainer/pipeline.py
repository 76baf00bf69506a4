"""The one training pipeline: recordings in, certified model file and training report out.

Used by the trainer node and by Python callers alike::

    from stable_vf_ros.trainer.pipeline import TrainerConfig, train_from_recordings
    outcome = train_from_recordings(TrainerConfig(bags=('demo_bag',), output='model.json'))

Steps: check the outputs can be written (an existing model is never replaced unless
``overwrite``); choose the space (``space:=auto``: joint or task, from what the recordings
hold); read every recording (:mod:`~stable_vf_ros.recordings.reader`); cut,
differentiate and check them (:mod:`~stable_vf_ros.trainer.demonstrations`); estimate the goal
and goal orientation; learn with :func:`stable_vf_ros.fit`; roll out from the demonstration
starts; stage the model, the YAML report and the PNG as temporary files next to their targets
and only then move them into place.
On any failure the temporary files are removed and nothing is left behind.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from stable_vf_ros.core import signing
from stable_vf_ros.core.files import refuse_dangling_symlink
from stable_vf_ros.core.obstacles import Obstacle, ObstacleError, read_obstacles_file
from stable_vf_ros.core.training import fit
from stable_vf_ros.trainer import outputs
from stable_vf_ros.trainer import report as report_module
from stable_vf_ros.trainer.config import (
    ConfigError,
    TrainerConfig,
    parameter_defaults,
    parameter_descriptions,
)
from stable_vf_ros.trainer.data import OutputPaths, RecordingSummary, TrainingData
from stable_vf_ros.trainer.demonstrations import (
    AXIS_NAMES,
    DifferentiationOptions,
    SegmentationOptions,
    average_quaternion,
    describe_run,
    estimate_goal,
    parse_axes,
    segment_track,
    stack_training_data,
    time_windows_from_flat,
)
from stable_vf_ros.trainer.omega import choose_omega
from stable_vf_ros.trainer.orientation import (
    ROTATION_AXES,
    choose_orientation,
    goal_orientation_checked,
    pose_demonstrations,
    pose_omega,
)

LogFunction = Callable[[str], None]


class CertificateError(ValueError):
    """Training finished but the stability certificate failed; nothing was written."""


@dataclass(frozen=True)
class TrainingOutcome:
    """What :func:`train_from_recordings` produced."""

    model: Any
    paths: OutputPaths
    data: TrainingData
    report: dict[str, Any]
    timings: dict[str, float]


def resolve_outputs(config: TrainerConfig, log: LogFunction | None = None) -> OutputPaths:
    """Work out and check the output paths before any work is done.

    Leftovers of an interrupted run for the same outputs are cleaned up first
    (:func:`~stable_vf_ros.trainer.outputs.recover`; what was done is logged).

    Raises
    ------
    ConfigError
        ``output`` empty, its directory (or ``report_dir``) missing or not writable, an
        output that exists (a file or a symlink) without ``overwrite``, or one that is a
        dangling symlink (with or without ``overwrite``).
    """
    if not config.output.strip():
        raise ConfigError('parameter output is empty: set the model file to write, '
                          'e.g. -p output:=/tmp/model.json')
    model = pathlib.Path(config.output).expanduser().absolute()
    report_dir = (pathlib.Path(config.report_dir).expanduser().absolute() if config.report_dir
                  else model.parent)
    for directory, what in ((model.parent, 'output'), (report_dir, 'report_dir')):
        if not directory.is_dir():
            raise ConfigError(f'{what}: directory {directory} does not exist')
    if model.is_dir():
        raise ConfigError(f'output {model} is a directory; give a file name')
    paths = OutputPaths(model=model, report=report_dir / f'{model.stem}_report.yaml',
                        plot=report_dir / f'{model.stem}_report.png' if config.plot else None)
    try:
        outputs.check_writable(paths)
    except outputs.OutputError as error:
        raise ConfigError(str(error)) from None
    for note in outputs.recover(paths):
        (log or _silent)(f'note: {note}')
    for path in paths.all():
        try:
            refuse_dangling_symlink(path)
        except FileExistsError as error:
            raise ConfigError(f'output {error}') from None
    existing = [path for path in paths.all() if os.path.lexists(path)]
    if existing and not config.overwrite:
        raise ConfigError(f'{", ".join(map(str, existing))} already exist(s); set '
                          'overwrite:=true to replace, or choose another output')
    for path in existing:
        if path.is_symlink():
            (log or _silent)(f'note: {path} is a symlink to {os.readlink(path)}: the link is '
                             'replaced by the new file, its target is left as it is')
    return paths


#: A joint whose recorded positions span less than this (its units) does not move.
JOINT_MOTION = 1e-2


def _report_obstacles(config: TrainerConfig) -> list[Obstacle]:
    """Return the obstacles to draw in the report (``report_obstacles``), read before any work."""
    if not config.report_obstacles:
        return []
    try:
        return read_obstacles_file(config.report_obstacles)
    except ObstacleError as error:
        raise ConfigError(f'parameter report_obstacles: {error}') from None


def load_training_data(config: TrainerConfig, log: LogFunction | None = None) -> TrainingData:
    """Read, segment and check every recording, estimate the goal and choose Omega.

    Raises
    ------
    ConfigError, RecordingError, DemonstrationError
        With a message naming the recording, topic or parameter at fault.
    """
    log = log or _silent
    if not config.bags:
        raise ConfigError('parameter bags is empty: give the recordings to learn from, '
                          'e.g. -p "bags:=[/path/to/bag]"')
    segmentation = SegmentationOptions(
        split_gap=config.split_gap, pause_speed=config.pause_speed,
        pause_duration=config.pause_duration,
        time_windows=time_windows_from_flat(config.time_windows),
        min_duration=config.min_duration, pause_angular_speed=config.pause_angular_speed)
    differentiation = DifferentiationOptions(
        savgol_window=config.savgol_window, savgol_order=config.savgol_order,
        resample_rate=config.resample_rate)
    space, notes = choose_space(config, log)
    config = dataclasses.replace(config, space=space)
    if config.space == 'joint' and config.orientation == 'learned':
        raise ConfigError('orientation:=learned applies to task space (poses), not to '
                          f'space:={config.space}')
    if config.space == 'joint':
        tracks, axes, axis_columns = _read_joint_tracks(config, log)
    else:
        tracks, axes, axis_columns = _read_pose_tracks(config)

    runs, found_runs = [], []
    frames: dict[str, list[str]] = {}
    for bag, track in zip(config.bags, tracks, strict=True):
        frame = (config.frame_id if config.space == 'joint'
                 else _track_frame(track, config.frame_id))
        frames.setdefault(frame, []).append(str(bag))
        found = segment_track(track, axis_columns, segmentation, differentiation)
        runs.extend(found.demonstrations)
        found_runs.append(found.demonstrations)
        notes.extend(found.notes)
        stamps = np.asarray(track.stamps)
        log(f'{bag}: {stamps.shape[0]} {"joint states" if track.names else "poses"} on '
            f'{track.topic} in {frame!r} ({track.time_source} time), '
            f'{len(found.demonstrations)} run(s) between rests')
        for note in (*track.notes, *found.notes):
            log(f'note: {note}')
    if len(frames) > 1:
        listing = '; '.join(f'{frame!r}: {", ".join(paths)}' for frame, paths in frames.items())
        raise ConfigError(f'the recordings are in different frames ({listing}); '
                          'record all demonstrations in one frame')
    units = tracks[0].units
    goal = estimate_goal(runs, config.goal_tolerance, config.align_goals, config.goal,
                         units=units)
    log(f'goal {np.round(goal.goal, 4).tolist()} ({goal.chosen_by}): '
        f'{len(goal.demonstrations)} of {len(runs)} run(s) are demonstrations')
    for dropped in goal.dropped:
        line = f'dropped run {describe_run(dropped.number, dropped.run)}: {dropped.reason}'
        notes.append(line)
        log(f'note: {line}')
    dropped_numbers = {dropped.number for dropped in goal.dropped}
    recordings, first = [], 0
    for bag, track, found_in_bag in zip(config.bags, tracks, found_runs, strict=True):
        stamps = np.asarray(track.stamps)
        numbers = range(first, first + len(found_in_bag))
        first += len(found_in_bag)
        recordings.append(RecordingSummary(
            path=str(bag), topic=track.topic,
            frame_id=next(iter(frames)),
            time_source=track.time_source, n_poses=int(stamps.shape[0]),
            duration=float(stamps[-1] - stamps[0]),
            n_demonstrations=sum(number not in dropped_numbers for number in numbers),
            notes=tuple(track.notes), n_runs=len(found_in_bag)))
    orientations = [demo.end_orientation for demo in goal.demonstrations
                    if demo.end_orientation is not None]
    goal_orientation = average_quaternion(np.stack(orientations)) if orientations else None
    space = config.space
    if space == 'task':
        choice = choose_orientation(config.orientation, goal.demonstrations, goal_orientation)
        log(f'orientation: {choice.mode} ({choice.reason})')
        if choice.mode == 'learned':
            assert goal_orientation is not None  # choose_orientation needs it for 'learned'
            goal_orientation = goal_orientation_checked(
                goal.demonstrations, config.goal_angle_tolerance, config.align_goals)
            goal = pose_demonstrations(goal, goal_orientation, differentiation)
            axes, space = (*axes, *ROTATION_AXES), 'pose'
    if space == 'pose':
        omega = pose_omega(goal.demonstrations, goal.goal, axes, margin=config.workspace_margin,
                           workspace_low=config.workspace_low,
                           workspace_high=config.workspace_high)
    else:
        omega = choose_omega(goal.demonstrations, goal.goal, axes,
                             margin=config.workspace_margin, workspace_low=config.workspace_low,
                             workspace_high=config.workspace_high,
                             joint_lower=config.joint_lower, joint_upper=config.joint_upper)
    log(f'workspace Omega from {omega.source}: [{np.round(omega.workspace.low, 4).tolist()}, '
        f'{np.round(omega.workspace.high, 4).tolist()}]')
    if goal_orientation is None and config.space == 'task':
        notes.append('no usable orientations recorded: the model has no goal orientation')
    return TrainingData(recordings=tuple(recordings), goal=goal,
                        goal_orientation=goal_orientation, frame_id=next(iter(frames)),
                        axes=axes, notes=tuple(notes), omega=omega, space=space, units=units)


def choose_space(config: TrainerConfig, log: LogFunction) -> tuple[str, list[str]]:
    """Return the space to learn in (``space:=auto``: from what the recordings hold) and notes.

    ``auto``: task space with ``tf_parent`` / ``tf_child``, or when the ``topic`` parameter
    names a pose topic; joint space when it names a JointState topic. Without them, each
    recording decides: a pose topic makes it task space (noted when it also has joint
    states), joint states without one joint space; all recordings must agree.

    Raises
    ------
    RecordingError
        A recording with neither poses nor joint states (naming what it has).
    ConfigError
        Recordings that hold different things.
    """
    if config.space != 'auto':
        return config.space, []
    if config.tf_parent or config.tf_child:
        log('space: task (space:=auto: tf_parent/tf_child read the pose from TF)')
        return 'task', []
    from stable_vf_ros.recordings.reader import (
        JOINT_STATE,
        POSE_TYPES,
        RecordingError,
        topic_kinds,
    )

    chosen: dict[str, list[tuple[str, str]]] = {}  # space -> (recording, why)
    notes: list[str] = []
    for bag in config.bags:
        kinds = topic_kinds(bag)
        if config.topic:
            space = 'joint' if config.topic in kinds.joint_states else 'task'
            why = f'topic {config.topic} is a {"JointState" if space == "joint" else "pose"} topic'
        elif kinds.poses:
            space, why = 'task', f'{kinds.poses[0][0]} is a pose topic'
            if kinds.joint_states:
                notes.append(f'{bag} also has joint states ({", ".join(kinds.joint_states)}): '
                             'space:=joint learns them instead of the poses')
        elif kinds.joint_states:
            space = 'joint'
            why = f'{kinds.joint_states[0]} is a JointState topic, and there is no pose topic'
            if kinds.tf:
                notes.append(f'{bag} also has TF ({", ".join(kinds.tf)}): tf_parent and '
                             'tf_child learn the pose of a frame instead of the joints')
        elif not (kinds.tf or kinds.others):
            space, why = 'task', 'an empty recording'  # the reader says so, precisely
        else:
            hint = ('; it has TF: pass tf_parent and tf_child to learn the pose of a frame'
                    if kinds.tf else '')
            raise RecordingError(
                f'{bag}: no pose topic ({", ".join(POSE_TYPES)}) and no {JOINT_STATE} '
                f'topic to learn from; it has {kinds.describe()}{hint}')
        chosen.setdefault(space, []).append((str(bag), why))
    if len(chosen) > 1:
        listing = '; '.join(f'{space} space for '
                            + ', '.join(f'{bag} ({why})' for bag, why in found)
                            for space, found in chosen.items())
        raise ConfigError(f'space:=auto: the recordings hold different things: {listing}; set '
                          'space:=task or space:=joint')
    ((space, found),) = chosen.items()
    log(f'space: {space} (space:=auto: {found[0][1]})')
    for note in notes:
        log(f'note: {note}')
    return space, notes


def _read_pose_tracks(config: TrainerConfig) -> tuple[list[Any], tuple[str, ...], tuple[int, ...]]:
    """Task space: read the pose track of every recording; return tracks, axes, columns."""
    from stable_vf_ros.recordings.reader import read_pose_track

    if bool(config.tf_parent) != bool(config.tf_child):
        raise ConfigError('set both tf_parent and tf_child (or neither), got '
                          f'tf_parent={config.tf_parent!r} tf_child={config.tf_child!r}')
    if config.topic and config.tf_parent:
        raise ConfigError(f'set either topic ({config.topic!r}) or tf_parent/tf_child, not both')
    if config.sample_rate and config.tf_parent:
        raise ConfigError('sample_rate applies to pose topics, not to TF chains '
                          '(tf_parent/tf_child)')
    for name in ('joints', 'joint_lower', 'joint_upper'):
        if getattr(config, name):
            raise ConfigError(f'parameter {name} applies to joint space: set space:=joint')
    axis_columns = parse_axes(config.axes)
    # Jumps are judged by the segmentation: one between two rests is a paused recording.
    tracks = [read_pose_track(bag, topic=config.topic or None,
                              tf_parent=config.tf_parent or None,
                              tf_child=config.tf_child or None, sample_rate=config.sample_rate,
                              keep_jumps=True)
              for bag in config.bags]
    return tracks, tuple(AXIS_NAMES[column] for column in axis_columns), axis_columns


def _read_joint_tracks(config: TrainerConfig, log: LogFunction,
                       ) -> tuple[list[Any], tuple[str, ...], tuple[int, ...]]:
    """Joint space: read the JointState track of every recording; return tracks, joints, columns.

    Without ``joints`` every recording must name the same joints in the same order, and the
    model takes those that move (span more than :data:`JOINT_MOTION`) in any recording.
    """
    from stable_vf_ros.recordings.reader import read_joint_track

    if config.tf_parent or config.tf_child:
        raise ConfigError('tf_parent/tf_child read poses: joint space (space:=joint) reads a '
                          'sensor_msgs/JointState topic')
    tracks = [read_joint_track(bag, topic=config.topic or None, joints=config.joints,
                               sample_rate=config.sample_rate, keep_jumps=True)
              for bag in config.bags]
    names = tracks[0].names
    for bag, track in zip(config.bags, tracks, strict=True):
        if track.names != names:
            raise ConfigError(f'{bag} ({track.topic}) names the joints {list(track.names)}, '
                              f'{config.bags[0]} names {list(names)}: set joints to the ones '
                              'to learn')
    if config.joints:
        return tracks, names, tuple(range(len(names)))
    spans = np.max([np.ptp(np.asarray(track.positions), axis=0) for track in tracks], axis=0)
    moving = tuple(int(k) for k in np.flatnonzero(spans > JOINT_MOTION))
    if len(moving) < 2:
        raise ConfigError(f'only {len(moving)} of the joints {list(names)} move by more than '
                          f'{JOINT_MOTION:g} (spans {np.round(spans, 4).tolist()}); the model '
                          'needs 2 or more: set joints')
    still = [names[k] for k in range(len(names)) if k not in moving]
    log(f'joints: learning {[names[k] for k in moving]} (the ones that move)'
        + (f'; leaving out {still} (they span less than {JOINT_MOTION:g})' if still else ''))
    return tracks, tuple(names[k] for k in moving), moving


def _track_frame(track: Any, required: str) -> str:
    """Return the track's frame, checked against the ``frame_id`` parameter."""
    frame = str(track.frame_id)
    where = f'{track.source} ({track.topic})'
    if not frame:
        if required:
            return required
        raise ConfigError(f'{where}: the poses carry no frame_id; set the frame_id parameter '
                          'to the frame they were recorded in')
    if required and frame != required:
        raise ConfigError(f'{where}: poses are in frame {frame!r}, but frame_id is '
                          f'{required!r}')
    return frame


def fit_model(config: TrainerConfig, data: TrainingData, log: LogFunction | None = None) -> Any:
    """Learn the field with :func:`stable_vf_ros.fit` on the prepared demonstrations."""
    log = log or _silent
    x, v = stack_training_data(data.demonstrations)
    log(f'learning from {x.shape[0]} samples, d = {x.shape[1]} ({", ".join(data.axes)}), '
        f'R = {config.hidden_neurons}, epsilon = {config.regularization:g}, '
        f'N_C = {config.samples_per_iteration}, Lyapunov candidate {config.lyapunov}'
        f'{", with certificate" if config.certify else ", no certificate"}')
    model = fit(
        x, v, data.goal.goal, workspace=None if data.omega is None else data.omega.workspace,
        seed=config.seed, certify=config.certify, frame_id=data.frame_id, units=data.units,
        axes=data.axes, space=data.space,
        goal_orientation=data.goal_orientation, hidden_neurons=config.hidden_neurons,
        regularization=config.regularization, n_candidates=config.samples_per_iteration,
        max_iterations=config.max_iterations, workspace_margin=config.workspace_margin,
        input_gain=config.input_gain, lyapunov=config.lyapunov, proof=config.proof,
        progress=log,
        **({} if config.tube_samples < 0 else {'tube_samples': config.tube_samples}))
    if config.joint_lower:
        # Stored with the model (the report is part of the checksummed file): the generator
        # keeps a moved Omega inside them.
        model.report['joint_limits'] = {'lower': list(config.joint_lower),
                                        'upper': list(config.joint_upper)}
    report = model.report
    log(f'learned in {report.get("timings", {}).get("total", float("nan")):.2f} s: '
        f'{report.get("iterations")} iteration(s), #U1 = {report.get("n_U1")}, '
        f'#U2 = {report.get("n_U2")}, E_tr = {report.get("E_tr", float("nan")):.3g}, '
        f'S/N_s = {report.get("S_over_Ns")}')
    # The one certificate line; the full statement goes to the report.
    log(f'certificate: {model.certificate_brief()}')
    return model


def train_from_recordings(config: TrainerConfig, *,
                          log: LogFunction | None = None) -> TrainingOutcome:
    """Train a model from recordings and write the model file and the training report.

    Parameters
    ----------
    config : TrainerConfig
        Every setting; ``bags`` and ``output`` are required.
    log : callable, optional
        Receives one progress line at a time (the node passes its logger).

    Returns
    -------
    TrainingOutcome
        The model, where the files went, the data and the report.

    Raises
    ------
    ConfigError, RecordingError, DemonstrationError, TrainingError
        Bad parameters or unusable recordings (``ValueError`` subclasses); nothing is written.
    CertificateError
        ``certify`` is true and the stability proof failed; nothing is written.
    """
    log = log or _silent
    timings: dict[str, float] = {}
    started = time.perf_counter()
    paths = resolve_outputs(config, log)
    obstacles = _report_obstacles(config)
    signing_key = signing.load_key(config.signing_key_file) if config.signing_key_file else None
    data = load_training_data(config, log)
    timings['read_and_preprocess_s'] = time.perf_counter() - started
    log(_describe_data(data))

    stage = time.perf_counter()
    model = fit_model(config, data, log)
    timings['fit_s'] = time.perf_counter() - stage
    if config.certify and not bool(model.certified):
        raise CertificateError(
            'the stability certificate failed: ' + model.certificate_statement() +
            '. Nothing was written. Try more regularization, fewer hidden_neurons or a larger '
            'max_iterations; certify:=false writes the model without a certificate')

    stage = time.perf_counter()
    reproductions = report_module.reproduce(model, data.demonstrations)
    report = report_module.build_report(config, data, model, reproductions, paths, timings)
    with outputs.output_set(paths, overwrite=config.overwrite) as staged:
        model.save(staged[paths.model], overwrite=True, signing_key=signing_key)
        report['files']['signed_with_key'] = (None if signing_key is None
                                              else signing.key_id(signing_key))
        report['files']['model_sha256'] = hashlib.sha256(
            staged[paths.model].read_bytes()).hexdigest()
        if paths.plot is not None:
            report_module.plot_report(staged[paths.plot], model, data, reproductions,
                                      obstacles=obstacles)
        timings['report_s'] = time.perf_counter() - stage
        timings['total_s'] = time.perf_counter() - started
        report['timings'] = {key: round(value, 4) for key, value in timings.items()}
        report_module.write_report_yaml(staged[paths.report], report)
    log(f'wrote {paths.model} and {paths.report}'
        + (f' and {paths.plot}' if paths.plot else '')
        + f' in {timings["total_s"]:.2f} s')
    return TrainingOutcome(model=model, paths=paths, data=data, report=report, timings=timings)


def _describe_data(data: TrainingData) -> str:
    """One log line about the demonstrations and the goal."""
    demos = data.demonstrations
    return (f'{len(demos)} demonstration(s), {sum(d.n_samples for d in demos)} samples, '
            f'{sum(d.duration for d in demos):.2f} s in frame {data.frame_id!r}; goal '
            f'{np.round(data.goal.goal, 4).tolist()} (end-point spread {data.goal.spread:.4g} '
            f'{data.units}'
            f'{", aligned" if data.goal.aligned else ""})')


def _silent(_message: str) -> None:
    """Discard a log line."""


__all__ = [
    'CertificateError',
    'ConfigError',
    'OutputPaths',
    'TrainerConfig',
    'TrainingData',
    'TrainingOutcome',
    'load_training_data',
    'parameter_defaults',
    'parameter_descriptions',
    'resolve_outputs',
    'train_from_recordings',
]
