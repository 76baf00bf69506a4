"""The one training pipeline: recordings in, certified model file and training report out.

Used by the trainer node and by Python callers alike::

    from stable_vf_ros.trainer.pipeline import TrainerConfig, train_from_recordings
    outcome = train_from_recordings(TrainerConfig(bags=('demo_bag',), output='model.json'))

Steps: check the outputs can be written (an existing model is never replaced unless
``overwrite``); read every recording (:mod:`~stable_vf_ros.recordings.reader`); cut,
differentiate and check them (:mod:`~stable_vf_ros.trainer.demonstrations`); estimate the goal
and goal orientation; learn with :func:`stable_vf_ros.fit`; roll out from the demonstration
starts; stage the model, the YAML report and the PNG as temporary files next to their targets
and only then move them into place.
On any failure the temporary files are removed and nothing is left behind.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import tempfile
import time
import typing
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from stable_vf_ros.core.training import FitOptions
from stable_vf_ros.trainer.demonstrations import (
    AXIS_NAMES,
    Demonstration,
    DifferentiationOptions,
    GoalEstimate,
    SegmentationOptions,
    average_quaternion,
    estimate_goal,
    parse_axes,
    segment_track,
    stack_training_data,
    time_windows_from_flat,
)

LogFunction = Callable[[str], None]
_LEARNER = FitOptions()


class ConfigError(ValueError):
    """A trainer parameter is missing, of the wrong type or inconsistent (the message names it)."""


class CertificateError(ValueError):
    """Training finished but the stability certificate failed; nothing was written."""


def _param(default: Any, description: str) -> Any:
    """Declare a config field with its ROS parameter description."""
    return field(default=default, metadata={'description': description})


@dataclass(frozen=True)
class TrainerConfig:
    """Every trainer parameter with its default (the ROS parameters of ``stable_vf_trainer``).

    The field descriptions (``dataclasses.fields(TrainerConfig)[i].metadata['description']``)
    are the ROS parameter descriptors; ``config/trainer.yaml`` lists the same defaults.
    """

    bags: tuple[str, ...] = _param(
        (), 'Recordings to learn from: rosbag2 directories, .mcap / .db3 files or ROS 1 .bag '
            'files (string list).')
    topic: str = _param(
        '', 'Pose topic (PoseStamped, PoseWithCovarianceStamped, TransformStamped, Odometry); '
            'empty: the only pose-like topic, unless tf_parent/tf_child are set.')
    tf_parent: str = _param('', 'TF parent frame: learn the pose of tf_child in this frame.')
    tf_child: str = _param('', 'TF child frame (the end effector) when reading /tf.')
    axes: tuple[str, ...] = _param(
        ('x', 'y', 'z'), "Position axes the model uses, in order: 2 or 3 of x, y, z, as a list "
                         "(quote them: ['x', 'y']; a bare y is a boolean in ROS YAML) or a "
                         'string such as xy.')
    frame_id: str = _param(
        '', 'Frame the recordings must be in (empty: take it from the recordings, which must '
            'agree).')
    sample_rate: float = _param(
        0.0, 'Rate (Hz) the poses were taken at, for recordings without usable time stamps '
             '(e.g. zero stamps written by a script): pose #i gets the time i / sample_rate '
             '(0: use the recorded stamps).')
    split_gap: float = _param(
        0.5, 'A time gap between poses longer than this (s) separates demonstrations.')
    pause_speed: float = _param(0.01, 'Speed (m/s) below which the end effector is at rest.')
    pause_duration: float = _param(
        0.5, 'A rest at least this long (s) separates demonstrations; rest at the start and '
             'end of each one is trimmed.')
    time_windows: tuple[float, ...] = _param(
        (), 'Explicit demonstrations as [start, end, start, end, ...] in seconds from each '
            "recording's first pose (empty: split by gaps and pauses).")
    min_duration: float = _param(0.2, 'Demonstrations shorter than this (s) are dropped.')
    resample_rate: float = _param(
        0.0, 'Rate (Hz) of the uniform grid demonstrations are resampled to (0: recorded rate).')
    savgol_window: float = _param(
        0.1, 'Savitzky-Golay differentiation window (s).')
    savgol_order: int = _param(2, 'Savitzky-Golay polynomial order.')
    goal_tolerance: float = _param(
        0.01, 'Largest allowed distance (m) of a demonstration end point from the mean goal.')
    align_goals: bool = _param(
        False, 'Translate demonstrations to end at the mean goal instead of failing when they '
               'end further apart than goal_tolerance.')
    # Learner defaults come from FitOptions so that the two cannot drift apart.
    hidden_neurons: int = _param(_LEARNER.hidden_neurons, 'Hidden neurons R of the network.')
    regularization: float = _param(
        _LEARNER.regularization, 'Ridge regularisation epsilon of the readout.')
    samples_per_iteration: int = _param(
        _LEARNER.n_candidates,
        'Candidate constraint samples N_C drawn in the workspace (and on its border) per '
        'iteration.')
    max_iterations: int = _param(
        _LEARNER.max_iterations, 'Cap on constraint-sampling iterations before training fails.')
    workspace_margin: float = _param(
        _LEARNER.workspace_margin,
        'Workspace = bounding box of data and goal grown by this fraction of its largest side '
        'on every side.')
    input_gain: float = _param(
        _LEARNER.input_gain,
        'Scale of the random input weights and biases (inputs normalised to the workspace).')
    seed: int = _param(0, 'Seed of the network weights and of constraint sampling.')
    certify: bool = _param(
        True, 'Prove stability on the whole workspace; if the proof fails nothing is written. '
              'false: skip it and write an uncertified model.')
    output: str = _param('', 'Model file to write (JSON); required.')
    overwrite: bool = _param(False, 'Replace an existing model file and report.')
    report_dir: str = _param(
        '', 'Directory for <model>_report.yaml and .png (empty: next to the model).')
    plot: bool = _param(True, 'Draw the PNG report (false saves about a second).')

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> TrainerConfig:
        """Build a config from loosely typed values (ROS parameters, YAML), checking each.

        Numbers given as integers are accepted for float parameters, a single string for a
        string list; ``None`` (an unset ROS parameter) means the default.

        Raises
        ------
        ConfigError
            Naming the parameter, the expected type and the value received.
        """
        unknown = sorted(set(values) - {spec.name for spec in fields(cls)})
        if unknown:
            raise ConfigError(f'unknown trainer parameter(s): {", ".join(unknown)}')
        hints = typing.get_type_hints(cls)
        coerced = {name: _coerce(name, hints[name], value)
                   for name, value in values.items() if value is not None}
        return cls(**coerced)


def parameter_defaults() -> dict[str, Any]:
    """Return ``{name: default}`` for every trainer parameter, lists as lists (ROS/YAML form)."""
    return {spec.name: list(spec.default) if isinstance(spec.default, tuple) else spec.default
            for spec in fields(TrainerConfig)}


def parameter_descriptions() -> dict[str, str]:
    """Return ``{name: description}`` for every trainer parameter."""
    return {spec.name: spec.metadata['description'] for spec in fields(TrainerConfig)}


def _coerce(name: str, hint: Any, value: Any) -> Any:
    """Convert a parameter value to the type of its field, or raise ConfigError."""
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f'parameter {name}: expected true or false, got {value!r}')
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f'parameter {name}: expected an integer, got {value!r}')
    if hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f'parameter {name}: expected a number, got {value!r}')
    if hint is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f'parameter {name}: expected a string, got {value!r}')
    item = typing.get_args(hint)[0]
    if isinstance(value, str | int | float) and not isinstance(value, bool):
        value = [value]
    if isinstance(value, Mapping | bool) or not hasattr(value, '__iter__'):
        raise ConfigError(f'parameter {name}: expected a list, got {value!r}')
    items = list(value)  # list, tuple, array.array (rclpy arrays) or numpy array
    if item is str and all(isinstance(entry, str) for entry in items):
        return tuple(items)
    if item is float and all(isinstance(entry, int | float) and not isinstance(entry, bool)
                             for entry in items):
        return tuple(float(entry) for entry in items)
    kind = 'strings' if item is str else 'numbers'
    raise ConfigError(f'parameter {name}: expected a list of {kind}, got {value!r}')


@dataclass(frozen=True)
class OutputPaths:
    """Where the outputs go."""

    model: pathlib.Path
    report: pathlib.Path
    plot: pathlib.Path | None

    def all(self) -> list[pathlib.Path]:
        """Return every output path."""
        return [path for path in (self.model, self.report, self.plot) if path is not None]


@dataclass(frozen=True)
class RecordingSummary:
    """What was read from one recording (for the report)."""

    path: str
    topic: str
    frame_id: str
    time_source: str
    n_poses: int
    duration: float
    n_demonstrations: int
    notes: tuple[str, ...]


@dataclass(frozen=True)
class TrainingData:
    """Demonstrations ready for learning, with what the report says about them."""

    recordings: tuple[RecordingSummary, ...]
    goal: GoalEstimate
    goal_orientation: np.ndarray | None
    frame_id: str
    axes: tuple[str, ...]
    notes: tuple[str, ...]

    @property
    def demonstrations(self) -> tuple[Demonstration, ...]:
        """The demonstrations used for training."""
        return self.goal.demonstrations


@dataclass(frozen=True)
class TrainingOutcome:
    """What :func:`train_from_recordings` produced."""

    model: Any
    paths: OutputPaths
    data: TrainingData
    report: dict[str, Any]
    timings: dict[str, float]


def resolve_outputs(config: TrainerConfig) -> OutputPaths:
    """Work out and check the output paths before any work is done.

    Raises
    ------
    ConfigError
        ``output`` empty, its directory (or ``report_dir``) missing, or an output that exists
        without ``overwrite``.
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
    if not config.overwrite:
        existing = [str(path) for path in paths.all() if path.exists()]
        if existing:
            raise ConfigError(f'{", ".join(existing)} already exist(s); set overwrite:=true '
                              'to replace, or choose another output')
    return paths


