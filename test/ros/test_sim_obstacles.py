"""The sim arm goes around a box on its path, static and moving (installed executables, real DDS).

The box sits on the straight line from the start to the goal: as an obstacles file (static),
then as a marker on the ``obstacles`` topic that slides across the path (moving, slower than the
stated fraction of the speed limit). The arm must reach the goal both times without its end
effector ever entering the box (judged at every step against the box's position then).
``test/benchmarks/picture_sim_obstacles.py`` draws the same two runs (doc/sim_arm_obstacles.png).
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np
import pytest
from sim_loop import record_and_train, run_around_a_box

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, Any]:
    model_path, model, log = record_and_train(tmp_path_factory.mktemp('sim_obstacles'), '-p',
                                              'plot:=false')
    assert model.certified, log
    return model_path, model


@pytest.mark.parametrize('moving', [False, True])
def test_the_arm_goes_around_a_box_on_its_path(trained: tuple[pathlib.Path, Any], ros: Any,
                                               tmp_path: pathlib.Path, moving: bool) -> None:
    model_path, model = trained
    run = run_around_a_box(ros, model_path, model, tmp_path, moving=moving)
    assert run.reached, (f'{np.linalg.norm(run.positions[-1] - run.goal):.4f} m from the '
                         'goal; ' + run.log[-1500:])
    assert run.gaps.size > 10 and run.gaps.min() > 0.0, f'entered the box ({run.gaps.min():.4f})'
    if not moving:  # the box was in the way: the straight line would have crossed it
        line = run.start + np.linspace(0.0, 1.0, 50)[:, None] * (run.goal - run.start)
        assert np.all(np.abs(line - run.boxes[0]) < run.half, axis=1).any()
