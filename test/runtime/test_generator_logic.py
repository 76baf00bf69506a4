"""Tests of the generator's state machine, command law and watchdogs (no DDS, injected clock)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.runtime.supervisor import (
    GeneratorConfig,
    GeneratorConfigError,
    GeneratorLogic,
    GeneratorState,
    PoseVerdict,
    StopReason,
    model_axis_indices,
)

IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass
class LinearFieldModel:
    """Test double of a learned model: f(x) = -gain_matrix (x - goal) on a box workspace."""

    goal: np.ndarray
    gain_matrix: np.ndarray
    workspace_low: np.ndarray
    workspace_high: np.ndarray
    axes: tuple[str, ...]
    frame_id: str = 'world'
    goal_orientation: np.ndarray | None = None
    certified: bool = True
    report: dict = field(default_factory=dict)
    demonstrated_speed: float = 1e6  # the hard cap far away unless a test is about it

    def certificate_statement(self) -> str:
        return 'certified: test double' if self.certified else 'NOT certified: test double'

    def certificate_brief(self) -> str:
        return 'proven (test double)' if self.certified else 'NOT proven (test double)'

    def velocity_at(self, point: np.ndarray) -> np.ndarray:
        return -self.gain_matrix @ (np.asarray(point, dtype=float) - self.goal)

    def velocity(self, points: np.ndarray) -> np.ndarray:
        return -(np.asarray(points, dtype=float) - self.goal) @ self.gain_matrix.T


def planar_model(**overrides: object) -> LinearFieldModel:
    """A 2-D (x, y) model with goal (0.5, 0.2), a spiralling field and Omega [-1, 1]^2."""
    values: dict[str, object] = {
        'goal': np.array([0.5, 0.2]),
        'gain_matrix': np.array([[2.0, -1.0], [1.0, 2.0]]),
        'workspace_low': np.array([-1.0, -1.0]),
        'workspace_high': np.array([1.0, 1.0]),
        'axes': ('x', 'y'),
    }
    values.update(overrides)
    return LinearFieldModel(**values)  # type: ignore[arg-type]


def spatial_model(**overrides: object) -> LinearFieldModel:
    """A 3-D model with goal (0.1, -0.2, 0.3) and Omega [-1, 1]^3."""
    values: dict[str, object] = {
        'goal': np.array([0.1, -0.2, 0.3]),
        'gain_matrix': np.diag([1.0, 2.0, 3.0]),
        'workspace_low': -np.ones(3),
        'workspace_high': np.ones(3),
        'axes': ('x', 'y', 'z'),
    }
    values.update(overrides)
    return LinearFieldModel(**values)  # type: ignore[arg-type]


class FakeClock:
    """Injectable monotonic clock the test advances by hand."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


def make_logic(model: LinearFieldModel | None = None, **config: object
               ) -> tuple[GeneratorLogic, FakeClock]:
    clock = FakeClock()
    settings: dict[str, object] = {'max_linear_speed': 0.0, 'pose_timeout': 0.1}
    settings.update(config)
    logic = GeneratorLogic(model or planar_model(), GeneratorConfig(**settings),  # type: ignore[arg-type]
                           clock=clock)
    return logic, clock


def running_logic(model: LinearFieldModel | None = None, position=(0.0, 0.0, 0.0),
                  **config: object) -> tuple[GeneratorLogic, FakeClock]:
    logic, clock = make_logic(model, **config)
    assert logic.on_pose('world', position, IDENTITY) is PoseVerdict.ACCEPTED
    assert logic.tick() is not None
    assert logic.state is GeneratorState.RUNNING
    logic.drain_events()
    return logic, clock


# ------------------------------------------------------------------------------ command law
def test_twist_equals_field_at_pose_in_model_axes() -> None:
    model = planar_model()
    logic, _ = running_logic(model, speed_scale=0.5)
    rng = np.random.default_rng(3)
    for point in rng.uniform(-0.9, 0.9, size=(20, 2)):
        logic.on_pose('world', (point[0], point[1], 0.0), IDENTITY)
        command = logic.tick()
        assert command is not None and command.kind == 'twist' and not command.is_stop
        assert_allclose(command.linear[:2], 0.5 * model.velocity_at(point), rtol=1e-12)
        assert command.linear[2] == 0.0  # z held at the first pose's value


def test_speed_clipped_by_norm_keeps_direction() -> None:
    model = planar_model()
    logic, _ = running_logic(model, max_linear_speed=0.1)
    logic.on_pose('world', (-0.9, -0.9, 0.0), IDENTITY)
    command = logic.tick()
    assert command is not None
    raw = model.velocity_at(np.array([-0.9, -0.9]))
    assert np.linalg.norm(raw) > 0.1
    assert_allclose(np.linalg.norm(command.linear), 0.1, rtol=1e-12)
    assert_allclose(command.linear[:2] / 0.1, raw / np.linalg.norm(raw), rtol=1e-12)


