"""The generator without ROS: a thin coordinator of its rooms.

:class:`GeneratorLogic` turns poses (or joint states) into commands from a learned stable
vector field. It works on any object with the model interface of :func:`stable_vf_ros.fit`
(:class:`VectorFieldModel`) and takes its time from an injectable clock, so that every rule is
tested without DDS; the ROS node (:mod:`stable_vf_ros.ros.generator_node`) is a thin adapter
around it. Each idea has its room, testable without the others:

* :mod:`~stable_vf_ros.runtime.tracking` -- the state as the model sees it: the latest and the
  last safe pose, the model's axes in it (x, y, z subsets, ``rx, ry, rz`` of a pose-space model,
  joints by name), the goal and Omega as a goal message moved them;
* :mod:`~stable_vf_ros.runtime.state_machine` -- ``waiting`` / ``running`` / ``stopped``, the
  stop reasons, ``enable``, the ``omega_exit`` watchdog, the events to log;
* :mod:`~stable_vf_ros.runtime.command_law` -- the command of each output kind;
* :mod:`~stable_vf_ros.runtime.modifiers` -- changes of the executed field (obstacles);
* :mod:`~stable_vf_ros.runtime.limits` -- the user's speed limits and the hard caps.

This module decides what an input does to the state (a stop, with its reason), the watchdogs
of a tick (``stale_pose``), the finite check of every command (``invalid_command``), and turns
any exception in a tick into the latched ``fault`` stop with its stop command. A reset runs a
dry tick first and is refused while that would fail again. The command depends on the latest
pose and goal only, so it is computed once per new pose or goal (in the first tick after it)
and re-published unchanged by the ticks in between.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core.settings import specs
from stable_vf_ros.runtime.command_law import Command, CommandLaw
from stable_vf_ros.runtime.config import (
    JOINT_OUTPUTS,
    GeneratorConfig,
    GeneratorConfigError,
)
from stable_vf_ros.runtime.limits import finite, norm
from stable_vf_ros.runtime.modifiers import FieldModifier
from stable_vf_ros.runtime.state_machine import Event, GeneratorState, StateMachine, StopReason
from stable_vf_ros.runtime.tracking import (
    PathSnapshot,
    PoseVerdict,
    TrackedState,
    model_axis_indices,
)

FloatArray = NDArray[np.float64]


class VectorFieldModel(Protocol):
    """What the generator needs from a learned model (see :func:`stable_vf_ros.fit`)."""

    @property
    def goal(self) -> FloatArray:
        """Attractor x*, shape (n_dims,)."""
        ...

    @property
    def workspace_low(self) -> FloatArray:
        """Lower corner of Omega, shape (n_dims,)."""
        ...

    @property
    def workspace_high(self) -> FloatArray:
        """Upper corner of Omega, shape (n_dims,)."""
        ...

    @property
    def axes(self) -> tuple[str, ...]:
        """Pose axis of each model dimension."""
        ...

    @property
    def frame_id(self) -> str:
        """Frame of the model's positions."""
        ...

    @property
    def goal_orientation(self) -> FloatArray | None:
        """Quaternion to hold at the goal, or None."""
        ...

    @property
    def certified(self) -> bool:
        """Whether the executed field is proven stable."""
        ...

    @property
    def demonstrated_speed(self) -> float:
        """Fastest demonstrated speed, model units/s (the base of the hard speed cap)."""
        ...

    def velocity(self, x: FloatArray) -> FloatArray:
        """Return the field at points of shape (n, n_dims)."""
        ...

    def certificate_statement(self) -> str:
        """Return one line on the stability guarantee."""
        ...

    def certificate_brief(self) -> str:
        """Return the guarantee in a few words (for the start-up log)."""
        ...

    def velocity_at(self, point: FloatArray) -> FloatArray:
        """Return the field at one point, shape (n_dims,) -> (n_dims,)."""
        ...


