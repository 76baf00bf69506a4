"""Synthetic 3-D reach demonstrations written as real bags, shared by trainer and node tests."""

from __future__ import annotations

import pathlib

import numpy as np
from bag_factory import write_pose_bag

GOAL = np.array([0.5, 0.0, 0.2])
STARTS = np.array([[0.2, 0.25, 0.45], [0.25, -0.2, 0.4], [0.15, 0.05, 0.5]])
BENDS = np.array([[0.0, 0.04, 0.0], [0.0, -0.04, 0.02], [0.03, 0.0, 0.03]])
# Each demonstration ends turned about z by a slightly different angle (mean 0.3 rad).
END_YAWS = np.array([0.28, 0.30, 0.32])
RATE = 100.0


def about_z(angle: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])


def synthetic_demonstrations(n_demos: int = 3, *, ends: np.ndarray | None = None,
                             move: float = 2.0, rest: float = 0.5, gap: float = 2.0,
                             start_s: float = 1.7e9) -> tuple[np.ndarray, ...]:
    """Three bent min-jerk reaches to GOAL at 100 Hz, each between rests, recorder paused between.

    Returns stamps (n,), positions (n, 3) in metres and orientations (n, 4).
    """
    stamps, positions, orientations = [], [], []
    start = start_s
    for k in range(n_demos):
        end = GOAL if ends is None else ends[k]
        local = np.arange(0.0, move + 2 * rest, 1.0 / RATE)
        s = np.clip((local - rest) / move, 0.0, 1.0)[:, None]
        s = 10 * s**3 - 15 * s**4 + 6 * s**5
        positions.append(STARTS[k] + (end - STARTS[k]) * s + BENDS[k] * np.sin(np.pi * s))
        orientations.append(np.stack([about_z(END_YAWS[k] * f) for f in s[:, 0]]))
        stamps.append(start + local)
        start = stamps[-1][-1] + gap
    return np.concatenate(stamps), np.concatenate(positions), np.concatenate(orientations)


def write_demo_bag(path: pathlib.Path, *, frame_id: str = 'base_link',
                   **kwargs: object) -> pathlib.Path:
    """Write :func:`synthetic_demonstrations` as PoseStamped on /ee_pose (rosbag2, MCAP)."""
    stamps, positions, orientations = synthetic_demonstrations(**kwargs)
    return write_pose_bag(path, positions, stamps=stamps, orientations=orientations,
                          topic='/ee_pose', frame_id=frame_id)
