"""The training report draws a given obstacle set (``report_obstacles``) over the streamlines."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
from demo_bags import write_demo_bag
from numpy.testing import assert_allclose

from stable_vf_ros.core.obstacles import Obstacle, outline
from stable_vf_ros.trainer import report
from stable_vf_ros.trainer.pipeline import ConfigError, TrainerConfig, train_from_recordings

CELL = """obstacles:
  - {name: fixture, shape: box, center: [0.45, 0.05, 0.2], size: [0.03, 0.05, 0.1]}
  - {name: pillar, shape: cylinder, center: [0.4, -0.05, 0.2], size: [0.02, 0.3], margin: 0.01}
"""


@pytest.fixture(scope='module')
def demo_bag(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    return write_demo_bag(tmp_path_factory.mktemp('bags') / 'demos')


def test_outline_is_the_projection_of_the_inflated_shape() -> None:
    ball = Obstacle('ball', 'sphere', (0.1, 0.2, 0.3), (0.2, 0.2, 0.2), margin=0.05)
    ring = outline(ball, (0, 2))
    assert_allclose(np.linalg.norm(ring - [0.1, 0.3], axis=1), 0.25, rtol=1e-12)
    turn = (0.0, 0.0, math.sin(math.pi / 8), math.cos(math.pi / 8))  # 45 degrees about z
    box = Obstacle('box', 'box', (0.0, 0.0, 0.0), (0.1, 0.1, 0.5), orientation=turn)
    square = outline(box, (0, 1), count=360)
    assert square[:, 0].max() == pytest.approx(0.1 * math.sqrt(2.0), rel=1e-9)
    assert np.abs(outline(box, (0, 2))[:, 1]).max() == pytest.approx(0.5)


def test_report_draws_each_obstacle_named(demo_bag: pathlib.Path, tmp_path: pathlib.Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    cell = tmp_path / 'cell.yaml'
    cell.write_text(CELL)
    drawn: list[list[str]] = []
    original = report._draw_obstacles

    def spy(axes, model, obstacles, plane, *, first):
        original(axes, model, obstacles, plane, first=first)
        drawn.append([text.get_text() for text in axes.texts])

    monkeypatch.setattr(report, '_draw_obstacles', spy)
    train_from_recordings(TrainerConfig(bags=(str(demo_bag),), output=str(tmp_path / 'm.json'),
                                        hidden_neurons=40, certify=False,
                                        report_obstacles=str(cell)))
    assert (tmp_path / 'm_report.png').read_bytes().startswith(b'\x89PNG')
    assert drawn == [['fixture', 'pillar']] * 3  # the xy, xz and yz panels


def test_a_bad_obstacles_file_is_refused_before_anything_is_written(
        demo_bag: pathlib.Path, tmp_path: pathlib.Path) -> None:
    cell = tmp_path / 'cell.yaml'
    cell.write_text('obstacles:\n  - {shape: box, center: [0, 0], size: [1, 1, 1]}\n')
    with pytest.raises(ConfigError, match=r"report_obstacles.*cell.yaml.*obstacles\[0\]"):
        train_from_recordings(TrainerConfig(bags=(str(demo_bag),),
                                            output=str(tmp_path / 'm.json'), certify=False,
                                            report_obstacles=str(cell)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ['cell.yaml']
