"""Benchmark of the obstacle avoidance (issue 21): safety, convergence, overhead, per-tick cost.

Models: 2-D LASA shapes (raw mm, ``--shapes``) and the bundled example's 3-D model (three LASA
Sshape demonstrations placed on a table in metres, as ``make_example_bag`` records them). Each is
fitted with the run-time filter proof (``proof='filter'``, certified in any dimension).

Obstacle sets (seeded, ``--seed``): 1-10 obstacles, each a sphere, box or cylinder (random
orientation; about z in 2-D), half-extents 2-5 % of Omega's size, margin 1 % of it, centred on a
random point of a random demonstration (15-85 % of its length) plus noise of 30 % of its size.
20 % of the accepted sets move (the kind of each generated set is drawn so that exactly 20 %
of the accepted ones are moving): each obstacle oscillates along a random direction with
amplitude 5-15 % of Omega's size and a peak speed 30-90 % of ``SPEED_FRACTION`` x the speed
limit; the runs see it through updates at 30 Hz (velocity from the stamps). Rejection rules, in
this order,
checked on 24 instants of the motion:

* ``holds_goal``: x* within 10 % of an obstacle's influence distance of its inflated surface;
* ``touching``: two inflated obstacles closer than the sum of their margins (the avoidance's
  own test, ``ObstacleAvoidance`` warns of them);
* ``face_clearance``: an inflated obstacle reaches a face of Omega (static), or comes closer
  than ``FACE_CLEARANCE`` x its influence distance (moving: the guarantee's assumption).

Starts: uniform in Omega, resampled when inside an inflated obstacle at t = 0 or within the
goal tolerance (``holds_start``, counted). Each start runs the generator (GeneratorLogic, twist
output, fake clock, ``dt``) with the avoidance and without it (the learned field alone: its
hits, and the path for the overhead); the stop-at-contact baseline is that run stopped at its
first contact. Horizon: 3x the demonstrated duration. Outcomes of the starts that do not reach
the goal: ``saddle`` (stalled on an obstacle's surface), ``blocked`` (a ``goal_blocked`` or
``inside_obstacle`` stop), ``other``.

Run: ``python test/benchmarks/benchmark_obstacles.py`` (50 sets x 100 starts per model) or
``--quick`` for the smoke test.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

FOLDER = pathlib.Path(__file__).resolve().parent
if str(FOLDER.parent) not in sys.path:
    sys.path.insert(0, str(FOLDER.parent))

import stable_vf_ros  # noqa: E402
from stable_vf_ros.recordings.example_bag import (  # noqa: E402
    ExampleSpec,
    lasa_demonstrations,
    place_on_table,
)
from stable_vf_ros.runtime.config import GeneratorConfig  # noqa: E402
from stable_vf_ros.runtime.obstacles import (  # noqa: E402
    FACE_CLEARANCE,
    SPEED_FRACTION,
    Obstacle,
    ObstacleAvoidance,
)
from stable_vf_ros.runtime.replay import ClosedLoopRun, closed_loop_rollout  # noqa: E402
from stable_vf_ros.runtime.supervisor import GeneratorLogic  # noqa: E402

SHAPES_2D = ('Sshape', 'Angle', 'GShape', 'Worm')
MOVING_FRACTION = 0.2
CHECK_INSTANTS = 24
SPEED_LIMIT_FACTOR = 1.5  # the benchmark's max_linear_speed, x the demonstrated speed
UPDATE_PERIOD = 1.0 / 30.0  # s, a camera-rate perception node


@dataclass
class Case:
    """One model with its demonstrations."""

    name: str
    model: Any
    paths: list[np.ndarray]  # demonstrated positions, each (n, d)
    duration: float  # longest demonstration, s
    config: GeneratorConfig
    size: float  # largest edge of Omega


@dataclass
class ObstacleSet:
    """A generated set: static obstacles or a motion (obstacles at time t)."""

    index: int
    obstacles: list[Obstacle]
    amplitudes: list[np.ndarray] = field(default_factory=list)  # (3,) per obstacle
    omegas: list[float] = field(default_factory=list)
    rejected: str = ''

    @property
    def moving(self) -> bool:
        return bool(self.amplitudes)

    def at(self, t: float) -> list[Obstacle]:
        if not self.moving:
            return self.obstacles
        return [replace(o, center=tuple(np.asarray(o.center) + a * math.sin(w * t)))
                for o, a, w in zip(self.obstacles, self.amplitudes, self.omegas, strict=True)]

    def source(self) -> list[Obstacle] | Callable[[float], list[Obstacle]]:
        return self.at if self.moving else self.obstacles


def make_case(name: str) -> Case:
    """Fit the model of a case: a LASA shape (2-D, mm) or ``example3d`` (3-D, m)."""
    shape = 'Sshape' if name == 'example3d' else name
    demos = lasa_demonstrations(shape, 3 if name == 'example3d' else 4)
    if name == 'example3d':
        paths = place_on_table([p for _, p in demos], ExampleSpec())
        goal = np.asarray(ExampleSpec().goal, dtype=float)
    else:
        paths = [p for _, p in demos]
        goal = np.zeros(2)
    x = np.vstack([p[::2] for p in paths])
    v = np.vstack([np.gradient(p, t, axis=0)[::2] for (t, _), p in zip(demos, paths, strict=True)])
    axes = ('x', 'y', 'z') if name == 'example3d' else ('x', 'y')
    model = stable_vf_ros.fit(x, v, goal, seed=0, certify=True, proof='filter',
                              lyapunov='quadratic', evaluation_starts=0, axes=axes,
                              frame_id='base_link')
    size = float(np.max(model.workspace_high - model.workspace_low))
    config = GeneratorConfig(max_linear_speed=SPEED_LIMIT_FACTOR * model.demonstrated_speed,
                             goal_tolerance=0.01 * size, pose_timeout=10.0, rate_hz=100.0,
                             frame_id='base_link')
    duration = max(float(t[-1]) for t, _ in demos)
    return Case(name, model, paths, duration, config, size)


def random_orientation(rng: np.random.Generator, planar: bool) -> tuple[float, ...]:
    if planar:
        half = rng.uniform(-math.pi, math.pi) / 2.0
        return (0.0, 0.0, math.sin(half), math.cos(half))
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(float(value) for value in q)


def generate_set(case: Case, index: int, rng: np.random.Generator,
                 moving: bool) -> ObstacleSet:
    d = case.model.goal.size
    planar = d == 2
    count = int(rng.integers(1, 11))
    limit = case.config.max_linear_speed
    obstacles, amplitudes, omegas = [], [], []
    for k in range(count):
        path = case.paths[int(rng.integers(len(case.paths)))]
        point = path[int(rng.uniform(0.15, 0.85) * len(path))]
        half = rng.uniform(0.02, 0.05, size=3) * case.size
        shape = ('sphere', 'box', 'cylinder')[int(rng.integers(3))]
        if shape == 'sphere':
            half[:] = half[0]
        elif shape == 'cylinder':
            half[1] = half[0]
        center = np.zeros(3)
        center[:d] = point + rng.normal(scale=0.3 * half[0], size=d)
        obstacles.append(Obstacle(
            name=f'set{index}/{k}', shape=shape, center=tuple(center), half_extents=tuple(half),
            orientation=random_orientation(rng, planar), margin=0.01 * case.size))
        if moving:
            direction = np.zeros(3)
            direction[:d] = rng.normal(size=d)
            direction /= np.linalg.norm(direction)
            amplitude = rng.uniform(0.05, 0.15) * case.size
            peak = rng.uniform(0.3, 0.9) * SPEED_FRACTION * limit
            amplitudes.append(direction * amplitude)
            omegas.append(peak / amplitude)
    result = ObstacleSet(index, obstacles, amplitudes, omegas)
    result.rejected = rejection(case, result)
    return result


def rejection(case: Case, obstacle_set: ObstacleSet) -> str:
    """The first rejection rule the set breaks ('' when accepted)."""
    model = case.model
    n = model.goal.size
    low, high = model.workspace_low, model.workspace_high
    period = max((2 * math.pi / w for w in obstacle_set.omegas), default=0.0)
    instants = np.linspace(0.0, period, CHECK_INSTANTS) if obstacle_set.moving else [0.0]
    for t in instants:
        avoidance = ObstacleAvoidance(model, clock=lambda: 0.0)
        avoidance.set_obstacles(obstacle_set.at(float(t)), stamp=0.0)
        distances = avoidance.distances(model.goal[:n].tolist())
        if any(d <= 0.1 * entry.influence
               for d, entry in zip(distances, avoidance._compiled, strict=True)):
            return 'holds_goal'
        if any('touch' in line for line in avoidance.warnings):
            return 'touching'
        for entry in avoidance._compiled:
            clearance = face_clearance(entry, avoidance.position_axes, low, high)
            needed = FACE_CLEARANCE * entry.influence if obstacle_set.moving else 0.0
            if clearance <= needed:
                return 'face_clearance'
    return ''


def face_clearance(entry: Any, axes: Sequence[int], low: np.ndarray, high: np.ndarray) -> float:
    """Smallest distance of an inflated obstacle to a face of Omega (support function)."""
    rotation = np.asarray(entry.rotation).reshape(3, 3)
    extents = np.asarray(entry.extents)
    best = math.inf
    for k, axis in enumerate(axes):
        row = rotation[axis]
        if entry.code == 0:
            reach = extents[0]
        elif entry.code == 1:
            reach = float(np.abs(row) @ extents)
        else:
            reach = extents[0] * math.sqrt(max(0.0, 1.0 - row[2] ** 2)) + extents[2] * abs(row[2])
        reach += entry.margin
        c = entry.center[axis]
        best = min(best, c - reach - low[k], high[k] - c - reach)
    return best


def min_distance(model: Any, path: np.ndarray, times: np.ndarray,
                 obstacle_set: ObstacleSet) -> np.ndarray:
    """Distance to the nearest inflated surface at every step (the obstacles at that time)."""
    probe = ObstacleAvoidance(model, clock=lambda: 0.0)
    probe.set_obstacles(obstacle_set.at(0.0), stamp=0.0)
    entries = probe._compiled
    result = np.empty(len(path))
    for k, (point, t) in enumerate(zip(path, times, strict=True)):
        if obstacle_set.moving:  # the true positions at t (not the runs' extrapolation)
            for entry, now in zip(entries, obstacle_set.at(float(t)), strict=True):
                entry.center = list(now.center)
            probe._version += 1
        result[k] = min(probe.distances(point.tolist()))
    return result


def path_length(path: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def sample_starts(case: Case, obstacle_set: ObstacleSet, count: int,
                  rng: np.random.Generator) -> tuple[list[np.ndarray], int]:
    model = case.model
    low, high = model.workspace_low, model.workspace_high
    probe = ObstacleAvoidance(model, clock=lambda: 0.0)
    probe.set_obstacles(obstacle_set.at(0.0), stamp=0.0)
    starts, resampled = [], 0
    while len(starts) < count:
        x = rng.uniform(low, high)
        near_goal = np.linalg.norm(x - model.goal) <= 2 * case.config.goal_tolerance
        if near_goal or min(probe.distances(x.tolist())) <= 0.0:
            resampled += 1
            continue
        starts.append(x)
    return starts, resampled


def classify(run: ClosedLoopRun, distances: np.ndarray, case: Case) -> str:
    if run.outcome == 'reached':
        return 'reached'
    if run.outcome in ('goal_blocked', 'inside_obstacle'):
        return 'blocked'
    if run.outcome == 'timeout' and len(run.positions) > 10:
        tail = run.positions[-10:]
        moved = np.linalg.norm(tail[-1] - tail[0])
        if distances[-1] < 0.1 * case.size and moved < 1e-3 * case.size:
            return 'saddle'
    return 'other'


def run_case(case: Case, options: argparse.Namespace, rng: np.random.Generator,
             report: Callable[[str], None]) -> dict[str, Any]:
    model = case.model
    low, high = model.workspace_low, model.workspace_high
    tol = 1e-9 * case.size
    horizon = 3.0 * case.duration
    counts: dict[str, Any] = {
        'sets_generated': 0, 'sets_rejected': {}, 'sets_accepted': 0, 'moving_sets': 0,
        'starts': 0, 'resampled_starts': 0, 'avoid': {}, 'none': {}, 'contact': {},
        'avoid_entered': 0, 'avoid_left_omega': 0, 'none_hits': 0, 'none_left_omega': 0,
        'violations': 0, 'violation_runs': 0, 'overhead': [], 'overhead_hit': [],
        'min_clearance': math.inf}
    index = 0
    moving_target = round(MOVING_FRACTION * options.sets)
    while counts['sets_accepted'] < options.sets:
        # Exactly MOVING_FRACTION of the accepted sets move, in a random order.
        need_moving = moving_target - counts['moving_sets']
        need_static = options.sets - moving_target - (counts['sets_accepted']
                                                       - counts['moving_sets'])
        moving = rng.random() < need_moving / max(need_moving + need_static, 1)
        obstacle_set = generate_set(case, index, rng, moving)
        index += 1
        counts['sets_generated'] += 1
        kinds = ('moving' if obstacle_set.moving else 'static')
        if obstacle_set.rejected:
            counts['sets_rejected'][obstacle_set.rejected] = (
                counts['sets_rejected'].get(obstacle_set.rejected, 0) + 1)
            report(f'  {case.name} set {obstacle_set.index}: {len(obstacle_set.obstacles)} '
                   f'{kinds} obstacles: rejected ({obstacle_set.rejected})')
            continue
        counts['sets_accepted'] += 1
        counts['moving_sets'] += obstacle_set.moving
        starts, resampled = sample_starts(case, obstacle_set, options.starts, rng)
        counts['resampled_starts'] += resampled
        set_outcomes: dict[str, int] = {}
        for start in starts:
            counts['starts'] += 1
            avoided = closed_loop_rollout(model, case.config, start, dt=options.dt,
                                          duration=horizon, obstacles=obstacle_set.source(),
                                          update_period=UPDATE_PERIOD)
            free = closed_loop_rollout(model, case.config, start, dt=options.dt,
                                       duration=horizon, avoid=False)
            d_avoid = min_distance(model, avoided.positions, avoided.times, obstacle_set)
            d_free = min_distance(model, free.positions, free.times, obstacle_set)
            entered = bool(np.any(d_avoid < 0.0))
            counts['min_clearance'] = min(counts['min_clearance'],
                                          float(d_avoid.min() / case.size))
            counts['avoid_entered'] += entered
            counts['avoid_left_omega'] += bool(np.any(avoided.positions < low - tol)
                                               or np.any(avoided.positions > high + tol))
            counts['violations'] += avoided.violations
            counts['violation_runs'] += avoided.violations > 0
            hit = bool(np.any(d_free < 0.0))
            counts['none_hits'] += hit
            counts['none_left_omega'] += bool(np.any(free.positions < low - tol)
                                              or np.any(free.positions > high + tol))
            outcome = classify(avoided, d_avoid, case)
            counts['avoid'][outcome] = counts['avoid'].get(outcome, 0) + 1
            set_outcomes[outcome] = set_outcomes.get(outcome, 0) + 1
            free_outcome = 'reached' if free.outcome == 'reached' else 'other'
            counts['none'][free_outcome] = counts['none'].get(free_outcome, 0) + 1
            contact = 'stopped_at_contact' if hit else free_outcome
            counts['contact'][contact] = counts['contact'].get(contact, 0) + 1
            if outcome == 'reached' and free.outcome == 'reached':
                overhead = (path_length(avoided.positions)
                            / max(path_length(free.positions), 1e-12) - 1.0)
                counts['overhead'].append(overhead)
                if hit:
                    counts['overhead_hit'].append(overhead)
        report(f'  {case.name} set {obstacle_set.index}: {len(obstacle_set.obstacles)} {kinds} '
               f'obstacles: accepted; {dict(sorted(set_outcomes.items()))}')
    return counts


def tick_cost(case: Case, counts: Sequence[int], repeats: int) -> dict[int, float]:
    """Mean generator tick (new pose each tick: the command is computed), us, per count.

    The obstacles sit around the state (all within their influence: the expensive case).
    """
    model = case.model
    d = model.goal.size
    x = np.asarray(case.paths[0][len(case.paths[0]) // 3], dtype=float)
    result = {}

    def clock() -> float:
        return 0.0

    for count in counts:
        obstacles = []
        for k in range(count):
            angle = 2 * math.pi * k / max(count, 1)
            center = np.zeros(3)
            center[:d] = x
            center[0] += 0.08 * case.size * math.cos(angle)
            center[1] += 0.08 * case.size * math.sin(angle)
            obstacles.append(Obstacle(f'o{k}', ('sphere', 'box', 'cylinder')[k % 3],
                                      tuple(center), (0.03 * case.size,) * 3))
        avoidance = ObstacleAvoidance(model, clock=clock, influence=3.0)
        avoidance.set_obstacles(obstacles)
        logic = GeneratorLogic(model, case.config, clock=clock,
                               modifiers=[avoidance] if count else [])
        pose = np.zeros(3)
        pose[:d] = x
        identity = (0.0, 0.0, 0.0, 1.0)
        frame = logic.frame_id
        best = math.inf
        for _ in range(5):
            tick = time.perf_counter()
            for k in range(repeats):
                pose[0] = x[0] + 1e-9 * (k & 1)
                logic.on_pose(frame, pose, identity)
                logic.tick()
            best = min(best, (time.perf_counter() - tick) / repeats * 1e6)
        result[count] = best
    return result


def table(case: Case, counts: dict[str, Any]) -> list[str]:
    starts = max(counts['starts'], 1)
    overhead = np.asarray(counts['overhead'])
    median = float(np.median(overhead)) if overhead.size else math.nan
    p95 = float(np.quantile(overhead, 0.95)) if overhead.size else math.nan
    hit = np.asarray(counts['overhead_hit'])
    hit_median = float(np.median(hit)) if hit.size else math.nan
    hit_p95 = float(np.quantile(hit, 0.95)) if hit.size else math.nan
    avoid = counts['avoid']
    rest = {key: value for key, value in avoid.items() if key != 'reached'}
    rejected = ', '.join(f'{k} {v}' for k, v in sorted(counts['sets_rejected'].items())) or 'none'
    return [
        f'{case.name}: {counts["sets_generated"]} sets generated, {counts["sets_accepted"]} '
        f'accepted ({counts["moving_sets"]} moving), rejected: {rejected}; {counts["starts"]} '
        f'starts ({counts["resampled_starts"]} resampled: holds_start)',
        '  | field | entered an inflated obstacle | left Omega | reached in 3x T | rest |',
        '  |---|---|---|---|---|',
        f'  | with avoidance | {counts["avoid_entered"]} | {counts["avoid_left_omega"]} | '
        f'{avoid.get("reached", 0)} ({avoid.get("reached", 0) / starts:.2%}) | '
        f'{rest or "-"} |',
        f'  | learned field, no avoidance | {counts["none_hits"]} | {counts["none_left_omega"]} '
        f'| {counts["none"].get("reached", 0)} (through the obstacles it hit) | - |',
        f'  | stop at contact | 0 | {counts["none_left_omega"]} | '
        f'{counts["contact"].get("reached", 0)} '
        f'({counts["contact"].get("reached", 0) / starts:.2%}) | stopped at contact '
        f'{counts["contact"].get("stopped_at_contact", 0)} |',
        f'  path-length overhead vs the same start without obstacles: median {median:.2%}, '
        f'p95 {p95:.2%} ({overhead.size} starts reaching in both); of the starts the learned '
        f'field alone would have hit: median {hit_median:.2%}, p95 {hit_p95:.2%} ({hit.size})',
        f'  assumption violations (face row infeasible with a moving obstacle): '
        f'{counts["violations"]} ticks in {counts["violation_runs"]} runs; smallest clearance '
        f'{counts["min_clearance"]:.3g} x size of Omega',
    ]


def picture(path: str, case: Case) -> None:
    """Draw a static and a moving box on the demonstrated path, with and without avoidance."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    from stable_vf_ros.core.obstacles import outline

    model = case.model
    demo = case.paths[0]
    center = np.zeros(3)
    center[:2] = demo[len(demo) // 2]
    half = 0.06 * case.size
    box = Obstacle('box', 'box', tuple(center), (half, 0.7 * half, half),
                   orientation=(0.0, 0.0, math.sin(0.3), math.cos(0.3)), margin=0.01 * case.size)
    tangent = demo[len(demo) // 2 + 5] - demo[len(demo) // 2 - 5]
    across = np.array([-tangent[1], tangent[0], 0.0]) / np.linalg.norm(tangent)
    peak = 0.8 * SPEED_FRACTION * case.config.max_linear_speed
    amplitude = 0.2 * case.size
    moving = ObstacleSet(0, [box], [across * amplitude], [peak / amplitude])
    figure = Figure(figsize=(11, 5.2), dpi=100, layout='constrained')
    FigureCanvasAgg(figure)
    starts = [demo[0], case.paths[1][0], case.paths[2][0]]
    horizon = 3.0 * case.duration
    for index, (title, source) in enumerate((('static box', [box]),
                                             ('box moving across the path', moving.at))):
        axes = figure.add_subplot(1, 2, index + 1)
        for p in case.paths:
            axes.plot(p[:, 0], p[:, 1], color='0.6', linewidth=1.0)
        for number, start in enumerate(starts):
            free = closed_loop_rollout(model, case.config, start, dt=0.01, duration=horizon,
                                       avoid=False)
            run = closed_loop_rollout(model, case.config, start, dt=0.01, duration=horizon,
                                      obstacles=source, update_period=UPDATE_PERIOD)
            axes.plot(free.positions[:, 0], free.positions[:, 1], '--', color='tab:red',
                      linewidth=1.0, label='learned field alone' if number == 0 else None)
            axes.plot(run.positions[:, 0], run.positions[:, 1], color='tab:blue',
                      linewidth=1.8, label=f'with avoidance ({run.outcome})' if number == 0
                      else None)
        instants = [0.0] if index == 0 else np.linspace(0.0, 0.6 * case.duration, 5)
        runs = {} if index == 0 else {'run': closed_loop_rollout(
            model, case.config, starts[1], dt=0.01, duration=horizon, obstacles=source,
            update_period=UPDATE_PERIOD)}
        for k, t in enumerate(instants):
            if runs:  # where the robot of the second start is at these instants
                step = min(round(t / 0.01), len(runs['run'].positions) - 1)
                axes.plot(*runs['run'].positions[step], 'o', color='tab:blue',
                          alpha=0.25 + 0.15 * k, markersize=7,
                          label='robot at the box instants' if k == 0 else None)
            shown = [box] if index == 0 else moving.at(float(t))
            axes.add_patch(Polygon(outline(shown[0], (0, 1)), closed=True, facecolor='0.3',
                                   alpha=0.5 if index == 0 else 0.15 + 0.15 * k,
                                   edgecolor='black', label='inflated box' if k == 0 else None))
        axes.plot(*model.goal[:2], '*', color='tab:orange', markersize=14, markeredgecolor='k')
        axes.set_aspect('equal', adjustable='box')
        axes.set_title(f'{case.name}: {title}')
        axes.legend(loc='best', fontsize='small')
    figure.savefig(path, format='png')


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--sets', type=int, default=50, help='accepted sets per model')
    parser.add_argument('--starts', type=int, default=100, help='random starts per set')
    parser.add_argument('--shapes', nargs='*', default=list(SHAPES_2D),
                        help='LASA shapes of the 2-D models (sets spread over them)')
    parser.add_argument('--no-3d', action='store_true', help='skip the 3-D example model')
    parser.add_argument('--dt', type=float, default=0.01, help='simulation step, s')
    parser.add_argument('--seed', type=int, default=21)
    parser.add_argument('--tick-repeats', type=int, default=2000)
    parser.add_argument('--picture', help='draw the static and moving box example to this PNG '
                        'and exit')
    parser.add_argument('--quick', action='store_true',
                        help='smoke test: 2 sets x 3 starts, one shape, 3-D included')
    options = parser.parse_args(argv)
    if options.quick:
        options.sets, options.starts, options.shapes = 2, 3, ['Sshape']
        options.tick_repeats = 200
    if options.picture:
        picture(options.picture, make_case(options.shapes[0] if options.shapes else 'Sshape'))
        return 0
    rng = np.random.default_rng(options.seed)
    lines: list[str] = []

    def report(line: str) -> None:
        print(line, flush=True)  # every generated set, rejected ones with the rule
        lines.append(line)

    names = list(options.shapes) + ([] if options.no_3d else ['example3d'])
    exit_code = 0
    shape_sets = {name: options.sets for name in names}
    if options.shapes and not options.quick:  # the 2-D sets spread over the shapes
        share, extra = divmod(options.sets, len(options.shapes))
        shape_sets.update({name: max(1, share + (k < extra))
                           for k, name in enumerate(options.shapes)})
    print(f'benchmark_obstacles: seed {options.seed}, dt {options.dt} s, SPEED_FRACTION '
          f'{SPEED_FRACTION}, FACE_CLEARANCE {FACE_CLEARANCE}, speed limit '
          f'{SPEED_LIMIT_FACTOR} x demonstrated speed', flush=True)
    cases = {}
    for name in names:
        case = cases[name] = make_case(name)
        case_options = argparse.Namespace(**{**vars(options), 'sets': shape_sets[name]})
        tick = time.perf_counter()
        counts = run_case(case, case_options, rng, report)
        for line in table(case, counts):
            print(line, flush=True)
        print(f'  ({time.perf_counter() - tick:.1f} s)', flush=True)
        if counts['avoid_entered'] or counts['avoid_left_omega']:
            exit_code = 1
    case = cases[names[-1]]
    costs = tick_cost(case, (0, 1, 10), options.tick_repeats)
    print(f'per-tick cost ({case.name}, generator tick with a new pose, obstacles all within '
          f'their influence): 0: {costs[0]:.1f} us, 1: {costs[1]:.1f} us, 10: {costs[10]:.1f} us '
          f'-> {(costs[1] - costs[0]):.1f} us for one, {(costs[10] - costs[0]) / 10:.1f} us '
          'per obstacle with ten (target <= 20 us)')
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
