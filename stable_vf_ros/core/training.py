"""``fit``: ELM + fitted quadratic Lyapunov candidate + constrained read-out, sampled by Alg. 1.

Alg. 1 as implemented: after a first solve with the equality v(x*) = 0 and the Jacobian rows at
x*, each iteration draws N_C fresh uniform samples in Omega (minus the excluded ball around x*)
and N_C d / 2 on its border (N_C / 4 per face in any d, as on the paper's square), plus N_C / 4
points on the (d-2)-dimensional edges (d >= 3) with both faces' normals. A sample satisfies a
condition when it holds with half of its margin (constraints are imposed with the full margin,
so accepted samples keep some slack); the corners of Omega are part of every border draw. If
fewer than the fraction p satisfy a condition, up to ``violators_per_iteration`` of the most
violating, mutually well-separated samples of that condition are moved uphill in their
violation to the worst point of their pocket (a few projected-gradient steps) and added, the
failing directions of the Jacobian condition all at once, and the QP is re-solved. When a draw
has fewer violators than ``violators_per_iteration``, a draw of ``EXTRA_DRAW_FACTOR`` N_C looks
for more before the re-solve (evaluating the field is far cheaper than a QP solve).

Why this matters in d >= 4 (measured on stacked LASA shapes): the border failures left are
tiny pockets along the edges where two faces meet (n.v ~ 1e-4 of the speed scale in a band
~1e-3 of the side wide), which a uniform draw on the faces almost never hits, and a random
violator inside a pocket fixes only its neighbourhood, so the same pocket is hit again and
again; with 2d faces and 2d(d-1) edges the number of such pockets grows with d.
After ``clean_draws`` consecutive draws in which all conditions (and the Jacobian condition at
x*) hold, one final draw of ``final_check_points`` must hold too (cheap next to a QP solve, and
it catches violating regions of ~1e-4 of Omega that two draws of 1000 miss); otherwise its
violators are added and sampling continues. After ``max_iterations`` re-solves TrainingError
names the failing condition and its count.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import numbers
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from threadpoolctl import threadpool_limits

from stable_vf_ros.core.certificate.result import PROOFS, Certificate
from stable_vf_ros.core.constraints import (
    ConstraintBuilder,
    ConstraintSet,
    initial_jacobian_directions,
)
from stable_vf_ros.core.elm import ExtremeLearningMachine, ridge_readout
from stable_vf_ros.core.evaluation import convergence_from_random_starts, training_error
from stable_vf_ros.core.lyapunov import (
    CertifiableCandidate,
    fit_neural_lyapunov,
    fit_quadratic_lyapunov,
    fit_wsaqf_lyapunov,
)
from stable_vf_ros.core.model import StableVectorField, validated_metadata
from stable_vf_ros.core.readout import SOLVERS, ConstrainedReadout, ReadoutError
from stable_vf_ros.core.safety import (
    RADIAL_KINDS,
    SafetyFilter,
    design_filter,
    filter_statement,
)
from stable_vf_ros.core.tube import tube_samples
from stable_vf_ros.core.workspace import Workspace

MIN_SAMPLES = 10
"""Fewest training samples accepted."""
LYAPUNOV_CHOICES = ('quadratic', 'neural', 'wsaqf', 'auto')
"""Values of the ``lyapunov`` option."""
MAX_TUBE_SAMPLES = 100_000
"""Most tube samples a fit accepts (their nearest-point search is chunked, their hidden layer
is not)."""
AUTO_TUBE = {'tube_samples': 1000}
"""Tube samples of every stage of ``auto`` (:mod:`~stable_vf_ros.core.tube`; not of its
quadratic fallback) unless the caller sets ``tube_samples``: on 26 LASA shapes (seed 0) the
held-out DTWD fell from 1008 to 869 mm, Snake from 3371 to 1980."""
AUTO_STAGES: tuple[tuple[str, dict[str, Any]], ...] = (
    ('neural', {'lyapunov': 'neural', 'lyapunov_neurons': 80, 'lyapunov_gain': 6.0,
                'lyapunov_positivity': 0.2, 'lyapunov_tube': 0.1}),
    ('neural_reference', {'lyapunov': 'neural', 'lyapunov_neurons': 100, 'lyapunov_gain': 10.0,
                          'lyapunov_positivity': 0.1, 'lyapunov_reference_cost': 3.0,
                          'lyapunov_refinements': 0}),
    ('neural_reference_wide', {'lyapunov': 'neural', 'lyapunov_neurons': 120,
                               'lyapunov_gain': 8.0, 'lyapunov_positivity': 0.1,
                               'lyapunov_reference_cost': 3.0, 'lyapunov_refinements': 0}),
    ('wsaqf', {'lyapunov': 'wsaqf'}),
)
"""Stages of ``lyapunov='auto'`` (name, option overrides). The first ``AUTO_POOL`` are all
tried and the certified one that reproduces the training data best wins. Only if none is
certified do the later ones run, in order, the first certified winning; else the quadratic
candidate with the caller's options.

* ``neural_reference_wide``: a cost-to-go candidate with another random layer. On 26 LASA
  shapes x 10 seeds, 4 models had no certified pool stage; it certified all four
  (DoubleBendedLine seed 3: 1856 mm, against 5750 with the quadratic fallback). As the
  second pool stage instead it won as often as it lost (26 x 5: 959 against 979 mm;
  DoubleBendedLine seed 1 from 1043 to 5590), and a pool of three costs half as much again.
* ``wsaqf``: convex level sets, but more shapes than L_P; its fit takes ~0.1 s.

(Two tube stages with more neurons, or with value bounds and border alignment, were dropped
earlier: with the reference stage in the pool neither was chosen on 26 shapes x 3 seeds, and
they cost up to 6 s each when they stall.)"""
AUTO_POOL = 2
"""Stages of ``AUTO_STAGES`` always tried and compared by :func:`reproduction_score`."""
AUTO_THREADS = 2
"""Threads the pool's stages run on."""
AUTO_FILTER_LIMITS = {'success_fraction': 0.999, 'clean_draws': 1, 'final_check_points': 2000,
                      'demonstration_checks': True}
"""Sampling of the filter pool's stages (with ``certify=True``): the filter proves the executed
field whatever the few samples Alg. 1 leaves violating (it corrects the field there), so
Alg. 1 stops once 99.9 % of each draw holds instead of chasing the last pockets along the
edges of Omega (7 stacked LASA dimensions: every stage failed in 25 iterations with p = 1;
with p < 1 all were certified), after one clean draw and a final one of 2000 (on 4 tilted
LASA shapes the same fields as with 2 and 10 000, 10-30 % faster). The demonstrated points
are part of every draw, so the filter leaves the field alone there (tilted Snake: it acted
on 1.5 % of them with p = 0.999 alone, on none with them)."""
AUTO_FILTER_STAGES: tuple[tuple[str, dict[str, Any]], ...] = (
    ('wsaqf', {'lyapunov': 'wsaqf'}),
    ('wsaqf_4', {'lyapunov': 'wsaqf', 'lyapunov_components': 4}),
    ('quadratic_tube', {'lyapunov': 'quadratic'}),
    ('quadratic_no_tube', {'lyapunov': 'quadratic', 'tube_samples': 0}),
)
"""Stages of ``auto`` where the neural ones do not run (d > ``AUTO_NEURAL_MAX_DIMS``, or
``proof='filter'``): all are tried, with tube samples, each proven by the run-time filter
(:mod:`~stable_vf_ros.core.safety`: both candidates rise along every ray from x*, which gives
the proof in every d without a grid), and the one reproducing the training data best wins.
The last is the paper's regression (no tube samples): on some shapes the tube costs more
than it gives (tilted JShape 698 mm with it, 480 without), and on two threads a fourth stage
runs beside the third, at little extra wall time.
On 7 LASA shapes rotated into a tilted plane in 3-D (seed 0, certify=False) the WSAQF
candidate with 2 terms gave a mean held-out DTWD of 2332 mm against 4497 for the quadratic
one without tubes; 4 terms won on some shapes (BendedLine 1065 against 2287) and lost badly
on others (Leaf_1 9690 against 2417), hence both, chosen per data set."""
AUTO_NEURAL_MAX_DIMS = 2
"""Largest d for which ``auto`` tries the neural stages. Their LP samples a grid of Omega (41^d
points): a 3-D spiral took 13.6 s and 766 MB against 5.8 s for the quadratic candidate, and
the neural candidate has no run-time filter proof (it need not rise along rays from x*);
above, ``AUTO_FILTER_STAGES`` run."""
AUTO_STAGE_LIMITS = {'max_iterations': 25, 'certificate_rounds': 2, 'stall_iterations': 8,
                     'lyapunov_screen': True}
"""Effort caps of the neural stages of ``auto`` (the quadratic fallback runs uncapped)."""


