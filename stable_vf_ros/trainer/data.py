"""What the training pipeline passes between its steps: data, summaries, output paths."""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import numpy as np

from stable_vf_ros.trainer.demonstrations import Demonstration, GoalEstimate
from stable_vf_ros.trainer.omega import OmegaChoice


@dataclass(frozen=True)
class OutputPaths:
    """Where the outputs go."""

    model: pathlib.Path
    report: pathlib.Path
    plot: pathlib.Path | None

    def all(self) -> list[pathlib.Path]:
        """Return every output path."""
        return [path for path in (self.model, self.report, self.plot) if path is not None]


@dataclass(frozen=True)
class RecordingSummary:
    """What was read from one recording (for the report).

    ``n_runs`` counts the motions between rests found in it, ``n_demonstrations`` those that
    end at the goal (the others are the goal estimate's dropped runs).
    """

    path: str
    topic: str
    frame_id: str
    time_source: str
    n_poses: int
    duration: float
    n_demonstrations: int
    notes: tuple[str, ...]
    n_runs: int = 0


@dataclass(frozen=True)
class TrainingData:
    """Demonstrations ready for learning, with what the report says about them."""

    recordings: tuple[RecordingSummary, ...]
    goal: GoalEstimate
    goal_orientation: np.ndarray | None
    frame_id: str
    axes: tuple[str, ...]
    notes: tuple[str, ...]
    omega: OmegaChoice | None = None
    space: str = 'task'
    units: str = 'm'

    @property
    def demonstrations(self) -> tuple[Demonstration, ...]:
        """The demonstrations used for training."""
        return self.goal.demonstrations


__all__ = ['OutputPaths', 'RecordingSummary', 'TrainingData']
