"""The installed ``trainer`` executable and the ``stable_vf_trainer`` node, with real rclpy."""

from __future__ import annotations

import hashlib
import os
import pathlib
import signal
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
import teaching_bags
import yaml
from bag_factory import (
    BagRecord,
    FieldsMsg,
    TfLink,
    tf_records,
    truncate_file,
    write_bag,
    write_pose_bag,
)
from conftest import (
    REPO_ROOT,
    install_prefix,
    installed_executable,
    ros_env,
    run_installed,
    wait_for,
)
from demo_bags import (
    GOAL,
    STARTS,
    min_jerk_reaches,
    runs_through,
    synthetic_demonstrations,
    write_demo_bag,
)
from numpy.testing import assert_allclose

import stable_vf_ros
from stable_vf_ros.trainer.pipeline import (
    ConfigError,
    TrainerConfig,
    parameter_defaults,
    parameter_descriptions,
)

SMALL = ('-p', 'hidden_neurons:=40')
BAD_CASES = ('missing path', 'empty bag', 'topic absent', 'wrong message type', 'single pose',
             'NaN poses', 'zero stamps, no receive times', 'demos ending apart',
             'truncated MCAP', 'two types on one topic', 'output exists',
             'output a dangling symlink', 'one demonstration and a move back',
             'jump inside a motion')


def yaml_parameters(path: pathlib.Path) -> dict[str, object]:
    return yaml.safe_load(path.read_text())['stable_vf_trainer']['ros__parameters']


def test_trainer_yaml_lists_every_parameter_with_its_default() -> None:
    assert yaml_parameters(REPO_ROOT / 'config' / 'trainer.yaml') == parameter_defaults()
    assert all(len(text) > 15 for text in parameter_descriptions().values())


def trainer_for(*ros_args: str) -> Any:
    from stable_vf_ros.ros.trainer_node import Trainer

    return Trainer(['trainer', '--ros-args', *ros_args])


def test_defaults_and_descriptions_come_from_the_settings() -> None:
    config = trainer_for().read_config()
    assert config == TrainerConfig()
    assert config.axes == ('x', 'y', 'z') and config.bags == () and not config.overwrite
    assert all(len(text) > 15 for text in parameter_descriptions().values())


def test_trainer_reads_typed_values_the_way_the_command_line_gives_them(
        tmp_path: pathlib.Path) -> None:
    params = tmp_path / 'params.yaml'
    params.write_text("/**:\n  ros__parameters:\n    seed: 4\n    split_gap: 2.0\n"
                      "stable_vf_trainer:\n  ros__parameters:\n    split_gap: 3\n"
                      "    axes: ['x', 'y']\n")
    config = trainer_for('--params-file', str(params), '-p', 'bags:=[a.mcap, b]',
                         '-p', 'time_windows:=[1, 2]', '-p', 'certify:=false',
                         '-p', 'stable_vf_trainer:seed:=5').read_config()
    assert config.bags == ('a.mcap', 'b') and config.time_windows == (1.0, 2.0)
    assert config.split_gap == 3.0 and config.axes == ('x', 'y') and config.certify is False
    assert config.seed == 5  # -p wins over the params file; node-specific over /**
    assert trainer_for('-p', 'axes:=xy').read_config().axes == ('xy',)
    with pytest.raises(ConfigError, match='split_gap'):
        trainer_for('-p', 'split_gap:=-1.0').read_config()
    with pytest.raises(ConfigError, match='hidden_neurons: expected an integer'):
        trainer_for('-p', 'hidden_neurons:=many').read_config()


def test_trainer_rejects_a_misspelt_parameter(tmp_path: pathlib.Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown parameter.*bag; the trainer takes bags"):
        trainer_for('-p', 'bag:=demo.mcap').read_config()
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    use_sim_time: false\n'
                      'stable_vf_trainer:\n  ros__parameters:\n    outptu: m.json\n'
                      '    qos_overrides:\n      /tf:\n        depth: 5\n'
                      'other_node:\n  ros__parameters:\n    not_ours: 1\n')
    with pytest.raises(ConfigError, match=r'unknown parameter\(s\) outptu;'):
        trainer_for('--params-file', str(params), '-p', 'other_node:x:=1').read_config()


