"""The training report: reproductions of the demonstrations, a YAML summary and a PNG (no rclpy).

The PNG shows, per panel, the workspace Omega, the level sets of the Lyapunov candidate L
(under the streamlines), streamlines of the learned field, the demonstrations, the model's
reproductions from the demonstration starts and the goal. The YAML reports, per
demonstration, how faithfully the reproduction follows it (DTW distance and largest
deviation, in the model's units). A 2-D
model gets one panel; a 3-D model gets the three projections xy, xz and yz, with the field drawn
on the plane through the goal (the third coordinate held at the goal's). A pose-space model
(learned orientation) gets a second row: the three components of the rotation vector r
(relative to the goal orientation, degrees) against time, demonstrations and reproductions.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from stable_vf_ros.core import quaternion as quat
from stable_vf_ros.core.evaluation import dtw_distance, orientation_fidelity
from stable_vf_ros.core.files import to_plain
from stable_vf_ros.core.integrate import rollout
from stable_vf_ros.core.obstacles import Obstacle, outline
from stable_vf_ros.core.tube import nearest_points
from stable_vf_ros.trainer.config import TrainerConfig
from stable_vf_ros.trainer.data import OutputPaths, TrainingData
from stable_vf_ros.trainer.demonstrations import Demonstration

REPORT_VERSION = 1
# Reproductions run for this many times the demonstration's duration (slow final approach).
HORIZON_FACTOR = 3.0
MAX_ROLLOUT_STEPS = 5000
STREAMLINE_GRID = 30
STREAMLINE_DENSITY = 0.7
LEVEL_SETS = 12
POSE_AXES = ('x', 'y', 'z')
"""Task-space axis names, in the order of the pose's position (obstacles are 3-D)."""
STILL_FRACTION = 1e-3
"""Reproduction points within this fraction of Omega's diagonal of the final point count as
arrived: the tail is dropped before the DTW (it would only add near-zero costs)."""


@dataclass(frozen=True)
class Reproduction:
    """The model integrated from a demonstration's start.

    Attributes
    ----------
    path : ndarray, shape (n_steps + 1, n_dims)
        RK4 rollout from the demonstration's first position.
    final_distance : float
        Distance of the rollout's last point from the goal.
    mean_deviation, max_deviation : float
        Mean and largest distance from a demonstration sample to the nearest rollout point.
    dtwd : float
        Dynamic time warping distance (summed Euclidean costs, no window) between the rollout
        (up to its arrival, see ``STILL_FRACTION``) and the demonstration.
    """

    path: np.ndarray
    final_distance: float
    mean_deviation: float
    max_deviation: float
    dtwd: float = math.nan


def reproduce(model: Any, demonstrations: Sequence[Demonstration]) -> list[Reproduction]:
    """Roll the model out from every demonstration's start and compare the paths.

    Parameters
    ----------
    model : StableVectorField
        The learned field.
    demonstrations : sequence of Demonstration
        All are integrated together (one batched RK4 rollout at the finest demonstration
        ``dt``) for ``HORIZON_FACTOR`` times the longest duration, at most
        ``MAX_ROLLOUT_STEPS`` steps.

    Returns
    -------
    list of Reproduction
        In the order of ``demonstrations``.
    """
    if not demonstrations:
        return []
    dt = min(demo.dt for demo in demonstrations)
    longest = max(demo.duration for demo in demonstrations)
    n_steps = min(MAX_ROLLOUT_STEPS, max(1, math.ceil(HORIZON_FACTOR * longest / dt)))
    starts = np.stack([demo.positions[0] for demo in demonstrations])
    paths = rollout(model, starts, dt, n_steps)  # (n_steps + 1, n_demos, n_dims)
    reproductions = []
    still = STILL_FRACTION * model.workspace.diagonal
    for index, demo in enumerate(demonstrations):
        path = paths[:, index, :]
        _, nearest = nearest_points(demo.positions, path)
        moving = np.flatnonzero(np.linalg.norm(path - path[-1], axis=1) > still)
        arrived = path[:moving[-1] + 2] if moving.size else path[:1]
        reproductions.append(Reproduction(
            path=path, final_distance=float(np.linalg.norm(path[-1] - model.goal)),
            mean_deviation=float(nearest.mean()), max_deviation=float(nearest.max()),
            dtwd=dtw_distance(arrived, demo.positions)))
    return reproductions