def test_off_axis_first_order_law_towards_first_pose_then_goal() -> None:
    logic, _ = running_logic(planar_model(), position=(0.0, 0.0, 0.4), off_axis_gain=2.0)
    logic.on_pose('world', (0.0, 0.0, 0.7), IDENTITY)
    command = logic.tick()
    assert command is not None
    assert_allclose(command.linear[2], -2.0 * (0.7 - 0.4))
    accepted, _ = logic.on_goal('world', (0.5, 0.2, 1.0), IDENTITY)
    assert accepted
    command = logic.tick()
    assert command is not None
    assert_allclose(command.linear[2], -2.0 * (0.7 - 1.0))


def test_model_axes_subset_maps_into_pose_position() -> None:
    model = planar_model(axes=('x', 'z'))
    logic, _ = running_logic(model, position=(0.1, 0.3, -0.2))
    logic.on_pose('world', (0.1, 0.5, -0.2), IDENTITY)
    command = logic.tick()
    assert command is not None
    assert_allclose(command.linear[[0, 2]], model.velocity_at(np.array([0.1, -0.2])))
    assert_allclose(command.linear[1], -1.0 * (0.5 - 0.3))
    assert model_axis_indices(('z', 'x')) == (2, 0)
    with pytest.raises(GeneratorConfigError, match='x, y, z'):
        model_axis_indices(('q1', 'q2'))


def test_orientation_law_angular_velocity_and_convergence() -> None:
    goal_q = quat.exp_map(np.array([0.0, 0.0, 0.3]))
    model = spatial_model(goal_orientation=goal_q)
    logic, clock = running_logic(model, position=(0.1, -0.2, 0.3), orientation_gain=2.0,
                                 max_angular_speed=0.0, goal_tolerance=0.01)
    current = quat.exp_map(np.array([0.4, -0.2, 0.1]))
    logic.on_pose('world', (0.1, -0.2, 0.3), current)
    command = logic.tick()
    assert command is not None
    expected = -2.0 * quat.log_map(quat.multiply(current, quat.conjugate(goal_q)))
    assert_allclose(command.angular, expected, atol=1e-12)
    # Integrate q' = 0.5 * omega_world * q: the error angle must decay like exp(-k t).
    q, dt = current.copy(), 1e-3
    for _ in range(1000):
        logic.on_pose('world', (0.1, -0.2, 0.3), q)
        command = logic.tick()
        assert command is not None
        q = quat.normalized(quat.multiply(quat.exp_map(command.angular * dt), q))
        clock.advance(dt)
    error = np.linalg.norm(quat.world_error(q, goal_q))
    initial = np.linalg.norm(quat.world_error(current, goal_q))
    assert_allclose(error, initial * math.exp(-2.0), rtol=1e-2)


def test_orientation_gain_zero_and_goal_orientation_from_first_pose() -> None:
    first = quat.exp_map(np.array([0.0, 0.2, 0.0]))
    logic, _ = make_logic(planar_model(), orientation_gain=1.0)
    logic.on_pose('world', (0.0, 0.0, 0.0), first)
    logic.tick()
    logic.on_pose('world', (0.0, 0.0, 0.0), quat.exp_map(np.array([0.0, 0.5, 0.0])))
    command = logic.tick()
    assert command is not None
    assert_allclose(command.angular, [0.0, -0.3, 0.0], atol=1e-12)  # back to the first pose's
    logic_free, _ = running_logic(planar_model(), orientation_gain=0.0)
    logic_free.on_pose('world', (0.0, 0.0, 0.0), quat.exp_map(np.array([1.0, 0.0, 0.0])))
    command = logic_free.tick()
    assert command is not None
    assert_array_equal(command.angular, np.zeros(3))


def test_angular_speed_clipped() -> None:
    model = spatial_model(goal_orientation=np.array(IDENTITY))
    logic, _ = running_logic(model, orientation_gain=5.0, max_angular_speed=0.5)
    logic.on_pose('world', (0.0, 0.0, 0.0), quat.exp_map(np.array([1.0, 1.0, 0.0])))
    command = logic.tick()
    assert command is not None
    assert_allclose(np.linalg.norm(command.angular), 0.5)


def test_pose_mode_target_is_integrated_field() -> None:
    model = planar_model()
    logic, _ = running_logic(model, output='pose', lookahead=0.2, substeps=8,
                             orientation_gain=0.0)
    x0 = np.array([-0.3, 0.6])
    logic.on_pose('world', (x0[0], x0[1], 0.0), IDENTITY)
    command = logic.tick()
    assert command is not None and command.kind == 'pose'
    # The linear field has the exact flow goal + expm(-A t) (x0 - goal).
    from scipy.linalg import expm

    exact = model.goal + expm(-model.gain_matrix * 0.2) @ (x0 - model.goal)
    assert_allclose(command.position[:2], exact, atol=1e-6)
    assert_allclose(command.position[2], 0.0)
    assert_allclose(command.orientation, IDENTITY)