def test_the_trainer_never_joins_the_dds_graph(tmp_path: pathlib.Path) -> None:
    """One shot: no participant, so a killed trainer leaves no DDS sockets or shm behind."""
    bag = write_demo_bag(tmp_path / 'demos')
    process = subprocess.Popen(
        [str(installed_executable('trainer')), '--ros-args', '-p', f'bags:=[{bag}]',
         '-p', f'output:={tmp_path / "model.json"}', '-p', 'hidden_neurons:=200'],
        env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in process.stdout:  # training has started: rclpy is up
            if 'learning from' in line:
                break
        sockets = [link for link in (pathlib.Path(f'/proc/{process.pid}/fd')).iterdir()
                   if os.readlink(link).startswith('socket:')]
        maps = pathlib.Path(f'/proc/{process.pid}/maps').read_text()
    finally:
        process.kill()
        process.wait(timeout=30)
    assert sockets == []
    assert '/dev/shm/fastrtps' not in maps  # Fast DDS maps its shared-memory segments there


def assert_reproduces(model: stable_vf_ros.StableVectorField, columns: list[int]) -> None:
    """From each demonstration's start the model ends at the goal, close to the demonstration."""
    _, positions, _ = synthetic_demonstrations()
    for start in STARTS[:, columns]:
        path = stable_vf_ros.rollout(model, start, 0.01, 1000)
        assert np.linalg.norm(path[-1] - GOAL[columns]) < 0.005
        # The demonstration that starts here (its samples within 1 mm of the start onwards).
        first = int(np.argmin(np.linalg.norm(positions[:, columns] - start, axis=1)))
        demo = positions[first:first + 300, columns]
        nearest = np.linalg.norm(demo[:, None] - path[None], axis=2).min(axis=1)
        assert nearest.max() < 0.02


def test_installed_trainer_with_ros_args_writes_a_certified_model(tmp_path: pathlib.Path) -> None:
    bag = write_demo_bag(tmp_path / 'demos')
    output = tmp_path / 'model.json'
    result = run_installed('trainer', '--ros-args', '-p', f'bags:=[{bag}]', '-p',
                           f'output:={output}', '-p', 'axes:=xy', *SMALL)
    log = result.stdout + result.stderr
    assert result.returncode == 0, log
    assert 'learned in' in log and '3 demonstration(s)' in log
    model = stable_vf_ros.load_model(output)
    assert model.certified, log
    assert tuple(model.axes) == ('x', 'y') and model.frame_id == 'base_link'
    assert_reproduces(model, [0, 1])
    report = yaml.safe_load((tmp_path / 'model_report.yaml').read_text())
    assert report['certificate']['certified'] is True
    assert report['certificate']['statement'].startswith('certified')
    assert (tmp_path / 'model_report.png').stat().st_size > 10_000
    # The certificate: one short log line, the full statement only in the report.
    lines = [line for line in log.splitlines() if ': certificate: ' in line]
    assert len(lines) == 1 and len(lines[0]) <= 160, lines
    assert lines[0].endswith(f': certificate: {model.certificate_brief()}')
    assert model.certificate_brief().startswith('proven (')
    assert report['certificate']['statement'] == model.certificate_statement()
    assert model.certificate_statement() not in log
    assert model.certificate_statement()[:60] not in log  # nor a shortened copy


def test_installed_trainer_with_params_files_writes_a_3d_model(tmp_path: pathlib.Path) -> None:
    bag = write_demo_bag(tmp_path / 'demos')
    output = tmp_path / 'model.json'
    params = tmp_path / 'mine.yaml'
    params.write_text(yaml.safe_dump({'stable_vf_trainer': {'ros__parameters': {
        'bags': [str(bag)], 'output': str(output), 'hidden_neurons': 40, 'certify': False,
        'plot': False}}}))
    shipped = install_prefix() / 'stable_vf_ros' / 'share' / 'stable_vf_ros' / 'config'
    result = run_installed('trainer', '--ros-args', '--params-file',
                           str(shipped / 'trainer.yaml'), '--params-file', str(params))
    log = result.stdout + result.stderr
    assert result.returncode == 0, log
    assert 'NO stability certificate' in log
    model = stable_vf_ros.load_model(output)
    assert model.n_dims == 3 and not model.certified
    assert_reproduces(model, [0, 1, 2])
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        'demos', 'mine.yaml', 'model.json', 'model_report.yaml']