PROOF_CHOICES = ('auto', *PROOFS)
"""Values of the ``proof`` option."""
GRID_AUTO_MAX_DIMS = 4
"""Largest d for which ``proof='auto'`` runs the grid certificate (it needs ~2.3e5 cells at
d = 4, and exhausts its budget at d >= 5 on the benchmark sets: there the filter proves)."""
FILTER_DESIGN_POINTS = 20_000
"""Uniform points of Omega (besides the demonstrations) the filter's rates are chosen on."""
FILTER_ACTIVITY_POINTS = 100_000
"""Uniform points of Omega on which the report measures how often the filter acts."""


def _is_integer(value: Any) -> bool:
    """Tell whether value is an int or a numpy integer (not a bool)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_finite(value: Any) -> bool:
    """Tell whether value is a finite real number, numpy ones included (not a bool)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(
        value)


class TrainingError(ValueError):
    """Training cannot produce a model from these inputs (bad data or an infeasible QP)."""


class SamplingError(TrainingError):
    """Alg. 1 stalled or ran out of iterations: the constraints could not all be met."""


@dataclass(frozen=True)
class FitOptions:
    """Hyperparameters of :func:`fit` (keyword ``**options`` of ``fit`` map onto these)."""

    hidden_neurons: int = 100
    """R, number of hidden sigmoid neurons."""
    regularization: float = 1.0
    """epsilon of Eq. 4/7 (on dimensionless velocities)."""
    input_gain: float = 6.0
    """Scale of the U[-1, 1] input weights and biases on the normalised inputs."""
    lyapunov: str = 'auto'
    """Lyapunov candidate: 'quadratic' (L_P, Eq. 11/12: the paper's), 'neural' (Neumann et al.
    2013: follows demonstrations that first move away from the goal), 'wsaqf' (Khansari-Zadeh &
    Billard 2014, cubed hinge: a few asymmetric quadratic terms, see ``lyapunov_components``)
    or 'auto' (the default: in 2-D two neural stages, the certified one reproducing the
    training data best wins, else a third neural stage, then wsaqf, then quadratic; in d >= 3
    and with ``proof='filter'`` wsaqf with 2 and 4 terms and quadratic, all with tube samples
    and the run-time filter, the one reproducing the training data best wins; see
    ``AUTO_STAGES``, ``AUTO_FILTER_STAGES`` and ``AUTO_NEURAL_MAX_DIMS``)."""
    lyapunov_alpha: float = 0.1
    """Lower bound of P's eigenvalues (the largest is 1)."""
    lyapunov_restarts: int = 2
    """Random restarts of the P fit besides P = I."""
    lyapunov_components: int = 2
    """Asymmetric terms of the wsaqf candidate."""
    lyapunov_neurons: int = 80
    """Hidden neurons of the neural candidate."""
    lyapunov_gain: float = 6.0
    """Scale of the neural candidate's random layer on u = (x - x*) / l."""
    lyapunov_positivity: float = 0.2
    """gamma of the neural candidate: grad L(u).u >= gamma |u|^2 on a grid of Omega."""
    lyapunov_tube: float = 0.1
    """Radius (fraction of l) around outward-moving data where the neural candidate trades
    radial positivity for descent along the demonstration."""
    tube_samples: int = 0
    """Regression samples of the read-out around the demonstrations (:mod:`~stable_vf_ros.
    core.tube`: follow the nearest demonstrated point and drift back to it; 0: none, the
    paper's regression; ``auto``'s stages use 1000)."""
    tube_radius: float = 0.25
    """Largest offset of a tube sample from its demonstrated point (fraction of half the
    largest side of Omega)."""
    tube_pull: float = 1.0
    """Return speed of a tube sample at the full offset (fraction of the speed there)."""
    tube_weight: float = 0.5
    """Weight of a tube sample in the regression (a demonstrated sample's is 1)."""
    lyapunov_weight_decay: float = 1e-4
    """L1 weight on the neural candidate's read-out."""
    lyapunov_value_bounds: tuple[float, float] | None = None
    """(c_lo, c_hi): hard rows c_lo |u|^2 <= L_u(u) <= c_hi |u|^2 on the neural candidate's
    grid (None: none)."""
    lyapunov_border_alignment: float = 0.0
    """beta > 0: hard rows grad L . n >= 2 beta (x - x*) . n / l^2 on the faces of Omega for
    the neural candidate (0: none)."""
    lyapunov_envelope_weight: float = 0.0
    """Weight of the neural candidate's regression L(x_i) ~ rho_i^2 to the envelope radius
    (:func:`~stable_vf_ros.core.lyapunov.neural.envelope_radius`; 0: none)."""
    lyapunov_reference_cost: float = 0.0
    """> 0: the neural candidate descends along the cost-to-go flow of the demonstrations
    (:func:`~stable_vf_ros.core.lyapunov.neural.reference_directions`, this access cost) on
    its grid instead of radially with a tube (0)."""
    lyapunov_refinements: int = 3
    """Rounds of the neural candidate's LP adding ``|grad L| >= gamma |u|`` rows where a finer
    grid shows it weak (each round is one more LP solve)."""
    lyapunov_screen: bool = False
    """Refuse a neural candidate before Alg. 1 when a grid shows it unusable (L < 0, a
    near-critical point, or grad L folding against a face's normal): ``auto`` sets it so a
    hopeless stage costs only its LP."""
    n_candidates: int = 1000
    """N_C, fresh samples per iteration in Omega and on its border (each)."""
    success_fraction: float = 1.0
    """p, fraction of a draw that must satisfy each condition."""
    clean_draws: int = 2
    """Consecutive satisfying draws of N_C needed before the final check."""
    final_check_points: int = 10_000
    """Size of the final draw (in Omega and on its border) that must also be clean to stop."""
    max_iterations: int = 100
    """Cap on Alg. 1 iterations."""
    violators_per_iteration: int = 10
    """Most violating, well-separated samples added per condition and iteration."""
    violator_separation: float = 0.05
    """Minimum distance between violators added together (fraction of the diagonal)."""
    decay_margin: float = 0.05
    """kappa: L-dot <= -2 kappa (s / l) L and the same rate for the Jacobian at x*."""
    border_margin: float = 0.01
    """Inward speed required on the border, as a fraction of the speed scale s. (1e-3 before
    the any-dimension work: in d >= 4 the field varies by more than that between the
    constrained border points, leaving pockets with n.v > 0 for the certificate to find.)"""
    exclusion_radius: float = 0.005
    """Radius of the ball around x* without L-dot samples (fraction of the diagonal)."""
    workspace_margin: float = 0.1
    """Relative margin of the automatic workspace around the data."""
    solver: str = 'daqp'
    """Read-out QP solver: 'daqp' (exact dense active set), 'nnls' (exact, Lawson-Hanson on the
    dual) or 'osqp' (polished ADMM; also the fallback of the other two)."""
    solver_eps: float = 1e-4
    """OSQP tolerance of its first attempt (tightened until the answer verifies)."""
    demonstration_checks: bool = False
    """Check L-dot on the demonstrated points in every draw of Alg. 1 (their violators become
    constraints like any other): ``auto`` sets it where the run-time filter proves, so that
    the filter need not correct the field on the demonstrations."""
    auto_stage: bool = False
    """Set by ``auto`` on its stages: measurements of the winner only (S/N_s, the filter's
    activity on Omega) are left to it."""
    evaluation_starts: int = 100
    """N_s random starts for the S/N_s report (0 skips the evaluation)."""
    certificate_cell_budget: int = 500_000
    """Cells (faces and interior) the rigorous certificate may bound: a count, not seconds,
    so the verdict is the same on any machine under any load (500 k: enough for the 4-D
    benchmark set, ~5 s; a round that exhausts it ends the certificate rounds)."""
    dense_check_points: int = 10_000
    """Points (interior, and as many on the border) of the dense check run once on the final
    field after the proof: an independent sampled cross-check (a sound proof implies a clean
    one), not part of the proof, so it is kept small (1e5 points were half of a 2-D fit)."""
    certificate_rounds: int = 5
    """When the certificate fails, rounds of adding its counterexamples (failing cell centres)
    as constraints and resuming Alg. 1 before giving up (0: report the first verdict)."""
    stall_iterations: int = 0
    """Give up Alg. 1 early when the violations in the draw have not reached a new low for
    this many iterations (0: never; ``auto`` uses it so a hopeless stage costs little)."""
    proof: str = 'auto'
    """Stability proof: 'grid' (the rigorous cell cover of the learned field; the executed
    field is the network), 'filter' (the run-time safety filter of :mod:`~stable_vf_ros.core.
    safety`: the executed field is v_safe, proven in any d; quadratic and wsaqf candidates,
    whose L rises along every ray from x*) or 'auto' (the grid up to ``GRID_AUTO_MAX_DIMS``;
    the filter where the grid does not certify or above that)."""

    def __post_init__(self) -> None:
        positive = ('hidden_neurons', 'regularization', 'input_gain', 'n_candidates',
                    'clean_draws', 'final_check_points', 'max_iterations',
                    'violators_per_iteration', 'decay_margin',
                    'exclusion_radius', 'workspace_margin', 'solver_eps',
                    'certificate_cell_budget', 'dense_check_points', 'lyapunov_neurons',
                    'lyapunov_gain', 'lyapunov_positivity', 'lyapunov_tube')
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise TrainingError(f'option {name} must be a positive number, got {value!r}')
        if not 0 < self.lyapunov_alpha <= 1:
            raise TrainingError(f'option lyapunov_alpha must be in (0, 1], '
                                f'got {self.lyapunov_alpha!r}')
        if not 0 < self.success_fraction <= 1:
            raise TrainingError(f'option success_fraction must be in (0, 1], '
                                f'got {self.success_fraction!r}')
        if self.lyapunov not in LYAPUNOV_CHOICES:
            raise TrainingError(f'option lyapunov must be one of {LYAPUNOV_CHOICES}, got '
                                f'{self.lyapunov!r}')
        checks = (
            ('lyapunov_components', _is_integer(self.lyapunov_components)
             and 1 <= self.lyapunov_components <= 16, 'an integer in [1, 16]'),
            ('tube_samples', _is_integer(self.tube_samples)
             and 0 <= self.tube_samples <= MAX_TUBE_SAMPLES,
             f'an integer in [0, {MAX_TUBE_SAMPLES}]'),
            ('tube_radius', _is_finite(self.tube_radius) and 0 < self.tube_radius <= 1,
             'a number in (0, 1]'),
            ('tube_pull', _is_finite(self.tube_pull) and self.tube_pull >= 0,
             'a finite number >= 0'),
            ('tube_weight', _is_finite(self.tube_weight) and self.tube_weight > 0,
             'a finite number > 0'),
            ('demonstration_checks', isinstance(self.demonstration_checks, bool), 'a bool'),
            ('auto_stage', isinstance(self.auto_stage, bool), 'a bool'))
        for name, valid, expected in checks:
            if not valid:
                raise TrainingError(f'option {name} must be {expected}, got '
                                    f'{getattr(self, name)!r}')
        if (not self.lyapunov_weight_decay >= 0 or self.stall_iterations < 0
                or self.lyapunov_refinements < 0):
            raise TrainingError('options lyapunov_weight_decay, lyapunov_refinements and '
                                'stall_iterations must be >= 0')
        bounds = self.lyapunov_value_bounds
        if bounds is not None and not (len(bounds) == 2 and 0 <= bounds[0] < 1 < bounds[1]):
            raise TrainingError('option lyapunov_value_bounds must be None or (c_lo, c_hi) with '
                                f'0 <= c_lo < 1 < c_hi, got {bounds!r}')
        if not self.lyapunov_reference_cost >= 0:
            raise TrainingError('option lyapunov_reference_cost must be >= 0, got '
                                f'{self.lyapunov_reference_cost!r}')
        if not (0 <= self.lyapunov_border_alignment < 1 and self.lyapunov_envelope_weight >= 0):
            raise TrainingError('options lyapunov_border_alignment must be in [0, 1) and '
                                'lyapunov_envelope_weight >= 0')
        if self.proof not in PROOF_CHOICES:
            raise TrainingError(f'option proof must be one of {PROOF_CHOICES}, got '
                                f'{self.proof!r}')
        if self.proof == 'filter' and self.lyapunov == 'neural':
            raise TrainingError("option proof='filter' needs a candidate that rises along every "
                                f"ray from x* (lyapunov one of {RADIAL_KINDS} or 'auto'); the "
                                'neural candidate is proven by the grid only')
        if self.solver not in SOLVERS:
            raise TrainingError(f'option solver must be one of {SOLVERS}, got {self.solver!r}')
        if (self.border_margin < 0 or self.violator_separation < 0
                or self.evaluation_starts < 0 or self.certificate_rounds < 0):
            raise TrainingError('options border_margin, violator_separation, '
                                'evaluation_starts and certificate_rounds must be >= 0')

    @classmethod
    def from_options(cls, options: dict[str, Any]) -> FitOptions:
        """Build from keyword options, naming any unknown one."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise TrainingError(f'unknown fit option(s) {unknown}; known: {sorted(known)}')
        return cls(**options)


def _validated_data(x: ArrayLike, v: ArrayLike,
                    goal: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                              NDArray[np.float64]]:
    try:
        positions = np.array(x, dtype=float)
        velocities = np.array(v, dtype=float)
        target = np.array(goal, dtype=float)
    except (TypeError, ValueError) as error:
        raise TrainingError(f'x, v and goal must be numeric arrays: {error}') from None
    if positions.ndim != 2 or positions.shape[1] == 0:
        raise TrainingError(f'x must have shape (n_samples, n_dims), got {positions.shape}')
    n_samples, n_dims = positions.shape
    if velocities.shape != positions.shape:
        raise TrainingError(f'v must have the shape of x {positions.shape}, got '
                            f'{velocities.shape}')
    if target.shape != (n_dims,):
        raise TrainingError(f'goal must have shape ({n_dims},) to match x, got {target.shape}')
    if n_samples < MIN_SAMPLES:
        raise TrainingError(f'too few samples: {n_samples}, need at least {MIN_SAMPLES}')
    for name, array in (('x', positions), ('v', velocities), ('goal', target)):
        bad = ~np.isfinite(array)
        if np.any(bad):
            raise TrainingError(f'{name} contains {np.count_nonzero(bad)} NaN/inf value(s)')
    if not np.any(velocities != 0):
        raise TrainingError('all velocities are zero: nothing to learn')
    return positions, velocities, target


def _workspace(workspace: Workspace | None, positions: NDArray[np.float64],
               target: NDArray[np.float64], margin: float) -> Workspace:
    try:
        if workspace is None:
            return Workspace.around(positions, target, margin)
        if not isinstance(workspace, Workspace):
            workspace = Workspace(*workspace)
        if workspace.n_dims != target.size:
            raise ValueError(f'workspace is {workspace.n_dims}-D, the data are {target.size}-D')
        workspace.require_inside(target, 'goal')
    except (TypeError, ValueError) as error:
        raise TrainingError(f'bad workspace: {error}') from None
    return workspace


def _spread_violators(points: NDArray[np.float64], slack: NDArray[np.float64], count: int,
                      separation: float) -> NDArray[np.int64]:
    """Pick up to ``count`` most violating points (slack < 0), pairwise >= separation apart."""
    candidates = np.flatnonzero(slack < 0)
    candidates = candidates[np.argsort(slack[candidates])]
    chosen: list[int] = []
    while candidates.size and len(chosen) < count:
        best = int(candidates[0])
        chosen.append(best)
        far = np.linalg.norm(points[candidates] - points[best], axis=1) >= separation
        candidates = candidates[far]
    return np.array(chosen, dtype=np.int64)


def _climb_border(elm: ExtremeLearningMachine, weights: NDArray[np.float64],
                  points: NDArray[np.float64], normals: NDArray[np.float64],
                  workspace: Workspace, steps: int = 12) -> NDArray[np.float64]:
    """Move border violators uphill in ``n . v`` on their faces, to the worst point nearby.

    A random violator lies somewhere in a small pocket where ``n . v > 0``; a constraint there
    leaves the pocket's worst part violating, and the next draws hit it again. Projected
    gradient ascent on the face (the normal coordinate fixed, the others clipped to the box)
    with a step that halves on every failure finds the pocket's maximum in a few field
    evaluations of the handful of points.

    Returns
    -------
    ndarray, shape (m, n_dims): the moved points (each at least as violating as its start).
    """
    if points.shape[0] == 0:
        return points
    direction = normals @ weights  # (m, R): d(n . W h)/dh
    tangent = 1.0 - np.abs(normals)  # zero on the face's own coordinate
    current = points.copy()
    value = np.sum(elm.hidden(current) * direction, axis=1)
    step = np.full(points.shape[0], 0.05 * float(np.max(workspace.extent)))
    for _ in range(steps):
        slope = np.einsum('mr,mrd->md', direction, elm.hidden_jacobian(current)) * tangent
        size = np.linalg.norm(slope, axis=1)
        size[size == 0] = 1.0
        trial = np.clip(current + (step / size)[:, None] * slope, workspace.low, workspace.high)
        trial_value = np.sum(elm.hidden(trial) * direction, axis=1)
        better = trial_value > value
        current[better], value[better] = trial[better], trial_value[better]
        step = np.where(better, step * 1.5, step * 0.5)
    return current


def _climb_decrease(builder: ConstraintBuilder, weights: NDArray[np.float64],
                    points: NDArray[np.float64], workspace: Workspace, exclusion: float,
                    steps: int = 12) -> NDArray[np.float64]:
    """Move L-dot violators uphill in their violation, inside Omega and off the goal's ball.

    The same search as :func:`_climb_border` on ``g(u)^T W h(u) - bound(u)``, with central
    finite differences (one vectorised evaluation of 2 d + 1 points per violator and step) so
    that it works for any Lyapunov candidate.

    Returns
    -------
    ndarray, shape (m, n_dims): the moved points (each at least as violating as its start).
    """
    count, n_dims = points.shape
    if count == 0:
        return points
    goal = builder.lyapunov.goal
    delta = 1e-4 * float(np.max(workspace.extent))
    offsets = np.vstack([np.zeros(n_dims), delta * np.eye(n_dims), -delta * np.eye(n_dims)])

    def violation(u: NDArray[np.float64]) -> NDArray[np.float64]:
        rows = builder.lyapunov_decrease(u)
        return rows.values(weights) - rows.bounds

    current = points.copy()
    step = np.full(count, 0.05 * float(np.max(workspace.extent)))
    value = violation(current)
    for _ in range(steps):
        probes = (current[:, None, :] + offsets[None, :, :]).reshape(-1, n_dims)
        sampled = violation(probes).reshape(count, 2 * n_dims + 1)
        slope = (sampled[:, 1:n_dims + 1] - sampled[:, n_dims + 1:]) / (2 * delta)
        size = np.linalg.norm(slope, axis=1)
        size[size == 0] = 1.0
        trial = np.clip(current + (step / size)[:, None] * slope, workspace.low, workspace.high)
        trial_value = violation(trial)
        better = (trial_value > value) & (np.linalg.norm(trial - goal, axis=1) > exclusion)
        current[better], value[better] = trial[better], trial_value[better]
        step = np.where(better, step * 1.5, step * 0.5)
    return current


EXTRA_DRAW_FACTOR = 2
"""Size of the extra draw when few violators are left, in units of N_C (2: the fastest of
2, 4, 10 over lasa4-7 and joints7, seeds 0 and 1: 12.8 s against 16.9 s and 19.2 s in all)."""
NEAR_GOAL_FRACTION = 0.2
"""Side of the extra box of interior samples around x*, as a fraction of Omega's sides."""