def load_training_data(config: TrainerConfig, log: LogFunction | None = None) -> TrainingData:
    """Read, segment and check every recording, and estimate the goal.

    Raises
    ------
    ConfigError, RecordingError, DemonstrationError
        With a message naming the recording, topic or parameter at fault.
    """
    from stable_vf_ros.recordings.reader import read_pose_track

    log = log or _silent
    if not config.bags:
        raise ConfigError('parameter bags is empty: give the recordings to learn from, '
                          'e.g. -p "bags:=[/path/to/bag]"')
    if bool(config.tf_parent) != bool(config.tf_child):
        raise ConfigError('set both tf_parent and tf_child (or neither), got '
                          f'tf_parent={config.tf_parent!r} tf_child={config.tf_child!r}')
    if config.topic and config.tf_parent:
        raise ConfigError(f'set either topic ({config.topic!r}) or tf_parent/tf_child, not both')
    axis_columns = parse_axes(config.axes)
    axes = tuple(AXIS_NAMES[column] for column in axis_columns)
    segmentation = SegmentationOptions(
        split_gap=config.split_gap, pause_speed=config.pause_speed,
        pause_duration=config.pause_duration,
        time_windows=time_windows_from_flat(config.time_windows),
        min_duration=config.min_duration)
    differentiation = DifferentiationOptions(
        savgol_window=config.savgol_window, savgol_order=config.savgol_order,
        resample_rate=config.resample_rate)
    if not (np.isfinite(config.sample_rate) and config.sample_rate >= 0.0):
        raise ConfigError(f'sample_rate must be a finite rate >= 0 Hz (0: use the recorded '
                          f'stamps), got {config.sample_rate}')
    if config.sample_rate and config.tf_parent:
        raise ConfigError('sample_rate applies to pose topics, not to TF chains '
                          '(tf_parent/tf_child)')
    if not config.goal_tolerance >= 0.0:
        raise ConfigError(f'goal_tolerance must be >= 0 m, got {config.goal_tolerance}')

    recordings, demonstrations, notes = [], [], []
    frames: dict[str, list[str]] = {}
    for bag in config.bags:
        track = read_pose_track(bag, topic=config.topic or None,
                                tf_parent=config.tf_parent or None,
                                tf_child=config.tf_child or None,
                                sample_rate=config.sample_rate)
        frame = _track_frame(track, config.frame_id)
        frames.setdefault(frame, []).append(str(bag))
        found = segment_track(track, axis_columns, segmentation, differentiation)
        demonstrations.extend(found.demonstrations)
        notes.extend(found.notes)
        stamps = np.asarray(track.stamps)
        recordings.append(RecordingSummary(
            path=str(bag), topic=track.topic, frame_id=frame, time_source=track.time_source,
            n_poses=int(stamps.shape[0]), duration=float(stamps[-1] - stamps[0]),
            n_demonstrations=len(found.demonstrations), notes=tuple(track.notes)))
        log(f'{bag}: {stamps.shape[0]} poses on {track.topic} in {frame!r} '
            f'({track.time_source} time), {len(found.demonstrations)} demonstration(s)')
        for note in (*track.notes, *found.notes):
            log(f'note: {note}')
    if len(frames) > 1:
        listing = '; '.join(f'{frame!r}: {", ".join(paths)}' for frame, paths in frames.items())
        raise ConfigError(f'the recordings are in different frames ({listing}); '
                          'record all demonstrations in one frame')
    goal = estimate_goal(demonstrations, config.goal_tolerance, config.align_goals)
    orientations = [demo.end_orientation for demo in demonstrations
                    if demo.end_orientation is not None]
    goal_orientation = average_quaternion(np.stack(orientations)) if orientations else None
    if goal_orientation is None:
        notes.append('no usable orientations recorded: the model has no goal orientation')
    return TrainingData(recordings=tuple(recordings), goal=goal,
                        goal_orientation=goal_orientation, frame_id=next(iter(frames)),
                        axes=axes, notes=tuple(notes))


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
    import stable_vf_ros

    log = log or _silent
    x, v = stack_training_data(data.demonstrations)
    log(f'learning from {x.shape[0]} samples, d = {x.shape[1]} ({", ".join(data.axes)}), '
        f'R = {config.hidden_neurons}, epsilon = {config.regularization:g}, '
        f'N_C = {config.samples_per_iteration}'
        f'{", with certificate" if config.certify else ", no certificate"}')
    model = stable_vf_ros.fit(
        x, v, data.goal.goal, workspace=None, seed=config.seed, certify=config.certify,
        frame_id=data.frame_id, units='m', axes=data.axes,
        goal_orientation=data.goal_orientation, hidden_neurons=config.hidden_neurons,
        regularization=config.regularization, n_candidates=config.samples_per_iteration,
        max_iterations=config.max_iterations, workspace_margin=config.workspace_margin,
        input_gain=config.input_gain, progress=log)
    report = model.report
    log(f'learned in {report.get("timings", {}).get("total", float("nan")):.2f} s: '
        f'{report.get("iterations")} iteration(s), #U1 = {report.get("n_U1")}, '
        f'#U2 = {report.get("n_U2")}, E_tr = {report.get("E_tr", float("nan")):.3g}, '
        f'S/N_s = {report.get("S_over_Ns")}; {certificate_statement(model)}')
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
    from stable_vf_ros.trainer import report as report_module

    log = log or _silent
    timings: dict[str, float] = {}
    started = time.perf_counter()
    paths = resolve_outputs(config)
    data = load_training_data(config, log)
    timings['read_and_preprocess_s'] = time.perf_counter() - started
    log(_describe_data(data))

    stage = time.perf_counter()
    model = fit_model(config, data, log)
    timings['fit_s'] = time.perf_counter() - stage
    if config.certify and not bool(model.certified):
        raise CertificateError(
            'the stability certificate failed: ' + certificate_statement(model) +
            '. Nothing was written. Try more regularization, fewer hidden_neurons or a larger '
            'max_iterations; certify:=false writes the model without a certificate')

    stage = time.perf_counter()
    reproductions = report_module.reproduce(model, data.demonstrations)
    report = report_module.build_report(config, data, model, reproductions, paths, timings)
    with _staged(paths, config.overwrite) as staged:
        model.save(staged[paths.model], overwrite=True)
        if paths.plot is not None:
            report_module.plot_report(staged[paths.plot], model, data, reproductions)
        timings['report_s'] = time.perf_counter() - stage
        timings['total_s'] = time.perf_counter() - started
        report['timings'] = {key: round(value, 4) for key, value in timings.items()}
        report_module.write_report_yaml(staged[paths.report], report)
    log(f'wrote {paths.model} and {paths.report}'
        + (f' and {paths.plot}' if paths.plot else '')
        + f' in {timings["total_s"]:.2f} s ({certificate_statement(model)})')
    return TrainingOutcome(model=model, paths=paths, data=data, report=report, timings=timings)


