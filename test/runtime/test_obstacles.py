"""Tests of the obstacle avoidance (runtime/obstacles.py) and its stops, without DDS."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from test_generator_logic import IDENTITY, FakeClock, LinearFieldModel, planar_model, spatial_model

from stable_vf_ros.runtime.config import GeneratorConfig
from stable_vf_ros.runtime.obstacles import (
    BLOCKED_FRACTION,
    DEFAULT_INFLUENCE,
    LATENCY_HORIZON,
    Obstacle,
    ObstacleAvoidance,
    ObstacleError,
    avoidance_from_config,
    obstacles_from_yaml,
)
from stable_vf_ros.runtime.replay import closed_loop_rollout
from stable_vf_ros.runtime.supervisor import GeneratorLogic, GeneratorState, StopReason

YAW = (0.0, 0.0, math.sin(0.35), math.cos(0.35))
TILT = tuple(np.array([0.3, -0.2, 0.5, 0.8]) / np.linalg.norm([0.3, -0.2, 0.5, 0.8]))


def obstacle(shape: str, center=(0.0, 0.0, 0.0), size=0.2, **extra: object) -> Obstacle:
    extents = {'sphere': (size, size, size), 'box': (size, 0.7 * size, 0.5 * size),
               'cylinder': (size, size, 0.8 * size)}[shape]
    values: dict[str, object] = {'name': f'{shape}_0', 'shape': shape, 'center': center,
                                 'half_extents': extents}
    values.update(extra)
    return Obstacle(**values)  # type: ignore[arg-type]


def straight_model(dims: int) -> LinearFieldModel:
    """f(x) = -(x - x*) with x* at +0.7 on the first axis: a start at -0.7 aims at the origin."""
    goal = np.zeros(dims)
    goal[0] = 0.7
    make = planar_model if dims == 2 else spatial_model
    return make(goal=goal, gain_matrix=np.eye(dims))


def euler(avoidance: ObstacleAvoidance, model: LinearFieldModel, start: np.ndarray,
          dt: float = 2e-3, steps: int = 5000) -> tuple[np.ndarray, float]:
    """Integrate the modulated field; return the end and the smallest distance on the way."""
    x = np.array(start, dtype=float)
    smallest = math.inf
    for _ in range(steps):
        x = x + dt * avoidance.modify(x, model.velocity_at(x))
        smallest = min(smallest, min(avoidance.distances(x.tolist())))
    return x, smallest


@pytest.mark.parametrize('dims', [2, 3])
@pytest.mark.parametrize('shape', ['sphere', 'box', 'cylinder'])
def test_motion_goes_around_and_reaches_the_goal_never_entering(shape: str, dims: int) -> None:
    model = straight_model(dims)
    avoidance = ObstacleAvoidance(model, clock=lambda: 0.0, margin=0.02)
    assert avoidance.set_obstacles([obstacle(shape, orientation=YAW if dims == 2 else TILT)]) \
        == []
    rng = np.random.default_rng(5)
    for _ in range(3):
        start = np.zeros(dims)
        start[0] = -0.7
        start[1:] = rng.normal(scale=0.02, size=dims - 1)  # near the head-on saddle
        end, smallest = euler(avoidance, model, start)
        assert smallest > 0.0
        assert_allclose(end, model.goal, atol=1e-3)


@pytest.mark.parametrize('shape', ['sphere', 'box', 'cylinder'])
def test_velocity_is_tangent_on_the_inflated_surface(shape: str) -> None:
    model = spatial_model()
    avoidance = ObstacleAvoidance(model, clock=lambda: 0.0, margin=0.05)
    avoidance.set_obstacles([obstacle(shape, center=(0.1, 0.1, 0.0), orientation=TILT)])
    entry = avoidance._compiled[0]
    rng = np.random.default_rng(1)
    checked = 0
    for direction in rng.normal(size=(60, 3)):
        # March from the centre outward to the inflated surface (distance 0).
        direction /= np.linalg.norm(direction)
        low, high = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (low + high)
            point = np.array(entry.center) + mid * direction
            low, high = (mid, high) if avoidance.distances(point.tolist())[0] < 0 else (low, mid)
        point = np.array(entry.center) + high * direction
        if np.any(np.abs(point) > 0.9):
            continue  # keep clear of Omega's faces (their rows are another test)
        normal = avoidance._geometry(point.tolist(), 0.0)[0][1:4]
        v = rng.normal(size=3)
        u = avoidance.modify(point, v.copy())
        assert abs(float(np.dot(u, normal))) <= 1e-6 * np.linalg.norm(v)
        checked += 1
    assert checked > 40


def test_field_is_left_alone_beyond_the_influence_distance() -> None:
    model = spatial_model()
    avoidance = ObstacleAvoidance(model, clock=lambda: 0.0, influence=0.5)
    avoidance.set_obstacles([obstacle('box', orientation=TILT)])
    rng = np.random.default_rng(2)
    far = 0
    for point in rng.uniform(-1.0, 1.0, size=(200, 3)):
        v = model.velocity_at(point)
        u = avoidance.modify(point, v.copy())
        if avoidance.distances(point.tolist())[0] >= avoidance._compiled[0].influence:
            assert np.array_equal(u, v)
            far += 1
        else:
            assert not np.array_equal(u, v) or np.allclose(v, 0.0)
    assert far > 50


def test_face_rows_hold_and_keep_the_motion_out_of_the_obstacle() -> None:
    # A box near the high x face: its modulation pushes the motion along it toward the face.
    model = planar_model(goal=np.array([-0.5, -0.5]), gain_matrix=np.eye(2))
    avoidance = ObstacleAvoidance(model, clock=lambda: 0.0, barrier_rate=2.0, influence=2.0)
    avoidance.set_obstacles([Obstacle('wall', 'box', (0.75, 0.0, 0.0), (0.15, 0.4, 0.5))])
    rng = np.random.default_rng(4)
    low, high = model.workspace_low, model.workspace_high
    for _ in range(400):
        point = rng.uniform([0.55, -0.6], [1.0, 0.6])
        d = avoidance.distances(point.tolist())[0]
        if d <= 0.0:
            continue
        v = rng.normal(scale=3.0, size=2)
        u = avoidance.modify(point, v.copy())
        assert np.all(u >= -2.0 * (point - low) - 1e-12)
        assert np.all(u <= 2.0 * (high - point) + 1e-12)
    # On a sphere's surface near the face, where the clip of the x row alone would turn the
    # tangent motion into it: the re-imposed rows keep it tangent or outward.
    ball = ObstacleAvoidance(model, clock=lambda: 0.0, barrier_rate=2.0)
    ball.set_obstacles([Obstacle('ball', 'sphere', (0.6, 0.0, 0.0), (0.2, 0.2, 0.2))])
    surface = np.array([0.6 + 0.2 / math.sqrt(2.0), 0.2 / math.sqrt(2.0)])
    normal = np.array([1.0, 1.0]) / math.sqrt(2.0)
    u = ball.modify(surface, np.array([3.0, -3.0]))
    assert float(np.dot(u, normal)) >= -1e-9
    assert u[0] <= 2.0 * (high[0] - surface[0]) + 1e-12
    assert np.linalg.norm(u) > 0.1  # not simply stopped


def test_omega_stays_invariant_in_closed_loop_with_an_obstacle_near_a_face() -> None:
    model = planar_model(goal=np.array([0.5, 0.0]), gain_matrix=np.eye(2))
    config = GeneratorConfig(max_linear_speed=0.0, goal_tolerance=1e-3, pose_timeout=1.0,
                             frame_id='world')
    run = closed_loop_rollout(model, config, (-0.9, 0.95), dt=2e-3, duration=20.0,
                              obstacles=[Obstacle('near_face', 'sphere', (-0.2, 0.55, 0.0),
                                                  (0.3, 0.3, 0.3))])
    assert run.outcome == 'reached'
    assert np.all(run.positions >= model.workspace_low) and np.all(
        run.positions <= model.workspace_high)
    assert run.avoidance is not None
    assert min(min(run.avoidance.distances(p.tolist())) for p in run.positions) > 0.0


def test_goal_inside_an_obstacle_stops_with_goal_blocked_at_its_surface() -> None:
    model = straight_model(2)
    config = GeneratorConfig(max_linear_speed=0.0, goal_tolerance=1e-3, pose_timeout=1.0,
                             frame_id='world')
    blocker = Obstacle('blocker', 'sphere', (0.6, 0.05, 0.0), (0.2, 0.2, 0.2))
    run = closed_loop_rollout(model, config, (-0.7, 0.1), dt=2e-3, duration=30.0,
                              obstacles=[blocker])
    assert run.outcome == 'goal_blocked'
    assert run.avoidance is not None
    distances = [run.avoidance.distances(p.tolist())[0] for p in run.positions]
    assert min(distances) > 0.0
    # Stopped at the surface: within the larger of the contact distance and 10 % of the
    # blocker's influence distance (DEFAULT_INFLUENCE x its half-extent 0.2; the modulated
    # approach slows to zero at the surface).
    assert distances[-1] <= max(run.avoidance.contact_distance,
                                BLOCKED_FRACTION * DEFAULT_INFLUENCE * 0.2)


def test_state_inside_an_obstacle_stops_with_inside_obstacle_and_reset_refuses() -> None:
    model = planar_model()
    clock = FakeClock()
    avoidance = ObstacleAvoidance(model, clock=clock)
    logic = GeneratorLogic(model, GeneratorConfig(max_linear_speed=0.0, pose_timeout=1.0),
                           clock=clock, modifiers=[avoidance])
    logic.on_pose('world', (-0.5, 0.0, 0.0), IDENTITY)
    assert logic.tick() is not None and logic.state is GeneratorState.RUNNING
    avoidance.set_obstacles([Obstacle('dropped', 'box', (-0.5, 0.0, 0.0), (0.1, 0.1, 0.1))])
    command = logic.tick()  # no new pose: the obstacle change alone recomputes
    assert command is not None and command.is_stop
    assert logic.stop_reason is StopReason.INSIDE_OBSTACLE
    assert "'dropped'" in logic.stop_detail
    assert re.search(r'\(0\.\d+ m inside its inflated surface\)', logic.stop_detail)
    accepted, reason = logic.reset()
    assert not accepted and 'inside_obstacle' in reason


def test_moving_obstacle_velocity_from_stamps_and_relative_tangency() -> None:
    model = spatial_model()
    clock = FakeClock()
    avoidance = ObstacleAvoidance(model, clock=clock)
    moving = obstacle('sphere', center=(0.0, 0.0, 0.0))
    avoidance.set_obstacles([moving], stamp=10.0)
    avoidance.set_obstacles([Obstacle(**{**moving.__dict__, 'center': (0.02, 0.0, 0.0)})],
                            stamp=10.1)
    assert_allclose(avoidance._compiled[0].velocity, [0.2, 0.0, 0.0], rtol=1e-9)
    clock.advance(0.5)  # extrapolated: the centre is now at 0.12
    point = np.array([0.12 + 0.2, 0.0, 0.0])  # on its surface, in front of it
    assert abs(avoidance.distances(point.tolist())[0]) < 1e-12
    # Seen from a standstill, the velocity change 0.2 over 0.1 s: a buffer of 2 x 0.02, plus
    # the latency buffer of 0.1 s at 0.2 m/s.
    assert avoidance._compiled[0].prediction == pytest.approx(0.04 + LATENCY_HORIZON * 0.2)
    u = avoidance.modify(point, np.array([-1.0, 0.3, 0.0]))
    # Relative to the obstacle the motion does not approach it (it leaves the prediction
    # buffer): the normal speed is at least the obstacle's.
    assert u[0] >= 0.2 - 1e-9
    buffer = avoidance._compiled[0].prediction
    outside = np.array([0.12 + 0.2 + buffer, 0.0, 0.0])  # on the buffer's edge: tangent
    u = avoidance.modify(outside, np.array([-1.0, 0.3, 0.0]))
    assert_allclose(u[0], 0.2, atol=1e-9)
    assert avoidance.needs_recompute()


def test_moving_obstacle_crossing_the_path_is_never_entered() -> None:
    model = straight_model(2)
    config = GeneratorConfig(max_linear_speed=0.0, goal_tolerance=1e-3, pose_timeout=1.0,
                             frame_id='world')

    def crossing(t: float) -> list[Obstacle]:
        return [Obstacle('cart', 'box', (0.0, -0.5 + 0.08 * t, 0.0), (0.1, 0.1, 0.1))]

    run = closed_loop_rollout(model, config, (-0.7, 0.0), dt=2e-3, duration=30.0,
                              obstacles=crossing, update_period=0.05)
    assert run.outcome == 'reached'
    probe = ObstacleAvoidance(model, clock=lambda: 0.0)
    for position, t in zip(run.positions, run.times, strict=True):
        probe.set_obstacles(crossing(float(t)), stamp=float(t))
        probe._compiled[0].moving = False  # the true position now, not an extrapolation
        assert probe.distances(position.tolist())[0] > 0.0


@pytest.mark.parametrize('start_y', [-0.3, -0.2])
def test_a_moving_obstacle_is_not_entered_when_the_speed_limit_binds(start_y: float) -> None:
    # The box crosses the path at 0.06 m/s (20 % of the limit) and catches the motion from the
    # side. The field (gain 10) is far above the 0.3 m/s limit and, at the box's surface,
    # mostly tangential: the limit's common factor alone leaves the motion slower along the
    # box's normal than the box (without the re-imposed rows these runs end inside it).
    model = planar_model(goal=np.array([0.7, 0.0]), gain_matrix=10.0 * np.eye(2))
    config = GeneratorConfig(max_linear_speed=0.3, goal_tolerance=1e-3, pose_timeout=1.0,
                             frame_id='world')

    def crossing(t: float) -> list[Obstacle]:
        return [Obstacle('cart', 'box', (-0.1, start_y + 0.06 * min(t, 8.0), 0.0),
                         (0.2, 0.2, 0.1))]

    run = closed_loop_rollout(model, config, (-0.7, 0.0), dt=2e-3, duration=30.0,
                              obstacles=crossing, update_period=0.05)
    assert run.outcome == 'reached'
    probe = ObstacleAvoidance(model, clock=lambda: 0.0)
    gaps = []
    for position, t in zip(run.positions, run.times, strict=True):
        probe.set_obstacles(crossing(float(t)), stamp=float(t))
        probe._compiled[0].moving = False  # the true position now, not an extrapolation
        gaps.append(probe.distances(position.tolist())[0])
    # Outside the latency buffer too (LATENCY_HORIZON x 0.06 m/s), up to 1 % of it.
    assert min(gaps) > 0.99 * LATENCY_HORIZON * 0.06, min(gaps)


def test_refusals_name_the_obstacle_and_apply_the_others_whole() -> None:
    model = spatial_model()
    avoidance = ObstacleAvoidance(model, clock=lambda: 0.0)
    good = obstacle('sphere', center=(0.5, 0.5, 0.5), name='good')
    refusals = avoidance.set_obstacles([
        good,
        obstacle('box', frame_id='camera', name='elsewhere'),
        obstacle('box', center=(math.nan, 0.0, 0.0), name='nan_center'),
        Obstacle('flat', 'box', (0.0, 0.0, 0.0), (0.1, 0.1, 0.0)),
        Obstacle('blob', 'torus', (0.0, 0.0, 0.0), (0.1, 0.1, 0.1)),
    ])
    assert len(refusals) == 4
    for name, what in (('elsewhere', 'frame'), ('nan_center', 'not finite'),
                       ('flat', 'degenerate'), ('blob', 'shape')):
        assert any(f"'{name}'" in line and what in line for line in refusals), refusals
    assert [o.name for o in avoidance.obstacles] == ['good']
    assert 'good' in avoidance.describe() and 'elsewhere' not in avoidance.describe()


def test_joint_space_models_are_refused() -> None:
    model = planar_model(axes=('q0', 'q1'))
    model.space = 'joint'  # type: ignore[attr-defined]
    with pytest.raises(ObstacleError, match='joint-space'):
        ObstacleAvoidance(model)


def test_lifetime_expires_and_touching_obstacles_are_named() -> None:
    model = spatial_model()
    clock = FakeClock()
    avoidance = ObstacleAvoidance(model, clock=clock)
    avoidance.set_obstacles([obstacle('sphere', name='a', lifetime=0.5),
                             obstacle('box', center=(0.25, 0.0, 0.0), name='b'),
                             obstacle('sphere', center=(0.0, 0.7, 0.0), name='c')])
    assert any("'a' and 'b' touch" in line for line in avoidance.warnings)
    assert not any("'c'" in line for line in avoidance.warnings)
    assert 'touching' in avoidance.describe()
    clock.advance(0.6)
    assert [o.name for o in avoidance.obstacles] == ['b', 'c']
    assert any("'a' expired" in line for line in avoidance.drain_warnings())
    assert avoidance.warnings == []


def test_certificate_statement_names_the_obstacles() -> None:
    model = planar_model()
    avoidance = ObstacleAvoidance(model, clock=lambda: 0.0)
    avoidance.set_obstacles([obstacle('cylinder', name='pillar')])
    logic = GeneratorLogic(model, GeneratorConfig(), clock=lambda: 0.0, modifiers=[avoidance])
    statement = logic.certificate_statement()
    assert statement.startswith('certified: test double')
    assert "'pillar' (cylinder" in statement and 'never enters an inflated obstacle' in statement
    assert logic.certificate_brief() == ('proven (test double); modified by obstacle avoidance '
                                         '(full statement in diagnostics)')


def test_obstacles_yaml_reads_and_names_a_bad_entry() -> None:
    good = obstacles_from_yaml({'obstacles': [
        {'name': 'box1', 'shape': 'box', 'center': [0.1, 0.2, 0.0], 'size': [0.1, 0.1, 0.2]},
        {'shape': 'cylinder', 'center': [0, 0, 0], 'size': [0.05, 0.3], 'margin': 0.01}]},
        'cell.yaml')
    assert [o.name for o in good] == ['box1', 'obstacle_1']
    assert good[1].half_extents == (0.05, 0.05, 0.3)
    with pytest.raises(ObstacleError, match=r'cell.yaml: obstacles\[0\]'):
        obstacles_from_yaml({'obstacles': [{'shape': 'box', 'center': [0, 0]}]}, 'cell.yaml')


def test_pose_space_models_avoid_with_the_position_part_only() -> None:
    model = spatial_model(goal=np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]),
                          gain_matrix=np.eye(6), workspace_low=-np.ones(6),
                          workspace_high=np.ones(6), axes=('x', 'y', 'z', 'rx', 'ry', 'rz'))
    model.space = 'pose'  # type: ignore[attr-defined]
    avoidance = ObstacleAvoidance(model, clock=lambda: 0.0)
    avoidance.set_obstacles([obstacle('sphere')])
    x = np.array([-0.25, 0.0, 0.0, 0.1, 0.2, 0.3])  # 0.05 in front of the sphere
    v = model.velocity_at(x)
    u = avoidance.modify(x, v.copy())
    assert np.array_equal(u[3:], v[3:])
    assert abs(u[0]) < abs(v[0])  # the approach along x is slowed near the surface


def test_moving_obstacles_recompute_the_command_every_tick_without_new_poses() -> None:
    model = straight_model(2)
    clock = FakeClock()
    avoidance = ObstacleAvoidance(model, clock=clock, influence=3.0)
    logic = GeneratorLogic(model, GeneratorConfig(max_linear_speed=0.0, pose_timeout=5.0),
                           clock=clock, modifiers=[avoidance])
    logic.on_pose('world', (-0.7, 0.0, 0.0), IDENTITY)
    free = logic.tick()
    assert free is not None
    free_linear = free.linear.copy()
    cart = Obstacle('cart', 'sphere', (-0.7, -0.6, 0.0), (0.2, 0.2, 0.2))
    avoidance.set_obstacles([cart], stamp=0.0)
    avoidance.set_obstacles([replace(cart, center=(-0.7, -0.5, 0.0))], stamp=1.0)  # 0.1 /s
    commands = []
    for _ in range(3):
        clock.advance(0.3)  # no new pose: the obstacle comes closer
        command = logic.tick()
        assert command is not None and not command.is_stop
        commands.append(command.linear.copy())
    assert not np.allclose(commands[0], free_linear)
    assert not np.allclose(commands[0], commands[-1])


def test_avoidance_from_the_generator_parameters(tmp_path) -> None:
    cell = tmp_path / 'cell.yaml'
    cell.write_text('obstacles:\n  - {name: post, shape: cylinder, center: [0.2, 0.1, 0.0], '
                    'size: [0.05, 0.2]}\n')
    config = GeneratorConfig(obstacles_file=str(cell), obstacle_margin=0.02,
                             obstacle_influence=2.0, rate_hz=500.0)
    avoidance, static, warnings = avoidance_from_config(planar_model(), config, lambda: 0.0)
    assert avoidance is not None and warnings == []
    assert [o.name for o in static] == ['post'] == [o.name for o in avoidance.obstacles]
    entry = avoidance._compiled[0]
    assert entry.margin == pytest.approx(0.02)
    assert entry.influence == pytest.approx(2.0 * (0.2 + 0.02))
    assert avoidance.period == pytest.approx(1.0 / 500.0)
    joint = planar_model(axes=('q0', 'q1'))
    joint.space = 'joint'  # type: ignore[attr-defined]
    none, _, warnings = avoidance_from_config(joint, config, lambda: 0.0)
    assert none is None and 'joint-space' in warnings[0] and 'cell.yaml' in warnings[0]
    cell.write_text('obstacles:\n  - {name: post, shape: cone, center: [0, 0, 0], size: 1}\n')
    with pytest.raises(ObstacleError, match=r"cell.yaml.*'post'.*cone"):
        avoidance_from_config(planar_model(), config, lambda: 0.0)
    with pytest.raises(ObstacleError, match='cannot read obstacles file'):
        avoidance_from_config(planar_model(), GeneratorConfig(
            obstacles_file=str(tmp_path / 'missing.yaml')), lambda: 0.0)


def test_two_close_obstacles_are_both_kept_out_of_in_closed_loop() -> None:
    # A gap of 0.06 between two inflated spheres, a fast path (0.1 per step) aimed into it.
    model = straight_model(2)
    model.gain_matrix = 10.0 * np.eye(2)
    config = GeneratorConfig(max_linear_speed=0.0, goal_tolerance=1e-3, pose_timeout=1.0,
                             frame_id='world')
    pair = [Obstacle('upper', 'sphere', (0.0, 0.23, 0.0), (0.2, 0.2, 0.2)),
            Obstacle('lower', 'sphere', (0.0, -0.23, 0.0), (0.2, 0.2, 0.2))]
    for start in ((-0.7, 0.0), (-0.7, 0.01), (-0.7, 0.2)):
        run = closed_loop_rollout(model, config, start, dt=0.01, duration=30.0,
                                  obstacles=pair)
        assert run.avoidance is not None and run.avoidance.warnings == []  # not touching
        distances = np.array([run.avoidance.distances(p.tolist()) for p in run.positions])
        assert distances.min() > 0.0
        assert run.outcome == 'reached'


def test_step_rule_holds_for_two_obstacles_at_once() -> None:
    # Between two surfaces 0.01 away, a fast command that approaches both: each row
    # n_i . u >= -rate d_i must hold at the end, not only the last one projected on.
    avoidance = ObstacleAvoidance(spatial_model(), clock=lambda: 0.0, period=0.01)
    avoidance.set_obstacles([obstacle('sphere', name='a'),
                             obstacle('sphere', center=(0.0, 0.9, 0.0), name='b')])
    first, second = avoidance._compiled
    n2 = np.array([-0.9, 0.436, 0.0]) / np.linalg.norm([-0.9, 0.436, 0.0])
    near = [(0.01, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, first),
            (0.01, float(n2[0]), float(n2[1]), 0.0, float(n2[0]), float(n2[1]), 0.0, second)]
    u = np.array(avoidance._step_rule(-10.0, -5.0, 0.0, near))  # type: ignore[arg-type]
    rate = 0.5 / 0.01
    assert u[0] >= -rate * 0.01 - 1e-9
    assert float(u @ n2) >= -rate * 0.01 - 1e-9
    assert np.linalg.norm(u) > 0.5  # moved on, not stopped
