"""ROS 2 adapter of the generator: ``ros2 run stable_vf_ros generator``.

Node ``stable_vf_generator``. All behaviour lives in :class:`~stable_vf_ros.runtime.supervisor.
GeneratorLogic`; this module declares the parameters, converts messages and runs the loop.

Interface (names relative, remappable): subscribes ``current_pose`` and ``goal``
(geometry_msgs/PoseStamped) and ``omega_exit`` (std_msgs/Bool); publishes ``cmd_twist``
(geometry_msgs/TwistStamped, ``output: twist``) or ``cmd_pose`` (geometry_msgs/PoseStamped,
``output: pose``), ``omega_exit``, ``~/planned_path`` (nav_msgs/Path) and ``/diagnostics``;
services ``~/reset`` (std_srvs/Trigger) and ``~/enable`` (std_srvs/SetBool).

Joint-space models (outputs ``joint_velocity`` / ``joint_trajectory``): subscribe
``joint_states`` and ``joint_goal`` (sensor_msgs/JointState) instead of ``current_pose`` and
``goal``; publish std_msgs/Float64MultiArray on ``/forward_velocity_controller/commands`` or
trajectory_msgs/JointTrajectory on ``/joint_trajectory_controller/joint_trajectory`` (the
model's joints, in its order); no ``~/planned_path``.

Pose-space models (learned orientation) use the task-space interface; the logic turns each
pose's orientation into the model's rotation-vector axes and the command's angular part comes
from the field.

Faults: an exception or a non-finite value anywhere on the command path (state read, field,
filter, integration, limits, message build, publish), in either timer mode, latches the
``fault`` stop and publishes the stop command at once; the node stays up (diagnostics ERROR)
and ``~/reset`` runs a dry tick before it releases. Only when publishing the stop command
itself fails does the process end, with a non-zero exit code.
"""

from __future__ import annotations

import functools
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped, TwistStamped
from nav_msgs.msg import Path
from rclpy.action.server import ActionServer, CancelResponse, GoalResponse
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.publisher import Publisher
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.task import Future
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from stable_vf_ros.core.model import load_model
from stable_vf_ros.core.settings import SettingError, from_values
from stable_vf_ros.core.signing import SigningKeyError, load_key
from stable_vf_ros.core.tf_tree import TfChainError
from stable_vf_ros.ros import pose_intake
from stable_vf_ros.ros.obstacle_input import ObstacleInput
from stable_vf_ros.ros.parameters import ParameterError, declare_settings, live_update_callback
from stable_vf_ros.ros.process import spin_until_interrupted
from stable_vf_ros.ros.tf_input import TfListener
from stable_vf_ros.ros.topics import JOINT_TRAJECTORY_TOPIC, JOINT_VELOCITY_TOPIC
from stable_vf_ros.runtime.config import GeneratorConfig, GeneratorConfigError
from stable_vf_ros.runtime.execution import Outcome, outcome, preempted
from stable_vf_ros.runtime.limits import finite
from stable_vf_ros.runtime.markers import scene
from stable_vf_ros.runtime.moving_goal import MovingGoal
from stable_vf_ros.runtime.obstacles import ObstacleError, avoidance_from_config
from stable_vf_ros.runtime.skills import (
    SkillLibrary,
    SkillLibraryError,
    library_files,
    switch_plan,
)
from stable_vf_ros.runtime.supervisor import (
    Command,
    GeneratorLogic,
    GeneratorState,
    StopReason,
    failure_text,
)
from stable_vf_ros.runtime.tf_buffer import TfBuffer
from stable_vf_ros_interfaces.action import Execute
from stable_vf_ros_interfaces.srv import SelectSkill

STOP_ACK_TIMEOUT_S = 2.0
#: Rate of the execute action's feedback (and of judging its end), Hz.
FEEDBACK_RATE_HZ = 20.0
NODE_NAME = 'stable_vf_generator'
OWN_TRUE_WINDOWS_KEPT = 8
OWN_STAMP_SLACK_NS = 1_000_000


def source_stamp(stamp: Any) -> float | None:
    """Return a header stamp in seconds; None for the zero stamp of unset headers."""
    return stamp.sec + stamp.nanosec * 1e-9 if stamp.sec or stamp.nanosec else None


@dataclass
class RunningGoal:
    """The execute goal in progress and the future its execute callback awaits."""

    handle: Any
    done: Future
    since: int  # the input serial once the goal was applied


class GeneratorStartupError(RuntimeError):
    """The generator cannot start (bad parameter, unreadable or uncertified model)."""


#: omega_exit is latched: a late subscriber (a supervisor, a recorder) hears the last value.
#: The display and diagnostics publishers go without QoS event handlers: each is a waitable
#: the executor walks on every wake-up (at 1 kHz it is a sizeable share of the CPU), and a
#: mismatched display QoS is not worth that; commands and inputs keep rclpy's warnings.
DISPLAY_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)

OMEGA_EXIT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)