def orientation_profiles(model: Any, demo: Demonstration,
                         item: Reproduction) -> tuple[np.ndarray, np.ndarray]:
    """Demonstrated and reproduced orientations of a pose-space model, ``q_goal exp(r)``.

    Returns
    -------
    demonstrated : ndarray, shape (n_samples, 4)
    reproduced : ndarray, shape (n_arrived, 4)
        The rollout up to its arrival (``STILL_FRACTION``).
    """
    still = STILL_FRACTION * model.workspace.diagonal
    moving = np.flatnonzero(np.linalg.norm(item.path - item.path[-1], axis=1) > still)
    path = item.path[:moving[-1] + 2] if moving.size else item.path[:1]
    goal_q = model.goal_orientation
    return tuple(np.stack([quat.multiply(goal_q, quat.exp_map(r)) for r in part[:, -3:]])
                 for part in (demo.positions, path))  # type: ignore[return-value]


def build_report(config: TrainerConfig, data: TrainingData, model: Any,
                 reproductions: Sequence[Reproduction], paths: OutputPaths,
                 timings: dict[str, float]) -> dict[str, Any]:
    """Assemble the YAML report (plain Python types only).

    Parameters
    ----------
    config : TrainerConfig
        The parameters the model was trained with (stored in full).
    data : TrainingData
        Recordings, demonstrations, goal.
    model : StableVectorField
        The learned model (its ``report`` and ``certificate``).
    reproductions : sequence of Reproduction
        From :func:`reproduce`.
    paths : OutputPaths
        Where the model, the report and the plot are written.
    timings : dict
        Stage timings (s) measured by the pipeline.

    Returns
    -------
    dict
        Sections ``files``, ``data``, ``learning``, ``certificate``, ``reproduction``,
        ``parameters``, ``timings``.
    """
    learned = model.report
    certificate = model.certificate
    demos = data.demonstrations
    report: dict[str, Any] = {
        'report_version': REPORT_VERSION,
        'files': {'model': str(paths.model), 'report': str(paths.report),
                  'plot': None if paths.plot is None else str(paths.plot)},
        'data': {
            'space': data.space, 'frame_id': data.frame_id, 'units': data.units,
            'axes': list(data.axes),
            'recordings': [dataclasses.asdict(recording) for recording in data.recordings],
            'n_demonstrations': len(demos),
            'n_samples': sum(demo.n_samples for demo in demos),
            'duration_s': sum(demo.duration for demo in demos),
            'demonstrations': [{
                'source': demo.source, 'start_time_s': demo.start_time,
                'start_stamp': demo.start_stamp, 'end_stamp': demo.end_stamp,
                'duration_s': demo.duration, 'samples': demo.n_samples, 'dt_s': demo.dt,
                'start': demo.positions[0], 'end_point': end,
                'peak_speed': float(np.linalg.norm(demo.velocities, axis=1).max()),
            } for demo, end in zip(demos, data.goal.end_points, strict=True)],
            # Runs between rests that end away from the goal (moves back to a start).
            'dropped_runs': [{
                'run': dropped.number, 'source': dropped.run.source,
                'start_stamp': dropped.run.start_stamp, 'end_stamp': dropped.run.end_stamp,
                'start_time_s': dropped.run.start_time, 'end_time_s': dropped.run.end_time,
                'start': dropped.run.positions[0], 'end_point': dropped.run.end_point,
                'distance_to_goal': dropped.distance, 'reason': dropped.reason,
            } for dropped in data.goal.dropped],
            'goal': data.goal.goal, 'goal_from': data.goal.chosen_by,
            'goal_spread': data.goal.spread,
            'goal_tolerance': config.goal_tolerance, 'goals_aligned': data.goal.aligned,
            'goal_orientation': data.goal_orientation,
            'notes': list(data.notes),
        },
        'learning': {
            'lyapunov': model.lyapunov.kind,
            'lyapunov_auto': learned.get('auto'),
            'tube_samples': learned.get('n_tube_samples'),
            'P': model.lyapunov_matrix,
            'M_identity': learned.get('M_identity'), 'M_fitted': learned.get('M_fitted'),
            'n_U1': learned.get('n_U1'), 'n_U2': learned.get('n_U2'),
            'iterations': learned.get('iterations'), 'qp_solves': learned.get('qp_solves'),
            'time_s': learned.get('timings', {}).get('total'),
            'E_tr': learned.get('E_tr'), 'training_error': learned.get('training_error'),
            'ridge_training_error': learned.get('ridge_training_error'),
            'S_over_Ns': learned.get('S_over_Ns'), 'convergence': learned.get('convergence'),
            'workspace': model.workspace.to_dict(),
            'workspace_source': None if data.omega is None else data.omega.source,
            'timings_s': learned.get('timings'),
        },
        'certificate': {
            **(certificate.summary() if certificate is not None else {}),
            'certified': bool(model.certified),
            'statement': model.certificate_statement(),
            'dense_check': learned.get('dense_check'),
            'safety_filter': learned.get('safety_filter'),
        },
        'reproduction': [{
            'final_distance': item.final_distance, 'mean_deviation': item.mean_deviation,
            'max_deviation': item.max_deviation, 'dtwd': item.dtwd,
            'dtwd_per_sample': item.dtwd / max(demo.n_samples, 1),
        } for item, demo in zip(reproductions, demos, strict=True)],
        'fidelity': {
            'units': model.units,
            'dtwd_mean': (float(np.mean([item.dtwd for item in reproductions]))
                          if reproductions else None),
            'max_deviation': (float(max(item.max_deviation for item in reproductions))
                              if reproductions else None),
            'note': 'per demonstration: the model integrated from its start vs the '
                    'demonstration; DTW distance summed over the warping path, largest '
                    'distance of a demonstration sample from the reproduction',
        },
        'orientation': {
            'mode': 'learned' if data.space == 'pose' else 'goal_law',
            'per_demonstration': [
                orientation_fidelity(*orientation_profiles(model, demo, item)[::-1])
                for item, demo in zip(reproductions, demos, strict=True)]
            if data.space == 'pose' else None,
            'note': 'learned: the reproduction vs the demonstrated orientation profile, '
                    'geodesic angle in degrees (DTW per point and discrete Frechet)',
        },
        'parameters': dataclasses.asdict(config),
        'timings': dict(timings),
    }
    return to_plain(report)


