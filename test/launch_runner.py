"""Run a launch table's processes as ``ros2 launch`` does, without ``launch`` (no wheels of it).

The mapping follows ``stable_vf_ros/ros/launch_actions.py`` step for step:

- arguments: the given values, else the defaults; a :class:`PackageFile` default is the file
  in the install tree's share directory (``FindPackageShare``); a required one missing is an
  error (as ``launch`` refuses it);
- :func:`~stable_vf_ros.ros.launch_tables.plan` evaluates the table (conditions, values,
  remaps) exactly as the launch file's ``OpaqueFunction`` does;
- each step is the installed executable with ``--ros-args -r __node:=<node> --params-file
  <file> -p <parameter>:=<value> ... -r <from>:=<to> ...`` (what ``launch_ros.actions.Node``
  passes: the parameters dict goes after the file);
- steps without ``after`` start at once, in table order; a step with ``after`` starts when
  that process exited with 0; another exit code ends the launch (every process is stopped),
  as the launch file's ``EmitEvent(Shutdown)`` does.
"""

from __future__ import annotations

import contextlib
import dataclasses
import pathlib
import subprocess
from collections.abc import Iterator, Mapping

from conftest import install_prefix
from sim_processes import installed_process

from stable_vf_ros.ros.launch_tables import PACKAGE, LaunchTable, PackageFile, Step, plan


def argument_values(table: LaunchTable, given: Mapping[str, str]) -> dict[str, str]:
    """Every argument's value: given, else its default (``DeclareLaunchArgument``'s part)."""
    names = {argument.name for argument in table.arguments}
    unknown = sorted(set(given) - names)
    assert not unknown, f'{table.file} has no argument(s) {unknown}'
    share = install_prefix() / PACKAGE / 'share' / PACKAGE
    values = {}
    for argument in table.arguments:
        if argument.name in given:
            values[argument.name] = given[argument.name]
        elif isinstance(argument.default, PackageFile):
            values[argument.name] = str(share / argument.default.path)
        elif argument.default is not None:
            values[argument.name] = argument.default
        else:
            raise ValueError(f'{table.file}: argument {argument.name} is required')
    return values


@dataclasses.dataclass
class Launched:
    """What a launch started: the steps, their processes and logs, and how it ended."""

    steps: tuple[Step, ...]
    log_dir: pathlib.Path
    processes: dict[str, subprocess.Popen[bytes]] = dataclasses.field(default_factory=dict)
    exit_codes: dict[str, int] = dataclasses.field(default_factory=dict)
    not_started: list[str] = dataclasses.field(default_factory=list)

    def log(self, node: str) -> str:
        return (self.log_dir / f'{node}.log').read_text(errors='replace')

    def logs(self) -> str:
        return '\n'.join(f'--- {node}\n{self.log(node)[-3000:]}' for node in self.processes)


def step_command(step: Step) -> tuple[dict[str, object], list[str], pathlib.Path]:
    """(parameters, remaps, params file) of a step in ``installed_process`` form."""
    remaps = [f'__node:={step.node}', *(f'{source}:={target}' for source, target in step.remaps)]
    return dict(step.parameters), remaps, pathlib.Path(step.params_file)


@contextlib.contextmanager
def launched(table: LaunchTable, log_dir: pathlib.Path, *, dependency_timeout: float = 240.0,
             **given: str) -> Iterator[Launched]:
    """Start a table's processes as its launch file would; stop those still running on exit.

    Yields once every step has started or the launch ended on a failed dependency.
    """
    run = Launched(plan(table, argument_values(table, given)), log_dir)
    with contextlib.ExitStack() as stack:
        def start(step: Step) -> None:
            parameters, remaps, params_file = step_command(step)
            run.processes[step.node] = stack.enter_context(installed_process(
                step.executable, log_dir / f'{step.node}.log', parameters, remaps,
                params_file=params_file))

        for step in run.steps:
            if step.after is None:
                start(step)
        for step in run.steps:
            if step.after is None:
                continue
            code = run.processes[step.after].wait(timeout=dependency_timeout)
            run.exit_codes[step.after] = code
            if code != 0:
                run.not_started = [s.node for s in run.steps if s.node not in run.processes]
                stack.close()  # the launch's Shutdown
                break
            start(step)
        yield run
        for node, process in run.processes.items():
            if process.poll() is not None:
                run.exit_codes.setdefault(node, process.returncode)