def failure_text(stage: str, error: BaseException) -> str:
    """One line on an exception: the stage, its type and text, where it was raised."""
    trace = error.__traceback__
    where = ''
    while trace is not None:
        frame = trace.tb_frame
        where = f' (in {frame.f_code.co_name}, {frame.f_code.co_filename}:{trace.tb_lineno})'
        trace = trace.tb_next
    return f'{stage} failed: {type(error).__name__}: {error}{where}'


def _joint_space(model: VectorFieldModel, config: GeneratorConfig) -> bool:
    """Return whether the model runs in joint space; refuse model/output/joints mismatches."""
    joint_model = getattr(model, 'space', 'task') == 'joint'
    if joint_model and config.output not in JOINT_OUTPUTS:
        raise GeneratorConfigError(
            f'the model is a joint-space model (joints {list(model.axes)}): set output to one '
            f'of {", ".join(JOINT_OUTPUTS)}, not {config.output!r}')
    if not joint_model and config.output in JOINT_OUTPUTS:
        raise GeneratorConfigError(
            f'output {config.output!r} needs a joint-space model (trainer space:=joint); this '
            f'model is in task space (axes {list(model.axes)})')
    if joint_model and config.joints and tuple(config.joints) != tuple(model.axes):
        raise GeneratorConfigError(
            f'parameter joints {list(config.joints)} does not match the model joints '
            f'{list(model.axes)} (names and order must agree)')
    return joint_model


def _resolve_frame(model_frame: str, parameter_frame: str) -> str:
    if model_frame and parameter_frame and model_frame != parameter_frame:
        raise GeneratorConfigError(
            f'parameter frame_id {parameter_frame!r} does not match the model frame '
            f'{model_frame!r}')
    return parameter_frame or model_frame


