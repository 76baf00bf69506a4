"""The report figure's legend lies outside the data: it covers no point of any drawn line."""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np
import pytest
from demo_bags import write_demo_bag
from orientation_demos import write_orientation_bag

from stable_vf_ros.trainer import report
from stable_vf_ros.trainer.pipeline import TrainerConfig, fit_model, load_training_data


def figure_of(bag: pathlib.Path, **values: Any) -> tuple[Any, Any]:
    """The report figure of a quick (uncertified) fit, and the training data."""
    config = TrainerConfig.from_parameters({'bags': [str(bag)], 'output': 'unused',
                                            'hidden_neurons': 40, 'certify': False, **values})
    data = load_training_data(config)
    model = fit_model(config, data)
    return report.report_figure(model, data, report.reproduce(model, data.demonstrations)), data


def assert_legend_outside_the_data(figure: Any, n_panels: int) -> None:
    """One figure legend; no point of a line (demonstrations, reproductions, starts, the goal)
    of any panel lies in it, nor does it overlap a panel."""
    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    assert [axes.get_legend() for axes in figure.axes] == [None] * n_panels
    (legend,) = figure.legends
    box = legend.get_window_extent(renderer)
    labels = [text.get_text() for text in legend.get_texts()]
    assert 'demonstrations' in labels and 'reproductions' in labels
    checked = 0
    for axes in figure.axes:
        assert not box.overlaps(axes.get_window_extent(renderer)), axes.get_title()
        for line in axes.get_lines():
            points = axes.transData.transform(np.asarray(line.get_xydata(), dtype=float))
            inside = ((points[:, 0] >= box.x0) & (points[:, 0] <= box.x1)
                      & (points[:, 1] >= box.y0) & (points[:, 1] <= box.y1))
            assert not inside.any(), (axes.get_title(), line.get_label())
            checked += len(points)
    assert checked > 1000  # the demonstrations and reproductions were among them


@pytest.mark.parametrize('axes', ['xy', 'xyz'])
def test_the_legend_of_the_position_panels_covers_no_data(tmp_path: pathlib.Path,
                                                         axes: str) -> None:
    figure, data = figure_of(write_demo_bag(tmp_path / 'demos'), axes=axes)
    assert_legend_outside_the_data(figure, 1 if axes == 'xy' else 3)
    # The xy panel holds the starts of the demonstrations (the data the old legend covered).
    xy = figure.axes[0]
    starts = np.array([demo.positions[0, :2] for demo in data.demonstrations])
    assert all(xy.viewLim.contains(*start) for start in starts)


def test_the_legend_of_the_orientation_report_covers_no_data(tmp_path: pathlib.Path) -> None:
    figure, data = figure_of(write_orientation_bag(tmp_path / 'turns'), orientation='learned')
    assert data.space == 'pose'
    assert_legend_outside_the_data(figure, 6)  # xy, xz, yz; rx, ry, rz against time
