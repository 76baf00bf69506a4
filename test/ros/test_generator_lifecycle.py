"""The generator as a managed (lifecycle) node: every transition over real DDS.

The generator starts with ``autostart:=false`` and is driven through ``~/change_state`` by a
client node, as a lifecycle manager (nav2's, or ``ros2 lifecycle set``) would: configure loads
the model and creates the interface but commands nothing, activate streams, deactivate sends
the stop command and goes silent, cleanup releases the interface, shutdown stops and finalizes,
and a transition that raises goes through the error processing (stop command, unconfigured).
"""

from __future__ import annotations

import pathlib
from typing import Any

import pytest
from conftest import wait_for
from generator_cell import Cell, cell, train_models

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    return train_models(tmp_path_factory.mktemp('lifecycle_models'))


class Manager:
    """The lifecycle client: ``~/change_state`` and ``~/get_state`` of the generator."""

    def __init__(self, harness: Cell) -> None:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState, GetState

        node = harness.controllers[1]
        self.harness = harness
        self.transitions = Transition
        self.change = node.create_client(ChangeState, f'/{harness.name}/change_state')
        self.get = node.create_client(GetState, f'/{harness.name}/get_state')
        self.change_type, self.get_type = ChangeState, GetState
        assert wait_for(lambda: self.change.service_is_ready() and self.get.service_is_ready(),
                        10.0, spin=harness.spin)

    def _call(self, client: Any, request: Any) -> Any:
        future = client.call_async(request)
        assert wait_for(future.done, 10.0, spin=self.harness.spin), 'no answer'
        return future.result()

    def state(self) -> str:
        return str(self._call(self.get, self.get_type.Request()).current_state.label)

    def transition(self, name: str) -> bool:
        request = self.change_type.Request()
        request.transition.id = getattr(self.transitions, f'TRANSITION_{name.upper()}')
        return bool(self._call(self.change, request).success)


def quiet(harness: Cell, seconds: float = 0.3) -> bool:
    """Stream states for a while; True if no command arrived meanwhile."""
    counts = [len(r) for r in harness.received]
    harness.stream_until(lambda: False, timeout=seconds)
    return [len(r) for r in harness.received] == counts


@pytest.mark.parametrize('timer_mode', ['executor', 'thread'])
def test_every_lifecycle_transition(models: dict[str, pathlib.Path], timer_mode: str) -> None:
    with cell(models, 'twist', timer_mode, running=False, autostart=False) as harness:
        manager = Manager(harness)
        controller = harness.controllers[0]
        assert manager.state() == 'unconfigured'
        assert controller.count_publishers('/cmd_twist') == 0  # no interface before configure
        assert manager.transition('configure') and manager.state() == 'inactive'
        assert wait_for(lambda: controller.count_publishers('/cmd_twist') == 1, 10.0,
                        spin=harness.spin)
        assert quiet(harness) and harness.received == [[], []]  # inactive commands nothing
        assert manager.transition('activate') and manager.state() == 'active'
        assert harness.stream_until(harness.running), 'active but no commands'
        assert manager.transition('deactivate') and manager.state() == 'inactive'
        assert harness.stream_until(harness.stopped_last)
        assert harness.node.logic.stop_reason.value == 'inactive'
        assert quiet(harness), 'commands after the deactivation'
        assert manager.transition('activate')  # the inactive stop lifts: running again
        assert harness.stream_until(harness.running)
        assert manager.transition('deactivate') and manager.transition('cleanup')
        assert manager.state() == 'unconfigured' and harness.node._logic is None
        assert wait_for(lambda: controller.count_publishers('/cmd_twist') == 0, 10.0,
                        spin=harness.spin)
        assert manager.transition('configure') and manager.transition('activate')
        assert harness.stream_until(harness.running)
        assert manager.transition('active_shutdown') and manager.state() == 'finalized'
        assert wait_for(lambda: all(received and harness.is_stop(received[-1])
                                    for received in harness.received), 5.0, spin=harness.spin)


def test_a_configure_that_fails_names_the_model_and_stays_unconfigured(
        models: dict[str, pathlib.Path], tmp_path: pathlib.Path) -> None:
    missing = tmp_path / 'no_such_model.json'
    harness = Cell(missing, 'twist', 'executor', autostart=False)
    try:
        manager = Manager(harness)
        assert not manager.transition('configure')
        assert manager.state() == 'unconfigured'
        assert str(missing) in harness.node.configure_error
    finally:
        harness.close()


def test_a_transition_that_raises_goes_through_error_processing(
        models: dict[str, pathlib.Path], monkeypatch: pytest.MonkeyPatch) -> None:
    with cell(models, 'twist', 'executor', running=False, autostart=False) as harness:
        manager = Manager(harness)
        assert manager.transition('configure')

        def broken() -> None:
            raise RuntimeError('injected: the timer cannot be made')
        monkeypatch.setattr(harness.node, '_start_ticking', broken)
        assert not manager.transition('activate')
        assert manager.state() == 'unconfigured' and harness.node._logic is None
        monkeypatch.undo()
        assert manager.transition('configure') and manager.transition('activate')
        assert harness.stream_until(harness.running)


def test_a_skill_library_refuses_duplicates_other_frames_and_uncertified_skills(
        models: dict[str, pathlib.Path], tmp_path: pathlib.Path, ros_context: Any) -> None:
    """Each refusal names the skill or file; the node does not start."""
    from rclpy.parameter import Parameter

    import stable_vf_ros
    from stable_vf_ros.ros.generator_node import GeneratorNode, GeneratorStartupError

    model = stable_vf_ros.load_model(models['task'])
    cases = {}
    for case, edit in (('duplicate', 'name'), ('frame', 'frame'), ('uncertified', 'proof')):
        directory = tmp_path / case
        directory.mkdir()
        model.save(directory / 'approach.json')
        other = stable_vf_ros.load_model(models['task'])
        if edit == 'name':
            other.report = {**other.report, 'skill': 'approach'}
        elif edit == 'frame':
            other.frame_id = 'tool'
        else:
            other.certificate = None
        other.save(directory / 'insert.json')
        cases[case] = directory
    for case, reason in (('duplicate', "two skills named 'approach'"),
                         ('frame', "skill 'insert' is in frame 'tool'"),
                         ('uncertified', "skill 'insert'")):
        with pytest.raises(GeneratorStartupError, match=reason) as raised:
            GeneratorNode(context=ros_context, parameter_overrides=[
                Parameter('model_paths', value=[str(cases[case])])])
        if case == 'uncertified':
            assert 'no stability certificate' in str(raised.value)