def train_session(bag: pathlib.Path, output: pathlib.Path) -> tuple[str, dict[str, Any]]:
    """Train on a teaching session with the shipped defaults, as the README says; return the
    log and the report."""
    shipped = install_prefix() / 'stable_vf_ros' / 'share' / 'stable_vf_ros' / 'config'
    result = run_installed('trainer', '--ros-args', '--params-file',
                           str(shipped / 'trainer.yaml'), '-p', f'bags:=[{bag}]',
                           '-p', f'output:={output}', '-p', 'plot:=false')
    log = result.stdout + result.stderr
    assert result.returncode == 0, log
    report = yaml.safe_load(output.with_name(f'{output.stem}_report.yaml').read_text())
    model = stable_vf_ros.load_model(output)
    assert model.certified, log
    assert_allclose(model.goal[:3], teaching_bags.GOAL, atol=0.002)
    assert report['data']['n_demonstrations'] == 3
    assert all(item['final_distance'] < 0.005 for item in report['reproduction'])
    return log, report


def test_installed_trainer_learns_a_continuous_teaching_session(tmp_path: pathlib.Path) -> None:
    """Three demonstrations, the arm moved back to the next start between them, one bag."""
    recording, moves_back = teaching_bags.continuous_session()
    bag = teaching_bags.write_session(tmp_path / 'session.mcap', recording)
    log, report = train_session(bag, tmp_path / 'model.json')
    assert '3 of 5 run(s) are demonstrations' in log
    dropped = report['data']['dropped_runs']
    assert [run['run'] for run in dropped] == [1, 3]
    epoch = recording.stamps[0] + 1.7e9  # write_arm_mcap's epoch
    for run, (start, end), (back_to, _) in zip(dropped, moves_back,
                                               teaching_bags.start_poses()[1:], strict=True):
        assert epoch + start < run['start_stamp'] < run['end_stamp'] < epoch + end
        assert_allclose(run['end_point'], back_to, atol=0.005)
        assert run['distance_to_goal'] > 0.2 and 'not a demonstration' in run['reason']
        assert f"dropped run #{run['run']} {bag} (/ee_pose) {run['start_stamp']:.3f}-" in log
    assert report['data']['recordings'][0]['n_runs'] == 5
    assert report['data']['goal_from'].startswith('the end point shared by most runs: 3 of 5')


def test_installed_trainer_learns_a_paused_teaching_session(tmp_path: pathlib.Path) -> None:
    """Three demonstrations, the recorder paused while the arm was put back to the next start."""
    bag = teaching_bags.write_session(tmp_path / 'paused.mcap', teaching_bags.paused_session())
    log, report = train_session(bag, tmp_path / 'model.json')
    assert report['data']['dropped_runs'] == []
    splits = [note for note in report['data']['notes']
              if 'a paused recording, split there' in note]
    assert len(splits) == 2 and all('/ee_pose' in note for note in splits)
    assert all('0.05 s gap in the stamps' in note for note in splits)
    assert log.count('a paused recording, split there') == 2