def _draw(builder: ConstraintBuilder, workspace: Workspace, rng: np.random.Generator,
          size: int, weights: NDArray[np.float64], exclusion: float
          ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                     NDArray[np.float64], NDArray[np.float64]]:
    """Draw Alg. 1's samples (without the corners) and their slack at half the margin.

    Interior points (off the goal's ball) with their L-dot slack; border points (the faces at
    N_C / 4 per face as for the paper's square, in any d; and the edges, where two faces'
    conditions meet and a uniform draw on the faces almost never lands in the thin band along
    the edge), their outward normals and their n.v slack.
    """
    n_dims, goal = workspace.n_dims, builder.lyapunov.goal
    # Near x* the L-dot margin (proportional to L) vanishes, so the pockets Alg. 1 misses sit
    # there: a quarter more samples in the box of a tenth of Omega's sides around x*.
    near = goal + (rng.random((size // 4, n_dims)) - 0.5) * (NEAR_GOAL_FRACTION
                                                             * workspace.extent)
    interior = np.vstack([workspace.sample_interior(rng, size),
                          near[workspace.contains(near)]])
    interior = interior[np.linalg.norm(interior - goal, axis=1) > exclusion]
    border, normals = workspace.sample_border(rng, size * max(n_dims, 2) // 2)
    edges, edge_normals = _edge_samples(workspace, rng, size // 4)
    border, normals = np.vstack([edges, border]), np.vstack([edge_normals, normals])
    decrease, inward = builder.lyapunov_decrease(interior), builder.border(border, normals)
    return (interior, 0.5 * decrease.bounds - decrease.values(weights), border, normals,
            0.5 * inward.bounds - inward.values(weights))


def _edge_samples(workspace: Workspace, rng: np.random.Generator,
                  n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points drawn uniformly on the (d-2)-dimensional edges of Omega, once per adjacent face.

    An edge is where two faces meet (coordinates i and j at a bound); it is chosen with
    probability proportional to its (d-2)-volume. Each point comes twice, with the outward
    normal of either face. In 2-D the edges are the corners, which are checked anyway.

    Returns
    -------
    points, normals : ndarray, shape (2 n, n_dims) each (empty for d < 3)
    """
    n_dims = workspace.n_dims
    if n_dims < 3 or n <= 0:
        return np.zeros((0, n_dims)), np.zeros((0, n_dims))
    extent = workspace.extent
    first, second = np.triu_indices(n_dims, 1)
    volumes = np.array([np.prod(np.delete(extent, [i, j])) for i, j in zip(first, second,
                                                                             strict=True)])
    pick = rng.choice(volumes.size, size=n, p=volumes / volumes.sum())
    rows = np.arange(n)
    points = workspace.sample_interior(rng, n)
    normals = []
    for axis in (first[pick], second[pick]):
        upper = rng.random(n) < 0.5
        points[rows, axis] = np.where(upper, workspace.high[axis], workspace.low[axis])
        normal = np.zeros((n, n_dims))
        normal[rows, axis] = np.where(upper, 1.0, -1.0)
        normals.append(normal)
    return np.vstack([points, points]), np.vstack(normals)


MAX_CORNER_DIMS = 10
"""Corners are checked explicitly up to this dimension (2^d d rows per draw)."""


def _corner_samples(workspace: Workspace) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Every corner once per adjacent face, with that face's outward normal.

    Returns
    -------
    points, normals : ndarray, shape (2^d d, n_dims) each (empty above MAX_CORNER_DIMS)
    """
    n_dims = workspace.n_dims
    if n_dims > MAX_CORNER_DIMS:
        return np.zeros((0, n_dims)), np.zeros((0, n_dims))
    upper = (np.arange(2**n_dims)[:, None] >> np.arange(n_dims)) & 1
    corners = np.where(upper == 1, workspace.high, workspace.low)
    points = np.repeat(corners, n_dims, axis=0)
    normals = np.tile(np.eye(n_dims), (corners.shape[0], 1))
    normals *= np.where(np.repeat(upper, n_dims, axis=0) == 1, 1.0, -1.0)
    return points, normals


@dataclass
class _SamplingState:
    """The constraint pools of Alg. 1, kept as one set in insertion order.

    Appending keeps the rows of earlier solves in place, so their duals warm-start the next one.
    """

    inequalities: ConstraintSet
    n_lyapunov: int = 0
    n_border: int = 0
    n_jacobian: int = 0
    points: dict[str, list[NDArray[np.float64]]] = dataclasses.field(
        default_factory=lambda: {'lyapunov': [], 'border': []})

    def add(self, rows: ConstraintSet, kind: str,
            points: NDArray[np.float64] | None = None) -> None:
        self.inequalities = self.inequalities.concatenate(rows)
        setattr(self, f'n_{kind}', getattr(self, f'n_{kind}') + len(rows))
        if points is not None:
            self.points[kind].append(points)

    def point_lists(self, kind: str) -> list[list[float]]:
        """Return the constraint points of one pool, shape (n, n_dims), as plain lists."""
        return [list(map(float, row)) for block in self.points[kind] for row in block]


def _sample_constraints(builder: ConstraintBuilder, readout: ConstrainedReadout,
                        workspace: Workspace, options: FitOptions,
                        rng: np.random.Generator,
                        progress: Callable[[str], None] | None = None,
                        state: _SamplingState | None = None,
                        anchors: NDArray[np.float64] | None = None,
                        ) -> tuple[NDArray[np.float64], dict[str, Any], _SamplingState]:
    """Alg. 1: returns the read-out W (n_dims, n_hidden), the sampling statistics and the pools.

    With ``state`` (the pools of an earlier call, possibly grown since), sampling resumes from
    them instead of starting from the goal's rows alone. ``anchors`` (shape (m, d), outside
    the goal's excluded ball) join the interior samples of every draw.
    """
    n_dims = builder.elm.n_dims
    diagonal = workspace.diagonal
    exclusion = options.exclusion_radius * diagonal
    separation = options.violator_separation * diagonal
    equalities = builder.goal_equilibrium()
    if state is None:
        directions = initial_jacobian_directions(n_dims)
        state = _SamplingState(builder.goal_jacobian(directions),
                               n_jacobian=directions.shape[0])
    weights, info = readout.solve(state.inequalities, equalities)
    solves, solver_seconds, worst_eps = 1, info.seconds, info.eps
    used = {info.solver: 1}
    corners, corner_normals = _corner_samples(workspace)
    corner_rows = builder.border(corners, corner_normals)
    clean, iteration, final_checks = 0, 0, 0
    best_violations, stalled = None, 0
    last: dict[str, Any] = {}
    while True:
        # After clean_draws clean draws, one larger final draw must be clean as well.
        final = clean >= options.clean_draws
        final_checks += int(final)
        size = options.final_check_points if final else options.n_candidates
        # A sample satisfies its condition with half the imposed margin (see module docstring).
        interior, slack_decrease, border, normals, slack_border = _draw(
            builder, workspace, rng, size, weights, exclusion)
        if anchors is not None and anchors.shape[0]:
            # The demonstrated points are checked in every draw: the filter should not have
            # to correct the field where the user showed it.
            rows = builder.lyapunov_decrease(anchors)
            interior = np.vstack([interior, anchors])
            slack_decrease = np.concatenate([slack_decrease,
                                             0.5 * rows.bounds - rows.values(weights)])
        # Corners are where the border fails first (several faces' conditions meet).
        corner_slack = 0.5 * corner_rows.bounds - corner_rows.values(weights)
        border = np.vstack([corners, border])
        normals = np.vstack([corner_normals, normals])
        slack_border = np.concatenate([corner_slack, slack_border])
        worst_jacobian, worst_direction = builder.goal_jacobian_worst(weights, 0.5)
        bad_decrease = int(np.count_nonzero(slack_decrease < 0))
        bad_border = int(np.count_nonzero(slack_border < 0))
        fail_decrease = bad_decrease > (1.0 - options.success_fraction) * interior.shape[0]
        fail_border = bad_border > (1.0 - options.success_fraction) * border.shape[0]
        fail_jacobian = worst_jacobian > 0
        last = {'decrease_violations': bad_decrease, 'border_violations': bad_border,
                'jacobian_worst': worst_jacobian}
        if not (fail_decrease or fail_border or fail_jacobian):
            if final:
                break
            clean += 1
            continue
        clean = 0
        iteration += 1
        violations = bad_decrease + bad_border + int(fail_jacobian)
        if not final:
            if best_violations is None or violations < best_violations:
                best_violations, stalled = violations, 0
            else:
                stalled += 1
        if options.stall_iterations and stalled >= options.stall_iterations:
            raise SamplingError(f'Alg. 1 stalled: no fewer violations for {stalled} '
                                f'iterations (best {best_violations} in a draw)')
        if progress is not None:
            progress(f'Alg. 1 iteration {iteration}: {bad_decrease} L-dot and {bad_border} '
                     f'border violations in the draw'
                     + (', Jacobian at the goal not yet negative' if fail_jacobian else '')
                     + f'; {len(state.inequalities)} constraints so far')
        if iteration > options.max_iterations:
            failing = [f'L-dot < 0 ({bad_decrease} of {interior.shape[0]} samples violate)'
                       if fail_decrease else '',
                       f'border n.v <= 0 ({bad_border} of {border.shape[0]} samples violate)'
                       if fail_border else '',
                       f'Jacobian at the goal (worst {worst_jacobian:.3g})'
                       if fail_jacobian else '']
            raise SamplingError(f'Alg. 1 did not converge in {options.max_iterations} '
                                f'iterations: ' + '; '.join(f for f in failing if f))
        if not final and 0 < bad_decrease + bad_border < options.violators_per_iteration:
            # A few violators left: a re-solve costs far more than evaluating the field, so
            # look for more of the small violating pockets in a larger draw first.
            extra = _draw(builder, workspace, rng, EXTRA_DRAW_FACTOR * options.n_candidates,
                          weights, exclusion)
            interior, slack_decrease = (np.vstack([interior, extra[0]]),
                                        np.concatenate([slack_decrease, extra[1]]))
            border, normals, slack_border = (np.vstack([border, extra[2]]),
                                             np.vstack([normals, extra[3]]),
                                             np.concatenate([slack_border, extra[4]]))
            fail_decrease |= bool(np.any(extra[1] < 0))
            fail_border |= bool(np.any(extra[4] < 0))
        if fail_decrease:
            pick = _spread_violators(interior, slack_decrease, options.violators_per_iteration,
                                     separation)
            worst = _climb_decrease(builder, weights, interior[pick], workspace, exclusion)
            state.add(builder.lyapunov_decrease(worst), 'lyapunov', worst)
        if fail_border:
            pick = _spread_violators(border, slack_border, options.violators_per_iteration,
                                     separation)
            worst = _climb_border(builder.elm, weights, border[pick], normals[pick], workspace)
            state.add(builder.border(worst, normals[pick]), 'border', worst)
        if fail_jacobian:
            failing_directions = builder.goal_jacobian_violating(weights, 0.5)
            if failing_directions.shape[0] == 0:  # round-off between the two eigen-solves
                failing_directions = worst_direction[None, :]
            state.add(builder.goal_jacobian(failing_directions), 'jacobian')
        weights, info = readout.solve(state.inequalities, equalities)
        solves += 1
        used[info.solver] = used.get(info.solver, 0) + 1
        solver_seconds += info.seconds
        worst_eps = min(worst_eps, info.eps)
    stats = {'n_U1': state.n_lyapunov, 'n_U2': state.n_border,
             'n_jacobian_directions': state.n_jacobian, 'iterations': iteration,
             'final_checks': final_checks, 'qp_solves': solves,
             'qp_seconds': solver_seconds, 'qp_smallest_eps': worst_eps,
             'qp_solver': options.solver, 'qp_solvers_used': used,
             'last_draw': last, 'exclusion_radius': exclusion,
             'U1_points': state.point_lists('lyapunov'), 'U2_points': state.point_lists('border')}
    return weights, stats, state


def fit(x: ArrayLike, v: ArrayLike, goal: ArrayLike, *, workspace: Workspace | None = None,
        seed: int = 0, certify: bool = True, frame_id: str = '', units: str = 'm',
        axes: Sequence[str] | None = None, goal_orientation: ArrayLike | None = None,
        space: str = 'task', progress: Callable[[str], None] | None = None,
        **options: Any) -> StableVectorField:
    """Learn a vector field with v(x*) = 0 that is asymptotically stable on the workspace.

    Parameters
    ----------
    x, v : array_like, shape (n_samples, n_dims)
        Demonstrated positions and velocities (``units`` and ``units`` per second).
    goal : array_like, shape (n_dims,)
        Attractor x*.
    workspace : Workspace, optional
        Omega; default: the data's bounding box plus ``workspace_margin``.
    seed : int
        Seeds the network, the P fit, Alg. 1 sampling and the evaluation.
    certify : bool
        Run the rigorous certificate and the dense check (``model.certified`` is True only
        if the certificate succeeds; with False it is always False).
    frame_id, units, axes, goal_orientation, space
        Metadata stored with the model (``space``: 'task', 'joint' or 'pose').
    progress : callable, optional
        Receives one line per Alg. 1 iteration (violations left, constraints so far) and per
        stage; the trainer node passes its logger.
    **options
        Fields of :class:`FitOptions`.

    Returns
    -------
    StableVectorField

    Raises
    ------
    TrainingError
        Bad input (too few samples, NaN/inf, all-zero velocities, goal outside Omega, shape
        mismatch, unknown option) or no constrained solution.
    """
    # BLAS threads only fight each other on these small matrices (measured: ~8x slower fits
    # with two OpenBLAS threads on two busy cores), so the whole fit runs on one.
    with threadpool_limits(limits=1, user_api='blas'):
        if options.get('lyapunov', FitOptions.lyapunov) == 'auto':
            return _fit_auto(x, v, goal, workspace=workspace, seed=seed, certify=certify,
                             frame_id=frame_id, units=units, axes=axes,
                             goal_orientation=goal_orientation, space=space, progress=progress,
                             **options)
        try:
            return _fit(x, v, goal, workspace=workspace, seed=seed, certify=certify,
                        frame_id=frame_id, units=units, axes=axes,
                        goal_orientation=goal_orientation, space=space, progress=progress,
                        **options)
        except TrainingError as error:
            candidate = options.get('lyapunov')
            if candidate in ('neural', 'wsaqf') and isinstance(error, SamplingError):
                raise TrainingError(
                    f"{error} (Lyapunov candidate {candidate!r} with these options: "
                    "lyapunov='auto', the default, tries several candidates and keeps a "
                    'certified one)') from None
            raise


def _fit_auto(x: ArrayLike, v: ArrayLike, goal: ArrayLike, *, certify: bool,
              progress: Callable[[str], None] | None, **arguments: Any) -> StableVectorField:
    """``lyapunov='auto'``: the stages of ``AUTO_STAGES`` with capped effort, then quadratic.

    Above ``AUTO_NEURAL_MAX_DIMS`` (or with ``proof='filter'``) the stages are
    ``AUTO_FILTER_STAGES``, all tried as a pool, proven by the run-time filter unless the
    caller sets ``proof``. The first ``AUTO_POOL`` stages are all tried; of those certified
    (with ``certify=False``: trained) the one whose reproductions of the training
    demonstrations follow them best (:func:`reproduction_score`, training data only) wins.
    If none is, the later stages are tried in order and the first certified wins, else the
    quadratic candidate. The pool's
    stages run on two threads; every stage reads out with ``AUTO_TUBE`` unless the caller sets
    ``tube_samples``; S/N_s is measured on the winner only. The report's ``auto`` entry
    lists every stage tried, its outcome, its score and its time.
    """
    started = time.perf_counter()
    arguments_options = {key: value for key, value in arguments.items()
                         if key in _OPTION_NAMES or key not in _FIT_KEYWORDS}
    # unknown or bad options fail before any stage
    evaluation_starts = FitOptions.from_options(arguments_options).evaluation_starts
    base = {key: value for key, value in arguments.items() if key in _FIT_KEYWORDS}
    stages: list[dict[str, Any]] = []
    positions, velocities, _ = _validated_data(x, v, goal)
    quadratic_options = {**arguments_options, 'lyapunov': 'quadratic'}

    def finish(model: StableVectorField, chosen: str, reason: str) -> StableVectorField:
        model.report['auto'] = {'chosen': chosen, 'reason': reason, 'stages': stages,
                                'seconds': time.perf_counter() - started}
        model.report['timings']['auto_total'] = time.perf_counter() - started
        return model

    n_dims = positions.shape[1]
    filter_pool = n_dims > AUTO_NEURAL_MAX_DIMS or arguments_options.get('proof') == 'filter'
    table = AUTO_FILTER_STAGES if filter_pool else AUTO_STAGES
    pool_size = len(AUTO_FILTER_STAGES) if filter_pool else AUTO_POOL
    # The filter pool proves with the run-time filter unless the caller asks for the grid;
    # only a filtered field may leave Alg. 1 a few violating samples (certify=False: none).
    proof = ({} if not filter_pool or arguments_options.get('proof', 'auto') != 'auto'
             else {'proof': 'filter', **(AUTO_FILTER_LIMITS if certify else {})})

    def run_stage(index: int) -> tuple[dict[str, Any], StableVectorField | None]:
        """Fit stage ``index`` (S/N_s deferred to the winner) and score it."""
        name, overrides = table[index]
        tick = time.perf_counter()
        trial = {**AUTO_TUBE, **arguments_options, **AUTO_STAGE_LIMITS, **overrides, **proof,
                 'evaluation_starts': 0, 'auto_stage': True}
        # The pool's stages log at once: each line names its stage.
        labelled = None if progress is None else (
            lambda line: progress(f'auto [{name}]: {line}'))
        try:
            model = _fit(x, v, goal, certify=certify, progress=labelled, **base, **trial)
        except TrainingError as error:
            if progress is not None:
                progress(f'auto: stage {name} failed to train ({error}); next stage')
            return ({'name': name, 'outcome': f'training failed: {error}', 'certified': False,
                     'seconds': time.perf_counter() - tick}, None)
        usable = model.certified or not certify
        score = reproduction_score(model.velocity, positions, velocities) if usable else None
        if score is None and progress is not None:
            progress(f'auto: stage {name} not certified; next stage')
        return ({'name': name, 'outcome': 'certified' if model.certified else
                 ('trained (certify=False)' if not certify else 'not certified'),
                 'certified': model.certified, 'reproduction_score': score,
                 'seconds': time.perf_counter() - tick}, model if usable else None)

    # The pool's stages are independent: on two threads they overlap where numpy, HiGHS and
    # DAQP release the GIL (measured: 0.86 s -> 0.65 s for both on an idle 2-core machine).
    # An interrupt (Ctrl-C) surfaces once both stages have ended (~1 s): threads cannot be
    # cancelled.
    with ThreadPoolExecutor(max_workers=AUTO_THREADS) as executor:
        outcomes = list(executor.map(run_stage, range(min(pool_size, len(table)))))
    for index in range(pool_size, len(table)):
        if any(model is not None for _, model in outcomes):
            break
        outcomes.append(run_stage(index))
    stages.extend(stage for stage, _ in outcomes)
    pool = [(stage['reproduction_score'], stage['name'], model)
            for stage, model in outcomes if model is not None]
    if pool:
        _, name, model = min(pool, key=lambda item: item[0])
        model.report['options']['evaluation_starts'] = evaluation_starts  # the caller's
        model.report['options']['auto_stage'] = False
        if model.safety_filter is not None:
            tick = time.perf_counter()
            model.report['safety_filter']['on_omega'] = filter_activity_on_omega(
                model.safety_filter, model.elm, model.workspace, arguments.get('seed', 0))
            model.report['timings']['safety_filter'] += time.perf_counter() - tick
        if evaluation_starts > 0:
            _evaluate_convergence(model, evaluation_starts, arguments.get('seed', 0),
                                  model.report, model.report['timings'])
        done = 'certified' if certify else 'trained (certify=False)'
        scores = ', '.join(f'{item[1]} {item[0]:.4g}' for item in pool)
        return finish(model, name, f'stage {name} was {done} and reproduces the training '
                      f'demonstrations best of {[item[1] for item in pool]} (scores: {scores}; '
                      'DTW on 100 points per demonstration, in units)')
    tick = time.perf_counter()
    model = _fit(x, v, goal, certify=certify, progress=progress, **base, **quadratic_options)
    stages.append({'name': 'quadratic', 'outcome': 'certified' if model.certified else
                   'not certified', 'certified': model.certified,
                   'seconds': time.perf_counter() - tick})
    return finish(model, 'quadratic', 'no stage was certified: the quadratic '
                  'candidate (the paper\'s) is the fallback')


VALIDATION_START = 20
"""Sample of each training demonstration a validation reproduction starts from (as the
benchmark's held-out starts; the first samples of LASA demonstrations barely move)."""
VALIDATION_MAX_RUNS = 32
"""Most demonstration runs :func:`reproduction_score` reproduces (the longest ones)."""


def reproduction_score(velocity: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                       positions: NDArray[np.float64], velocities: NDArray[np.float64]
                       ) -> float:
    """How well a field reproduces the training demonstrations (lower is better, in units).

    Each demonstration (the runs of :func:`~stable_vf_ros.core.lyapunov.neural.
    demonstration_runs`) is reproduced by explicit Euler from its ``VALIDATION_START``-th
    sample (its first if shorter; the ``VALIDATION_MAX_RUNS`` longest runs only) with 1/200 of
    the longest demonstration's duration as step,
    for at most 2000 steps; the score is the mean over demonstrations of the DTW on both paths
    resampled to 100 points evenly spaced in arc length, divided by 100.

    Parameters
    ----------
    velocity : callable
        Field, points (n, d) -> velocities (n, d).
    positions, velocities : ndarray, shape (n_samples, d)
    """
    from stable_vf_ros.core.evaluation import dtw_distance, euler_reproduction, resample_path
    from stable_vf_ros.core.lyapunov.neural import demonstration_runs

    starts, lengths = demonstration_runs(positions, velocities)
    speed = np.maximum(np.linalg.norm(velocities[:-1], axis=1), 1e-12)
    runs = [(begin, end) for begin, end in itertools.pairwise(starts)
            if end - begin >= 2]
    # Noisy recordings can split into thousands of runs: score the longest (the demonstrations).
    runs = sorted(sorted(runs, key=lambda run: run[0] - run[1])[:VALIDATION_MAX_RUNS])
    if not runs:
        return 0.0
    duration = max(float(np.sum(lengths[begin:end - 1] / speed[begin:end - 1]))
                   for begin, end in runs)
    first = [begin + (VALIDATION_START if end - begin > 2 * VALIDATION_START else 0)
             for begin, end in runs]
    scale = float(np.sqrt(np.mean(np.sum(velocities**2, axis=1))))
    paths = euler_reproduction(velocity, positions[first], dt=duration / 200.0,
                               max_steps=2000, still_speed=1e-3 * scale)
    return float(np.mean([dtw_distance(resample_path(paths[k]),
                                       resample_path(positions[begin:end])) / 100.0
                          for k, (begin, end) in enumerate(runs)]))


_OPTION_NAMES = frozenset(f.name for f in dataclasses.fields(FitOptions))
_FIT_KEYWORDS = frozenset(('workspace', 'seed', 'frame_id', 'units', 'axes',
                           'goal_orientation', 'space'))


def _fit(x: ArrayLike, v: ArrayLike, goal: ArrayLike, *, workspace: Workspace | None = None,
         seed: int = 0, certify: bool = True, frame_id: str = '', units: str = 'm',
         axes: Sequence[str] | None = None, goal_orientation: ArrayLike | None = None,
         space: str = 'task', progress: Callable[[str], None] | None = None,
         **options: Any) -> StableVectorField:
    """Body of :func:`fit`."""
    started = time.perf_counter()
    settings = FitOptions.from_options(options)
    positions, velocities, target = _validated_data(x, v, goal)
    omega = _workspace(workspace, positions, target, settings.workspace_margin)
    n_dims = target.size
    try:  # checked before training, not after
        model_axes, orientation = validated_metadata(n_dims, axes, goal_orientation)
    except (TypeError, ValueError) as error:
        raise TrainingError(str(error)) from None
    rng = np.random.default_rng(seed)
    timings: dict[str, float] = {}

    tick = time.perf_counter()
    lyapunov: CertifiableCandidate
    if settings.lyapunov == 'neural':
        lyapunov, lyapunov_info = fit_neural_lyapunov(
            positions, velocities, target, omega.low, omega.high,
            n_neurons=settings.lyapunov_neurons, gain=settings.lyapunov_gain, seed=seed,
            positivity=settings.lyapunov_positivity, tube=settings.lyapunov_tube,
            weight_decay=settings.lyapunov_weight_decay,
            value_bounds=settings.lyapunov_value_bounds,
            border_alignment=settings.lyapunov_border_alignment,
            envelope_weight=settings.lyapunov_envelope_weight,
            reference_cost=settings.lyapunov_reference_cost,
            refinements=settings.lyapunov_refinements,
            soft_fallback=not settings.lyapunov_screen)
        if settings.lyapunov_screen:
            problem = ('its LP is infeasible with the shape rows hard'
                       if lyapunov_info['lp_infeasible'] else _screen_candidate(lyapunov, omega))
            if problem:
                raise TrainingError(f'neural candidate screened out: {problem}')
    elif settings.lyapunov == 'wsaqf':
        lyapunov, lyapunov_info = fit_wsaqf_lyapunov(
            positions, velocities, target, omega.low, omega.high,
            n_components=settings.lyapunov_components, alpha=settings.lyapunov_alpha,
            n_restarts=settings.lyapunov_restarts, seed=seed)
    else:
        lyapunov, lyapunov_info = fit_quadratic_lyapunov(
            positions, velocities, target, settings.lyapunov_alpha,
            n_restarts=settings.lyapunov_restarts, seed=seed)
    timings['lyapunov'] = time.perf_counter() - tick
    if progress is not None:
        progress('Lyapunov candidate fitted: violation M = '
                 f"{lyapunov_info['violation_identity']:.4g} for P = I, "
                 f"{lyapunov_info['violation_fitted']:.4g} for the fitted P")

    speed_scale = float(np.sqrt(np.mean(np.sum(velocities**2, axis=1))))
    elm = ExtremeLearningMachine.initialize(omega, settings.hidden_neurons, rng,
                                            input_gain=settings.input_gain,
                                            output_scale=speed_scale)
    tick = time.perf_counter()
    hidden = elm.hidden(positions)
    ridge_weights = ridge_readout(hidden, velocities / speed_scale, settings.regularization)
    timings['ridge'] = time.perf_counter() - tick

    tick_constrained = time.perf_counter()
    regression_hidden, regression_targets = hidden, velocities / speed_scale
    tube_x = np.zeros((0, n_dims))
    if settings.tube_samples > 0:
        tube_x, tube_v = tube_samples(positions, velocities, omega,
                                      settings.tube_samples, settings.tube_radius,
                                      settings.tube_pull, np.random.default_rng([seed, 11]))
        root = np.sqrt(settings.tube_weight)
        regression_hidden = np.vstack([hidden, root * elm.hidden(tube_x)])
        regression_targets = np.vstack([regression_targets, root * tube_v / speed_scale])
    readout = ConstrainedReadout(regression_hidden, regression_targets, settings.regularization,
                                 eps=settings.solver_eps, solver=settings.solver)
    builder = ConstraintBuilder(elm, lyapunov, decay_margin=settings.decay_margin,
                                border_margin=settings.border_margin)
    model_metadata: dict[str, Any] = {
        'frame_id': frame_id, 'units': units, 'axes': model_axes,
        'goal_orientation': orientation, 'space': space,
        'demonstrated_speed': float(np.sqrt(np.max(np.sum(velocities**2, axis=1))))}
    sampling: dict[str, Any] = {}
    state: _SamplingState | None = None
    certificate: Certificate | None = None
    timings['certificate'] = 0.0
    run_grid = certify and (settings.proof == 'grid' or (
        settings.proof == 'auto' and n_dims <= GRID_AUTO_MAX_DIMS))
    anchors = None
    if settings.demonstration_checks:
        inside = positions[omega.contains(positions)]
        anchors = inside[np.linalg.norm(inside - target, axis=1)
                         > settings.exclusion_radius * omega.diagonal]
    for certificate_round in range(settings.certificate_rounds + 1):
        try:
            weights, round_stats, state = _sample_constraints(
                builder, readout, omega, settings, rng, progress, state, anchors)
        except ReadoutError as error:
            raise TrainingError(str(error)) from None
        sampling = _merged_sampling_stats(sampling, round_stats)
        elm.output_weights = weights
        if progress is not None:
            progress(f"constrained read-out solved: #U1 = {sampling['n_U1']}, #U2 = "
                     f"{sampling['n_U2']} after {sampling['iterations']} iterations")
        if not run_grid:
            break
        tick = time.perf_counter()
        candidate = StableVectorField(elm, lyapunov, target, omega, report={},
                                      **model_metadata)
        certificate = _certify(candidate, lyapunov, settings)
        timings['certificate'] += time.perf_counter() - tick
        # A proven round is said once, by the caller's one certificate line.
        if progress is not None and not certificate.certified:
            progress(f'grid proof, round {certificate_round}: {certificate.brief(units)}')
        if certificate.certified or certificate_round == settings.certificate_rounds:
            break
        if certificate.cell_budget_exhausted:
            # The grid cannot close within the budget: counterexamples will not change that.
            if progress is not None:
                progress('grid proof: cell budget exhausted, no further rounds')
            break
        if not _add_counterexamples(state, builder, certificate):
            break
        if progress is not None:
            progress(f'grid proof, round {certificate_round + 1}: its counterexamples become '
                     'constraints, Alg. 1 resumes')
    sampling['certificate_rounds'] = certificate_round if run_grid else 0
    timings['constrained'] = time.perf_counter() - tick_constrained - timings['certificate']

    ridge_elm = dataclasses.replace(elm, output_weights=ridge_weights)
    report: dict[str, Any] = {
        'method': (f'ELM + {lyapunov.kind} Lyapunov candidate + constrained QP '
                   '(Lemme et al. 2014)' + (', neural L: Neumann et al. 2013'
                                            if lyapunov.kind == 'neural' else '')),
        'lyapunov_candidate': lyapunov.kind,
        'seed': int(seed), 'options': dataclasses.asdict(settings),
        'n_samples': int(positions.shape[0]), 'n_dims': int(n_dims),
        'n_tube_samples': int(tube_x.shape[0]),
        'speed_scale': speed_scale, 'length_scale': elm.input_scale,
        'n_samples_outside_workspace': int(np.count_nonzero(~omega.contains(positions))),
        'lyapunov': lyapunov_info, 'M_identity': lyapunov_info['violation_identity'],
        'M_fitted': lyapunov_info['violation_fitted'], **sampling,
        'training_error': training_error(elm.velocity, positions, velocities),
        'ridge_training_error': training_error(ridge_elm.velocity, positions, velocities),
        'certified': False,
    }
    report['E_tr'] = report['training_error']['relative']
    safety: SafetyFilter | None = None
    if (certify and settings.proof != 'grid' and lyapunov.kind in RADIAL_KINDS
            and (certificate is None or not certificate.certified)):
        tick = time.perf_counter()
        safety, report['safety_filter'] = _safety_filter(
            elm, lyapunov, omega, positions, seed, measure_omega=not settings.auto_stage)
        timings['safety_filter'] = time.perf_counter() - tick
        if progress is not None:
            progress(f"safety filter: kappa = {safety.decay_rate:.3g}/s, gamma = "
                     f"{safety.barrier_rate:.3g}/s, active at "
                     f"{report['safety_filter']['on_demonstrations']['active_fraction']:.2%} of "
                     'the demonstration points')
    model = StableVectorField(elm, lyapunov, target, omega, report=report, **model_metadata,
                              safety_filter=safety)
    if settings.evaluation_starts > 0:
        _evaluate_convergence(model, settings.evaluation_starts, seed, report, timings)
    if safety is not None:
        certificate = _filter_certificate(safety, elm, certificate)
    if certificate is not None:
        from stable_vf_ros.core.certificate import dense_check

        tick = time.perf_counter()
        # The proof is about this field: bind it by its digest.
        certificate = dataclasses.replace(certificate, field_digest=model.field_digest())
        # Once, on the final field: an independent sampled check next to the proof.
        report['dense_check'] = dict(dense_check(
            model.velocity, lyapunov.P, lyapunov.goal, omega.low, omega.high,
            n_points=settings.dense_check_points, seed=seed,
            exclusion_radius=sampling['exclusion_radius'],
            gradient_fn=None if lyapunov.kind == 'quadratic' else lyapunov.gradient))
        timings['dense_check'] = time.perf_counter() - tick
        if certificate.certified and not report['dense_check'].get('passed', False):
            # A sound proof implies a clean dense check; disagreement means a bug: refuse.
            certificate = certificate.with_verdict(
                False, 'not certified: the dense check found violations the proof missed '
                       f'(please report this as a bug): {certificate.statement}')
        model.certificate = certificate
        report['certified'] = model.certified
    timings['total'] = time.perf_counter() - started
    report['timings'] = timings
    model.report = report
    return model


def _evaluate_convergence(model: StableVectorField, n_starts: int, seed: int,
                          report: dict[str, Any], timings: dict[str, float]) -> None:
    """S/N_s of the model from ``n_starts`` random starts into report (its time: timings)."""
    tick = time.perf_counter()
    convergence = convergence_from_random_starts(
        model.velocity, model.goal, model.workspace, n_starts=n_starts, seed=seed)
    timings['evaluation'] = time.perf_counter() - tick
    report['convergence'] = convergence
    report['S_over_Ns'] = convergence['success_ratio']


SCREEN_GRID = 41
"""Points per axis of the grid :func:`_screen_candidate` inspects."""
SCREEN_GRADIENT_RATIO = 0.05
"""Smallest ``|grad L| l / L`` the screen accepts (Alg. 1 needs |v| ~ 2 kappa s / ratio)."""
SCREEN_BORDER_COSINE = -0.99
"""Smallest cosine between grad L and a face's outward normal the screen accepts (loose:
certified stage-1 candidates of LShape and Worm reach -0.86 and -0.94; nearly antiparallel
means no admissible field there)."""


def _screen_candidate(lyapunov: CertifiableCandidate, space: Workspace) -> str:
    """Why Alg. 1 cannot succeed with this candidate ('' if the grid shows no reason)."""
    n_dims = space.n_dims
    if n_dims > 3:
        return ''
    axes = [np.linspace(lo, hi, SCREEN_GRID) for lo, hi in zip(space.low, space.high,
                                                               strict=True)]
    points = np.stack(np.meshgrid(*axes, indexing='ij'), -1).reshape(-1, n_dims)
    scale = float(np.max(np.maximum(lyapunov.goal - space.low, space.high - lyapunov.goal)))
    offset = np.linalg.norm(points - lyapunov.goal, axis=1)
    points = points[offset > 0.02 * scale]
    value = lyapunov.value(points)
    if np.any(value <= 0):
        return f'L <= 0 at {np.count_nonzero(value <= 0)} of {len(points)} grid points'
    gradient = lyapunov.gradient(points)
    ratio = np.linalg.norm(gradient, axis=1) * scale / value
    if ratio.min() < SCREEN_GRADIENT_RATIO:
        return f'near-critical point: |grad L| l / L = {ratio.min():.3g}'
    norm = np.maximum(np.linalg.norm(gradient, axis=1), 1e-300)
    for k in range(n_dims):
        for side, sign in ((space.low[k], -1.0), (space.high[k], 1.0)):
            on_face = np.isclose(points[:, k], side)
            cosine = sign * gradient[on_face, k] / norm[on_face]
            if cosine.size and cosine.min() < SCREEN_BORDER_COSINE:
                return (f'grad L folds against the outward normal of a face (cosine '
                        f'{cosine.min():.2f})')
    return ''


_SUMMED_STATS = ('iterations', 'final_checks', 'qp_solves', 'qp_seconds')


def _merged_sampling_stats(earlier: dict[str, Any], latest: dict[str, Any]) -> dict[str, Any]:
    """Statistics of resumed Alg. 1 runs: counters add up, the pools are the latest."""
    merged = dict(latest)
    for key in _SUMMED_STATS:
        merged[key] = earlier.get(key, 0) + latest[key]
    if earlier:
        merged['qp_smallest_eps'] = min(earlier['qp_smallest_eps'], latest['qp_smallest_eps'])
        used = dict(earlier['qp_solvers_used'])
        for name, count in latest['qp_solvers_used'].items():
            used[name] = used.get(name, 0) + count
        merged['qp_solvers_used'] = used
    return merged


def _add_counterexamples(state: _SamplingState, builder: ConstraintBuilder,
                         certificate: Certificate) -> bool:
    """Add the certificate's failing cell centres to the pools; False if it listed none."""
    from stable_vf_ros.core.certificate import counterexample_points

    interior, border, normals = counterexample_points(certificate)
    if interior.shape[0]:
        state.add(builder.lyapunov_decrease(interior), 'lyapunov', interior)
    if border.shape[0]:
        state.add(builder.border(border, normals), 'border', border)
    return bool(interior.shape[0] or border.shape[0])


def _safety_filter(elm: ExtremeLearningMachine, lyapunov: CertifiableCandidate,
                   space: Workspace, positions: NDArray[np.float64],
                   seed: int, measure_omega: bool = True) -> tuple[SafetyFilter, dict[str, Any]]:
    """Design the run-time filter on the demonstrations and Omega; measure how often it acts.

    ``measure_omega`` False leaves out the ``FILTER_ACTIVITY_POINTS`` uniform points (``auto``
    measures them on its winner only, :func:`filter_activity_on_omega`).
    """
    rng = np.random.default_rng([seed, 7])
    inside = positions[space.contains(positions)]
    design = np.vstack([inside, space.sample_interior(rng, FILTER_DESIGN_POINTS)])
    safety = design_filter(lyapunov.P, lyapunov.goal, space.low, space.high, elm.velocity,
                           design, candidate=None if lyapunov.kind == 'quadratic' else lyapunov)
    report = {'decay_rate': safety.decay_rate, 'barrier_rate': safety.barrier_rate,
              'goal_velocity_norm': float(np.linalg.norm(safety.goal_velocity)),
              'on_demonstrations': safety.activity(inside, elm.velocity(inside))}
    if measure_omega:
        report['on_omega'] = filter_activity_on_omega(safety, elm, space, seed)
    return safety, report


def filter_activity_on_omega(safety: SafetyFilter, elm: ExtremeLearningMachine,
                             space: Workspace, seed: int) -> dict[str, Any]:
    """How often the filter acts on ``FILTER_ACTIVITY_POINTS`` uniform points of Omega."""
    uniform = space.sample_interior(np.random.default_rng([seed, 8]), FILTER_ACTIVITY_POINTS)
    return safety.activity(uniform, elm.velocity(uniform))


def _filter_certificate(safety: SafetyFilter, elm: ExtremeLearningMachine,
                        grid: Certificate | None) -> Certificate:
    """Return the certificate of the filtered field (the grid attempt's figures, if any)."""
    statement = filter_statement(safety, 'not attempted (proof option or d)' if grid is None
                                 else grid.statement)
    if grid is not None:
        return dataclasses.replace(grid, certified=True, statement=statement, proof='filter')
    n_dims = safety.goal.size
    return Certificate(
        certified=True, statement=statement, n_dims=n_dims, hidden_neurons=elm.n_hidden,
        decay_rate=safety.decay_rate, goal_velocity_norm=0.0, hessian_bound=None,
        linearisation_radius=0.0, ball_radius=0.0, equilibrium_radius=0.0, cells_checked=0,
        cells_failed=0, counterexample_cells=0, cells_unresolved=0, failing_cells=[],
        worst_interior_bound=None, border_cells_checked=0, border_cells_failed=0,
        border_cells_unresolved=0, failing_border_cells=[], worst_border_bound=None, faces={},
        min_cell_size=0.0, time_s=0.0, time_budget_s=0.0, timed_out=False,
        lyapunov='quadratic' if safety.candidate is None else safety.candidate.kind,
        proof='filter')


def _certify(model: StableVectorField, lyapunov: CertifiableCandidate,
             settings: FitOptions) -> Certificate:
    """Run the rigorous certificate."""
    from stable_vf_ros.core.certificate import certify_candidate, certify_field

    a_matrix, b_vector, c_matrix = model.elm.affine_form()
    space = model.workspace
    if lyapunov.kind != 'quadratic':
        return certify_candidate(a_matrix, b_vector, c_matrix, lyapunov, space.low,
                                 space.high, cell_budget=settings.certificate_cell_budget,
                                 axis_names=model.axes)
    return certify_field(a_matrix, b_vector, c_matrix, lyapunov.P, lyapunov.goal,
                         space.low, space.high, cell_budget=settings.certificate_cell_budget,
                         axis_names=model.axes)