class GeneratorLogic:
    """The generator's coordinator (see the module docstring).

    Parameters
    ----------
    model : VectorFieldModel
        The learned field.
    config : GeneratorConfig
        Settings.
    clock : callable returning float, optional
        Monotonic time in seconds (default :func:`time.monotonic`); tests inject their own.
    modifiers : sequence of FieldModifier, optional
        Changes of the executed field (see :mod:`~stable_vf_ros.runtime.modifiers`).

    Raises
    ------
    GeneratorConfigError
        Uncertified model without ``allow_uncertified``, frame mismatch, or a model the
        generator cannot drive.
    """

    def __init__(self, model: VectorFieldModel, config: GeneratorConfig,
                 clock: Callable[[], float] = time.monotonic,
                 modifiers: Sequence[FieldModifier] = ()) -> None:
        self.model = model
        self.config = config
        self._clock = clock
        #: The unit of distances in the model state, for messages.
        self.units = str(getattr(model, 'state_units', 'm'))
        # Checked once: verifying a certificate hashes the field, no work for the 1 Hz path.
        self.certified = bool(model.certified)
        if not self.certified and not config.allow_uncertified:
            raise GeneratorConfigError(
                'the model has no stability certificate: refusing to run it (set '
                'allow_uncertified:=true to run it anyway, without the stability guarantee)')
        self.frame_id = _resolve_frame(str(model.frame_id or ''), config.frame_id)
        self.joint_space = _joint_space(model, config)
        self.tracked = TrackedState(model, joint_space=self.joint_space)
        demonstrated = float(getattr(model, 'demonstrated_speed', math.nan))
        if not (math.isfinite(demonstrated) and demonstrated > 0.0):
            raise GeneratorConfigError(f'model demonstrated_speed {demonstrated!r} is not a '
                                       'positive number: the hard speed cap needs it')
        self.law = CommandLaw(model, config, self.tracked, demonstrated, modifiers)
        self._bind_modifiers(modifiers)
        self.machine = StateMachine(clock)
        self._wrong_frame_count = 0
        self._last_wrong_frame_warning = -math.inf
        self._computed_serial = -1  # input serial the current command was computed from
        self._commanded_serial = -1  # the same, of the latest field command (never reset)
        # stale_pose resume: fresh poses in a row, and whether a jump latched the stop
        self._fresh_poses = 0
        self._resume_blocked = False
        #: Why the input gave no pose lately (a TF lookup), '' once a pose is accepted.
        self._input_problem = ''
        if self.pose_space:
            self.machine.emit('info', (
                'pose-space model: the orientation follows the learned field (rx, ry, rz '
                f'relative to the goal orientation); orientation_gain {config.orientation_gain:g} '
                'is unused'))
        if not config.start_enabled:
            self.machine.enabled = False
            self.machine.stop(StopReason.DISABLED, 'start_enabled is false')

    def _bind_modifiers(self, modifiers: Sequence[FieldModifier]) -> None:
        """Hooks of modifiers that have them (see :mod:`~stable_vf_ros.runtime.modifiers`).

        ``attach(tracked)`` gives the goal and Omega as goal messages move them;
        ``stop_condition(x)`` returns ``(reason, detail)`` to stop with; ``needs_recompute()``
        asks for a new command without a new pose (obstacles changed or moving).
        """
        self._stop_conditions: list[Callable[[FloatArray], tuple[str, str] | None]] = []
        self._recompute_checks: list[Callable[[], bool]] = []
        for modifier in modifiers:
            attach = getattr(modifier, 'attach', None)
            if attach is not None:
                attach(self.tracked)
            condition = getattr(modifier, 'stop_condition', None)
            if condition is not None:
                self._stop_conditions.append(condition)
            recompute = getattr(modifier, 'needs_recompute', None)
            if recompute is not None:
                self._recompute_checks.append(recompute)

    def certificate_statement(self) -> str:
        """Return the model's certificate statement and what each field modifier changes of it."""
        parts = [self.model.certificate_statement()]
        parts += [modifier.describe() for modifier in self.law.modifiers]
        return '; '.join(parts)

    def certificate_brief(self) -> str:
        """Return the guarantee in a few words and which field modifiers change it."""
        modifiers = [modifier.brief() for modifier in self.law.modifiers]
        return self.model.certificate_brief() + (
            f'; modified by {", ".join(modifiers)} (full statement in diagnostics)'
            if modifiers else '')

    def _modifier_stop(self) -> bool:
        """Stop if a modifier's condition holds at the latest state; return whether it did."""
        x = self.tracked.model_state()
        for condition in self._stop_conditions:
            found = condition(x)
            if found is not None:
                self.machine.stop(StopReason(found[0]), found[1])
                return True
        return False

    # ----------------------------------------------------------------------------- views
    @property
    def pose_space(self) -> bool:
        """Whether the model learned the orientation (state ``(p, r)``)."""
        return self.tracked.pose_space

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The model's joints in its order (joint space), else ()."""
        return self.tracked.joint_names

    @property
    def hard_speed(self) -> float:
        """The cap no parameter lifts (model units/s), applied after every other limit."""
        return self.law.limits.hard

    @property
    def state(self) -> GeneratorState:
        """``waiting``, ``running`` or ``stopped``."""
        return self.machine.state

    @property
    def stop_reason(self) -> StopReason | None:
        """Why the generator stopped (None while not stopped)."""
        return self.machine.stop_reason

    @property
    def stop_detail(self) -> str:
        """The stop's detail, as logged."""
        return self.machine.stop_detail

    @property
    def enabled(self) -> bool:
        """False after ``~/enable false`` (or ``start_enabled`` false)."""
        return self.machine.enabled

    @property
    def reached(self) -> bool:
        """Whether the latest commanded state is within ``goal_tolerance`` of the goal."""
        return self.law.reached and self.machine.state is GeneratorState.RUNNING

    @property
    def goal(self) -> FloatArray:
        """Current attractor in model axes, shape (n_dims,)."""
        return self.tracked.goal.copy()

    @property
    def workspace(self) -> tuple[FloatArray, FloatArray]:
        """Current (moved) workspace Omega as (low, high), each shape (n_dims,)."""
        return self.tracked.low.copy(), self.tracked.high.copy()

    def update_config(self, config: GeneratorConfig) -> None:
        """Use new settings from the next command on (a live parameter change).

        Parameters
        ----------
        config : GeneratorConfig
            Must agree with the current settings in every read-only field (they shape the
            node's topics and timers, and the frame and model checked at start-up).

        Raises
        ------
        GeneratorConfigError
            A read-only setting differs.
        """
        fixed = [spec.name for spec in specs(GeneratorConfig) if spec.read_only
                 and getattr(config, spec.name) != getattr(self.config, spec.name)]
        if fixed:
            raise GeneratorConfigError(f'parameter(s) {", ".join(fixed)} cannot change while '
                                       'the generator runs')
        self.config = config
        self.law.update_config(config)
        self._computed_serial = -1  # recompute the command with the new settings

    # ----------------------------------------------------------------------------- inputs
    def _now(self, received_at: float | None) -> float:
        return self._clock() if received_at is None else min(received_at, self._clock())

    def on_pose(self, frame_id: str, position: Iterable[float], orientation: Iterable[float], *,
                received_at: float | None = None, stamp: float | None = None) -> PoseVerdict:
        """Take a pose from ``current_pose``.

        A pose in another frame is rejected (a warning at most once per second) and does not
        refresh the pose watchdog; if only such poses arrive, the stale-pose stop follows.
        A NaN/inf pose or a non-unit quaternion stops with ``invalid_pose``; a state outside
        Omega stops with ``omega_exit`` at once (its event asks to publish ``true``).

        Parameters
        ----------
        frame_id : str
            ``header.frame_id`` of the pose.
        position : array, shape (3,)
            Position x, y, z.
        orientation : array, shape (4,)
            Quaternion x, y, z, w.
        received_at : float, optional
            Arrival time in this logic's clock when the pose is handed over later (default:
            now); the pose watchdog counts from it.
        stamp : float, optional
            The message's source stamp, s: a pose resumes after a ``stale_pose`` stop only if
            it is newer than the last accepted one (None: judged by arrival).

        Returns
        -------
        PoseVerdict
            What was done with the pose.
        """
        now = self._now(received_at)
        if self.frame_id and frame_id != self.frame_id:
            self._wrong_frame_count += 1
            if now - self._last_wrong_frame_warning >= 1.0:
                self._last_wrong_frame_warning = now
                self.machine.emit('warn', (
                    f'rejected pose in frame {frame_id!r}: expected {self.frame_id!r} '
                    f'({self._wrong_frame_count} rejected so far)'))
            return PoseVerdict.WRONG_FRAME
        # Position-only publishers leave the quaternion zero: with orientation free it is not
        # used, so it reads as the identity instead of an invalid pose.
        orientation_free = self.config.orientation_gain == 0.0 and not self.pose_space
        before = self._resume_reference()
        verdict, detail = self.tracked.take_pose(position, orientation, now,
                                                 orientation_free=orientation_free, stamp=stamp)
        return self._judge(verdict, detail, before, stamp)

    def on_joints(self, names: Iterable[str], positions: Iterable[float], *,
                  received_at: float | None = None, stamp: float | None = None) -> PoseVerdict:
        """Take a joint state from ``joint_states`` (joint space; the watchdogs of poses).

        The model's joints are picked by name (other joints are ignored). A joint state that
        lacks one of them, has fewer positions than names, or a NaN/inf position stops with
        ``invalid_pose``; a state outside Omega stops with ``omega_exit``.

        Parameters
        ----------
        names : sequence of str
            ``name`` of the message.
        positions : sequence of float
            ``position`` of the message, one per name.
        received_at, stamp : float, optional
            As in :meth:`on_pose`.

        Returns
        -------
        PoseVerdict
            What was done with the joint state.
        """
        before = self._resume_reference()
        verdict, detail = self.tracked.take_joints(names, positions, self._now(received_at),
                                                   stamp=stamp)
        return self._judge(verdict, detail, before, stamp)

    def _judge(self, verdict: PoseVerdict, detail: str,
               before: tuple[FloatArray, float | None] | None,
               stamp: float | None) -> PoseVerdict:
        """Stop on an invalid state or one outside Omega; count fresh poses to resume.

        A ``stale_pose`` stop gives way to the latched stop of such a state (it then no
        longer resumes); any other stop keeps its first reason.
        """
        machine = self.machine
        if verdict is PoseVerdict.ACCEPTED:
            self._input_problem = ''
            if before is not None:
                self._count_fresh_pose(*before, stamp)
            return verdict
        reason, omega_exit = ((StopReason.INVALID_POSE, None) if verdict is PoseVerdict.INVALID
                              else (StopReason.OMEGA_EXIT, True))
        if machine.stop_reason is StopReason.STALE_POSE:
            machine.stop(reason, detail, omega_exit=omega_exit)
        else:
            machine.stop_unless_stopped(reason, detail, omega_exit=omega_exit)
        return verdict

    def note_input_problem(self, reason: str) -> None:
        """Record why the pose input gave no pose (a stale stop then names it).

        Parameters
        ----------
        reason : str
            E.g. a TF lookup's error, naming the frame or link.
        """
        self._input_problem = reason

    def _resume_reference(self) -> tuple[FloatArray, float | None] | None:
        """Return the last accepted state and stamp while a stale stop may resume, else None."""
        machine = self.machine
        if (machine.stop_reason is not StopReason.STALE_POSE or self._resume_blocked
                or self.config.stale_pose != 'resume' or not machine.enabled):
            return None
        tracked = self.tracked
        return tracked.safe_position[tracked.model_idx], tracked.accepted_stamp

    def _count_fresh_pose(self, previous: FloatArray, previous_stamp: float | None,
                          stamp: float | None) -> None:
        """Resume after ``resume_ticks`` fresh poses in a row; a jump latches the stop."""
        if stamp is not None and previous_stamp is not None and stamp <= previous_stamp:
            self._fresh_poses = 0  # not newer than the last accepted pose
            return
        tracked = self.tracked
        jump = norm(tracked.model_state() - previous)
        bound = self.config.resume_jump * norm(tracked.high - tracked.low)
        machine = self.machine
        if not jump <= bound:
            self._resume_blocked = True
            machine.emit('error', (
                f'stale_pose stop latched: the state jumped {jump:.6g} {self.units} between '
                f'two poses (resume_jump bound {bound:.6g} {self.units}): call ~/reset'))
            return
        self._fresh_poses += 1
        if self._fresh_poses < self.config.resume_ticks:
            return
        refusal = self._dry_tick(None)
        if refusal:
            self._resume_blocked = True
            machine.emit('error', f'stale_pose stop latched: {refusal}: call ~/reset')
            return
        previous_text = machine.reason_text()
        machine.release(GeneratorState.RUNNING)
        machine.emit('info', f'resumed after {self._fresh_poses} fresh poses (was stopped: '
                             f'{previous_text})')

    def on_goal(self, frame_id: str, position: ArrayLike,
                orientation: ArrayLike | None = None, *,
                margin: float = 0.0) -> tuple[bool, str]:
        """Move the attractor (and Omega with it) to a new goal pose.

        Parameters
        ----------
        frame_id : str
            ``header.frame_id`` of the goal.
        position : array, shape (3,)
            Goal position; the model axes move the attractor, the others set the off-axis goal.
        orientation : array, shape (4,) or None
            Goal orientation; None or an all-zero quaternion keeps the current goal orientation.
        margin : float
            Fraction of each side of Omega by which the current state must stay inside the
            moved Omega (0: anywhere inside).

        Returns
        -------
        (bool, str)
            Whether the goal was accepted, and why (the adapter logs refusals as warnings).
        """
        if self.frame_id and frame_id != self.frame_id:
            return False, f'goal refused: frame {frame_id!r}, expected {self.frame_id!r}'
        return self.tracked.goal_from_pose(position, orientation, margin=margin)

    def on_joint_goal(self, names: Iterable[str], positions: Iterable[float]) -> tuple[bool, str]:
        """Move the attractor (and Omega with it) to new goal joint positions (joint space).

        A goal that would move Omega beyond the joint limits the trainer stored
        (``model.report['joint_limits']``) is refused.

        Parameters
        ----------
        names : sequence of str
            ``name`` of the joint state; must contain every model joint.
        positions : sequence of float
            ``position``, one per name.

        Returns
        -------
        (bool, str)
            Whether the goal was accepted, and why.
        """
        return self.tracked.goal_from_joints(names, positions)

    def on_omega_exit(self, value: bool, sent_at: float | None = None) -> None:
        """Take a message from the ``omega_exit`` topic (anyone's, including our own).

        ``true`` stops a generator that is not stopped yet (reason ``watchdog``), except our
        own ``true`` sent before the last reset/enable: the reset acknowledged it, so its
        late arrival must not stop us again. The node passes ``sent_at`` only for its own
        samples; another node's ``true`` always stops.

        Parameters
        ----------
        value : bool
            The message's data.
        sent_at : float or None
            Send time in this logic's clock, given only for this generator's own samples.
        """
        self.machine.on_omega_exit(value, sent_at)

    def set_enabled(self, enabled: bool) -> tuple[bool, str]:
        """Serve ``~/enable``: false stops (reason ``disabled``); true lifts that stop.

        After ``true`` the generator waits for a fresh pose inside Omega; a stop for another
        reason still needs ``~/reset``.

        Returns
        -------
        (bool, str)
            Success and a message for the service response.
        """
        return self.machine.set_enabled(enabled)

    def take_over_from(self, previous: GeneratorLogic) -> None:
        """Start as the next skill after ``previous``: its enable and a latched stop stay.

        The stop command of such a stop went out already: the new skill stays silent.
        """
        machine = self.machine
        machine.enabled = machine.enabled and previous.enabled
        if previous.state is GeneratorState.STOPPED and previous.stop_reason is not None:
            machine.stop(previous.stop_reason,
                         f'{previous.stop_detail} (kept across a skill switch)')
            machine.stop_command_pending = False

    def activate(self) -> None:
        """Lifecycle activation: lift the ``inactive`` stop (then wait for a fresh pose).

        Any other stop stays latched: a deactivation does not reset a fault.
        """
        machine = self.machine
        if machine.stop_reason is StopReason.INACTIVE:
            machine.release(GeneratorState.WAITING)
            machine.emit('info', 'activated: waiting for a fresh pose inside Omega')

    def reset(self, check: Callable[[Command], object] | None = None) -> tuple[bool, str]:
        """Serve ``~/reset``: leave the stopped state if the latest pose is fresh and in Omega.

        A dry tick runs first: the command is computed (and handed to ``check``, the node's
        message build) without being published; if it raises or is not finite, the reset is
        refused with the reason, so a fault does not come straight back. On success the event
        asks to publish ``false`` on ``omega_exit``.

        Parameters
        ----------
        check : callable, optional
            Called with the dry command; an exception refuses the reset.

        Returns
        -------
        (bool, str)
            Success and the reason (the service response).
        """
        machine = self.machine
        if machine.state is not GeneratorState.STOPPED:
            return True, f'not stopped (state {machine.state.value}): nothing to reset'
        if not machine.enabled:
            return False, 'disabled: call ~/enable first'
        refusal = (self.tracked.refusal(self._clock(), self.config.pose_timeout)
                   or self._dry_tick(check))
        if refusal:
            return False, f'reset refused: {refusal}'
        previous = machine.reason_text()
        machine.release(GeneratorState.RUNNING)
        machine.emit('info', f'reset: running again (was stopped: {previous})', omega_exit=False)
        return True, 'running'

    # ----------------------------------------------------------------------------- output
    def stop(self, reason: StopReason, detail: str) -> Command | None:
        """Stop now (shutdown, an internal fault) and return the stop command to publish.

        Returns
        -------
        Command or None
            One zero twist, or the last safe pose; None when already stopped (the stop
            command went out then) or when pose mode never had a safe pose.
        """
        machine = self.machine
        if machine.state is GeneratorState.STOPPED and not machine.stop_command_pending:
            return None
        machine.stop_unless_stopped(reason, detail)
        return self._stop_command()

    def fault(self, detail: str) -> Command | None:
        """Latch the ``fault`` stop (a failure anywhere in a tick) and return the stop command.

        The stop command goes out again when stopped for another reason (whatever failed may
        have kept that stop command from being sent); a fault while the fault stop is latched
        changes nothing (silence, as in every stop). Logged once per fault.

        Parameters
        ----------
        detail : str
            What failed (:func:`failure_text`).

        Returns
        -------
        Command or None
            As :meth:`stop`.
        """
        if self.machine.stop_reason is StopReason.FAULT:
            return None
        self.machine.stop(StopReason.FAULT, detail)
        return self._stop_command()

    def tick(self) -> Command | None:
        """Advance the watchdogs and return the command to publish now, or None for silence.

        Never raises: an exception in the command law latches the ``fault`` stop and returns
        the stop command; a non-finite command stops with ``invalid_command``.

        Returns
        -------
        Command or None
            The command (the same object every tick: copy what you keep), or None.
        """
        try:
            return self._tick()
        except Exception as error:  # every failure ends in the stop command
            return self.fault(failure_text('command computation', error))

    def _tick(self) -> Command | None:
        now = self._clock()
        machine = self.machine
        state = machine.state
        tracked = self.tracked
        if state is GeneratorState.RUNNING:
            age = now - tracked.pose_time
            if age > self.config.pose_timeout:
                resumes = self.config.stale_pose == 'resume'
                problem = f'; {self._input_problem}' if self._input_problem else ''
                machine.stop(StopReason.STALE_POSE, (
                    f'no pose for {age:.3f} s (pose_timeout {self.config.pose_timeout} s)'
                    f'{problem}; '
                    + (f'resumes after {self.config.resume_ticks} fresh poses' if resumes
                       else 'waiting for ~/reset (stale_pose latch)')))
                self._fresh_poses, self._resume_blocked = 0, False
                return self._stop_command()
            return self._field_command()
        if state is GeneratorState.WAITING:
            if tracked.have_pose and not tracked.refusal(now, self.config.pose_timeout):
                machine.state = GeneratorState.RUNNING
                machine.emit('info', 'running: fresh pose inside Omega')
                return self._field_command()
            return None
        if machine.stop_command_pending:
            return self._stop_command()
        return None

    def _stop_command(self) -> Command | None:
        self.machine.stop_command_pending = False
        self._computed_serial = -1  # the shared command object now holds the stop command
        return self.law.stop_command()

    def _field_command(self) -> Command | None:
        # The command is a function of the latest pose and goal only: compute it once per new
        # input, not once per tick (poses often arrive slower than the command rate).
        serial = self.tracked.serial
        recompute = False
        for check in self._recompute_checks:
            recompute = check() or recompute
        if self._computed_serial != serial or recompute:
            if self._stop_conditions and self._modifier_stop():
                return self._stop_command()
            command, values = self.law.compute()
            if not finite(values):
                # Never publish what the field cannot vouch for: stop with the reason.
                self.machine.stop(StopReason.INVALID_COMMAND, (
                    f'the model gave a non-finite {command.kind} command {values} at '
                    f'state {self.tracked.model_state().tolist()}'))
                return self._stop_command()
            self._computed_serial = self._commanded_serial = serial
        return self.law.command

    def _dry_tick(self, check: Callable[[Command], object] | None) -> str:
        """Compute the command the next tick would publish; return why it fails ('' if not)."""
        try:
            x = self.tracked.model_state()
            for condition in self._stop_conditions:
                found = condition(x)
                if found is not None:
                    return f'{found[0]}: {found[1]}'
            command, values = self.law.compute()
            if not finite(values):
                return f'the command would not be finite: {command.kind} {values}'
            if check is not None:
                check(command)
        except Exception as error:  # the reason is the answer
            return f'the command would fail again: {failure_text("dry tick", error)}'
        finally:
            self._computed_serial = -1  # the dry command is never published: compute anew
        return ''

    def drain_events(self) -> list[Event]:
        """Return and forget the events since the last call (logs, ``omega_exit`` values).

        Returns
        -------
        list of Event
            In the order they happened.
        """
        return self.machine.drain_events()

    # ----------------------------------------------------------------------------- display
    def planned_path(self) -> FloatArray | None:
        """Return the path the field would take from the latest pose (for display).

        Equivalent to ``planned_path_from(self.path_snapshot())``; the node takes the snapshot
        under its lock and integrates outside it, so the command loop never waits for this.

        Returns
        -------
        array, shape (path_points + 1, 3) or None
            Positions, or None when there is no valid pose.
        """
        snapshot = self.path_snapshot()
        return None if snapshot is None else self.planned_path_from(snapshot)

    def path_snapshot(self) -> PathSnapshot | None:
        """Copy the state the planned path starts from (None without a valid pose)."""
        return self.tracked.path_snapshot()

    def planned_path_from(self, snapshot: PathSnapshot) -> FloatArray:
        """Integrate the planned path from a snapshot (see :meth:`CommandLaw.planned_path`)."""
        return self.law.planned_path(snapshot)

    def progress(self) -> tuple[float, float]:
        """Return L at the latest state (the model's frame) and its distance to the goal.

        ``L`` is the model's Lyapunov candidate (``nan`` for a model without one); both are
        ``nan`` without a valid state.
        """
        tracked = self.tracked
        if not (tracked.have_pose and tracked.pose_valid):
            return math.nan, math.nan
        x = tracked.model_state()
        distance = norm(x - tracked.goal)
        value = getattr(self.model, 'lyapunov_value', None)
        return (math.nan if value is None else float(value(x - tracked.offset))), distance

    @property
    def input_serial(self) -> int:
        """Count of the poses and goals taken so far."""
        return self.tracked.serial

    @property
    def commanded_serial(self) -> int:
        """The input serial the latest published field command was computed from."""
        return self._commanded_serial

    def status(self) -> str:
        """Return ``waiting``, ``running``, ``reached`` or ``stopped``."""
        if self.reached:
            return 'reached'
        return self.machine.state.value

    def diagnostics(self) -> dict[str, str]:
        """Return key/value pairs for the diagnostics message.

        Returns
        -------
        dict of str to str
            State, stop reason, goal, workspace, pose age and the full certificate statement.
        """
        machine, tracked = self.machine, self.tracked
        age = self._clock() - tracked.pose_time
        return {
            'state': self.status(),
            'stop_reason': machine.stop_reason.value if machine.stop_reason else '',
            'stop_detail': machine.stop_detail,
            'enabled': str(machine.enabled).lower(),
            'output': self.config.output,
            'frame_id': self.frame_id,
            'goal': str(tracked.goal.tolist()),
            'workspace_low': str(tracked.low.tolist()),
            'workspace_high': str(tracked.high.tolist()),
            'pose_age_s': f'{age:.3f}' if math.isfinite(age) else 'never',
            'rejected_wrong_frame': str(self._wrong_frame_count),
            'certified': str(self.certified).lower(),
            'certificate': self.certificate_statement(),
        }


__all__ = ['Command', 'Event', 'GeneratorConfig', 'GeneratorConfigError', 'GeneratorLogic',
           'GeneratorState', 'PathSnapshot', 'PoseVerdict', 'StopReason', 'VectorFieldModel',
           'failure_text', 'model_axis_indices']