class GeneratorNode(LifecycleNode):
    """Managed (lifecycle) rclpy adapter around :class:`GeneratorLogic` (module docstring).

    Transitions: *configure* loads and checks the model and creates the interface (inputs,
    outputs, services); *activate* starts the command loop; *deactivate* sends the stop
    command and stops the loop; *cleanup* and *shutdown* release everything (shutdown sends
    the stop command first when active). A transition that raises goes through the
    lifecycle's error processing: the stop command, then everything released (unconfigured).
    With ``autostart`` (the default) the node configures and activates itself at start.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.lifecycle.LifecycleNode` (``context``,
        ``parameter_overrides``, ...).

    Raises
    ------
    GeneratorStartupError
        A bad parameter, or with ``autostart`` a configure/activate that failed, with a
        message naming the parameter or the model file; the node is destroyed.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._lock = threading.Lock()
        self._loop_thread: threading.Thread | None = None
        self._loop_takes_poses = False
        self._running = threading.Event()
        self._tick_timer: Any = None
        self._entities: list[Any] = []  # made by configure, destroyed by cleanup
        self._active = False
        self._goal: RunningGoal | None = None  # the execute goal in progress
        self._logic: GeneratorLogic | None = None
        self.fault = ''  # set when even the stop command failed: main() then exits non-zero
        #: Why the last configure failed ('' when it did not).
        self.configure_error = ''
        #: (start, duration) of every tick's logic (field + state machine), monotonic ns; the
        #: benchmark switches it on by assigning a list.
        self.tick_log: list[tuple[int, int]] | None = None
        try:
            self.config = from_values(GeneratorConfig, declare_settings(self, GeneratorConfig))
        except (ParameterError, SettingError) as error:
            self.destroy_node()
            raise GeneratorStartupError(str(error)) from error
        self.add_on_set_parameters_callback(live_update_callback(
            lambda: self.config, self._apply_config))
        if self.config.autostart:
            started = (self.trigger_configure() is TransitionCallbackReturn.SUCCESS
                       and self.trigger_activate() is TransitionCallbackReturn.SUCCESS)
            if not started:
                reason = self.configure_error or 'the activation failed'
                self.destroy_node()
                raise GeneratorStartupError(reason)

    # ----------------------------------------------------------------------------- lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load and check the model, create the interface; FAILURE names the problem."""
        self.configure_error = ''
        try:
            self._configure()
        except GeneratorStartupError as error:
            self.configure_error = str(error)
            self._release()
            if not self.config.autostart:  # with autostart, main() reports it
                self.get_logger().error(f'configure failed: {error}')
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the command loop (the ``inactive`` stop is lifted)."""
        logic = self.logic
        self._active = True
        with self._lock:
            logic.activate()
            self._flush_events()
        self._start_ticking()
        self.get_logger().info(
            f'{self.config.output} commands at {self.config.rate_hz} Hz ({self.timer_mode} '
            f'timer), state {logic.status()}')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Send the stop command, then stop the command loop."""
        self.publish_stop(StopReason.INACTIVE, 'deactivated (lifecycle)')
        self._stop_ticking()
        self._active = False
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the model and the interface (back to unconfigured)."""
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop command when active, then release everything."""
        self.publish_stop(StopReason.SHUTDOWN, 'lifecycle shutdown')
        self._stop_ticking()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Handle a transition that raised: stop command, release, back to unconfigured."""
        self.get_logger().error(f'a lifecycle transition from {state.label!r} failed: sending '
                                'the stop command and releasing the model')
        self.publish_stop(StopReason.FAULT, f'lifecycle transition from {state.label} failed')
        self._stop_ticking()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    @property
    def logic(self) -> GeneratorLogic:
        """The configured generator logic (callbacks exist only while it does)."""
        if self._logic is None:
            raise RuntimeError('the generator is not configured')
        return self._logic

    def _release(self) -> None:
        """Destroy what configure made (timers, services, publishers, subscriptions)."""
        self._stop_ticking()
        self._active = False
        goal = self._goal
        if goal is not None and self._logic is not None:
            self._finish(goal, outcome(self._logic, goal.since) or Outcome(
                False, StopReason.INACTIVE.value, 'the generator was released', math.nan))
        destroyers: dict[type, Callable[[Any], object]] = {
            Subscription: self.destroy_subscription, Publisher: self.destroy_publisher,
            Service: self.destroy_service, Timer: self.destroy_timer,
            ActionServer: ActionServer.destroy}
        for entity in reversed(self._entities):
            destroyers[type(entity)](entity)
        self._entities.clear()
        with self._lock:
            self._logic = None

    def _track(self, entity: Any) -> Any:
        self._entities.append(entity)
        return entity

    def _start_ticking(self) -> None:
        if self.timer_mode == 'executor':
            self._tick_timer = self.create_timer(1.0 / self.config.rate_hz, self._tick)
            return
        self._running.set()
        self._loop_takes_poses = self._pose_sub is not None  # TF arrives through the executor
        self._loop_thread = threading.Thread(
            target=self._loop, name='stable_vf_generator_loop', daemon=True)
        self._loop_thread.start()

    def _stop_ticking(self) -> None:
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
            self._tick_timer = None
        self._stop_loop()
        self._loop_takes_poses = False

    # ----------------------------------------------------------------------------- setup
    def _configure(self) -> None:
        config = self.config
        try:
            files = library_files(config.model_path, config.model_paths)
            self._library = SkillLibrary.from_files(
                files, lambda path: self._load_model(str(path), config.require_signature_key_file))
            first = self._library.first(config.skill, config.model_path)
            model = self._library.model(first)
        except GeneratorConfigError as error:
            raise GeneratorStartupError(str(error)) from error
        self._skill = first
        self._model_path = str(self._library.files[first])
        try:
            self._logic = self._make_logic(model)
        except (GeneratorConfigError, ObstacleError) as error:
            raise GeneratorStartupError(f'{error} (model {self._model_path})') from error
        for name in self._library.names:  # every skill must be one the generator may run
            try:
                GeneratorLogic(self._library.model(name), config, clock=time.monotonic)
            except GeneratorConfigError as error:
                raise GeneratorStartupError(f'skill {name!r} ({self._library.files[name]}): '
                                            f'{error}') from error
        joint_space = self.logic.joint_space
        if not self.logic.frame_id and not joint_space:
            raise GeneratorStartupError(
                f'the model {self._model_path} has no frame_id and the frame_id parameter is '
                f'empty: commands need a frame, set frame_id:=<frame>')
        self.get_logger().info(
            f'model {self._model_path}: axes {tuple(model.axes)}, goal {self.logic.goal.tolist()}'
            f', frame {self.logic.frame_id!r}')
        self.get_logger().info(f'certificate: {self.logic.certificate_brief()}')
        if not model.certified:
            self.get_logger().warning('running an UNCERTIFIED model (allow_uncertified is true)')

        timer_mode = config.timer_mode
        state_type: Any = JointState if joint_space else PoseStamped
        state_topic = 'joint_states' if joint_space else 'current_pose'
        # the state message's reader, chosen once
        self._feed_state = self._feed_joints if joint_space else self._feed_pose
        on_state = self._on_state
        self._pose_sub = None
        if config.pose_source == 'tf' or config.goal_frame:
            self._listen_to_tf(joint_space)
        if timer_mode == 'thread' and config.pose_source == 'topic':
            # The loop thread takes the poses itself right before each tick (no executor
            # round trip per pose); the executor never sees them.
            self._pose_sub = self._track(self.create_subscription(
                state_type, state_topic, on_state, qos_profile_sensor_data,
                callback_group=pose_intake.LoopOwnedCallbackGroup()))
            problem = pose_intake.take_supported(self._pose_sub)
            if problem:
                self.get_logger().warning(
                    f'timer_mode thread is not supported by this rclpy ({problem}): using '
                    'executor mode')
                self.destroy_subscription(self._entities.pop())
                timer_mode = 'executor'
        if timer_mode == 'executor' and config.pose_source == 'topic':
            self._pose_sub = self._track(self.create_subscription(
                state_type, state_topic, on_state, qos_profile_sensor_data))
        if joint_space:
            self._track(self.create_subscription(
                JointState, 'joint_goal', self._guarded('joint goal', self._on_joint_goal), 10))
        else:
            self._track(self.create_subscription(
                PoseStamped, 'goal', self._guarded('goal', self._on_goal), 10))
        self._track(self.create_subscription(
            MarkerArray, 'obstacles', self._guarded('obstacles', self._on_obstacles), 10))
        self._omega_pub = self._track(self.create_publisher(Bool, 'omega_exit', OMEGA_EXIT_QOS))
        self._own_true_windows: list[tuple[int, int]] = []
        # Transient local hears latched values; volatile also hears default-QoS publishers.
        # Two-argument callbacks get the MessageInfo (source stamp); rclpy's hint lacks that.
        on_omega_exit = self._guarded('omega_exit', self._on_omega_exit)
        for qos in (OMEGA_EXIT_QOS, 10):
            self._track(self.create_subscription(Bool, 'omega_exit', on_omega_exit, qos))
        if config.output == 'joint_velocity':
            self._cmd_pub = self._track(self.create_publisher(Float64MultiArray,
                                                              JOINT_VELOCITY_TOPIC, 10))
            self._velocity_msg = Float64MultiArray()
        elif config.output == 'joint_trajectory':
            self._cmd_pub = self._track(self.create_publisher(JointTrajectory,
                                                              JOINT_TRAJECTORY_TOPIC, 10))
            self._trajectory_msg = JointTrajectory()
            # A zero stamp: the controller starts the point on receipt (its own clock).
            self._trajectory_msg.joint_names = list(self.logic.joint_names)
            point = JointTrajectoryPoint()
            point.time_from_start = Duration(seconds=1.0 / config.rate_hz).to_msg()
            self._trajectory_msg.points = [point]
        elif config.output == 'twist':
            self._cmd_pub = self._track(self.create_publisher(TwistStamped, 'cmd_twist', 10))
            self._twist_msg = TwistStamped()
            self._twist_msg.header.frame_id = self.logic.frame_id
        else:
            self._cmd_pub = self._track(self.create_publisher(PoseStamped, 'cmd_pose', 10))
            self._pose_msg = PoseStamped()
            self._pose_msg.header.frame_id = self.logic.frame_id
        self._path_pub = self._track(self.create_publisher(
            Path, '~/planned_path', 1, event_callbacks=DISPLAY_EVENTS))
        self._diag_pub = self._track(self.create_publisher(
            DiagnosticArray, '/diagnostics', 10, event_callbacks=DISPLAY_EVENTS))
        self._track(self.create_service(Trigger, '~/reset',
                                        self._guarded('reset', self._on_reset, service=True)))
        self._track(self.create_service(SetBool, '~/enable',
                                        self._guarded('enable', self._on_enable, service=True)))
        self._track(self.create_timer(1.0, self._guarded('diagnostics',
                                                         self._publish_diagnostics)))
        if config.path_rate_hz > 0.0 and not joint_space:
            self._track(self.create_timer(1.0 / config.path_rate_hz,
                                          self._guarded('planned path', self._publish_path)))
        if config.markers_rate_hz > 0.0:
            self._markers_pub = self._track(self.create_publisher(
                MarkerArray, '~/markers', 1, event_callbacks=DISPLAY_EVENTS))
            self._track(self.create_timer(1.0 / config.markers_rate_hz,
                                          self._guarded('markers', self._publish_markers)))
        self._goal = None
        self._track(self.create_service(
            SelectSkill, '~/select_skill', self._guarded('select skill', self._on_select_skill,
                                                       service=True)))
        self._track(ActionServer(
            self, Execute, '~/execute', execute_callback=self._execute,
            goal_callback=self._accept_goal,
            cancel_callback=lambda request: CancelResponse.ACCEPT))
        self._track(self.create_timer(1.0 / FEEDBACK_RATE_HZ,
                                      self._guarded('execute goal', self._follow_goal)))
        self.timer_mode = timer_mode
        with self._lock:
            self._flush_events()

    def _listen_to_tf(self, joint_space: bool) -> None:
        """TF input: the pose of ``ee_frame`` (``pose_source: tf``) and the ``goal_frame``."""
        config = self.config
        if joint_space:
            raise GeneratorStartupError(
                "pose_source 'tf' and goal_frame are for task-space models; a joint-space "
                'model reads joint_states and joint_goal')
        if config.pose_source == 'tf' and not config.ee_frame:
            raise GeneratorStartupError("pose_source 'tf' needs ee_frame:=<end-effector frame>")
        base_frame = config.base_frame or self.logic.frame_id
        if base_frame != self.logic.frame_id:
            raise GeneratorStartupError(
                f'base_frame {base_frame!r} is not the model frame {self.logic.frame_id!r}: the '
                'pose must be expressed in the frame the model learned in')
        self._tf_frames = (base_frame, config.ee_frame)
        self._tf_stamp_ns = -1
        self._moving_goal = MovingGoal(config.goal_speed_fraction, config.goal_margin)
        self._goal_seen_ns: int | None = None
        self._tf_buffer = TfBuffer()
        listener = TfListener(self, self._tf_buffer, on_refused=self._tf_refused,
                              on_message=self._guarded('TF input', self._on_tf))
        for subscription in listener.subscriptions:
            self._track(subscription)

    def _on_tf(self, message: Any, static: bool) -> None:
        """Look the chains up after each TF message: the pose, then the goal frame."""
        with self._lock:
            if self.config.pose_source == 'tf':
                self._pose_from_tf()
            if self.config.goal_frame:
                self._goal_from_tf()
            self._flush_events()

    def _pose_from_tf(self) -> None:
        """Feed the chain's pose when it has a newer stamp (lock held)."""
        base_frame, ee_frame = self._tf_frames
        try:
            pose = self._tf_buffer.lookup(
                base_frame, ee_frame, now_ns=self.get_clock().now().nanoseconds,
                timeout=self.config.tf_timeout)
        except TfChainError as error:
            self.logic.note_input_problem(str(error))
            self.get_logger().warning(f'no pose from TF: {error}',
                                      throttle_duration_sec=5.0)
            return
        if pose.stamp_ns <= self._tf_stamp_ns:
            return
        self._tf_stamp_ns = pose.stamp_ns
        self.logic.on_pose(base_frame, pose.position.tolist(), pose.orientation.tolist(),
                           stamp=pose.stamp_ns * 1e-9)

    def _goal_from_tf(self) -> None:
        """Move the attractor to the goal frame's pose by the moving-goal rules (lock held)."""
        base_frame, goal_frame = self._tf_frames[0], self.config.goal_frame
        now_ns = self.get_clock().now().nanoseconds
        try:
            pose = self._tf_buffer.lookup(base_frame, goal_frame, now_ns=now_ns,
                                          timeout=self.config.tf_timeout)
        except TfChainError as error:
            lost_for = (math.inf if self._goal_seen_ns is None
                        else (now_ns - self._goal_seen_ns) * 1e-9)
            if lost_for > self.config.tf_timeout and self._goal_seen_ns is not None:
                command = self.logic.stop(StopReason.GOAL_LOST,
                                          f'goal frame {goal_frame!r}: {error}')
                if command is not None:
                    self._cmd_pub.publish(self._message(command))
            return
        self._goal_seen_ns = now_ns
        if not self._moving_goal.offer(self.logic, base_frame, pose.position, pose.orientation,
                                       pose.stamp_ns) and self._moving_goal.rejected:
            self.get_logger().warning(self._moving_goal.rejected, throttle_duration_sec=2.0)

    def _tf_refused(self, line: str) -> None:
        self.get_logger().warning(line, throttle_duration_sec=5.0)

    def _load_model(self, path: str, key_file: str) -> Any:
        try:
            key = load_key(key_file) if key_file else None
        except SigningKeyError as error:
            raise GeneratorStartupError(f'parameter require_signature_key_file: {error}') from None
        try:
            return load_model(path, signature_key=key)
        except (OSError, ValueError) as error:
            raise GeneratorStartupError(f'cannot load model_path {path!r}: {error}') from error

    # ----------------------------------------------------------------------------- skills
    def select_skill(self, name: str) -> tuple[bool, str]:
        """Switch to another skill of the library (see :mod:`stable_vf_ros.runtime.skills`).

        Call with the lock held. Returns success and how the switch happened, or why not.
        """
        if name == self._skill:
            return True, f'already running skill {name!r}'
        try:
            model = self._library.model(name)
        except SkillLibraryError as error:
            return False, str(error)
        old = self.logic
        plan = switch_plan(old)
        new = self._make_logic(model)
        if plan == 'stop':
            command = old.stop(StopReason.SKILL_SWITCH, f'switching to skill {name!r}')
            if command is not None:
                self._cmd_pub.publish(self._message(command))
            self._flush_events()
        else:
            new.take_over_from(old)
        self._logic, self._skill = new, name
        self._model_path = str(self._library.files[name])
        how = {'rest': 'at rest', 'stop': 'through a stop (the stop command went out first)',
               'stopped': 'while stopped (the stop stays latched: ~/reset releases it)'}[plan]
        message = f'skill {name!r} ({self._model_path}) runs now, switched {how}'
        self.get_logger().info(message)
        self._flush_events()
        return True, message

    def _make_logic(self, model: Any) -> GeneratorLogic:
        """Return the logic of one model, with the obstacle avoidance as its modifier.

        A skill switch makes a new avoidance: the static obstacles stay, markers come back with
        the next ``obstacles`` message.
        """
        avoidance, static, warnings = avoidance_from_config(model, self.config, time.monotonic)
        for line in warnings:
            self.get_logger().warning(line)
        self._avoidance = avoidance
        self._obstacle_input = (None if avoidance is None
                                else ObstacleInput(avoidance, static=static))
        return GeneratorLogic(model, self.config, clock=time.monotonic,
                              modifiers=[] if avoidance is None else [avoidance])

    def _on_obstacles(self, message: Any) -> None:
        """Take the obstacles of a MarkerArray (refused, with a warning, in joint space)."""
        with self._lock:
            if self._obstacle_input is None:
                self.get_logger().warning(
                    'obstacles refused: the model is a joint-space model',
                    throttle_duration_sec=10.0)
                return
            lines = self._obstacle_input.take(message)
        for line in lines:
            self.get_logger().warning(line)

    def _on_select_skill(self, request: Any, response: Any) -> Any:
        with self._lock:
            response.success, response.message = self.select_skill(request.skill)
        if not response.success:
            self.get_logger().warning(response.message)
        return response

    # ----------------------------------------------------------------------------- callbacks
    def _guarded(self, stage: str, callback: Any, *, service: bool = False) -> Any:
        """Wrap a callback: an exception in it publishes the stop command (see _fail).

        In executor mode an exception out of a callback would end the spin, and the process,
        with the last command still applied by the controller. A service answers the failure.
        """
        @functools.wraps(callback)  # rclpy reads the signature (message info or not)
        def guarded(*args: Any) -> Any:
            try:
                return callback(*args)
            except Exception as error:
                with self._lock:
                    self._fail(failure_text(stage, error))
                if not service:
                    return None
                response = args[1]
                response.success, response.message = False, f'{stage} failed: {error!r}'
                return response
        return guarded

    def _on_state(self, msg: PoseStamped | JointState) -> None:
        with self._lock:
            try:
                self._feed_state(msg, None)
                self._flush_events()
            except Exception as error:  # every failure ends in the stop command
                self._fail(failure_text('state read', error))

    def _on_joint_goal(self, msg: JointState) -> None:
        with self._lock:
            accepted, message = self.logic.on_joint_goal(msg.name, msg.position)
        if accepted:
            self.get_logger().info(message)
        else:
            self.get_logger().warning(message)

    def _feed_joints(self, msg: Any, received_at: float | None) -> None:
        self.logic.on_joints(msg.name, msg.position, received_at=received_at,
                             stamp=source_stamp(msg.header.stamp))

    def _feed_pose(self, msg: Any, received_at: float | None) -> None:
        position, orientation = msg.pose.position, msg.pose.orientation
        self.logic.on_pose(msg.header.frame_id, (position.x, position.y, position.z),
                           (orientation.x, orientation.y, orientation.z, orientation.w),
                           received_at=received_at, stamp=source_stamp(msg.header.stamp))

    def _take_poses(self) -> None:
        """Thread mode: feed every queued pose, in order, with its receive time (lock held)."""
        if self._pose_sub is None:
            return
        for message, received_at in pose_intake.take_all(self._pose_sub):
            self._feed_state(message, received_at)

    def _apply_config(self, config: GeneratorConfig) -> None:
        """Apply a validated live parameter change from the next command on."""
        with self._lock:
            previous = self.config
            if self._logic is not None:
                if config.skill and config.skill != self._skill:
                    switched, message = self.select_skill(config.skill)
                    if not switched:
                        raise GeneratorConfigError(f'parameter skill: {message}')
                self._logic.update_config(config)
            self.config = config
        self.get_logger().info('parameters changed: ' + ', '.join(
            f'{name} = {getattr(config, name)!r}' for name in GeneratorConfig.__dataclass_fields__
            if getattr(config, name) != getattr(previous, name)))

    def _on_goal(self, msg: PoseStamped) -> None:
        position, orientation = msg.pose.position, msg.pose.orientation
        with self._lock:
            accepted, message = self.logic.on_goal(
                msg.header.frame_id, (position.x, position.y, position.z),
                (orientation.x, orientation.y, orientation.z, orientation.w))
        if accepted:
            self.get_logger().info(message)
        else:
            self.get_logger().warning(message)

    def _on_omega_exit(self, msg: Bool, info: Any) -> None:
        source = info.get('source_timestamp') if isinstance(info, dict) else None
        sent_at = None
        if source and self._is_own_true(int(source)):
            # Only our own sample is matched against the reset time: it was stamped by our
            # clock. Another node's true always stops us, whatever its clock says.
            sent_at = time.monotonic() - (time.time_ns() - int(source)) * 1e-9
        with self._lock:
            self.logic.on_omega_exit(bool(msg.data), sent_at)
            self._flush_events()

    def _is_own_true(self, source_ns: int) -> bool:
        slack = OWN_STAMP_SLACK_NS  # DDS time has its own rounding
        return any(before - slack <= source_ns <= after + slack
                   for before, after in self._own_true_windows)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        with self._lock:
            response.success, response.message = self.logic.reset(check=self._message)
            self._flush_events()
        if not response.success:
            self.get_logger().warning(response.message)
        return response

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> Any:
        with self._lock:
            response.success, response.message = self.logic.set_enabled(bool(request.data))
            self._flush_events()
        return response

    # ----------------------------------------------------------------------------- output
    def _tick(self) -> None:
        """One command: never raises (a failure publishes the stop command, see _fail)."""
        with self._lock:
            stage = 'state read'
            try:
                if self._loop_takes_poses:
                    self._take_poses()
                stage = 'command'
                start = time.monotonic_ns()
                command = self.logic.tick()
                if self.tick_log is not None:
                    # The benchmark's "field + state machine" time: the logic alone, no publish.
                    self.tick_log.append((start, time.monotonic_ns() - start))
                if command is not None:
                    stage = 'message build'
                    message = self._message(command)
                    stage = 'publish'
                    self._cmd_pub.publish(message)
                stage = 'events'
                self._flush_events()
            except Exception as error:  # every failure ends in the stop command
                self._fail(failure_text(stage, error))

    def _fail(self, detail: str) -> None:
        """Latch the fault stop and publish the stop command (lock held).

        If even that fails, the robot cannot be told to stop by us: say so and end the
        process (``main`` returns non-zero).
        """
        try:
            command = self.logic.fault(detail)
            if command is not None:
                self._cmd_pub.publish(self._message(command))
            self._flush_events()
        except Exception as error:
            self.fault = f'{detail}; then the stop command failed: {failure_text("stop", error)}'
            self.get_logger().fatal(self.fault)
            self.context.try_shutdown()

    def _message(self, command: Command) -> Any:
        """Fill the output's message from a command; refuse a non-finite value in it."""
        if command.kind == 'joint_velocity':
            values = command.joint_velocities.tolist()
            self._velocity_msg.data = values
            message: Any = self._velocity_msg
        elif command.kind == 'joint_trajectory':
            point = self._trajectory_msg.points[0]
            point.positions = command.joint_positions.tolist()
            point.velocities = command.joint_velocities.tolist()
            values = [*point.positions, *point.velocities]
            message = self._trajectory_msg
        elif command.kind == 'twist':
            message = self._twist_msg
            message.header.stamp = self.get_clock().now().to_msg()
            linear, angular = command.linear.tolist(), command.angular.tolist()
            twist = message.twist
            twist.linear.x, twist.linear.y, twist.linear.z = linear
            twist.angular.x, twist.angular.y, twist.angular.z = angular
            values = linear + angular
        else:
            message = self._pose_msg
            message.header.stamp = self.get_clock().now().to_msg()
            position, orientation = command.position.tolist(), command.orientation.tolist()
            pose = message.pose
            pose.position.x, pose.position.y, pose.position.z = position
            pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (
                orientation)
            values = position + orientation
        if not finite(values):
            raise ValueError(f'non-finite value in the {command.kind} message: {values}')
        return message

    # ----------------------------------------------------------------------------- execute
    def _accept_goal(self, request: Any) -> GoalResponse:
        """Goals are taken only while active (an inactive generator commands nothing)."""
        return GoalResponse.ACCEPT if self._active else GoalResponse.REJECT

    async def _execute(self, goal_handle: Any) -> Any:
        """Run one goal: preempt the running one, apply the goal, await its outcome."""
        try:
            with self._lock:
                if self._goal is not None:
                    self._finish(self._goal, preempted(self.logic))
                problem = self._start_goal(goal_handle.request)
                since = self.logic.input_serial
                self._flush_events()
        except Exception as error:  # every failure ends in the stop command
            with self._lock:
                self._fail(failure_text('execute goal', error))
            problem = f'execute failed: {error!r}'
        if problem:
            goal_handle.abort()
            return Execute.Result(reached=False, stop_reason='refused', message=problem,
                                  final_distance=math.nan)
        done: Future = Future()
        self._goal = RunningGoal(goal_handle, done, since)
        return await done

    def _start_goal(self, request: Any) -> str:
        """Apply a goal's skill, goal pose or joints and release a stop; return why not."""
        if request.skill:
            switched, message = self.select_skill(request.skill)
            if not switched:
                return message
        logic = self.logic
        joint_goal = list(request.joint_goal)
        if joint_goal:
            if not logic.joint_space:
                return 'joint_goal needs a joint-space model'
            accepted, message = logic.on_joint_goal(logic.joint_names, joint_goal)
            if not accepted:
                return message
        if request.use_goal:
            if logic.joint_space:
                return 'use_goal (a goal pose) needs a task-space model; give joint_goal'
            position, orientation = request.goal.pose.position, request.goal.pose.orientation
            accepted, message = logic.on_goal(
                request.goal.header.frame_id, (position.x, position.y, position.z),
                (orientation.x, orientation.y, orientation.z, orientation.w))
            if not accepted:
                return message
        if logic.state is GeneratorState.STOPPED:
            released, message = logic.reset(check=self._message)
            if not released:
                return message
        return ''

    def _follow_goal(self) -> None:
        """Feedback of the running goal, and its end: reached, stopped or canceled."""
        goal = self._goal
        if goal is None:
            return
        with self._lock:
            logic = self.logic
            if goal.handle.is_cancel_requested:
                command = logic.stop(StopReason.CANCELED, 'the execute goal was canceled')
                if command is not None:
                    self._cmd_pub.publish(self._message(command))
                self._flush_events()
                self._finish(goal, outcome(logic, goal.since) or Outcome(
                    False, StopReason.CANCELED.value, 'canceled', logic.progress()[1]))
                return
            end = outcome(logic, goal.since)
            if end is None:
                value, distance = logic.progress()
                goal.handle.publish_feedback(Execute.Feedback(
                    stamp=self.get_clock().now().to_msg(), lyapunov_value=value,
                    distance_to_goal=distance, state=logic.status()))
                return
            self._finish(goal, end)

    def _finish(self, goal: RunningGoal, end: Outcome) -> None:
        """Set the goal's terminal state and hand its result to the awaiting execute."""
        handle = goal.handle
        if handle.is_active:
            if end.reached:
                handle.succeed()
            elif end.stop_reason == StopReason.CANCELED.value and handle.is_cancel_requested:
                handle.canceled()
            else:
                handle.abort()
        goal.done.set_result(Execute.Result(
            reached=end.reached, stop_reason=end.stop_reason, message=end.message,
            final_distance=end.final_distance))
        if self._goal is goal:
            self._goal = None

    def _flush_events(self) -> None:
        """Log the logic's events and publish the ``omega_exit`` values they ask for."""
        logger = self.get_logger()
        for event in self.logic.drain_events():
            if event.omega_exit is not None:
                before = time.time_ns()
                self._omega_pub.publish(Bool(data=event.omega_exit))
                if event.omega_exit:
                    # The source stamp of our own sample lies in this window (same clock).
                    self._own_true_windows.append((before, time.time_ns()))
                    del self._own_true_windows[:-OWN_TRUE_WINDOWS_KEPT]
            if event.level == 'error':
                logger.error(event.message)
            elif event.level == 'warn':
                logger.warning(event.message)
            else:
                logger.info(event.message)

    def _publish_path(self) -> None:
        with self._lock:
            if self.logic.state is GeneratorState.STOPPED:
                return
            snapshot = self.logic.path_snapshot()
        if snapshot is None:
            return
        try:
            # Outside the lock: the command loop must not wait for a 100-step rollout.
            points = self.logic.planned_path_from(snapshot)
        except (ImportError, ValueError) as error:
            self.get_logger().warning(f'planned path unavailable: {error}',
                                      throttle_duration_sec=10.0)
            return
        path = Path()
        path.header.frame_id = self.logic.frame_id
        path.header.stamp = self.get_clock().now().to_msg()
        poses = []
        for point in points:
            pose = PoseStamped()
            pose.header = path.header
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
                float(point[0]), float(point[1]), float(point[2]))
            pose.pose.orientation.w = 1.0
            poses.append(pose)
        path.poses = poses
        self._path_pub.publish(path)

    def _publish_markers(self) -> None:
        """Omega, goal, arrow field and state as a MarkerArray (see runtime/markers)."""
        with self._lock:
            shapes = scene(self.logic)
            frame = self.logic.frame_id
        stamp = self.get_clock().now().to_msg()
        markers = []
        for index, shape in enumerate(shapes):
            marker = Marker()
            marker.header.frame_id, marker.header.stamp = frame, stamp
            marker.ns, marker.id, marker.action = shape.namespace, index, Marker.ADD
            marker.pose.orientation.w = 1.0
            marker.color.r, marker.color.g, marker.color.b, marker.color.a = shape.colour
            if shape.kind == 'arrows':
                marker.type = Marker.LINE_LIST
                marker.scale.x = float(shape.scale[0])
                marker.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                                 for p in shape.segments.reshape(-1, 3)]
            else:
                marker.type = {'cube': Marker.CUBE, 'sphere': Marker.SPHERE,
                               'text': Marker.TEXT_VIEW_FACING}[shape.kind]
                position = marker.pose.position
                position.x, position.y, position.z = shape.position.tolist()
                marker.scale.x, marker.scale.y, marker.scale.z = shape.scale.tolist()
                marker.text = shape.text
            markers.append(marker)
        self._markers_pub.publish(MarkerArray(markers=markers))

    def _publish_diagnostics(self) -> None:
        with self._lock:
            values = self.logic.diagnostics()
            status_text = self.logic.status()
            obstacle_lines = [] if self._avoidance is None else self._avoidance.drain_warnings()
            if self._avoidance is not None:  # what the motion goes around now, by name
                values['obstacles'] = ', '.join(
                    obstacle.name for obstacle in self._avoidance.obstacles) or 'none'
        for line in obstacle_lines:
            self.get_logger().warning(line)
        with self._lock:
            if self.config.goal_frame:
                values['goal_frame'] = self.config.goal_frame
                values['goal_rejected'] = self._moving_goal.rejected
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: state'
        status.hardware_id = self._model_path
        if status_text in ('running', 'reached'):
            status.level = DiagnosticStatus.OK
            status.message = status_text
        elif status_text == 'waiting' or values['stop_reason'] in ('disabled', 'inactive'):
            status.level = DiagnosticStatus.WARN
            status.message = (status_text if status_text == 'waiting'
                              else f"stopped: {values['stop_reason']}")
        else:
            status.level = DiagnosticStatus.ERROR
            status.message = f"stopped: {values['stop_reason']}"
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self._diag_pub.publish(array)

    # ----------------------------------------------------------------------------- loop thread
    def _loop(self) -> None:
        """Fixed-rate loop on absolute deadlines; a late tick does not shift later ones."""
        period_ns = round(1e9 / self.config.rate_hz)
        deadline = time.monotonic_ns() + period_ns
        while self._running.is_set() and self.context.ok():
            delay = deadline - time.monotonic_ns()
            if delay > 0:
                time.sleep(delay * 1e-9)
            if not self._running.is_set():
                break
            self._tick()
            if self.fault:  # the stop command itself failed: the process ends
                break
            deadline += period_ns
            now = time.monotonic_ns()
            if now - deadline > period_ns:
                # More than a period behind (e.g. suspended): skip ticks instead of bursting.
                deadline = now + period_ns - (now - deadline) % period_ns

    def publish_stop(self, reason: StopReason, detail: str) -> None:
        """Stop the logic and publish its stop command while the context is still up.

        Waits (up to :data:`STOP_ACK_TIMEOUT_S`) until every subscriber acknowledged it: the
        process may end right after this, and a stop command still in a send queue is lost.
        """
        if self._logic is None:
            return
        try:
            with self._lock:
                command = self.logic.stop(reason, detail)
                published = False
                if command is not None and self.context.ok():
                    self._cmd_pub.publish(self._message(command))
                    published = True
                self._flush_events()
            if published and not self._cmd_pub.wait_for_all_acked(
                    Duration(seconds=STOP_ACK_TIMEOUT_S)):
                self.get_logger().warning(
                    f'the stop command was not acknowledged by every subscriber within '
                    f'{STOP_ACK_TIMEOUT_S} s')
        except Exception as error:  # shutting down anyway: report, do not mask the cause
            self.get_logger().error(f'could not publish the stop command: {error!r}')

    def _stop_loop(self) -> None:
        self._running.clear()
        thread = self._loop_thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)
        self._loop_thread = None

    def destroy_node(self) -> None:
        """Stop the loop thread, then destroy the node."""
        self._stop_loop()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Run the generator until interrupted; return the process exit code.

    Parameters
    ----------
    args : sequence of str, optional
        Command line (default ``sys.argv``), including ``--ros-args ...``.

    Returns
    -------
    int
        0 after a clean shutdown, 1 when the node could not start.
    """
    return spin_until_interrupted(
        NODE_NAME, GeneratorNode, GeneratorStartupError, args,
        on_interrupt=lambda node: node.publish_stop(StopReason.SHUTDOWN,
                                                    'the node is shutting down'),
        failed=lambda node: bool(node.fault))


if __name__ == '__main__':
    sys.exit(main())