def test_pose_mode_target_stays_inside_omega() -> None:
    # A field pointing straight out of Omega (not a certified field; it tests the clamp).
    model = planar_model(gain_matrix=-np.eye(2) * 50.0)
    logic, _ = running_logic(model, output='pose', lookahead=0.5, position=(0.9, 0.9, 0.0))
    command = logic.tick()
    assert command is not None
    assert np.all(command.position[:2] <= model.workspace_high)


def test_goal_tolerance_reports_reached_and_zero_field() -> None:
    logic, _ = running_logic(planar_model(), goal_tolerance=0.01)
    logic.on_pose('world', (0.505, 0.2, 0.0), IDENTITY)
    command = logic.tick()
    assert command is not None
    assert_array_equal(command.linear, np.zeros(3))
    assert logic.status() == 'reached' and logic.state is GeneratorState.RUNNING
    logic.on_pose('world', (0.52, 0.2, 0.0), IDENTITY)
    command = logic.tick()
    assert command is not None and np.linalg.norm(command.linear) > 0.0
    assert logic.status() == 'running'


# ------------------------------------------------------------------------------ states and stops
def test_waiting_publishes_nothing_until_a_pose() -> None:
    logic, clock = make_logic()
    for _ in range(5):
        assert logic.tick() is None
        clock.advance(0.05)
    assert logic.state is GeneratorState.WAITING
    logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)
    assert logic.tick() is not None
    assert logic.state is GeneratorState.RUNNING


def test_omega_exit_stops_with_one_zero_twist_then_silence() -> None:
    logic, clock = running_logic()
    assert logic.on_pose('world', (1.2, 0.0, 0.0), IDENTITY) is PoseVerdict.OUTSIDE_OMEGA
    events = logic.drain_events()
    assert [e.omega_exit for e in events] == [True]
    assert 'omega_exit' in events[0].message and events[0].level == 'error'
    assert logic.stop_reason is StopReason.OMEGA_EXIT
    command = logic.tick()
    assert command is not None and command.is_stop
    assert_array_equal(command.linear, np.zeros(3))
    assert_array_equal(command.angular, np.zeros(3))
    for _ in range(10):
        logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)  # back inside: still stopped
        clock.advance(0.01)
        assert logic.tick() is None
    assert logic.drain_events() == []  # logged once


def test_pose_mode_stop_publishes_last_safe_pose() -> None:
    logic, _ = running_logic(output='pose')
    logic.on_pose('world', (0.3, -0.4, 0.1), IDENTITY)
    logic.tick()
    logic.on_pose('world', (0.3, -1.5, 0.1), IDENTITY)
    command = logic.tick()
    assert command is not None and command.is_stop
    assert_allclose(command.position, [0.3, -0.4, 0.1])
    assert logic.tick() is None


def test_watchdog_true_stops_and_false_does_not() -> None:
    logic, _ = running_logic()
    logic.on_omega_exit(False)
    assert logic.state is GeneratorState.RUNNING
    logic.on_omega_exit(True)
    assert logic.stop_reason is StopReason.WATCHDOG
    events = logic.drain_events()
    assert len(events) == 1 and events[0].omega_exit is None  # we do not echo others' true
    command = logic.tick()
    assert command is not None and command.is_stop


def test_watchdog_true_sent_before_reset_is_acknowledged(clock_step: float = 0.01) -> None:
    logic, clock = running_logic()
    logic.on_pose('world', (1.5, 0.0, 0.0), IDENTITY)
    sent_at = clock.now
    clock.advance(clock_step)
    logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)
    assert logic.reset()[0]
    logic.on_omega_exit(True, sent_at=sent_at)  # our own true, delivered after the reset
    assert logic.state is GeneratorState.RUNNING
    logic.on_omega_exit(True, sent_at=clock.now + 0.001)
    assert logic.stop_reason is StopReason.WATCHDOG


def test_a_foreign_true_after_a_reset_always_stops() -> None:
    logic, _ = running_logic()
    logic.on_omega_exit(True)
    assert logic.reset()[0]
    # no sent_at: not our own sample, so its sender's clock is never compared with ours
    logic.on_omega_exit(True)
    assert logic.stop_reason is StopReason.WATCHDOG


def test_stop_for_shutdown_returns_one_stop_command() -> None:
    logic, _ = running_logic()
    command = logic.stop(StopReason.SHUTDOWN, 'shutting down')
    assert command is not None and command.is_stop
    assert_allclose(command.linear, 0.0)
    assert logic.stop_reason is StopReason.SHUTDOWN
    assert logic.stop(StopReason.SHUTDOWN, 'again') is None  # already sent
    assert logic.tick() is None


