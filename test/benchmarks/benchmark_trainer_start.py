"""How long a SIGINT can be lost: from starting the installed trainer to its first log line.

Run from the repository root (after ``colcon build``)::

    python test/benchmarks/benchmark_trainer_start.py            # 20 runs
    python test/benchmarks/benchmark_trainer_start.py --runs 2   # tiny run (part of the suite)

Each run starts ``install/.../trainer`` the way a background job of a non-interactive shell
does (SIGINT inherited as ignored), reads its log, and times two events from ``Popen``:

* ``first line``: ``started (pid N)``. The trainer's SIGINT handler is installed before it;
  before it, a SIGINT can be discarded by the kernel (the README's promise starts here);
* ``recording read``: the line of the first recording, the trainer's first line before the
  ``started`` line existed (the learner had to load first).

Then the run gets a SIGINT and must exit with 130 having written nothing. The runs are one
after the other. Wall times depend on the machine's load (printed with them); the CPU time the
trainer had used at each event (utime + stime from ``/proc/<pid>/stat``) hardly does.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import signal
import statistics
import subprocess
import sys
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # test/: conftest, demo_bags

from conftest import installed_executable, ros_env  # noqa: E402
from demo_bags import write_demo_bag  # noqa: E402

EVENTS = {'first line': ': started (pid ', 'recording read': ' poses on '}


def cpu_seconds(pid: int) -> float:
    """Return the CPU time (user + system) process ``pid`` has used so far."""
    fields = pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def timed_run(bag: pathlib.Path, out: pathlib.Path) -> dict[str, tuple[float, float]]:
    """Start the trainer with SIGINT ignored; return (wall s from Popen, CPU s) per event."""
    command = [str(installed_executable('trainer')), '--ros-args', '-p', f'bags:=[{bag}]',
               '-p', f'output:={out / "model.json"}']
    started = time.perf_counter()
    process = subprocess.Popen(
        command, env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    seen: dict[str, tuple[float, float]] = {}
    try:
        assert process.stdout is not None
        for line in process.stdout:
            for event, text in EVENTS.items():
                if text in line and event not in seen:
                    seen[event] = (time.perf_counter() - started, cpu_seconds(process.pid))
            if len(seen) == len(EVENTS):
                break
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    if len(seen) != len(EVENTS) or process.returncode != 130 or any(out.iterdir()):
        raise SystemExit(f'run failed: events {sorted(seen)}, exit {process.returncode}, '
                         f'files {sorted(p.name for p in out.iterdir())}')
    return seen


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=20)
    options = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        root = pathlib.Path(scratch)
        bag = write_demo_bag(root / 'demos')
        timings = []
        for number in range(options.runs):
            out = root / f'out{number}'
            out.mkdir()
            timings.append(timed_run(bag, out))
    print(f'{options.runs} runs of the installed trainer, SIGINT inherited as ignored; '
          f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs')
    for event in EVENTS:
        values = [timing[event][0] * 1e3 for timing in timings]
        cpu = [timing[event][1] * 1e3 for timing in timings]
        print(f'{event:>15}: median {statistics.median(values):7.0f} ms, '
              f'max {max(values):7.0f} ms, min {min(values):7.0f} ms '
              f'(CPU used by then: median {statistics.median(cpu):.0f} ms)')
    print('every run: SIGINT after these lines -> exit 130, nothing written')
    return 0


if __name__ == '__main__':
    sys.exit(main())
