"""The installed executables start as `ros2 run` starts them and read parameters through rclpy."""

from __future__ import annotations

from conftest import REPO_ROOT, run_installed


def test_trainer_reports_a_missing_bag_by_name(tmp_path) -> None:
    missing = tmp_path / 'no_such_recording'
    output = tmp_path / 'model.json'
    result = run_installed(
        'trainer', '--ros-args', '--params-file', str(REPO_ROOT / 'config' / 'trainer.yaml'),
        '-p', f'bags:=[{missing}]', '-p', f'output:={output}')
    assert result.returncode != 0
    assert str(missing) in result.stdout + result.stderr
    assert not output.exists()
    assert list(tmp_path.iterdir()) == []


def test_generator_reports_a_bad_model_path_by_name(tmp_path) -> None:
    missing = tmp_path / 'no_such_model.json'
    result = run_installed(
        'generator', '--ros-args', '--params-file', str(REPO_ROOT / 'config' / 'generator.yaml'),
        '-p', f'model_path:={missing}', timeout=60)
    assert result.returncode != 0
    assert str(missing) in result.stdout + result.stderr


def test_generator_rejects_a_model_file_from_elsewhere(tmp_path) -> None:
    foreign = tmp_path / 'foreign.json'
    foreign.write_text('{"format": "someone_else/policy", "version": 3}')
    result = run_installed('generator', '--ros-args', '-p', f'model_path:={foreign}', timeout=60)
    assert result.returncode != 0
    assert str(foreign) in result.stdout + result.stderr
    assert foreign.read_text() == '{"format": "someone_else/policy", "version": 3}'
