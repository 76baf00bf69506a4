"""Demonstrations whose orientation turns through 90 deg along curved paths, as real bags.

The orientation is tied to the progress along the path, and its rotation vector relative to
the goal orientation follows a curve (not the geodesic the generator's goal law takes): the
tool tilts about one axis while it approaches and swings about another on the way.
"""

from __future__ import annotations

import pathlib

import numpy as np
from bag_factory import write_pose_bag
from demo_bags import BENDS, GOAL, STARTS, min_jerk_reaches

from stable_vf_ros.core import quaternion as quat

#: Goal orientation: turned about z by 0.3 rad, then about x by 0.4 rad.
GOAL_Q = quat.multiply(quat.exp_map([0.0, 0.0, 0.3]), quat.exp_map([0.4, 0.0, 0.0]))
#: Start rotation vectors relative to the goal orientation: 90 deg about slightly different axes.
START_AXES = np.array([[0.0, 1.0, 0.15], [0.1, 1.0, -0.1], [-0.12, 1.0, 0.05]])
START_R = 0.5 * np.pi * START_AXES / np.linalg.norm(START_AXES, axis=1, keepdims=True)
#: Sideways swing of the rotation vector halfway (rad): the profile is curved.
SWING = np.array([0.55, 0.0, 0.0])


def rotation_vector_profile(phase: np.ndarray, start_r: np.ndarray) -> np.ndarray:
    """r(s) = (1 - s) r0 + sin(pi s) swing: shape (n, 3) for phases (n,) in [0, 1]."""
    s = phase[:, None]
    return (1.0 - s) * start_r + np.sin(np.pi * s) * SWING


def orientation_demonstrations(n_demos: int = 3) -> tuple[np.ndarray, ...]:
    """Stamps (n,), positions (n, 3), orientations (n, 4) and phases (n,) of the reaches."""
    stamps, positions, phases = min_jerk_reaches(STARTS[:n_demos], np.tile(GOAL, (n_demos, 1)),
                                                 BENDS[:n_demos])
    per_demo = len(stamps) // n_demos
    r = np.concatenate([rotation_vector_profile(phases[k * per_demo:(k + 1) * per_demo],
                                                START_R[k]) for k in range(n_demos)])
    orientations = np.stack([quat.multiply(GOAL_Q, quat.exp_map(vector)) for vector in r])
    # A recorder publishes q or -q at will: flip the sign of every third sample.
    orientations[::3] *= -1.0
    return stamps, positions, orientations, phases


def write_orientation_bag(path: pathlib.Path, *, n_demos: int = 3,
                          frame_id: str = 'base_link') -> pathlib.Path:
    """Write :func:`orientation_demonstrations` as PoseStamped on /ee_pose (rosbag2, MCAP)."""
    stamps, positions, orientations, _ = orientation_demonstrations(n_demos)
    return write_pose_bag(path, positions, stamps=stamps, orientations=orientations,
                          topic='/ee_pose', frame_id=frame_id)


def orientation_profiles(model: object, data: object, *, gain: float = 2.0) -> list[dict]:
    """Compare, per demonstration, the learned and the goal-law orientation profiles.

    The learned profile is the pose model's reproduction (the trainer report's RK4 rollout of
    the 6-D field from the demonstration's start) mapped by ``q = q_goal exp(r)``; the goal law
    is the generator's fixed law ``omega = -gain log(q q_goal^-1)`` from the same start
    orientation over the same time (its closed form, :func:`quaternion.converge`). Both are
    compared with the demonstrated profile by :func:`orientation_fidelity` (degrees).

    Returns
    -------
    list of dict
        ``learned`` and ``goal_law`` fidelity dicts per demonstration.
    """
    from stable_vf_ros.core.evaluation import orientation_fidelity
    from stable_vf_ros.trainer.report import orientation_profiles as profiles
    from stable_vf_ros.trainer.report import reproduce

    goal_q = model.goal_orientation  # type: ignore[attr-defined]
    rows = []
    demos = data.demonstrations  # type: ignore[attr-defined]
    for demo, item in zip(demos, reproduce(model, demos), strict=True):
        demonstrated, learned = profiles(model, demo, item)
        times = demo.dt * np.arange(len(learned))
        law = np.stack([quat.converge(demonstrated[0], goal_q, float(np.exp(-gain * t)))
                        for t in times])
        rows.append({'learned': orientation_fidelity(learned, demonstrated),
                     'goal_law': orientation_fidelity(law, demonstrated)})
    return rows