def test_a_zero_quaternion_is_invalid_unless_orientation_is_free() -> None:
    logic, _ = running_logic()
    logic.on_pose('world', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    assert logic.stop_reason is StopReason.INVALID_POSE
    free, _ = running_logic(orientation_gain=0.0)
    free.on_pose('world', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    assert free.state is GeneratorState.RUNNING
    free.on_pose('world', (0.0, 0.0, float('nan')), (0.0, 0.0, 0.0, 0.0))
    assert free.stop_reason is StopReason.INVALID_POSE


def test_stale_pose_stops() -> None:
    logic, clock = running_logic(pose_timeout=0.1)
    clock.advance(0.09)
    assert logic.tick() is not None and logic.state is GeneratorState.RUNNING
    clock.advance(0.02)
    command = logic.tick()
    assert command is not None and command.is_stop
    assert logic.stop_reason is StopReason.STALE_POSE
    assert logic.tick() is None


@pytest.mark.parametrize('position, orientation', [
    ((math.nan, 0.0, 0.0), IDENTITY),
    ((0.0, math.inf, 0.0), IDENTITY),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (0.0, 0.0, math.nan, 1.0)),
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.5, 0.5)),
])
def test_invalid_pose_stops(position: tuple, orientation: tuple) -> None:
    logic, _ = running_logic()
    assert logic.on_pose('world', position, orientation) is PoseVerdict.INVALID
    assert logic.stop_reason is StopReason.INVALID_POSE
    command = logic.tick()
    assert command is not None and command.is_stop
    assert not logic.reset()[0]  # the latest pose is still invalid


def test_wrong_frame_rejected_throttled_then_stale() -> None:
    logic, clock = running_logic()
    for _ in range(50):
        assert logic.on_pose('map', (0.9, 0.9, 0.0), IDENTITY) is PoseVerdict.WRONG_FRAME
        clock.advance(0.001)
    warnings = logic.drain_events()
    assert len(warnings) == 1 and "'map'" in warnings[0].message
    command = logic.tick()  # 50 ms without a pose in the right frame: still fine
    assert command is not None and not command.is_stop
    clock.advance(0.06)
    command = logic.tick()
    assert command is not None and command.is_stop
    assert logic.stop_reason is StopReason.STALE_POSE
    clock.advance(1.0)
    logic.on_pose('map', (0.0, 0.0, 0.0), IDENTITY)
    assert len(logic.drain_events()) == 2  # the stale stop, then the next throttled warning


def test_reset_rules() -> None:
    logic, clock = make_logic()
    assert logic.reset() == (True, 'not stopped (state waiting): nothing to reset')
    logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)
    logic.tick()
    logic.on_pose('world', (2.0, 0.0, 0.0), IDENTITY)
    logic.drain_events()
    ok, message = logic.reset()
    assert not ok and 'outside' in message
    logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)
    clock.advance(0.2)
    ok, message = logic.reset()
    assert not ok and 'old' in message
    logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)
    assert logic.reset() == (True, 'running')
    events = logic.drain_events()
    assert [e.omega_exit for e in events] == [False]
    assert logic.state is GeneratorState.RUNNING
    command = logic.tick()
    assert command is not None and not command.is_stop


def test_enable_disable() -> None:
    logic, clock = running_logic()
    assert logic.set_enabled(False)[0]
    assert logic.stop_reason is StopReason.DISABLED
    command = logic.tick()
    assert command is not None and command.is_stop
    assert logic.tick() is None
    ok, message = logic.reset()
    assert not ok and 'enable' in message
    logic.set_enabled(True)
    assert logic.state is GeneratorState.WAITING
    clock.advance(0.5)
    assert logic.tick() is None  # the latest pose is stale: wait for a fresh one
    logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)
    assert logic.tick() is not None and logic.state is GeneratorState.RUNNING
    # Enabling does not lift an omega_exit stop.
    logic.on_pose('world', (3.0, 0.0, 0.0), IDENTITY)
    logic.set_enabled(False)
    assert logic.stop_reason is StopReason.OMEGA_EXIT
    ok, message = logic.set_enabled(True)
    assert ok and 'reset' in message and logic.state is GeneratorState.STOPPED


def test_start_disabled() -> None:
    logic, _ = make_logic(start_enabled=False)
    assert logic.stop_reason is StopReason.DISABLED
    assert [e.level for e in logic.drain_events()] == ['warn']
    command = logic.tick()
    assert command is not None and command.is_stop
    logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)
    assert logic.tick() is None


def test_pose_outside_omega_while_waiting_stops() -> None:
    logic, _ = make_logic()
    logic.on_pose('world', (0.0, 5.0, 0.0), IDENTITY)
    assert logic.stop_reason is StopReason.OMEGA_EXIT
    assert [e.omega_exit for e in logic.drain_events()] == [True]


