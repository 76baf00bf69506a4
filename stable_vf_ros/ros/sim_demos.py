"""``ros2 run stable_vf_ros record_sim_demos OUTPUT.mcap``: teach the simulated arm, record it.

Runs the scripted reaches of :func:`stable_vf_ros.sim.demonstrations.teach_reaches` (no DDS:
the simulation is stepped directly, faster than real time) and writes ``/joint_states`` and
``/ee_pose`` to an MCAP file that the trainer reads.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections.abc import Sequence

from stable_vf_ros.recordings.arm_recording import write_arm_mcap
from stable_vf_ros.sim.arm import JOINT_NAMES
from stable_vf_ros.sim.config import SimArmConfig
from stable_vf_ros.sim.demonstrations import EXAMPLE_GOAL_JOINTS, teach_reaches

FRAME_ID = SimArmConfig().frame_id  # the frame sim_arm publishes ee_pose in


def record(path: pathlib.Path, *, seed: int = 0, overwrite: bool = False,
           space: str = 'task') -> pathlib.Path:
    """Teach the example reaches (to one pose, or in joint space to one posture) into ``path``."""
    recording = teach_reaches(seed=seed,
                              goal_joints=EXAMPLE_GOAL_JOINTS if space == 'joint' else None)
    return write_arm_mcap(path, recording.stamps, JOINT_NAMES, recording.joint_positions,
                          recording.joint_velocities, recording.ee_positions,
                          recording.ee_orientations, frame_id=FRAME_ID, overwrite=overwrite)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point; return the exit code."""
    parser = argparse.ArgumentParser(prog='record_sim_demos', description=__doc__.splitlines()[0])
    parser.add_argument('output', type=pathlib.Path, help='MCAP file to write')
    parser.add_argument('--seed', type=int, default=0, help='seed of the bends and durations')
    parser.add_argument('--overwrite', action='store_true', help='replace an existing file')
    parser.add_argument('--space', choices=('task', 'joint'), default='task',
                        help='teach the end effector to one pose (task) or the joints to one '
                             'posture (joint, kinesthetic teaching)')
    args = parser.parse_args(argv)
    try:
        path = record(args.output, seed=args.seed, overwrite=args.overwrite, space=args.space)
    except (OSError, ValueError) as error:
        print(f'record_sim_demos: {error}', file=sys.stderr)
        return 1
    print(f'wrote {path}: topics /joint_states, /ee_pose (frame {FRAME_ID!r})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
