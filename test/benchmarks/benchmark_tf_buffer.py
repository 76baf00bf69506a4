"""Benchmark: the live TF buffer's cost per /tf message and per lookup, and the chain product.

The chain is the sim arm's (``base -> link0`` static, ``link0 -> ... -> link7`` moving,
``link7 -> ee`` static: 9 links, 7 of them moving). Figures are CPU time per call
(``time.process_time``, so that other processes on a loaded machine count less), each against
a baseline measured in the same run:

* ``add``: the 7 transforms of one /tf message into the buffer; baseline: copying the same 7
  transforms into Python tuples (the least any intake does);
* ``lookup``: ``base -> ee`` at the latest common time, every link sampled there (the sim arm),
  and with the moving links one sample apart (6 of 7 links blended); baseline: the product of
  the same 9 links one link at a time with the quaternion helpers (the former composition);
* ``compose``: the recorded-chain product over many times (the bag reader's path), 3 links;
  baseline: the same per-link quaternion product.

Run: ``python test/benchmarks/benchmark_tf_buffer.py [--calls N] [--times N]``.
Not collected by pytest; ``test_benchmark_tf_buffer_smoke.py`` runs a tiny size.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from stable_vf_ros.core import quaternion as quat  # noqa: E402
from stable_vf_ros.core.tf_tree import compose  # noqa: E402
from stable_vf_ros.runtime.tf_buffer import TfBuffer  # noqa: E402
from stable_vf_ros.sim.arm import EE_FRAME, LINK_NAMES, SimulatedArm  # noqa: E402

STEP_NS = 2_000_000  # 500 Hz, the sim arm's rate


def cpu_us(call: Callable[[], object], calls: int) -> float:
    """CPU microseconds per call of ``call`` (after one warm-up call)."""
    call()
    start = time.process_time()
    for _ in range(calls):
        call()
    return (time.process_time() - start) / calls * 1e6


def per_link_product(translations: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Baseline: the chain product one link at a time (quaternion multiply and rotate)."""
    translation = np.zeros((translations.shape[1], 3))
    rotation = np.tile(quat.IDENTITY_QUATERNION, (translations.shape[1], 1))
    for t_link, q_link in zip(translations, rotations, strict=True):
        translation = translation + quat.rotate(rotation, t_link)
        rotation = quat.normalized(quat.multiply(rotation, q_link))
    return translation


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--calls', type=int, default=5000, help='calls per figure')
    parser.add_argument('--times', type=int, default=100_000,
                        help='times of the recorded-chain product')
    args = parser.parse_args()
    arm = SimulatedArm()
    joint_t, joint_q = arm.joint_links()
    ee_t, ee_q = arm.ee_link()
    message = [(LINK_NAMES[i], LINK_NAMES[i + 1], tuple(joint_t[i]), tuple(joint_q[i]))
               for i in range(7)]

    def filled(lag_ns: int) -> tuple[TfBuffer, list[int]]:
        """A buffer with a second of the sim arm at 500 Hz; link1 -> link2 ``lag_ns`` late."""
        buffer = TfBuffer(history=1.0)
        buffer.add('base', LINK_NAMES[0], 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0),
                   static=True)
        buffer.add(LINK_NAMES[-1], EE_FRAME, 0, ee_t, ee_q, static=True)
        clock = [0]
        for _ in range(600):
            clock[0] += STEP_NS
            for index, (parent, child, t, q) in enumerate(message):
                late = lag_ns if index == 1 else 0
                buffer.add(parent, child, clock[0] - late, t, q, static=False)
        return buffer, clock

    buffer, clock = filled(0)

    def add() -> None:
        clock[0] += STEP_NS
        for parent, child, t, q in message:
            buffer.add(parent, child, clock[0], t, q, static=False)

    def copy() -> None:
        [(parent, child, clock[0] + STEP_NS, tuple(t), tuple(q))
         for parent, child, t, q in message]

    add_us, copy_us = cpu_us(add, args.calls), cpu_us(copy, args.calls)
    now = clock[0]
    lookup_us = cpu_us(lambda: buffer.lookup('base', EE_FRAME, now_ns=now, timeout=1.0),
                       args.calls)
    chain_t = np.vstack([[[0.0, 0.0, 0.0]], joint_t, ee_t[None]])[:, None, :]
    chain_q = np.vstack([[quat.IDENTITY_QUATERNION], joint_q, ee_q[None]])[:, None, :]
    baseline_us = cpu_us(lambda: per_link_product(chain_t, chain_q), args.calls)
    # link1 -> link2 half a step late: the other six moving links are blended at its stamp.
    lagging, lag_clock = filled(STEP_NS // 2)
    blended = lagging.lookup('base', EE_FRAME, now_ns=lag_clock[0], timeout=1.0)
    assert blended.stamp_ns == lag_clock[0] - STEP_NS // 2, 'the common time is the lagging link\'s'
    blend_us = cpu_us(lambda: lagging.lookup('base', EE_FRAME, now_ns=lag_clock[0],
                                             timeout=1.0), args.calls)
    print(f'TF buffer, sim-arm chain (9 links, 7 moving), CPU per call, {args.calls} calls:')
    print(f'  add one /tf message (7 transforms): {add_us:8.1f} us   '
          f'(copy into tuples {copy_us:.1f} us, ratio {add_us / copy_us:.1f} x)')
    print(f'  lookup at a common sample:          {lookup_us:8.1f} us   '
          f'(per-link quaternion product {baseline_us:.1f} us, ratio '
          f'{lookup_us / baseline_us:.2f} x)')
    print(f'  lookup, 6 links blended:            {blend_us:8.1f} us')

    rng = np.random.default_rng(0)
    many_t = rng.normal(size=(3, args.times, 3))
    many_q = quat.normalized(rng.normal(size=(3, args.times, 4)))
    calls = max(1, args.calls // 500)
    compose_us = cpu_us(lambda: compose(many_t, many_q, np.zeros(3, dtype=bool)), calls)
    per_link_us = cpu_us(lambda: per_link_product(many_t, many_q), calls)
    positions, _ = compose(many_t, many_q, np.zeros(3, dtype=bool))
    assert np.allclose(positions, per_link_product(many_t, many_q), atol=1e-12)
    print(f'recorded chain, 3 links x {args.times} times: compose {compose_us / 1e3:.1f} ms '
          f'(per-link quaternion product {per_link_us / 1e3:.1f} ms, ratio '
          f'{compose_us / per_link_us:.2f} x)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