# ------------------------------------------------------------------------------ goal
def test_goal_moves_attractor_and_omega() -> None:
    model = planar_model()
    logic, _ = running_logic(model, position=(0.6, 0.3, 0.0))
    ok, _ = logic.on_goal('world', (0.7, 0.4, 0.0), IDENTITY)
    assert ok
    offset = np.array([0.2, 0.2])
    assert_allclose(logic.goal, [0.7, 0.4])
    low, high = logic.workspace
    assert_allclose(low, model.workspace_low + offset)
    assert_allclose(high, model.workspace_high + offset)
    x = np.array([1.1, 1.1])  # outside the model's Omega, inside the moved one
    assert logic.on_pose('world', (x[0], x[1], 0.0), IDENTITY) is PoseVerdict.ACCEPTED
    command = logic.tick()
    assert command is not None
    assert_allclose(command.linear[:2], model.velocity_at(x - offset))
    assert logic.on_pose('world', (-0.9, 0.0, 0.0), IDENTITY) is PoseVerdict.OUTSIDE_OMEGA


def test_goal_refusals() -> None:
    logic, _ = running_logic(position=(-0.9, -0.9, 0.0))
    before = logic.goal
    ok, message = logic.on_goal('world', (0.9, 0.9, 0.0), IDENTITY)
    assert not ok and 'outside' in message
    ok, message = logic.on_goal('map', (0.5, 0.2, 0.0), IDENTITY)
    assert not ok and "'map'" in message
    ok, message = logic.on_goal('world', (math.nan, 0.2, 0.0), IDENTITY)
    assert not ok and 'finite' in message
    ok, message = logic.on_goal('world', (0.5, 0.2, 0.0), (0.0, 0.0, 0.3, 0.3))
    assert not ok and 'quaternion' in message
    assert_array_equal(logic.goal, before)
    assert logic.state is GeneratorState.RUNNING


def test_closed_loop_reaches_goal_from_several_starts() -> None:
    model = planar_model()
    rng = np.random.default_rng(11)
    for start in rng.uniform(-0.95, 0.95, size=(5, 2)):
        logic, clock = make_logic(model, goal_tolerance=0.005, max_linear_speed=0.5)
        position, dt = np.array([start[0], start[1], 0.0]), 0.01
        for _ in range(1500):
            logic.on_pose('world', position, IDENTITY)
            command = logic.tick()
            assert command is not None and not command.is_stop
            position = position + dt * command.linear
            clock.advance(dt)
        assert np.linalg.norm(position[:2] - model.goal) <= 0.005


# ------------------------------------------------------------------------------ configuration
def test_uncertified_model_refused_unless_allowed() -> None:
    with pytest.raises(GeneratorConfigError, match='allow_uncertified'):
        make_logic(planar_model(certified=False))
    logic, _ = make_logic(planar_model(certified=False), allow_uncertified=True)
    assert logic.diagnostics()['certified'] == 'false'


def test_frame_parameter_overrides_or_checks_model_frame() -> None:
    logic, _ = make_logic(planar_model(frame_id=''), frame_id='base_link')
    assert logic.frame_id == 'base_link'
    logic, _ = make_logic(planar_model(frame_id='world'))
    assert logic.frame_id == 'world'
    with pytest.raises(GeneratorConfigError, match='base_link'):
        make_logic(planar_model(frame_id='world'), frame_id='base_link')


@pytest.mark.parametrize('name, value', [
    ('rate_hz', 0.0), ('pose_timeout', -1.0), ('output', 'wrench'), ('substeps', 0),
    ('speed_scale', math.nan), ('max_linear_speed', -0.1),
    # Upper bounds a real robot could use (the safety issue: 1e308 passed validation).
    ('speed_scale', 10.5), ('speed_scale', 1e308), ('rate_hz', 6000.0),
    ('orientation_gain', 101.0), ('off_axis_gain', 1e9), ('max_angular_speed', 1e308),
    ('pose_timeout', 11.0), ('lookahead', 60.0), ('max_linear_speed', math.inf),
])
def test_bad_config_names_the_parameter(name: str, value: object) -> None:
    with pytest.raises(GeneratorConfigError, match=name):
        GeneratorConfig(**{name: value})  # type: ignore[arg-type]


def test_diagnostics_and_certificate_text() -> None:
    logic, _ = running_logic()
    logic.on_omega_exit(True)
    values = logic.diagnostics()
    assert values['state'] == 'stopped' and values['stop_reason'] == 'watchdog'
    # The full statement is in the diagnostics; the start-up log has the brief one.
    assert values['certificate'] == 'certified: test double'
    assert logic.certificate_brief() == 'proven (test double)'
    modified = GeneratorLogic(planar_model(), GeneratorConfig(), clock=FakeClock(),
                              modifiers=[RecordingModifier((0.0, 0.0))])
    assert modified.diagnostics()['certificate'] == 'certified: test double; test modifier'
    assert modified.certificate_brief() == ('proven (test double); modified by the test '
                                            'modifier (full statement in diagnostics)')


