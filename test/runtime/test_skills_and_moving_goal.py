"""Skill libraries and moving goals, without ROS: names, refusals, switch plans, goal rules."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from numpy.testing import assert_allclose
from test_generator_logic import IDENTITY, make_logic, planar_model

from stable_vf_ros.runtime.moving_goal import MovingGoal
from stable_vf_ros.runtime.skills import (
    SkillLibrary,
    SkillLibraryError,
    library_files,
    skill_name,
    switch_plan,
)
from stable_vf_ros.runtime.state_machine import GeneratorState, StopReason


def test_library_files_expand_directories_and_name_what_is_missing(tmp_path: pathlib.Path) -> None:
    (tmp_path / 'b.json').write_text('{}')
    (tmp_path / 'a.json').write_text('{}')
    (tmp_path / 'notes.txt').write_text('')
    assert library_files('', [str(tmp_path)]) == [tmp_path / 'a.json', tmp_path / 'b.json']
    assert library_files('m.json', []) == [pathlib.Path('m.json')]
    with pytest.raises(SkillLibraryError, match='model_path is empty'):
        library_files('', [])
    with pytest.raises(SkillLibraryError, match=r'gone\.json does not exist'):
        library_files('', [str(tmp_path / 'gone.json')])
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(SkillLibraryError, match='holds no'):
        library_files('', [str(empty)])


def test_skills_are_named_checked_and_refused_by_name() -> None:
    approach = planar_model(report={'skill': 'approach'})
    retreat = planar_model(goal=np.array([-0.5, 0.0]))
    assert skill_name(pathlib.Path('x/insert.json'), approach) == 'approach'
    assert skill_name(pathlib.Path('x/retreat.json'), retreat) == 'retreat'
    models = {pathlib.Path('a.json'): approach, pathlib.Path('retreat.json'): retreat}
    library = SkillLibrary.from_files(list(models), models.__getitem__)
    assert library.names == ['approach', 'retreat']
    assert library.first('', 'retreat.json') == 'retreat' and library.first('', '') == 'approach'
    with pytest.raises(SkillLibraryError, match=r"unknown skill 'insert'.*'approach', 'retreat'"):
        library.model('insert')
    twins = {pathlib.Path('a.json'): approach, pathlib.Path('b.json'): approach}
    with pytest.raises(SkillLibraryError,
                       match=r"two skills named 'approach': a\.json and b\.json"):
        SkillLibrary.from_files(list(twins), twins.__getitem__)
    other = {pathlib.Path('a.json'): approach,
             pathlib.Path('c.json'): planar_model(frame_id='tool')}
    with pytest.raises(SkillLibraryError, match="skill 'c' is in frame 'tool'"):
        SkillLibrary.from_files(list(other), other.__getitem__)


def test_a_switch_is_at_rest_through_a_stop_or_keeps_the_stop() -> None:
    logic, _ = make_logic(planar_model(), pose_timeout=10.0)
    assert switch_plan(logic) == 'rest'  # waiting
    logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)
    logic.tick()
    assert switch_plan(logic) == 'stop'  # moving
    logic.on_pose('world', (0.5, 0.2, 0.0), IDENTITY)  # at the goal
    logic.tick()
    assert logic.reached and switch_plan(logic) == 'rest'
    logic.on_omega_exit(True)
    logic.tick()
    assert switch_plan(logic) == 'stopped'
    successor, _ = make_logic(planar_model(goal=np.array([-0.5, 0.0])))
    successor.take_over_from(logic)
    assert successor.state is GeneratorState.STOPPED
    assert successor.stop_reason is StopReason.WATCHDOG
    assert successor.tick() is None  # the stop command went out before the switch


def test_a_moving_goal_is_taken_within_its_speed_and_margin() -> None:
    logic, _ = make_logic(planar_model(), max_linear_speed=0.2, pose_timeout=10.0)
    logic.on_pose('world', (0.0, 0.0, 0.0), IDENTITY)
    goal = MovingGoal(speed_fraction=0.5, margin=0.05)  # at most 0.1 units/s
    q = np.array(IDENTITY)
    assert goal.offer(logic, 'world', np.array([0.5, 0.2, 0.0]), q, 1_000_000_000)
    # 0.05 in 1 s: taken; the attractor and Omega moved with it.
    assert goal.offer(logic, 'world', np.array([0.55, 0.2, 0.0]), q, 2_000_000_000)
    assert_allclose(logic.goal, [0.55, 0.2])
    assert_allclose(logic.workspace[0], [-0.95, -1.0])
    # 0.2 in 1 s is too fast: held, with the reason.
    assert not goal.offer(logic, 'world', np.array([0.75, 0.2, 0.0]), q, 3_000_000_000)
    assert 'moves at 0.2 m/s' in goal.rejected and 'goal_rejected' in goal.rejected
    assert goal.rejected.endswith('the speed limit = 0.1 m/s')
    assert_allclose(logic.goal, [0.55, 0.2])
    # The same place later is slow enough from the last valid goal: taken.
    assert goal.offer(logic, 'world', np.array([0.75, 0.2, 0.0]), q, 5_000_000_000)
    assert goal.rejected == ''
    # A goal whose moved Omega leaves the state within 5 % of a side of its border: held.
    assert not goal.offer(logic, 'world', np.array([1.45, 0.2, 0.0]), q, 20_000_000_000)
    assert 'margin of 0.05' in goal.rejected
    # Not newer than the last taken pose: ignored.
    assert not goal.offer(logic, 'world', np.array([0.7, 0.2, 0.0]), q, 5_000_000_000)
