"""How much the numbers the tests compare move with the CPU's BLAS kernels and thread count.

numpy's bundled OpenBLAS picks its kernels per CPU (issue 17: a field digest pinned on one
machine differed on an AMD EPYC). This script computes the quantities behind the suite's
numerical comparisons once per setting, each in its own subprocess, for
``OPENBLAS_CORETYPE`` in (native, Haswell, SkylakeX, Sandybridge) x ``OPENBLAS_NUM_THREADS``
in (1, 2), and prints for each quantity its largest spread over the settings:

* arrays (fields at fixed points, matrices): max |a - a_native| / max |a_native|, the
  relative measure the tests' tolerances use;
* same-process differences (a fit repeated, the default against the explicit option): the
  largest relative difference seen in any setting;
* discrete outcomes (verdicts, chosen candidates, counts): the distinct values seen, plus the
  margin of the choice (the score gap between the auto stages) where there is one.

The quantities come from the test modules' own functions, so what is measured is what the
tests compute. SkylakeX is skipped (with a note) on CPUs without AVX-512F, where OpenBLAS would
fall back to another kernel.

Usage::

    python test/benchmarks/numeric_spread.py            # all settings (~1 min per setting)
    python test/benchmarks/numeric_spread.py --settings native:1 Sandybridge:2
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time
from typing import Any

import numpy as np

TEST_ROOT = pathlib.Path(__file__).resolve().parent.parent
for folder in (TEST_ROOT.parent, TEST_ROOT, TEST_ROOT / 'core'):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))

from tolerances import relative_difference  # noqa: E402

CORE_TYPES = ('native', 'Haswell', 'SkylakeX', 'Sandybridge')
THREAD_COUNTS = (1, 2)


def quantities() -> dict[str, Any]:
    """Every measured quantity of this process (arrays as lists), keyed by a readable name."""
    import test_certificate
    import test_lyapunov
    import test_lyapunov_candidates as candidates
    import test_training
    from lasa_demos import lasa_stacked

    from stable_vf_ros import fit
    from stable_vf_ros.core.certificate import certify_field
    from stable_vf_ros.core.lyapunov import fit_quadratic_lyapunov

    out: dict[str, Any] = {}
    # test_lyapunov_candidates: the quadratic candidate against its stored field, auto default
    quadratic = candidates.small_bended_line_fit(lyapunov='quadratic')
    out['array: quadratic fit, field at the probe points'] = quadratic.velocity(
        candidates.PROBE_POINTS).tolist()
    out['array: quadratic fit, P'] = quadratic.lyapunov_matrix.tolist()
    out['discrete: quadratic fit, certified'] = quadratic.certified
    out['discrete: quadratic fit, n_U1 n_U2 iterations'] = [
        quadratic.report[key] for key in ('n_U1', 'n_U2', 'iterations')]
    default = candidates.small_bended_line_fit()
    explicit = candidates.small_bended_line_fit(lyapunov='auto')
    out['array: auto fit, field at the probe points'] = default.velocity(
        candidates.PROBE_POINTS).tolist()
    out['same process: auto fit, default against explicit field'] = relative_difference(
        default.velocity(candidates.PROBE_POINTS), explicit.velocity(candidates.PROBE_POINTS))
    out['discrete: auto fit, chosen and certified (default, explicit)'] = [
        default.report['auto']['chosen'], default.certified,
        explicit.report['auto']['chosen'], explicit.certified]
    # test_training: the seed reproduces the fit; mm and m give the same Alg. 1 choices
    x, v = test_training.lasa_shape('Sshape')
    first = fit(x, v, np.zeros(2), certify=False, seed=0, lyapunov='quadratic')
    again = fit(x, v, np.zeros(2), certify=False, seed=0, evaluation_starts=0,
                lyapunov='quadratic')
    in_metres = fit(x / 1000.0, v / 1000.0, np.zeros(2), certify=False, seed=0,
                    lyapunov='quadratic')
    out['array: Sshape quadratic fit, output weights'] = first.elm.output_weights.tolist()
    out['same process: Sshape fit repeated, output weights'] = relative_difference(
        again.elm.output_weights, first.elm.output_weights)
    probe = first.workspace.sample_interior(np.random.default_rng(4), 500)
    out['same process: Sshape mm against m, field'] = relative_difference(
        1000.0 * in_metres.velocity(probe / 1000.0), first.velocity(probe))
    out['discrete: Sshape n_U1 n_U2 in mm, in m'] = [
        first.report['n_U1'], first.report['n_U2'],
        in_metres.report['n_U1'], in_metres.report['n_U2']]
    # test_lyapunov: the P fit repeated with its seed
    sheared_x, sheared_v = test_lyapunov.sheared_linear_data()
    small, _ = fit_quadratic_lyapunov(sheared_x, sheared_v, np.zeros(2), seed=3)
    repeated, _ = fit_quadratic_lyapunov(sheared_x, sheared_v, np.zeros(2), seed=3)
    out['array: sheared data, fitted P'] = small.P.tolist()
    out['same process: sheared data, P fit repeated'] = relative_difference(repeated.P, small.P)
    # test_certificate: the proof's cell counts do not depend on the units
    goal, low, high = (test_certificate.GOAL_2D, test_certificate.LOW_2D,
                       test_certificate.HIGH_2D)
    a_matrix, b_vector, c_matrix = test_certificate.elm_fit_of_linear_field(
        goal, [[1.0, -0.5], [0.5, 1.0]], low, high, input_gain=6.0)
    counts = []
    for scale in (1.0, 1e-3, 1e3):
        proof = certify_field(a_matrix / scale, b_vector, scale * c_matrix, np.eye(2),
                              scale * goal, scale * low, scale * high)
        counts.append([proof.certified, proof.cells_checked, proof.border_cells_checked])
    out['discrete: certificate in units 1, 1e-3, 1e3: verdict, cells, border cells'] = counts
    # test_lyapunov_candidates: the stages auto tries and chooses
    bended = [candidates.bended_line()]
    bx = np.vstack([p for p, _ in bended[0]])
    bv = np.vstack([q for _, q in bended[0]])
    for label, (px, pv, seed) in {'BendedLine seed 0': (bx, bv, 0),
                                  'WShape seed 4': (*lasa_stacked('WShape'), 4)}.items():
        model = fit(px, pv, np.zeros(2), seed=seed, evaluation_starts=0)
        grid = np.stack(np.meshgrid(*np.linspace(model.workspace_low, model.workspace_high,
                                                 5).T, indexing='ij'), -1).reshape(-1, 2)
        out[f'array: {label}, auto fit, field at a 5 x 5 grid of Omega'] = model.velocity(
            grid).tolist()
        stages = model.report['auto']['stages']
        out[f'discrete: {label}, auto stages (certified) and chosen'] = [
            [stage['name'], stage['certified']] for stage in stages] + [
            model.report['auto']['chosen']]
        scores = sorted(stage['reproduction_score'] for stage in stages
                        if stage.get('reproduction_score') is not None)
        out[f'margin: {label}, relative gap of the two best auto scores'] = (
            (scores[1] - scores[0]) / scores[0] if len(scores) > 1 else None)
    return out


def has_avx512f() -> bool:
    """Whether this CPU has AVX-512F (Linux: /proc/cpuinfo), which SkylakeX kernels need."""
    try:
        return ' avx512f' in pathlib.Path('/proc/cpuinfo').read_text()
    except OSError:
        return False


def run_setting(core_type: str, threads: int) -> dict[str, Any]:
    """The quantities in a subprocess with the given OpenBLAS core type and thread count."""
    environment = {**os.environ, 'OPENBLAS_NUM_THREADS': str(threads)}
    environment.pop('OPENBLAS_CORETYPE', None)
    if core_type != 'native':
        environment['OPENBLAS_CORETYPE'] = core_type
    result = subprocess.run([sys.executable, __file__, '--child'], env=environment,
                            capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise RuntimeError(f'setting {core_type}:{threads} failed:\n{result.stderr}')
    return json.loads(result.stdout.splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--settings', nargs='+', metavar='CORE:THREADS',
                        default=[f'{core}:{n}' for core in CORE_TYPES for n in THREAD_COUNTS],
                        help='core type (native = OpenBLAS picks) and thread count')
    parser.add_argument('--child', action='store_true', help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.child:
        print(json.dumps(quantities()))
        return 0
    settings = [(text.split(':')[0], int(text.split(':')[1])) for text in arguments.settings]
    if not has_avx512f():
        print('SkylakeX skipped: this CPU has no AVX-512F')
        settings = [setting for setting in settings if setting[0] != 'SkylakeX']
    results: dict[str, dict[str, Any]] = {}
    for core_type, threads in settings:
        tick = time.perf_counter()
        results[f'{core_type}:{threads}'] = run_setting(core_type, threads)
        print(f'setting {core_type}:{threads} done in {time.perf_counter() - tick:.1f} s')
    reference_setting = next(iter(results))
    names = results[reference_setting]
    print(f'\nspread over {len(results)} settings {list(results)} '
          f'(arrays relative to {reference_setting}):')
    for name in names:
        values = [result[name] for result in results.values()]
        kind = name.split(':')[0]
        if kind == 'array':
            spread = max(relative_difference(value, values[0]) for value in values)
            print(f'  {name}: max relative spread {spread:.3g}')
        elif kind == 'same process':
            print(f'  {name}: max relative difference {max(values):.3g}')
        elif kind == 'margin':
            known = [value for value in values if value is not None]
            print(f'  {name}: min {min(known):.3g}' if known else f'  {name}: no gap (one '
                  'scored stage)')
        else:
            distinct = {json.dumps(value) for value in values}
            print(f'  {name}: {"the same in every setting" if len(distinct) == 1 else "DIFFERS"}'
                  f': {" | ".join(sorted(distinct))}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