# ------------------------------------------------------------------------------ quaternions
def test_quaternion_exp_log_round_trip() -> None:
    rng = np.random.default_rng(5)
    for vector in rng.uniform(-1.5, 1.5, size=(20, 3)):
        assert_allclose(quat.log_map(quat.exp_map(vector)), vector, atol=1e-12)
    q = quat.exp_map(np.array([0.0, 0.0, 1.0]))
    assert_allclose(quat.converge(q, quat.IDENTITY_QUATERNION, 0.5),
                    quat.exp_map(np.array([0.0, 0.0, 0.5])), atol=1e-12)
    assert_allclose(quat.log_map(-q), quat.log_map(q), atol=1e-12)  # q and -q: one rotation


def test_planned_path_follows_the_moved_field_and_off_axis_law() -> None:
    from scipy.linalg import expm

    model = planar_model()
    logic, _ = running_logic(model, position=(0.0, 0.0, 0.5), path_horizon=1.0, path_points=50,
                             speed_scale=2.0, off_axis_gain=3.0)
    assert logic.on_goal('world', (0.6, 0.3, 0.2), IDENTITY)[0]
    logic.on_pose('world', (-0.2, 0.4, 0.5), IDENTITY)
    path = logic.planned_path()
    assert path is not None and path.shape == (51, 3)
    assert_allclose(path[0], [-0.2, 0.4, 0.5])
    goal = np.array([0.6, 0.3])  # the field moved with the goal: flow towards it, twice as fast
    exact = goal + expm(-model.gain_matrix * 2.0) @ (np.array([-0.2, 0.4]) - goal)
    assert_allclose(path[-1, :2], exact, atol=1e-6)
    assert_allclose(path[-1, 2], 0.2 + 0.3 * math.exp(-3.0), atol=1e-12)
    logic.on_pose('world', (math.nan, 0.0, 0.0), IDENTITY)
    assert logic.planned_path() is None


@pytest.mark.parametrize('output', ['twist', 'pose'])
def test_a_non_finite_command_is_never_published(output: str) -> None:
    """A field that returns NaN at a valid pose inside Omega: stop, never a NaN command."""
    model = planar_model(gain_matrix=np.array([[np.nan, 0.0], [0.0, 1.0]]))
    logic, clock = make_logic(model, output=output, max_linear_speed=0.0)
    logic.on_pose('world', (0.2, 0.1, 0.0), IDENTITY)
    first = logic.tick()
    assert logic.state is GeneratorState.STOPPED
    assert logic.stop_reason is StopReason.INVALID_COMMAND
    assert first is not None and first.is_stop
    values = first.linear if output == 'twist' else first.position
    assert np.all(np.isfinite(values))
    if output == 'twist':
        assert np.all(first.linear == 0.0) and np.all(first.angular == 0.0)
    else:
        assert_allclose(first.position, [0.2, 0.1, 0.0])  # the last safe pose
    clock.now += 0.01
    logic.on_pose('world', (0.2, 0.1, 0.0), IDENTITY)
    assert logic.tick() is None  # silence after the stop
    assert any('non-finite' in event.message for event in logic.drain_events())


# ------------------------------------------------------------------------------ hard cap, faults
@pytest.mark.parametrize('output', ['twist', 'pose'])
def test_the_hard_cap_holds_with_every_limit_off_and_the_largest_speed_scale(output: str) -> None:
    """10x the fastest demonstrated speed, whatever the parameters (0: no limit of a kind)."""
    model = planar_model(gain_matrix=np.diag([1e300, 1e300]), demonstrated_speed=0.02)
    logic, _ = running_logic(model, output=output, max_linear_speed=0.0, speed_scale=10.0,
                             position=(0.9, -0.9, 0.0))
    assert logic.hard_speed == pytest.approx(0.2)
    command = logic.tick()
    assert command is not None and not command.is_stop
    if output == 'twist':
        assert np.linalg.norm(command.linear) == pytest.approx(0.2, rel=1e-12)
        direction = model.velocity_at(np.array([0.9, -0.9]))
        assert_allclose(command.linear[:2] / 0.2, direction / math.hypot(*direction))
    else:  # the look-ahead target lies at most lookahead * cap away
        step = np.linalg.norm(command.position[:2] - np.array([0.9, -0.9]))
        assert 0.0 < step <= 0.2 * logic.config.lookahead * (1 + 1e-9)
    # A user limit below the cap still binds; one above it does not lift the cap.
    logic.update_config(GeneratorConfig(max_linear_speed=0.05, speed_scale=10.0,
                                        pose_timeout=0.1, output=output))
    logic.on_pose('world', (0.9, -0.9, 0.0), IDENTITY)
    command = logic.tick()
    assert command is not None
    if output == 'twist':
        assert np.linalg.norm(command.linear) == pytest.approx(0.05, rel=1e-12)
        logic.update_config(GeneratorConfig(max_linear_speed=5.0, speed_scale=10.0,
                                            pose_timeout=0.1))
        logic.on_pose('world', (0.9, -0.9, 0.0), IDENTITY)
        command = logic.tick()
        assert command is not None
        assert np.linalg.norm(command.linear) == pytest.approx(0.2, rel=1e-12)


