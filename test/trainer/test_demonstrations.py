"""Segmentation, differentiation, resampling, goal and orientation estimation on pose tracks."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from stable_vf_ros.trainer.demonstrations import (
    DemonstrationError,
    DifferentiationOptions,
    SegmentationOptions,
    average_quaternion,
    estimate_goal,
    motion_ranges,
    parse_axes,
    resample_uniform,
    savgol_velocity,
    segment_track,
    split_indices,
    stack_training_data,
    time_windows_from_flat,
)

RATE = 100.0
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def min_jerk(start: np.ndarray, end: np.ndarray, duration: float,
             times: np.ndarray) -> np.ndarray:
    """Minimum-jerk point-to-point motion, array shape (len(times), 3); rests outside [0, T]."""
    s = np.clip(times / duration, 0.0, 1.0)[:, None]
    return start + (end - start) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def track(stamps: np.ndarray, positions: np.ndarray, orientations: np.ndarray | None = None,
          source: str = 'demo.mcap') -> SimpleNamespace:
    """Return a pose track with the fields of ``recordings.PoseTrack`` that segmentation reads."""
    if orientations is None:
        orientations = np.tile(IDENTITY, (len(stamps), 1))
    return SimpleNamespace(source=source, topic='/ee_pose', frame_id='base_link', stamps=stamps,
                           positions=positions, orientations=orientations,
                           time_source='header', notes=(), jumps=(), units='m')


def rest_move_rest(start: np.ndarray, end: np.ndarray, *, rest_before: float = 0.5,
                   move: float = 2.0, rest_after: float = 0.5,
                   t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Stamps (n,) and positions (n, 3) of a rest, a min-jerk move and a rest."""
    stamps = t0 + np.arange(0.0, rest_before + move + rest_after, 1.0 / RATE)
    return stamps, min_jerk(start, end, move, stamps - t0 - rest_before)


A = np.array([0.4, 0.2, 0.1])
B = np.array([0.6, -0.1, 0.1])
C = np.array([0.3, 0.3, 0.2])


def test_savgol_velocity_matches_the_analytic_derivative() -> None:
    dt = 0.01
    times = np.arange(0.0, 2.0, dt)
    positions = np.column_stack([np.sin(2 * times), 0.5 * times**2])
    velocity = savgol_velocity(positions, dt, DifferentiationOptions(savgol_window=0.1))
    expected = np.column_stack([2 * np.cos(2 * times), times])
    assert_allclose(velocity, expected, rtol=1e-2, atol=1e-3)


def test_savgol_smooths_noise_better_than_finite_differences() -> None:
    rng = np.random.default_rng(3)
    dt = 0.01
    times = np.arange(0.0, 2.0, dt)
    clean = np.column_stack([np.sin(times), np.cos(times)])
    noisy = clean + rng.normal(scale=1e-4, size=clean.shape)
    expected = np.column_stack([np.cos(times), -np.sin(times)])
    smooth_error = np.abs(savgol_velocity(noisy, dt, DifferentiationOptions()) - expected).max()
    finite_error = np.abs(np.gradient(noisy, dt, axis=0) - expected).max()
    assert smooth_error < 0.5 * finite_error


def test_one_rest_move_rest_track_gives_one_trimmed_demonstration() -> None:
    stamps, positions = rest_move_rest(A, B)
    result = segment_track(track(stamps, positions), parse_axes('xyz'), SegmentationOptions(),
                           DifferentiationOptions())
    assert len(result.demonstrations) == 1
    demo = result.demonstrations[0]
    speed = np.linalg.norm(demo.velocities, axis=1)
    # Leading rest trimmed: the demo starts where the speed first reaches pause_speed.
    assert speed[0] >= 0.01
    assert 0.5 <= demo.start_time < 0.7
    # Trailing rest trimmed to one sample, close to where the motion settled (B).
    assert speed[-1] < 0.01
    assert_allclose(demo.positions[-1], B, atol=1e-3)
    assert_allclose(demo.end_point, B, atol=1e-9)
    assert 1.6 < demo.duration <= 2.0
    assert demo.dt == pytest.approx(1.0 / RATE)
    assert_allclose(demo.end_orientation, IDENTITY)


