"""Fault injection into a running generator over real DDS: every failure ends in the stop command.

The generator runs in this process (so that a stage can be made to fail) in a ROS context of
its own; two subscriber nodes in another context play the controllers. For each output and
timer mode, each stage of the command path is made to raise, then to return NaN, in turn:
the last command both subscribers received must be the stop command, the generator must stay
up in the latched stop, refuse ``~/reset`` while the failure would come back (the dry tick),
and run again once it is gone. Finally the stop command itself is made to fail: the node then
ends its context and reports the fault (``main`` returns non-zero on it).
"""

from __future__ import annotations

import contextlib
import math
import pathlib
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from conftest import wait_for
from generator_cell import START, cell, train_models

from stable_vf_ros.runtime import command_law
from stable_vf_ros.runtime.supervisor import GeneratorState, StopReason

pytestmark = pytest.mark.ros

#: Stages of the command path, and the outputs whose path goes through them.
STAGES = ('state read', 'field', 'filter', 'integration', 'limits', 'message build', 'publish')
INTEGRATING = ('pose', 'joint_trajectory')


@pytest.fixture(scope='module')
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    return train_models(tmp_path_factory.mktemp('fault_models'))


@contextlib.contextmanager
def failing(stage: str, mode: str, node: Any, monkeypatch: pytest.MonkeyPatch,
            ) -> Iterator[None]:
    """Make ``stage`` raise (``mode`` 'raise') or give NaN ('nan') until the block ends."""
    def broken(*_: Any, **__: Any) -> Any:
        raise RuntimeError(f'injected fault in {stage}')

    model = node.logic.model
    with monkeypatch.context() as patch:
        if stage == 'state read':
            if mode == 'raise':
                patch.setattr(node, '_feed_state', broken)
            else:  # a NaN state: the state message itself carries it (see the test)
                pass
        elif stage == 'field':
            if mode == 'raise':
                patch.setattr(model, 'velocity_at', broken)
            else:
                patch.setattr(model, '_a_half', np.full_like(model._a_half, math.nan))
        elif stage == 'filter':
            fused = model._fused
            patch.setattr(model, '_fused', broken if mode == 'raise'
                          else lambda point: fused(point) * math.nan)
        elif stage == 'integration':
            real_step = command_law.step
            patch.setattr(command_law, 'step', broken if mode == 'raise'
                          else lambda *a, **k: real_step(*a, **k) + math.inf)
        elif stage == 'limits':
            patch.setattr(command_law, 'limit_factor', broken if mode == 'raise'
                          else lambda speed, limit: math.nan)
        elif stage == 'message build':
            build = node._message

            def bad_message(command: Any) -> Any:
                if command.is_stop:
                    return build(command)
                if mode == 'raise':
                    broken()
                for values in (command.linear, command.position, command.joint_velocities):
                    values[:] = math.inf
                return build(command)
            patch.setattr(node, '_message', bad_message)
        elif stage == 'publish':
            publish = node._cmd_pub.publish

            def bad_publish(message: Any) -> None:
                if node.logic.state is GeneratorState.RUNNING:
                    broken()
                publish(message)
            patch.setattr(node._cmd_pub, 'publish', bad_publish)
        yield


def applicable(output: str, stage: str, mode: str) -> bool:
    if stage == 'integration':
        return output in INTEGRATING
    return not (stage == 'publish' and mode == 'nan')  # publish returns nothing to corrupt


@pytest.mark.parametrize('timer_mode', ['executor', 'thread'])
@pytest.mark.parametrize('output', ['twist', 'pose', 'joint_velocity', 'joint_trajectory'])
def test_every_failing_stage_ends_in_the_stop_command_and_reset_waits_for_a_good_tick(
        models: dict[str, pathlib.Path], monkeypatch: pytest.MonkeyPatch, output: str,
        timer_mode: str) -> None:
    with cell(models, output, timer_mode) as harness:
        node = harness.node
        checked = []
        for stage in STAGES:
            for mode in ('raise', 'nan'):
                if not applicable(output, stage, mode):
                    continue
                nan_state = stage == 'state read' and mode == 'nan'
                position = (math.nan, START[1]) if nan_state else START
                with failing(stage, mode, node, monkeypatch):
                    assert harness.stream_until(harness.stopped_last, position), (
                        stage, mode, node.logic.stop_reason, [r[-1:] for r in harness.received])
                    reason = node.logic.stop_reason
                    expected = ({StopReason.INVALID_POSE} if nan_state else
                                {StopReason.FAULT, StopReason.INVALID_COMMAND})
                    assert reason in expected, (stage, mode, reason, node.logic.stop_detail)
                    if mode == 'raise':  # the reason names what raised, and where
                        assert reason is StopReason.FAULT and \
                            f'injected fault in {stage}' in node.logic.stop_detail, (
                                stage, node.logic.stop_detail)
                    # Silence after the stop: more states, and still the stop is the last word.
                    counts = [len(r) for r in harness.received]
                    harness.stream_until(lambda: False, position, timeout=0.2)
                    assert [len(r) for r in harness.received] == counts, (stage, mode)
                    assert node.logic.state is GeneratorState.STOPPED and not node.fault
                    if stage not in ('state read', 'publish'):
                        # The dry tick meets the same failure: the reset is refused.
                        answer = harness.reset()
                        assert not answer.success and 'reset refused' in answer.message, (
                            stage, mode, answer.message)
                # The failure is gone: a reset runs again.
                assert harness.stream_until(lambda: harness.reset().success), (stage, mode)
                assert harness.stream_until(harness.running), (stage, mode)
                checked.append((stage, mode))
        assert len(checked) == (13 if output in INTEGRATING else 11)


@pytest.mark.parametrize('timer_mode', ['executor', 'thread'])
def test_a_stop_command_that_cannot_be_sent_ends_the_node_with_the_fault(
        models: dict[str, pathlib.Path], monkeypatch: pytest.MonkeyPatch,
        timer_mode: str) -> None:
    with cell(models, 'twist', timer_mode) as harness:
        node = harness.node

        def broken(message: Any) -> None:
            raise RuntimeError('injected: the publisher is gone')
        monkeypatch.setattr(node._cmd_pub, 'publish', broken)
        assert harness.stream_until(lambda: bool(node.fault)), 'the fault was not reported'
        assert 'the stop command failed' in node.fault and 'injected' in node.fault
        assert wait_for(lambda: not harness.contexts[0].ok(), 5.0, spin=harness.spin)
