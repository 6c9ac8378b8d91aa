"""Time several variants in interleaved rounds, so that they can be compared pairwise.

Timing each variant's rounds back to back lets a slow minute of the machine (another process,
frequency scaling, a noisy neighbour) shift every round of one variant and none of another, and
a claim "a is faster than b" then flips between runs of unchanged code. Here each round times
every variant once, in a seeded random order, so such a spell falls on all variants of a round
alike and the per-round difference cancels it (:func:`replication.report.stats.
compare_timing_rounds` decides on those differences).

The clock is the process's CPU time (``time.process_time``), not the wall clock: on one thread
it equals the wall time of an idle machine, and time the process waits for a core held by
another process (a test worker, a sweep job) does not count.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

import numpy as np


def interleaved_rounds(
    funcs: Mapping[str, Callable[[], object]],
    rounds: int,
    seed: int = 0,
    warmup: int = 1,
    clock: Callable[[], float] = time.process_time,
) -> dict[str, list[float]]:
    """Time every function once per round, in a seeded random order per round.

    Parameters
    ----------
    funcs : mapping of str to callable
        Variant name -> a call without arguments (the work of one depth map, say).
    rounds : int
        Timed rounds (>= 1); ``warmup`` untimed rounds run first.
    seed : int
        Seed of ``numpy.random.default_rng`` that orders each round.
    warmup : int
        Untimed rounds before the timed ones (caches, lazy imports, allocator).
    clock : callable
        Seconds from a monotonic clock; the process's CPU time by default.

    Returns
    -------
    dict of str to list of float
        Variant -> its ``rounds`` times in seconds of ``clock``, in round order.

    Raises
    ------
    ValueError
        If there is no function or ``rounds`` < 1 or ``warmup`` < 0.
    """
    if not funcs:
        raise ValueError("interleaved_rounds needs at least one function")
    if rounds < 1 or warmup < 0:
        raise ValueError(f"rounds must be >= 1 and warmup >= 0, not {rounds} and {warmup}")
    names = list(funcs)
    rng = np.random.default_rng(seed)
    times: dict[str, list[float]] = {n: [] for n in names}
    for r in range(warmup + rounds):
        for i in rng.permutation(len(names)):
            name = names[int(i)]
            t0 = clock()
            funcs[name]()
            dt = clock() - t0
            if r >= warmup:
                times[name].append(dt)
    return times