def test_a_long_pause_splits_and_a_short_one_does_not() -> None:
    stamps_1, first = rest_move_rest(A, B, rest_after=0.0)
    stamps_2, second = rest_move_rest(B, C, rest_before=1.0, t0=stamps_1[-1] + 1.0 / RATE)
    stamps = np.concatenate([stamps_1, stamps_2])
    positions = np.concatenate([first, second])
    axes = parse_axes(['x', 'y', 'z'])
    split = segment_track(track(stamps, positions), axes,
                          SegmentationOptions(pause_duration=0.5), DifferentiationOptions())
    assert len(split.demonstrations) == 2
    assert_allclose(split.demonstrations[0].end_point, B, atol=1e-9)
    assert_allclose(split.demonstrations[1].end_point, C, atol=1e-9)
    assert split.demonstrations[1].start_time > stamps_2[0] - stamps[0] + 0.9
    kept = segment_track(track(stamps, positions), axes,
                         SegmentationOptions(pause_duration=1.5), DifferentiationOptions())
    assert len(kept.demonstrations) == 1
    assert_allclose(kept.demonstrations[0].end_point, C, atol=1e-9)


def test_a_time_gap_splits_even_without_rest() -> None:
    # A constant-speed line with a recorder gap in the middle: only the gap rule can split it.
    stamps = np.concatenate([np.arange(0.0, 1.0, 0.01), np.arange(3.0, 4.0, 0.01)])
    positions = np.column_stack([0.1 * stamps, np.zeros_like(stamps), np.zeros_like(stamps)])
    result = segment_track(track(stamps, positions), parse_axes('xy'),
                           SegmentationOptions(split_gap=0.5), DifferentiationOptions())
    assert [round(demo.start_time, 6) for demo in result.demonstrations] == [0.0, 3.0]
    assert all(demo.positions.shape[1] == 2 for demo in result.demonstrations)
    assert_allclose(result.demonstrations[0].velocities, [[0.1, 0.0]] * 100, atol=1e-9)


def test_split_indices_by_time_windows_relative_to_the_first_pose() -> None:
    stamps = 100.0 + np.arange(0.0, 10.0, 0.01)
    ranges = split_indices(stamps, SegmentationOptions(time_windows=((1.0, 2.0), (5.0, 6.5))))
    assert [(round(stamps[a] - 100.0, 6), round(stamps[b - 1] - 100.0, 6))
            for a, b in ranges] == [(1.0, 2.0), (5.0, 6.5)]


def test_time_windows_select_demonstrations_and_ignore_the_rest() -> None:
    stamps_1, first = rest_move_rest(A, B)
    stamps_2, second = rest_move_rest(B, C, t0=stamps_1[-1] + 0.01)
    stamps = np.concatenate([stamps_1, stamps_2])
    positions = np.concatenate([first, second])
    windows = time_windows_from_flat([stamps_2[0] - stamps[0], stamps[-1] - stamps[0]])
    result = segment_track(track(stamps, positions), parse_axes('xyz'),
                           SegmentationOptions(time_windows=windows), DifferentiationOptions())
    assert len(result.demonstrations) == 1
    assert_allclose(result.demonstrations[0].end_point, C, atol=1e-9)


def test_resampling_puts_jittered_stamps_on_a_uniform_grid() -> None:
    rng = np.random.default_rng(0)
    stamps = np.cumsum(rng.uniform(0.008, 0.012, size=300))
    positions = np.column_stack([stamps, 2 * stamps])
    times, grid = resample_uniform(stamps, positions, 50.0)
    assert_allclose(np.diff(times), 0.02, rtol=1e-9)
    assert times[0] == stamps[0] and times[-1] <= stamps[-1]
    assert_allclose(grid, np.column_stack([times, 2 * times]), atol=1e-12)
    median_times, _ = resample_uniform(stamps, positions, 0.0)
    assert_allclose(np.diff(median_times), np.median(np.diff(stamps)), rtol=1e-9)


def test_resample_rate_sets_the_demonstration_grid() -> None:
    stamps, positions = rest_move_rest(A, B)
    result = segment_track(track(stamps, positions), parse_axes('xyz'), SegmentationOptions(),
                           DifferentiationOptions(resample_rate=40.0))
    assert result.demonstrations[0].dt == pytest.approx(0.025)


def test_short_motions_are_dropped_with_a_note() -> None:
    stamps_1, first = rest_move_rest(A, B, rest_after=0.0)
    # A 0.1 s twitch after a long rest.
    stamps_2, second = rest_move_rest(B, B + 0.002, rest_before=1.0, move=0.1,
                                      t0=stamps_1[-1] + 0.01)
    result = segment_track(
        track(np.concatenate([stamps_1, stamps_2]), np.concatenate([first, second])),
        parse_axes('xyz'), SegmentationOptions(min_duration=0.3), DifferentiationOptions())
    assert len(result.demonstrations) == 1
    assert any('min_duration' in note for note in result.notes)


