"""Synthetic 3-D reach demonstrations written as real bags, shared by trainer and node tests."""

from __future__ import annotations

import pathlib

import numpy as np
from bag_factory import joint_records, write_bag, write_pose_bag

GOAL = np.array([0.5, 0.0, 0.2])
STARTS = np.array([[0.2, 0.25, 0.45], [0.25, -0.2, 0.4], [0.15, 0.05, 0.5]])
BENDS = np.array([[0.0, 0.04, 0.0], [0.0, -0.04, 0.02], [0.03, 0.0, 0.03]])
# Each demonstration holds a yaw about z, slightly different per demonstration (mean 0.3 rad):
# they turn by less than 5 deg from the goal orientation, so the trainer keeps the goal law.
END_YAWS = np.array([0.28, 0.30, 0.32])
RATE = 100.0


def about_z(angle: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def min_jerk_reaches(starts: np.ndarray, ends: np.ndarray, bends: np.ndarray, *,
                     move: float = 2.0, rest: float = 0.5, gap: float = 2.0,
                     start_s: float = 1.7e9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bent min-jerk reaches ``starts[k] -> ends[k]`` at 100 Hz between rests, paused between.

    Returns stamps (n,), positions (n, d) and the phase (n,) in [0, 1] of each sample.
    """
    stamps, positions, phases = [], [], []
    start = start_s
    for first, end, bend in zip(starts, ends, bends, strict=True):
        local = np.arange(0.0, move + 2 * rest, 1.0 / RATE)
        s = np.clip((local - rest) / move, 0.0, 1.0)[:, None]
        s = 10 * s**3 - 15 * s**4 + 6 * s**5
        positions.append(first + (end - first) * s + bend * np.sin(np.pi * s))
        phases.append(s[:, 0])
        stamps.append(start + local)
        start = stamps[-1][-1] + gap
    return np.concatenate(stamps), np.concatenate(positions), np.concatenate(phases)


def synthetic_demonstrations(n_demos: int = 3, *, ends: np.ndarray | None = None,
                             **kwargs: float) -> tuple[np.ndarray, ...]:
    """Three bent min-jerk reaches to GOAL at 100 Hz, each between rests, recorder paused between.

    Returns stamps (n,), positions (n, 3) in metres and orientations (n, 4).
    """
    targets = np.tile(GOAL, (n_demos, 1)) if ends is None else np.asarray(ends)[:n_demos]
    stamps, positions, _ = min_jerk_reaches(STARTS[:n_demos], targets, BENDS[:n_demos],
                                            **kwargs)
    samples_per_demo = len(stamps) // n_demos
    yaws = np.repeat(END_YAWS[:n_demos], samples_per_demo)
    return stamps, positions, np.stack([about_z(yaw) for yaw in yaws])


def write_demo_bag(path: pathlib.Path, *, frame_id: str = 'base_link',
                   **kwargs: object) -> pathlib.Path:
    """Write :func:`synthetic_demonstrations` as PoseStamped on /ee_pose (rosbag2, MCAP)."""
    stamps, positions, orientations = synthetic_demonstrations(**kwargs)
    return write_pose_bag(path, positions, stamps=stamps, orientations=orientations,
                          topic='/ee_pose', frame_id=frame_id)


#: A 7-joint arm (Franka-like names and goal, rad) for the joint-space tests.
JOINT_NAMES = tuple(f'fr3_joint{k}' for k in range(1, 8))
JOINT_GOAL = np.array([0.0, 0.3, 0.0, -1.8, 0.0, 2.0, 0.8])
JOINT_STARTS = JOINT_GOAL + np.array([[0.6, -0.4, 0.3, 0.5, -0.3, -0.4, 0.5],
                                      [-0.5, 0.4, -0.4, 0.3, 0.4, 0.3, -0.5],
                                      [0.3, 0.5, 0.5, -0.4, -0.5, 0.4, 0.3]])
JOINT_BENDS = np.array([[0.0, 0.1, 0.0, 0.0, 0.1, 0.0, 0.0],
                        [0.1, 0.0, 0.0, 0.1, 0.0, 0.0, 0.1],
                        [0.0, 0.0, 0.1, 0.0, 0.0, 0.1, 0.0]])


def joint_demonstrations(n_demos: int = 3, **kwargs: float) -> tuple[np.ndarray, np.ndarray]:
    """Bent min-jerk reaches of the 7 joints to JOINT_GOAL: stamps (n,), positions (n, 7) rad."""
    stamps, positions, _ = min_jerk_reaches(JOINT_STARTS[:n_demos],
                                            np.tile(JOINT_GOAL, (n_demos, 1)),
                                            JOINT_BENDS[:n_demos], **kwargs)
    return stamps, positions


def write_joint_bag(path: pathlib.Path, *, storage: str = 'rosbag2_mcap',
                    names: tuple[str, ...] = JOINT_NAMES, extra_joints: int = 0,
                    positions: np.ndarray | None = None, stamps: np.ndarray | None = None,
                    **kwargs: object) -> pathlib.Path:
    """Write :func:`joint_demonstrations` as sensor_msgs/JointState on /joint_states.

    ``extra_joints`` appends that many still joints (``finger_<k>`` at 0.04) after the arm's,
    as a gripper in the same message would be.
    """
    if positions is None or stamps is None:
        stamps, positions = joint_demonstrations(**kwargs)  # type: ignore[arg-type]
    names = tuple(names) + tuple(f'finger_{k}' for k in range(extra_joints))
    table = np.column_stack([positions, np.full((len(positions), extra_joints), 0.04)])
    return write_bag(path, joint_records(table, stamps, names), storage=storage)


def runs_through(waypoints: np.ndarray, **kwargs: float) -> tuple[np.ndarray, np.ndarray]:
    """Min-jerk runs ``waypoints[k] -> waypoints[k + 1]`` between rests, recorded without pause.

    A teaching session in its simplest form: every run rests 0.5 s before and after, the next
    one starts where the last one ended, one sample period later. Returns stamps (n,) and
    positions (n, d).
    """
    points = np.asarray(waypoints, dtype=float)
    stamps, positions, _ = min_jerk_reaches(points[:-1], points[1:], np.zeros_like(points[1:]),
                                            gap=1.0 / RATE, **kwargs)
    return stamps, positions