def write_report_yaml(path: str | pathlib.Path, report: dict[str, Any]) -> None:
    """Write the report as YAML (block style, keys in report order)."""
    text = yaml.safe_dump(to_plain(report), sort_keys=False, default_flow_style=None, width=100,
                          allow_unicode=True)
    pathlib.Path(path).write_text('# stable_vf_ros training report\n' + text, encoding='utf-8')


def plot_report(path: str | pathlib.Path, model: Any, data: TrainingData,
                reproductions: Sequence[Reproduction],
                obstacles: Sequence[Obstacle] = ()) -> None:
    """Write :func:`report_figure` to a PNG (cropped to what is drawn, the legend included)."""
    report_figure(model, data, reproductions, obstacles).savefig(path, format='png',
                                                                 bbox_inches='tight')


def report_figure(model: Any, data: TrainingData, reproductions: Sequence[Reproduction],
                  obstacles: Sequence[Obstacle] = ()) -> Any:
    """Draw demonstrations, field streamlines, reproductions, Omega and the goal.

    One legend for every panel, below them: inside a panel it would cover data (the start
    of a demonstration).

    Parameters
    ----------
    model : StableVectorField
        The learned field.
    data : TrainingData
        Demonstrations (as trained on) and goal.
    reproductions : sequence of Reproduction
        One per demonstration.
    obstacles : sequence of Obstacle
        Drawn as the projections of the inflated obstacles onto each panel's plane (the
        generator's avoidance keeps the motion out of them: check a cell layout before running).

    Returns
    -------
    matplotlib.figure.Figure
        With an Agg canvas.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    n_dims = model.n_dims
    planes = [(0, 1)] if n_dims == 2 else [(0, 1), (0, 2), (1, 2)]
    rows = 2 if data.space == 'pose' else 1
    figure = Figure(figsize=(5.2 * len(planes), 5.0 * rows), dpi=100, layout='constrained')
    FigureCanvasAgg(figure)
    low, high, goal = model.workspace_low, model.workspace_high, model.goal
    for index, (i, j) in enumerate(planes):
        axes = figure.add_subplot(rows, len(planes), index + 1)
        grid_i = np.linspace(low[i], high[i], STREAMLINE_GRID)
        grid_j = np.linspace(low[j], high[j], STREAMLINE_GRID)
        mesh_i, mesh_j = np.meshgrid(grid_i, grid_j)
        points = np.tile(goal, (mesh_i.size, 1))
        points[:, i], points[:, j] = mesh_i.ravel(), mesh_j.ravel()
        velocity = model.velocity(points)
        speed = np.linalg.norm(velocity[:, [i, j]], axis=1).reshape(mesh_i.shape)
        fine_i = np.linspace(low[i], high[i], 4 * STREAMLINE_GRID)
        fine_j = np.linspace(low[j], high[j], 4 * STREAMLINE_GRID)
        level_i, level_j = np.meshgrid(fine_i, fine_j)
        level_points = np.tile(goal, (level_i.size, 1))
        level_points[:, i], level_points[:, j] = level_i.ravel(), level_j.ravel()
        values = model.lyapunov_value(level_points)
        # Levels at quantiles: the sets are spread over the panel for any candidate.
        levels = np.unique(np.quantile(values, np.linspace(0.01, 0.95, LEVEL_SETS) ** 2))
        if levels.size > 1:
            axes.contour(level_i, level_j, values.reshape(level_i.shape), levels=levels,
                         colors='tab:purple', alpha=0.35, linewidths=0.6, zorder=0)
            axes.plot([], [], color='tab:purple', alpha=0.35, linewidth=0.6,
                      label=f'level sets of L ({model.lyapunov.kind})' if index == 0 else None)
        axes.streamplot(grid_i, grid_j, velocity[:, i].reshape(mesh_i.shape),
                        velocity[:, j].reshape(mesh_i.shape), color=speed, cmap='Blues',
                        # Start the colour scale below zero so slow flow stays visible.
                        norm=Normalize(vmin=-0.5 * speed.max(), vmax=speed.max()),
                        density=STREAMLINE_DENSITY, linewidth=0.7, arrowsize=0.8)
        axes.add_patch(Rectangle((low[i], low[j]), high[i] - low[i], high[j] - low[j],
                                 fill=False, edgecolor='0.3', linestyle='--', linewidth=1.0,
                                 label='workspace Ω'))
        for number, demo in enumerate(data.demonstrations):
            axes.plot(demo.positions[:, i], demo.positions[:, j], color='black', linewidth=2.0,
                      label='demonstrations' if number == 0 else None)
        for number, item in enumerate(reproductions):
            axes.plot(item.path[:, i], item.path[:, j], color='tab:red', linestyle='--',
                      linewidth=1.5, label='reproductions' if number == 0 else None)
            axes.plot(item.path[0, i], item.path[0, j], 'o', color='tab:red', markersize=4)
        for key, colour, label in (('U1_points', 'tab:green', 'U₁ (L̇ < 0 constraints)'),
                                   ('U2_points', 'tab:red', 'U₂ (border constraints)')):
            constraint_points = np.asarray(model.report.get(key) or [], dtype=float)
            if constraint_points.size:
                axes.plot(constraint_points[:, i], constraint_points[:, j], '+', color=colour,
                          markersize=7, markeredgewidth=1.5, label=label if index == 0 else None)
        _draw_obstacles(axes, model, obstacles, (i, j), first=index == 0)
        axes.plot(goal[i], goal[j], '*', color='tab:orange', markersize=14,
                  markeredgecolor='black', label='goal x*')
        # A little room around Omega so its dashed outline stays visible.
        pad_i, pad_j = 0.03 * (high[i] - low[i]), 0.03 * (high[j] - low[j])
        axes.set_xlim(low[i] - pad_i, high[i] + pad_i)
        axes.set_ylim(low[j] - pad_j, high[j] + pad_j)
        axes.set_aspect('equal', adjustable='box')
        axes.set_xlabel(f'{model.axes[i]} [{model.units}]')
        axes.set_ylabel(f'{model.axes[j]} [{model.units}]')
        if n_dims == 3:
            held = ({0, 1, 2} - {i, j}).pop()
            axes.set_title(f'{model.axes[i]}{model.axes[j]} (field at '
                           f'{model.axes[held]} = {goal[held]:.3g} {model.units})')
        elif n_dims > 3:
            axes.set_title(f'{model.axes[i]} / {model.axes[j]} (others at the goal)')
    if rows == 2:
        _plot_rotation_rows(figure, len(planes), model, data, reproductions)
    verdict = 'certified' if model.certified else 'NOT certified'
    where = 'joint space' if data.space == 'joint' else (model.frame_id or '?')
    figure.suptitle(f'stable_vf_ros: {len(data.demonstrations)} demonstration(s) in '
                    f'{where}, {verdict}')
    entries: dict[str, Any] = {}  # label -> handle, the first panel's of each label
    for panel in figure.axes:
        for handle, label in zip(*panel.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    figure.legend(list(entries.values()), list(entries), loc='outside lower center',
                  ncols=min(len(entries), 4), fontsize='small')
    return figure


def _draw_obstacles(axes: Any, model: Any, obstacles: Sequence[Obstacle],
                    plane: tuple[int, int], *, first: bool) -> None:
    """Fill each inflated obstacle's projection onto the panel's plane (task-space axes)."""
    from matplotlib.patches import Polygon

    names = tuple(model.axes)
    if not obstacles or not all(names[k] in POSE_AXES for k in plane):
        return
    pose_plane = (POSE_AXES.index(names[plane[0]]), POSE_AXES.index(names[plane[1]]))
    for number, obstacle in enumerate(obstacles):
        polygon = outline(obstacle, pose_plane)
        axes.add_patch(Polygon(polygon, closed=True, facecolor='0.45', alpha=0.45,
                               edgecolor='black', linewidth=0.8, zorder=3,
                               label='obstacles (inflated)' if first and number == 0 else None))
        centre = polygon.mean(axis=0)
        axes.annotate(obstacle.name, centre, fontsize='x-small', ha='center', va='center',
                      zorder=4)


def _plot_rotation_rows(figure: Any, columns: int, model: Any, data: TrainingData,
                        reproductions: Sequence[Reproduction]) -> None:
    """Second row of a pose-space report: rx, ry, rz (degrees) against time."""
    low, high = model.workspace_low, model.workspace_high
    dt = min(demo.dt for demo in data.demonstrations) if data.demonstrations else 1.0
    for component in range(3):
        axis = model.n_dims - 3 + component
        axes = figure.add_subplot(2, columns, columns + 1 + component)
        for number, demo in enumerate(data.demonstrations):
            axes.plot(demo.dt * np.arange(demo.n_samples), np.degrees(demo.positions[:, axis]),
                      color='black', linewidth=2.0, label='demonstrations' if number == 0 else None)
        for number, item in enumerate(reproductions):
            axes.plot(dt * np.arange(item.path.shape[0]), np.degrees(item.path[:, axis]),
                      color='tab:red', linestyle='--', linewidth=1.5,
                      label='reproductions' if number == 0 else None)
        for bound in (low[axis], high[axis]):
            axes.axhline(np.degrees(bound), color='0.3', linestyle='--', linewidth=1.0)
        axes.set_xlabel('time [s]')
        axes.set_ylabel(f'{model.axes[axis]} [deg]')
        axes.set_title(f'{model.axes[axis]}: rotation vector relative to the goal orientation')