def _bad_cases(root: pathlib.Path) -> dict[str, tuple[list[str], tuple[str, ...]]]:
    """Case -> (extra --ros-args, words the error must contain)."""
    stamps, positions, _ = synthetic_demonstrations()
    nan_positions = positions.copy()
    nan_positions[100:105] = np.nan
    apart = GOAL + np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.05, 0.0]])
    one_left = runs_through([STARTS[0], GOAL, STARTS[1]])
    jump_stamps, jump_positions, _ = min_jerk_reaches(STARTS[:2], np.tile(GOAL, (2, 1)),
                                                      np.zeros((2, 3)), gap=0.05)
    jump_stamps[150:] += 0.01  # mid-motion: a sample missing and a 0.3 m jump
    jump_positions[150:, 1] += 0.3
    truncated = write_demo_bag(root / 'truncated')
    truncate_file(truncated, 0.6)
    string_records = [BagRecord('/ee_pose', 'std_msgs/msg/String', 1_700_000_000 * 10**9 + i,
                                FieldsMsg({'data': 'hello'})) for i in range(3)]
    bags = {
        'missing path': (root / 'no_such_bag', (), ('no_such_bag', 'not found')),
        'empty bag': (write_bag(root / 'empty', []), (), ('empty', 'no messages')),
        'topic absent': (write_demo_bag(root / 'topic', n_demos=1), ('topic:=/robot/pose',),
                         ("'/robot/pose' is not in the recording", '/ee_pose')),
        'wrong message type': (write_bag(root / 'string', string_records),
                               ('topic:=/ee_pose',), ('std_msgs/msg/String',)),
        'single pose': (write_pose_bag(root / 'single', positions[:1], stamps=stamps[:1]), (),
                        ('only 1',)),
        'NaN poses': (write_pose_bag(root / 'nan', nan_positions, stamps=stamps), (),
                      ('nan', 'non-finite')),
        'zero stamps, no receive times': (
            write_pose_bag(root / 'zero', positions, stamps=stamps, zero_stamps=True,
                           receive_times=np.zeros(len(stamps))), (), ('no usable timestamps',)),
        'demos ending apart': (write_demo_bag(root / 'apart', ends=apart), (),
                               ('end at different places', 'align_goals')),
        'truncated MCAP': (truncated, (), ('truncated',)),
        'two types on one topic': (
            write_pose_bag(root / 'mixed', positions, stamps=stamps, topic='/ee_pose',
                           extra=[BagRecord('/ee_pose', r.msgtype, r.receive_ns, r.message)
                                  for r in tf_records([TfLink('world', 'tool', stamps[:5],
                                                              positions[:5])])]), (),
            ("'/ee_pose' carries 2 message types", f'PoseStamped ({len(stamps)} messages)',
             'TFMessage (5 messages)')),
        'output exists': (write_demo_bag(root / 'fine'), (), ('already exist', 'overwrite')),
        'output a dangling symlink': (root / 'fine', ('overwrite:=true',),
                                      ('model.json is a dangling symlink', 'unmounted')),
        'one demonstration and a move back': (
            write_pose_bag(root / 'one_left', one_left[1], stamps=one_left[0], topic='/ee_pose'),
            (), ('fewer than 2 demonstrations left', '1 of the 2 runs', '#0 ', '#1 ',
                 'ends at [0.25, -0.2, 0.4]')),
        'jump inside a motion': (
            write_pose_bag(root / 'jump', jump_positions, stamps=jump_stamps, topic='/ee_pose'),
            (), ('jump (/ee_pose): the position jumps', 'at t = 1.510 s',
                 'a jump inside a motion')),
    }
    return {case: ([f'bags:=[{bag}]', *extra], words)
            for case, (bag, extra, words) in bags.items()}


@pytest.fixture(scope='module')
def bad_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, object]]:
    """Run the installed trainer on every bad case at once (2 cores: concurrency halves it)."""
    root = tmp_path_factory.mktemp('bad')
    executable = installed_executable('trainer')
    cases = _bad_cases(root)
    assert tuple(cases) == BAD_CASES
    runs = {}
    for number, (case, (args, words)) in enumerate(cases.items()):
        out = root / f'out{number}'
        out.mkdir()
        if case == 'output exists':
            (out / 'model.json').write_text('precious model')
        if case == 'output a dangling symlink':
            (out / 'model.json').symlink_to(root / 'unmounted' / 'model.json')
        command = [str(executable), '--ros-args', '-p', f'output:={out / "model.json"}']
        for arg in args:
            command += ['-p', arg]
        process = subprocess.Popen(command, env=ros_env(), stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True)
        runs[case] = {'process': process, 'out': out, 'words': words}
    try:
        for run in runs.values():
            run['log'], _ = run['process'].communicate(timeout=120)
            run['returncode'] = run['process'].returncode
    finally:  # a timeout must not leave the other trainers running
        for run in runs.values():
            if run['process'].poll() is None:
                run['process'].kill()
                run['process'].wait()
    return runs


@pytest.mark.parametrize('case', BAD_CASES)
def test_bad_input_gives_one_clear_error_exit_2_and_no_file(
        bad_runs: dict[str, dict[str, object]], case: str) -> None:
    run = bad_runs[case]
    log = str(run['log'])
    assert run['returncode'] == 2, log
    errors = [line for line in log.splitlines() if '[ERROR]' in line]
    assert len(errors) == 1, log
    for word in run['words']:
        assert word.lower() in errors[0].lower(), errors[0]
    out = run['out']
    if case == 'output exists':
        assert sorted(p.name for p in out.iterdir()) == ['model.json']
        assert (out / 'model.json').read_text() == 'precious model'
    elif case == 'output a dangling symlink':  # refused before reading, the link kept
        assert 'demonstration(s)' not in log
        assert sorted(p.name for p in out.iterdir()) == ['model.json']
        assert os.readlink(out / 'model.json') == str(out.parent / 'unmounted' / 'model.json')
    else:
        assert list(out.iterdir()) == [], log