def test_motion_ranges_keep_short_hesitations_inside_a_demo() -> None:
    speed = np.r_[np.zeros(10), np.ones(20), np.zeros(5), np.ones(20), np.zeros(10)]
    long_pause = SegmentationOptions(pause_speed=0.5, pause_duration=1.0)
    assert motion_ranges(speed, 0.1, long_pause) == [(10, 56, 65)]
    short_pause = SegmentationOptions(pause_speed=0.5, pause_duration=0.5)
    assert motion_ranges(speed, 0.1, short_pause) == [(10, 31, 35), (35, 56, 65)]
    assert motion_ranges(np.ones(5), 0.1, short_pause) == [(0, 5, 5)]
    assert motion_ranges(np.zeros(5), 0.1, SegmentationOptions()) == []


@pytest.mark.parametrize(('stamps', 'positions', 'match'), [
    (np.array([0.0]), np.array([[0.0, 0.0, 0.0]]), 'only 1 pose'),
    (np.arange(0.0, 1.0, 0.01), np.full((100, 3), np.nan), 'NaN'),
    (np.arange(0.0, 1.0, 0.01), np.zeros((100, 3)), 'no motion found'),
])
def test_unusable_tracks_raise_a_clear_error(stamps: np.ndarray, positions: np.ndarray,
                                            match: str) -> None:
    with pytest.raises(DemonstrationError, match=match) as error:
        segment_track(track(stamps, positions, source='bad.mcap'), parse_axes('xyz'),
                      SegmentationOptions(), DifferentiationOptions())
    assert 'bad.mcap' in str(error.value) and '/ee_pose' in str(error.value)


def demo_ending_at(end: np.ndarray, start: np.ndarray = A) -> object:
    stamps, positions = rest_move_rest(start, end)
    return segment_track(track(stamps, positions), parse_axes('xyz'), SegmentationOptions(),
                         DifferentiationOptions()).demonstrations[0]


def test_goal_is_the_mean_end_point_and_its_spread_is_reported() -> None:
    demos = [demo_ending_at(B + offset) for offset in ([0.002, 0, 0], [-0.002, 0, 0])]
    estimate = estimate_goal(demos, tolerance=0.01, align=False)
    assert_allclose(estimate.goal, B, atol=1e-9)
    assert estimate.spread == pytest.approx(0.002, abs=1e-9)
    assert estimate.demonstrations == tuple(demos)


def test_goal_spread_above_tolerance_fails_unless_aligned() -> None:
    demos = [demo_ending_at(B), demo_ending_at(B + np.array([0.1, 0.0, 0.0]))]
    with pytest.raises(DemonstrationError, match=r'end at different places.*align_goals'):
        estimate_goal(demos, tolerance=0.01, align=False)
    aligned = estimate_goal(demos, tolerance=0.01, align=True)
    assert aligned.aligned
    for demo, original in zip(aligned.demonstrations, demos, strict=True):
        assert_allclose(demo.end_point, aligned.goal, atol=1e-12)
        assert_allclose(demo.positions - original.positions,
                        np.broadcast_to(aligned.goal - original.end_point, demo.positions.shape))
    assert_array_equal(aligned.demonstrations[1].velocities, demos[1].velocities)
    x, v = stack_training_data(aligned.demonstrations)
    assert x.shape == v.shape == (sum(d.n_samples for d in demos), 3)


def test_average_quaternion_handles_sign_flips_and_averages_the_angle() -> None:
    def about_z(angle: float) -> np.ndarray:
        return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])
    quaternions = np.stack([about_z(0.1), -about_z(0.3), about_z(0.2)])
    assert_allclose(average_quaternion(quaternions), about_z(0.2), atol=1e-3)
    assert average_quaternion(-quaternions)[3] > 0


def test_parse_axes_and_windows_reject_bad_values() -> None:
    assert parse_axes(['y', 'x']) == (1, 0)
    assert parse_axes('xz') == parse_axes(['x,z']) == parse_axes(('X', 'Z')) == (0, 2)
    for bad, match in ((['x'], '2 or 3'), (['x', 'x'], 'twice'), (['x', 'q'], 'unknown')):
        with pytest.raises(DemonstrationError, match=match):
            parse_axes(bad)
    with pytest.raises(DemonstrationError, match='pairs'):
        time_windows_from_flat([0.0, 1.0, 2.0])
    with pytest.raises(DemonstrationError, match='start < end'):
        SegmentationOptions(time_windows=((2.0, 1.0),))
    with pytest.raises(DemonstrationError, match='savgol_order'):
        DifferentiationOptions(savgol_order=0)
