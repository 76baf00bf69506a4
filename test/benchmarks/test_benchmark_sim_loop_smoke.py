"""The closed-loop benchmark's own parts (random starts, figure) so the script cannot rot; its
DDS part is test/sim_loop.py, which test/ros/test_sim_closed_loop.py runs."""

from __future__ import annotations

import types

import benchmark_sim_loop
import numpy as np

from stable_vf_ros.sim import SimulatedArm

MODEL = types.SimpleNamespace(workspace_low=np.array([0.185, -0.24, 0.26, -1.0, -1.0, -1.0]),
                              workspace_high=np.array([0.57, 0.239, 0.692, 1.0, 1.0, 1.0]),
                              goal=np.array([0.5, 0.05, 0.3, 0.0, 0.0, 0.0]), space='pose',
                              axes=('x', 'y', 'z', 'rx', 'ry', 'rz'),
                              goal_orientation=np.array([0.0, 0.0, 0.0, 1.0]))


def test_random_starts_are_seeded_and_inside_omega():
    starts = benchmark_sim_loop.random_starts(MODEL, 5, seed=1)
    np.testing.assert_array_equal(starts, benchmark_sim_loop.random_starts(MODEL, 5, seed=1))
    arm = SimulatedArm()
    for q in starts:
        arm.reset(q)
        position, orientation = arm.ee_pose()
        assert benchmark_sim_loop.orientation_inside(MODEL, orientation)
        assert np.all(position > MODEL.workspace_low[:3] + 0.02)
        assert np.all(position < MODEL.workspace_high[:3] - 0.02)
        assert np.linalg.norm(position - MODEL.goal[:3]) > 0.05


def test_the_figure_is_small(tmp_path):
    path = np.linspace([0.3, 0.1, 0.5], MODEL.goal[:3], 50)
    figure = tmp_path / 'run.png'
    benchmark_sim_loop.draw(figure, MODEL, [path, path[::-1]])
    assert figure.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert figure.stat().st_size < 150_000
    assert benchmark_sim_loop.rate([0.0, 0.002, 0.004, 0.010]) == '300 / 500'