@pytest.mark.parametrize('signal_number', [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_training_exits_130_and_leaves_nothing(tmp_path: pathlib.Path,
                                                              signal_number: int) -> None:
    bag = write_demo_bag(tmp_path / 'demos')
    out = tmp_path / 'out'
    out.mkdir()
    process = subprocess.Popen(
        [str(installed_executable('trainer')), '--ros-args', '-p', f'bags:=[{bag}]', '-p',
         f'output:={out / "model.json"}', '-p', 'hidden_neurons:=200'],
        env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in process.stdout:  # wait until training has started
            if 'learning from' in line:
                break
        process.send_signal(signal_number)
        log, _ = process.communicate(timeout=30)
    finally:
        process.kill()
    assert process.returncode == 130, log
    assert 'interrupted' in log
    assert list(out.iterdir()) == []


def test_an_unwritable_output_directory_is_refused_before_reading(tmp_path: pathlib.Path) -> None:
    bag = write_demo_bag(tmp_path / 'demos')
    result = run_installed('trainer', '--ros-args', '-p', f'bags:=[{bag}]',
                           '-p', 'output:=/sys/model.json', *SMALL)
    log = result.stdout + result.stderr
    assert result.returncode == 2, log
    assert '/sys is not writable' in log
    assert 'demonstration(s)' not in log  # refused before any recording was read


@pytest.mark.parametrize('step', range(1, 6))
def test_trainer_killed_at_any_commit_step_leaves_all_old_or_all_new(
        tmp_path: pathlib.Path, step: int) -> None:
    """SIGKILL the installed trainer before each file operation of its commit (plot off:
    report, then model); the next run recovers, and the set is the old one or the new one."""
    from stable_vf_ros.trainer.outputs import KILL_AT_STEP_VARIABLE

    bag = write_demo_bag(tmp_path / 'demos')
    out = tmp_path / 'out'
    out.mkdir()
    old = {'model.json': 'old model', 'model_report.yaml': 'old report'}
    for name, text in old.items():
        (out / name).write_text(text)
    arguments = ['--ros-args', '-p', f'output:={out / "model.json"}', '-p', 'overwrite:=true',
                 '-p', 'plot:=false', '-p', 'certify:=false', '-p', 'hidden_neurons:=30']
    killed = subprocess.run(
        [str(installed_executable('trainer')), *arguments, '-p', f'bags:=[{bag}]'],
        env={**ros_env(), KILL_AT_STEP_VARIABLE: str(step)}, capture_output=True, text=True,
        timeout=120, check=False)
    assert killed.returncode == -signal.SIGKILL, killed.stdout + killed.stderr
    # The next run (here one that then fails on a missing bag) cleans up first.
    after = run_installed('trainer', *arguments, '-p', f'bags:=[{tmp_path / "missing"}]')
    assert after.returncode == 2, after.stdout + after.stderr
    assert 'interrupted run' in after.stdout + after.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ['model.json', 'model_report.yaml'], names
    texts = {name: (out / name).read_text() for name in names}
    if step <= 2:  # before the journal: the previous set, untouched
        assert texts == old
    else:  # after it: the new set, completed
        assert stable_vf_ros.load_model(out / 'model.json').n_dims == 3
        report = yaml.safe_load(texts['model_report.yaml'])
        assert report['files']['model_sha256'] == hashlib.sha256(
            (out / 'model.json').read_bytes()).hexdigest()


def test_console_scripts_install_interrupt_handlers_before_the_heavy_imports() -> None:
    """A SIGINT can only be lost before the handler exists: keep that window tiny."""
    code = ('import sys, signal; from stable_vf_ros.ros import entry_points; '
            'print(sorted(m for m in ("numpy", "rclpy", "scipy", "yaml") if m in sys.modules))')
    result = subprocess.run([sys.executable, '-c', code], env=ros_env(), capture_output=True,
                            text=True, timeout=60, check=True)
    assert result.stdout.strip() == '[]'
    code = ('from importlib.metadata import distribution; print(sorted('
            'f"{e.name}={e.value}" for e in distribution("stable-vf-ros").entry_points))')
    result = subprocess.run([sys.executable, '-c', code], env=ros_env(), capture_output=True,
                            text=True, timeout=60, check=True)
    for name in ('trainer', 'generator', 'replay'):
        assert f'{name}=stable_vf_ros.ros.entry_points:{name}' in result.stdout, result.stdout
    # The trainer logs its first line (its handler installed) before the learner loads.
    code = ('import sys; from stable_vf_ros.ros import trainer_node; '
            'print(sorted(m for m in ("numpy", "scipy", "rosbags") if m in sys.modules))')
    result = subprocess.run([sys.executable, '-c', code], env=ros_env(), capture_output=True,
                            text=True, timeout=60, check=True)
    assert result.stdout.strip() == '[]'


def _catches(pid: int, number: int) -> bool:
    status = pathlib.Path(f'/proc/{pid}/status').read_text()
    caught = int(next(line.split()[1] for line in status.splitlines()
                      if line.startswith('SigCgt:')), 16)
    return bool(caught & (1 << (number - 1)))


def test_sigint_inherited_as_ignored_still_interrupts_early(tmp_path: pathlib.Path) -> None:
    """A background job of a shell without job control starts with SIGINT ignored."""
    bag = write_demo_bag(tmp_path / 'demos')
    out = tmp_path / 'out'
    out.mkdir()
    process = subprocess.Popen(
        [str(installed_executable('trainer')), '--ros-args', '-p', f'bags:=[{bag}]', '-p',
         f'output:={out / "model.json"}'], env=ros_env(), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        assert wait_for(lambda: process.poll() is not None or _catches(process.pid,
                                                                       signal.SIGINT), 30.0)
        process.send_signal(signal.SIGINT)  # as early as the handler exists
        log, _ = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130, log
    assert 'interrupted' in log
    assert list(out.iterdir()) == []


# Events of a run, in order, that an interrupt is sent right after (judged by the log lines,
# not by the clock): the first log line (the learner still loading), the recording read, the
# fit begun, Alg. 1 done (the certificate next), the fit done (the outputs being staged: the
# model and report are written and the PNG drawn before anything is committed).
INTERRUPT_POINTS = (': started (pid ', ' poses on ', ' learning from ',
                    ' constrained read-out solved', ' learned in ')
RUNS_PER_POINT = 10
# Runs at once: two cores, and each run spends most of its time loading the learner.
PARALLEL_RUNS = 3


def _interrupted_run(bag: pathlib.Path, out: pathlib.Path, point: str) -> dict[str, Any]:
    """Start the installed trainer as a background job would (SIGINT ignored when it starts),
    send SIGINT right after the log line containing ``point``; return its log and exit code."""
    command = [str(installed_executable('trainer')), '--ros-args', '-p', f'bags:=[{bag}]',
               '-p', f'output:={out / "model.json"}', '-p', 'overwrite:=true',
               '-p', 'axes:=xy', '-p', 'hidden_neurons:=20', '-p', 'lyapunov:=quadratic']
    process = subprocess.Popen(
        command, env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    lines: list[str] = []
    try:
        assert process.stdout is not None
        for line in process.stdout:
            lines.append(line)
            if point in line:
                process.send_signal(signal.SIGINT)
                break
        rest, _ = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    return {'log': ''.join(lines) + rest, 'returncode': process.returncode,
            'signalled': any(point in line for line in lines)}


def test_every_sigint_after_the_first_log_line_exits_130_and_writes_nothing(
        tmp_path: pathlib.Path) -> None:
    """The README's promise, as a background job gets it: SIGINT inherited as ignored, then
    an interrupt right after the first log line or after any later event up to the commit:
    exit 130, and the output directory exactly as before (the old model and an unrelated file
    kept, nothing new, no staging leftovers)."""
    from concurrent.futures import ThreadPoolExecutor

    bag = write_demo_bag(tmp_path / 'demos')
    before = {'model.json': 'old model', 'notes.txt': 'keep me'}
    runs = []
    for number, point in enumerate(point for point in INTERRUPT_POINTS
                                   for _ in range(RUNS_PER_POINT)):
        out = tmp_path / f'out{number}'
        out.mkdir()
        for name, text in before.items():
            (out / name).write_text(text)
        runs.append((out, point))
    with ThreadPoolExecutor(max_workers=PARALLEL_RUNS) as pool:
        results = list(pool.map(lambda run: _interrupted_run(bag, *run), runs))
    failures = []
    for (out, point), result in zip(runs, results, strict=True):
        log = str(result['log'])
        after = {path.name: path.read_bytes().decode(errors="replace") for path in out.iterdir()}
        if not (result['signalled'] and result['returncode'] == 130 and after == before
                and 'interrupted: no model written' in log and ' wrote ' not in log):
            failures.append(f'{out.name} at {point!r}: exit {result["returncode"]}, '
                            f'{sorted(after)}\n{log}')
    assert not failures, f'{len(failures)} of {len(runs)} runs:\n' + '\n'.join(failures[:3])
