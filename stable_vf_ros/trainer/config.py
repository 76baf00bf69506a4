"""Trainer settings: the single source of every trainer parameter's default and range."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from stable_vf_ros.core.settings import (
    SettingError,
    check_all,
    defaults,
    descriptions,
    from_values,
    setting,
)
from stable_vf_ros.core.training import (
    AUTO_TUBE,
    LYAPUNOV_CHOICES,
    MAX_TUBE_SAMPLES,
    PROOF_CHOICES,
    FitOptions,
)

_LEARNER = FitOptions()
#: What the ``space`` parameter takes.
SPACES = ('auto', 'task', 'joint')


class ConfigError(SettingError):
    """A trainer parameter is missing, of the wrong type or inconsistent (the message names it)."""


@dataclass(frozen=True)
class TrainerConfig:
    """Every trainer parameter with its default (the ROS parameters of ``stable_vf_trainer``).

    Declared with :func:`~stable_vf_ros.core.settings.setting`: the ROS parameters (all
    read-only: the trainer runs once), ``config/trainer.yaml`` and the README table come from
    these fields. Learner defaults come from :class:`~stable_vf_ros.core.training.FitOptions`
    so that the two cannot drift apart.
    """

    bags: tuple[str, ...] = setting(
        (),
        'Recordings to learn from: rosbag2 directories, .mcap / .db3 files or ROS 1 .bag '
        'files (string list).',
        read_only=True,
    )
    topic: str = setting(
        '',
        'Pose topic (PoseStamped, PoseWithCovarianceStamped, TransformStamped, Odometry); '
        'empty: the only pose-like topic, unless tf_parent/tf_child are set.',
        read_only=True,
    )
    tf_parent: str = setting(
        '', 'TF parent frame: learn the pose of tf_child in this frame.', read_only=True
    )
    tf_child: str = setting(
        '', 'TF child frame (the end effector) when reading /tf.', read_only=True
    )
    space: str = setting(
        'auto',
        "What the model learns: 'task' (positions of a pose topic or TF chain, metres), "
        "'joint' (positions of a sensor_msgs/JointState topic, the joints' units, normally "
        "rad; topic empty: the only JointState topic) or 'auto' (joint when the recordings "
        'have joint states and no pose topic, else task; topic or tf_parent decide when set; '
        'the trainer logs which). In joint space the speed and distance parameters are in '
        'the joints\' units.',
        choices=SPACES,
        read_only=True,
    )
    orientation: str = setting(
        'auto',
        "Task space: 'learned' (one coupled field of the position and the rotation vector "
        "r = log(q_goal^-1 q): the model space is 'pose' and the generator commands the "
        "learned angular velocity), 'goal_law' (position only; the generator turns to the "
        "goal orientation by its fixed law) or 'auto' (learned when the demonstrations turn "
        'by more than 5 deg from the goal orientation; the trainer logs which and why).',
        choices=('auto', 'learned', 'goal_law'),
        read_only=True,
    )
    goal_angle_tolerance: float = setting(
        10.0,
        'Learned orientation: largest allowed angle (deg) of a demonstration end orientation '
        'from the mean goal orientation (align_goals measures each demonstration from its own '
        'end orientation instead).',
        low=0.0,
        read_only=True,
    )
    joints: tuple[str, ...] = setting(
        (),
        'Joint space: the joints the model uses, in order (empty: every joint that moves in '
        'the recordings, in message order; the trainer logs which).',
        read_only=True,
    )
    joint_lower: tuple[float, ...] = setting(
        (),
        'Joint space: lower joint limits, one per model joint (empty: none). Omega is clipped '
        'to the limits; demonstrations outside them are an error.',
        read_only=True,
    )
    joint_upper: tuple[float, ...] = setting(
        (), 'Joint space: upper joint limits, one per model joint (empty: none).', read_only=True
    )
    workspace_low: tuple[float, ...] = setting(
        (),
        "Omega's lower corner in the model's axes (empty: from the data and "
        'workspace_margin); set together with workspace_high. Demonstrations and goal must '
        'lie inside.',
        read_only=True,
    )
    workspace_high: tuple[float, ...] = setting(
        (), "Omega's upper corner in the model's axes (empty: from the data).", read_only=True
    )
    axes: tuple[str, ...] = setting(
        ('x', 'y', 'z'),
        'Position axes the model uses, in order: 2 or 3 of x, y, z, as a list '
        "(quote them: ['x', 'y']; a bare y is a boolean in ROS YAML) or a "
        'string such as xy.',
        read_only=True,
    )
    frame_id: str = setting(
        '',
        'Frame the recordings must be in (empty: take it from the recordings, which must agree).',
        read_only=True,
    )
    sample_rate: float = setting(
        0.0,
        'Rate (Hz) the poses were taken at, for recordings without usable time stamps '
        '(e.g. zero stamps written by a script): pose #i gets the time i / sample_rate '
        '(0: use the recorded stamps).',
        low=0.0,
        read_only=True,
    )
    split_gap: float = setting(
        0.5,
        'A time gap between poses longer than this (s) separates demonstrations.',
        low=0.0,
        low_inclusive=False,
        read_only=True,
    )
    pause_speed: float = setting(
        0.01, 'Speed below which the end effector is at rest, m/s (joint space: rad/s).',
        low=0.0, read_only=True
    )
    pause_angular_speed: float = setting(
        0.05,
        'Angular speed (rad/s) below which the end effector is at rest as well (recordings '
        'with orientations; a turn in place is motion). 0: only the speed counts.',
        low=0.0,
        read_only=True,
    )
    pause_duration: float = setting(
        0.5,
        'A rest at least this long (s) separates demonstrations; rest at the start and '
        'end of each one is trimmed.',
        low=0.0,
        low_inclusive=False,
        read_only=True,
    )
    time_windows: tuple[float, ...] = setting(
        (),
        'Explicit demonstrations as [start, end, start, end, ...] in seconds from each '
        "recording's first pose (empty: split by gaps and pauses).",
        read_only=True,
    )
    min_duration: float = setting(
        0.2, 'Demonstrations shorter than this (s) are dropped.', low=0.0, read_only=True
    )
    resample_rate: float = setting(
        0.0,
        'Rate (Hz) of the uniform grid demonstrations are resampled to (0: recorded rate).',
        low=0.0,
        read_only=True,
    )
    savgol_window: float = setting(
        0.1,
        'Savitzky-Golay differentiation window (s).',
        low=0.0,
        low_inclusive=False,
        read_only=True,
    )
    savgol_order: int = setting(
        2, 'Savitzky-Golay polynomial order.', low=1, high=10, read_only=True
    )
    goal_tolerance: float = setting(
        0.01,
        'Largest allowed distance (m; joint space: rad) of a demonstration end point from the '
        'goal. A run between rests that ends further away (a move back to a start in a '
        'teaching session) is not a demonstration: it is dropped and listed in the report.',
        low=0.0,
        read_only=True,
    )
    goal: tuple[float, ...] = setting(
        (),
        "The goal position, one value per entry of axes (joint space: per model joint), in "
        "the recordings' frame (empty: the mean end point of the demonstrations, or when the "
        'runs end at different places the end point most runs share within goal_tolerance, '
        'ties to the later run).',
        read_only=True,
    )
    align_goals: bool = setting(
        False,
        'Keep every run between rests as a demonstration and translate each to end at the '
        'goal (the mean end point, or goal) instead of dropping the runs that end elsewhere.',
        read_only=True,
    )
    hidden_neurons: int = setting(
        _LEARNER.hidden_neurons,
        'Hidden neurons R of the network.',
        low=1,
        high=100_000,
        read_only=True,
    )
    regularization: float = setting(
        _LEARNER.regularization,
        'Ridge regularisation epsilon of the readout.',
        low=0.0,
        low_inclusive=False,
        read_only=True,
    )
    samples_per_iteration: int = setting(
        _LEARNER.n_candidates,
        'Candidate constraint samples N_C drawn in the workspace (and on its border) per '
        'iteration.',
        low=1,
        read_only=True,
    )
    max_iterations: int = setting(
        _LEARNER.max_iterations,
        'Cap on constraint-sampling iterations before training fails.',
        low=1,
        read_only=True,
    )
    workspace_margin: float = setting(
        _LEARNER.workspace_margin,
        'Workspace = bounding box of data and goal grown by this fraction of its largest side '
        'on every side.',
        low=0.0,
        low_inclusive=False,
        read_only=True,
    )
    input_gain: float = setting(
        _LEARNER.input_gain,
        'Scale of the random input weights and biases (inputs normalised to the workspace).',
        low=0.0,
        low_inclusive=False,
        read_only=True,
    )
    lyapunov: str = setting(
        _LEARNER.lyapunov,
        'Lyapunov candidate: auto (2-D: two neural candidates, the tube one and the cost-to-go '
        'one, each read out with tube samples that lead back to the demonstrations; the '
        'certified one whose reproductions of the training demonstrations follow them best '
        'wins, else a third neural candidate, then wsaqf, then quadratic; 3-D and up: wsaqf '
        'with 2 and 4 terms and quadratic with tube samples, quadratic without, each proven by '
        'the run-time filter, the one that reproduces the training demonstrations best wins), '
        'quadratic (the paper\'s '
        'L_P), '
        'neural (Neumann et al. 2013, follows demonstrations that first move away from the '
        'goal) or wsaqf (Khansari-Zadeh & Billard 2014: a few asymmetric quadratic terms, a '
        'fast fit).',
        choices=LYAPUNOV_CHOICES,
        read_only=True,
    )
    tube_samples: int = setting(
        -1,
        'Regression samples around the demonstrations that teach the field to follow the '
        'nearest one and drift back to it: -1 (default) lets the Lyapunov candidate choose '
        f'(auto: {AUTO_TUBE["tube_samples"]} in its stages; an explicit candidate: none), 0 '
        'none (the paper\'s regression), n > 0 that many.',
        low=-1,
        high=MAX_TUBE_SAMPLES,
        read_only=True,
    )
    seed: int = setting(
        0, 'Seed of the network weights and of constraint sampling.', low=0, read_only=True
    )
    certify: bool = setting(
        True,
        'Prove stability on the whole workspace; if the proof fails nothing is written. '
        'false: skip it and write an uncertified model.',
        read_only=True,
    )
    proof: str = setting(
        _LEARNER.proof,
        'Stability proof when certify is true: grid (the cell cover of the learned field), '
        'filter (a run-time safety filter makes the executed field stable in any dimension; '
        'quadratic or wsaqf candidate) or auto (the grid up to 4-D, the filter where the grid '
        'does not '
        'certify or above).',
        choices=PROOF_CHOICES,
        read_only=True,
    )
    output: str = setting('', 'Model file to write (JSON); required.', read_only=True)
    overwrite: bool = setting(False, 'Replace an existing model file and report.', read_only=True)
    report_dir: str = setting(
        '', 'Directory for <model>_report.yaml and .png (empty: next to the model).', read_only=True
    )
    plot: bool = setting(True, 'Draw the PNG report (false saves about a second).', read_only=True)
    report_obstacles: str = setting(
        '', 'Obstacles YAML (doc/obstacles.md) drawn over the streamlines of the PNG report, to '
        'check a cell layout before running. Empty: none.', read_only=True)
    signing_key_file: str = setting(
        '',
        'Sign the model file with HMAC-SHA256 using this key file (at least 16 bytes); a '
        'generator with require_signature_key_file runs only models signed with it. Empty: '
        'unsigned.',
        read_only=True,
    )

    def __post_init__(self) -> None:
        """Check every value against its type and range, naming the parameter."""
        try:
            check_all(self)
        except SettingError as error:
            raise ConfigError(str(error)) from None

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
        try:
            return from_values(cls, values)
        except SettingError as error:
            raise ConfigError(
                str(error).replace('unknown parameter(s)', 'unknown trainer parameter(s)')
            ) from None


def parameter_defaults() -> dict[str, Any]:
    """Return ``{name: default}`` for every trainer parameter, lists as lists (ROS/YAML form)."""
    return defaults(TrainerConfig)


def parameter_descriptions() -> dict[str, str]:
    """Return ``{name: description}`` for every trainer parameter."""
    return descriptions(TrainerConfig)


__all__ = ['SPACES', 'ConfigError', 'TrainerConfig', 'parameter_defaults', 'parameter_descriptions']
