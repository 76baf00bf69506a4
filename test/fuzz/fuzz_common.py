"""Shared settings of the fuzz tests: a small fixed budget in CI, any budget on demand.

CI runs every fuzz target with :data:`CI_EXAMPLES` examples, derandomised (the same inputs on
every run). A long run draws fresh random inputs::

    STABLE_VF_FUZZ_EXAMPLES=100000 python -m pytest test/fuzz -q --hypothesis-show-statistics

(one target: add ``-k model_file``, ``-k mcap``, ``-k sqlite`` or ``-k ros1``).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

CI_EXAMPLES = 40
LONG_RUN = os.environ.get('STABLE_VF_FUZZ_EXAMPLES')


def fuzz_settings(ci_examples: int = CI_EXAMPLES) -> settings:
    """Return the hypothesis settings of one fuzz target."""
    return settings(
        max_examples=int(LONG_RUN) if LONG_RUN else ci_examples,
        derandomize=not LONG_RUN, deadline=None, database=None, print_blob=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                               HealthCheck.filter_too_much])
