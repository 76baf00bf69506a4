"""Teaching sessions as a person records them with the simulated arm, written as real MCAP bags.

Two ways of recording three demonstrations in one bag:

- *continuous*: the recorder runs all the time; after each demonstration the teacher moves the
  arm back to the next start (a run that ends away from the goal), rests, and demonstrates.
- *paused*: the recorder is paused after each demonstration and the arm put back to the next
  start while it is paused (the poses jump across a short gap in the stamps).

What is recorded is what the simulated arm did (:mod:`stable_vf_ros.sim.demonstrations`).
"""

from __future__ import annotations

import pathlib

import numpy as np

from stable_vf_ros.recordings.arm_recording import write_arm_mcap
from stable_vf_ros.sim.arm import JOINT_NAMES, SimulatedArm
from stable_vf_ros.sim.demonstrations import (
    EXAMPLE_GOAL_ORIENTATION,
    EXAMPLE_GOAL_POSITION,
    EXAMPLE_STARTS,
    ArmRecording,
    scripted_reach,
    teach_reaches,
)

#: Three starts of the example (joint positions, rad) and the goal all demonstrations reach.
STARTS = EXAMPLE_STARTS[:3]
GOAL = EXAMPLE_GOAL_POSITION
#: Recorder paused between demonstrations for this long (s): shorter than split_gap, so the
#: arm put back to the next start shows as a position jump across a gap in the stamps.
PAUSE = 0.05
#: Sample period of the recordings (s): 2 ms physics steps, every 5th recorded.
PERIOD = 0.01
BULGES = np.array([[0.0, 0.08, 0.08], [0.0, -0.08, 0.1], [0.05, 0.0, 0.12]])
#: Moves back to a start take a straighter, quicker path than the demonstrations.
BACK_BULGE = np.array([0.0, 0.0, 0.03])


def start_poses(starts: np.ndarray = STARTS) -> list[tuple[np.ndarray, np.ndarray]]:
    """End-effector pose (position (3,), quaternion (4,)) of the arm at each start posture."""
    arm = SimulatedArm(starts[0])
    poses = []
    for start in starts:
        arm.reset(start)
        poses.append(arm.ee_pose())
    return poses


def continuous_session(starts: np.ndarray = STARTS, *, ends: np.ndarray | None = None
                       ) -> tuple[ArmRecording, list[tuple[float, float]]]:
    """Reach the goal from each start, moving back to the next start in between.

    Parameters
    ----------
    starts : ndarray, shape (k, 7)
        Start postures, rad.
    ends : ndarray, shape (k, 3), optional
        Where each demonstration ends (default: all at :data:`GOAL`).

    Returns
    -------
    recording : ArmRecording
        The whole session, stamps from 0 s without gaps.
    moves_back : list of (float, float)
        Start and end (s) of each move back, in the recording's time.
    """
    targets = np.tile(GOAL, (len(starts), 1)) if ends is None else np.asarray(ends)
    arm = SimulatedArm(starts[0])
    backs = start_poses(starts)[1:]
    parts, moves_back = [], []
    time = 0.0
    for index, target in enumerate(targets):
        parts.append(scripted_reach(arm, target, EXAMPLE_GOAL_ORIENTATION, duration=2.5,
                                    bulge=BULGES[index % len(BULGES)], start_time=time))
        time = float(parts[-1].stamps[-1]) + PERIOD
        if index < len(backs):
            back_position, back_orientation = backs[index]
            parts.append(scripted_reach(arm, back_position, back_orientation, duration=1.5,
                                        bulge=BACK_BULGE, start_time=time))
            moves_back.append((time, float(parts[-1].stamps[-1])))
            time = float(parts[-1].stamps[-1]) + PERIOD
    return ArmRecording.concatenate(parts), moves_back


def paused_session(starts: np.ndarray = STARTS) -> ArmRecording:
    """Reach the goal from each start; the recorder paused while the arm is put back."""
    return teach_reaches(starts, GOAL, EXAMPLE_GOAL_ORIENTATION, gap=PAUSE)


def write_session(path: pathlib.Path, recording: ArmRecording) -> pathlib.Path:
    """Write ``/joint_states`` and ``/ee_pose`` (frame ``base_link``) as one MCAP file."""
    return write_arm_mcap(path, recording.stamps, JOINT_NAMES, recording.joint_positions,
                          recording.joint_velocities, recording.ee_positions,
                          recording.ee_orientations, frame_id='base_link')