def _describe_data(data: TrainingData) -> str:
    """One log line about the demonstrations and the goal."""
    demos = data.demonstrations
    return (f'{len(demos)} demonstration(s), {sum(d.n_samples for d in demos)} samples, '
            f'{sum(d.duration for d in demos):.2f} s in frame {data.frame_id!r}; goal '
            f'{np.round(data.goal.goal, 4).tolist()} (end-point spread {data.goal.spread:.4g} m'
            f'{", aligned" if data.goal.aligned else ""})')


def certificate_statement(model: Any) -> str:
    """Return the model certificate's one-line statement (or that there is none)."""
    certificate = model.certificate or {}
    if certificate.get('statement'):
        return str(certificate['statement'])
    return 'certified' if model.certified else 'no certificate (certify is false)'


@contextlib.contextmanager
def _staged(paths: OutputPaths, overwrite: bool) -> Iterator[dict[pathlib.Path, pathlib.Path]]:
    """Yield a temporary path beside every output; move them all into place on success.

    Without ``overwrite`` an output that appeared meanwhile is not replaced (hard link, which
    fails on an existing name). If anything fails, every temporary file and every output
    already moved in this call is removed, and with ``overwrite`` the files they replaced are
    put back (kept as hard-linked backups until the end).
    """
    staged: dict[pathlib.Path, pathlib.Path] = {}
    committed: list[pathlib.Path] = []
    backups: dict[pathlib.Path, pathlib.Path] = {}
    try:
        for path in paths.all():
            handle, name = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp',
                                            dir=path.parent)
            os.close(handle)
            staged[path] = pathlib.Path(name)
        yield staged
        mode = _default_file_mode()
        if overwrite:
            backups = _back_up(staged)
        for path, temporary in staged.items():
            # mkstemp makes 0600 files; outputs get the permissions open() would give them.
            os.chmod(temporary, mode)
            _commit(temporary, path, overwrite)
            committed.append(path)
    except BaseException:
        for path in committed:
            path.unlink(missing_ok=True)
        for path, backup in backups.items():
            # rename() between two links of one file does nothing: that output was never
            # replaced, so the backup is simply dropped (in finally).
            if not (path.exists() and os.path.samefile(path, backup)):
                os.replace(backup, path)  # what the user had comes back
        raise
    finally:
        for temporary in [*staged.values(), *backups.values()]:
            temporary.unlink(missing_ok=True)


def _back_up(staged: dict[pathlib.Path, pathlib.Path]) -> dict[pathlib.Path, pathlib.Path]:
    """Hard-link every existing output to a backup name beside it (cheap, same inode)."""
    backups: dict[pathlib.Path, pathlib.Path] = {}
    for path, temporary in staged.items():
        if path.exists():
            backup = temporary.with_name(temporary.name + '.previous')
            os.link(path, backup)
            backups[path] = backup
    return backups


def _commit(temporary: pathlib.Path, path: pathlib.Path, overwrite: bool) -> None:
    """Move ``temporary`` to ``path`` atomically; without ``overwrite`` never replace a file."""
    if overwrite:
        os.replace(temporary, path)
        return
    try:
        os.link(temporary, path)
    except FileExistsError:
        raise ConfigError(f'{path} appeared while training; not replaced (overwrite is '
                          'false)') from None
    except OSError:
        # File systems without hard links: the pre-check in resolve_outputs has to do.
        if path.exists():
            raise ConfigError(f'{path} exists; not replaced (overwrite is false)') from None
        os.replace(temporary, path)


def _default_file_mode() -> int:
    """Return the mode a new file gets from ``open`` under the current umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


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