def test_huge_finite_field_values_give_a_capped_command_not_an_exception() -> None:
    """Finite values near the float maximum: norms by hypot do not overflow, nothing raises."""
    model = planar_model(gain_matrix=np.diag([-1.7e308, -1.7e308]))  # v = (6.8e307, 1.2e308)
    logic, _ = running_logic(model, max_linear_speed=0.0, position=(0.9, 0.9, 0.0))
    command = logic.tick()
    assert command is not None and logic.state is GeneratorState.RUNNING
    assert np.all(np.isfinite(command.linear))
    assert np.linalg.norm(command.linear) == pytest.approx(logic.hard_speed, rel=1e-12)


def test_the_angular_velocity_has_a_hard_cap_too() -> None:
    from stable_vf_ros.runtime.config import HARD_ANGULAR_SPEED

    logic, _ = running_logic(orientation_gain=100.0, max_angular_speed=0.0)
    half = math.sqrt(0.5)
    logic.on_pose('world', (0.0, 0.0, 0.0), (half, 0.0, 0.0, half))  # 90 deg off the goal
    command = logic.tick()
    assert command is not None
    assert np.linalg.norm(command.angular) == pytest.approx(HARD_ANGULAR_SPEED, rel=1e-9)


class RaisingModel(LinearFieldModel):
    """The field raises while ``broken`` is set (a fault inside the command law)."""

    broken: bool = False

    def velocity_at(self, point: np.ndarray) -> np.ndarray:
        if self.broken:
            raise OverflowError('injected overflow in the field')
        return super().velocity_at(point)


@pytest.mark.parametrize('output', ['twist', 'pose'])
def test_an_exception_in_the_tick_latches_the_fault_stop_and_reset_runs_a_dry_tick(
        output: str) -> None:
    model = RaisingModel(**vars(planar_model()))
    logic, _ = running_logic(model, output=output)
    model.broken = True
    logic.on_pose('world', (0.3, 0.1, 0.0), IDENTITY)
    command = logic.tick()  # must not raise
    assert command is not None and command.is_stop
    assert logic.state is GeneratorState.STOPPED and logic.stop_reason is StopReason.FAULT
    assert 'OverflowError' in logic.stop_detail and 'velocity_at' in logic.stop_detail
    events = logic.drain_events()
    assert [e.level for e in events] == ['error'] and 'fault' in events[0].message
    logic.on_pose('world', (0.3, 0.1, 0.0), IDENTITY)
    assert logic.tick() is None and logic.fault('again') is None  # latched: silence
    assert logic.drain_events() == []  # logged once
    accepted, message = logic.reset()
    assert not accepted and 'would fail again' in message and 'OverflowError' in message
    assert logic.state is GeneratorState.STOPPED
    refusing = logic.reset(check=lambda command: 1 / 0)  # the node's message build fails
    model.broken = False
    assert not logic.reset(check=lambda command: 1 / 0)[0] and not refusing[0]
    accepted, message = logic.reset()
    assert accepted, message
    command = logic.tick()
    assert command is not None and not command.is_stop and logic.state is GeneratorState.RUNNING
    if output == 'twist':
        assert_allclose(command.linear[:2], model.velocity_at(np.array([0.3, 0.1])))


class RecordingModifier:
    """A field modifier that records what it was given and returns a fixed velocity."""

    def __init__(self, velocity: tuple[float, float]) -> None:
        self.velocity = np.array(velocity)
        self.seen: list[tuple[np.ndarray, np.ndarray]] = []

    def modify(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        self.seen.append((x.copy(), v.copy()))
        return self.velocity.copy()

    def describe(self) -> str:
        return 'test modifier'

    def brief(self) -> str:
        return 'the test modifier'


@pytest.mark.parametrize('output', ['twist', 'pose'])
def test_field_modifiers_act_after_the_field_and_before_the_limits(output: str) -> None:
    """A modifier sees the moved-frame state and the scaled field; the limits still bind."""
    model = planar_model()
    modifier = RecordingModifier((3.0, 4.0))  # |v| = 5: above the 0.5 speed limit
    clock = FakeClock()
    logic = GeneratorLogic(model, GeneratorConfig(output=output, max_linear_speed=0.5,
                                                  speed_scale=2.0, pose_timeout=0.1),
                           clock=clock, modifiers=[modifier])
    assert logic.on_goal('world', (0.6, 0.3, 0.0))[0]  # the attractor moves by (0.1, 0.1)
    logic.on_pose('world', (0.2, -0.1, 0.0), IDENTITY)
    command = logic.tick()
    assert command is not None and not command.is_stop
    x, v = modifier.seen[0]
    assert_allclose(x, [0.2, -0.1])  # where the robot is, not the model's frame
    assert_allclose(v, 2.0 * model.velocity_at(np.array([0.1, -0.2])))  # scaled, moved field
    if output == 'twist':
        assert_allclose(command.linear[:2], [0.3, 0.4])  # clipped to 0.5, direction kept
    else:
        assert np.linalg.norm(command.position[:2] - [0.2, -0.1]) <= 0.5 * 0.1 * (1 + 1e-9)
    modifier.velocity = np.array([math.nan, 0.0])
    logic.on_pose('world', (0.2, -0.1, 0.0), IDENTITY)
    command = logic.tick()
    assert command is not None and command.is_stop
    assert logic.stop_reason is StopReason.INVALID_COMMAND


# ------------------------------------------------------------------------------ stale pose resume
def stale_logic(**config: object) -> tuple[GeneratorLogic, FakeClock]:
    """A running generator (pose stamped 1.0 at (0, 0)) stopped by a 0.2 s pose gap."""
    logic, clock = make_logic(**config)
    assert logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY, stamp=1.0) is PoseVerdict.ACCEPTED
    assert logic.tick() is not None
    clock.advance(0.2)
    command = logic.tick()
    assert command is not None and command.is_stop and logic.stop_reason is StopReason.STALE_POSE
    logic.drain_events()
    return logic, clock


def feed(logic: GeneratorLogic, clock: FakeClock, stamps: list[float],
         step: float = 0.001) -> list[object]:
    """Poses a small step apart with the given stamps; return the tick results after each."""
    results = []
    for k, stamp in enumerate(stamps, start=1):
        clock.advance(0.01)
        logic.on_pose('world', (step * k, 0.0, 0.0), IDENTITY, stamp=stamp)
        results.append(logic.tick())
    return results


def test_a_stale_pose_stop_resumes_after_resume_ticks_fresh_poses() -> None:
    logic, clock = stale_logic(resume_ticks=3)
    results = feed(logic, clock, [1.1, 1.2])
    assert results == [None, None] and logic.state is GeneratorState.STOPPED
    (command,) = feed(logic, clock, [1.3])
    assert command is not None and not command.is_stop and logic.state is GeneratorState.RUNNING
    events = logic.drain_events()
    assert [e.message for e in events if 'resumed' in e.message] == [
        events[0].message] and 'resumed after 3 fresh poses' in events[0].message


def test_stale_poses_do_not_count_and_break_the_run_of_fresh_ones() -> None:
    logic, clock = stale_logic(resume_ticks=2)
    feed(logic, clock, [1.0, 0.5, 1.1, 1.1])  # same/older stamps, one fresh, a repeat
    assert logic.state is GeneratorState.STOPPED
    feed(logic, clock, [1.2, 1.3])
    assert logic.state is GeneratorState.RUNNING


def test_latch_waits_for_reset() -> None:
    logic, clock = stale_logic(stale_pose='latch')
    feed(logic, clock, [1.1 + 0.1 * k for k in range(10)])
    assert logic.state is GeneratorState.STOPPED and logic.stop_reason is StopReason.STALE_POSE
    assert 'waiting for ~/reset' in logic.stop_detail
    assert logic.reset()[0] and logic.state is GeneratorState.RUNNING


def test_a_jump_latches_the_stale_stop_until_reset() -> None:
    logic, clock = stale_logic(resume_ticks=2)
    clock.advance(0.01)
    logic.on_pose('world', (0.5, 0.5, 0.0), IDENTITY, stamp=1.1)  # 0.71 > 0.05 * 2.83
    events = logic.drain_events()
    assert len(events) == 1 and '~/reset' in events[0].message
    assert 'the state jumped 0.707107 m between two poses (resume_jump bound 0.141421 m)' in (
        events[0].message)
    feed(logic, clock, [1.2 + 0.1 * k for k in range(5)])
    assert logic.state is GeneratorState.STOPPED and logic.drain_events() == []  # logged once
    assert logic.reset()[0] and logic.state is GeneratorState.RUNNING


@pytest.mark.parametrize('position, reason', [
    ((2.0, 0.0, 0.0), StopReason.OMEGA_EXIT), ((math.nan, 0.0, 0.0), StopReason.INVALID_POSE)])
def test_a_bad_pose_during_a_stale_stop_latches_its_own_stop(position: tuple,
                                                             reason: StopReason) -> None:
    logic, clock = stale_logic(resume_ticks=1)
    clock.advance(0.01)
    logic.on_pose('world', position, IDENTITY, stamp=1.1)
    assert logic.stop_reason is reason
    command = logic.tick()
    assert command is not None and command.is_stop  # the new stop sends its stop command
    feed(logic, clock, [1.2 + 0.1 * k for k in range(5)])
    assert logic.state is GeneratorState.STOPPED and logic.stop_reason is reason


def test_only_stale_stops_resume() -> None:
    logic, clock = running_logic(resume_ticks=1)
    logic.on_omega_exit(True)
    assert logic.tick() is not None and logic.stop_reason is StopReason.WATCHDOG
    feed(logic, clock, [1.0 + 0.1 * k for k in range(5)])
    assert logic.state is GeneratorState.STOPPED
