"""Statistics of the report on tiny, hand-checkable inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from replication.report.stats import (
    INCONCLUSIVE,
    NOT_SUPPORTED,
    SUPPORTED,
    bootstrap_mean_ci,
    combine_verdicts,
    compare_timings,
    mean_sd,
    outside_tolerance,
    paired_compare,
    relative_difference,
    sign_test,
)


def test_mean_sd() -> None:
    m = mean_sd([1.0, 2.0, 3.0])
    assert (m.mean, m.sd, m.n) == (2.0, 1.0, 3)
    assert m.format(2) == "2.00 ± 1.00 (n=3)"
    one = mean_sd([0.5, float("nan")])
    assert one.n == 1 and math.isnan(one.sd) and one.format(1) == "0.5 (n=1)"
    assert mean_sd([]).format() == "missing"


def test_bootstrap_constant_and_deterministic() -> None:
    assert bootstrap_mean_ci(np.full(7, -0.25)) == (-0.25, -0.25)
    d = np.array([-1.0, 0.0, 1.0, 2.0])
    lo, hi = bootstrap_mean_ci(d, n_resamples=2000, seed=3)
    assert (lo, hi) == bootstrap_mean_ci(d, n_resamples=2000, seed=3)
    assert -1.0 <= lo < 0.5 < hi <= 2.0  # mean 0.5 inside, bounded by min/max
    assert all(math.isnan(x) for x in bootstrap_mean_ci(np.array([])))


def test_bootstrap_matches_loop() -> None:
    """The vectorised resampling equals a plain loop over the same random indices."""
    d = np.array([0.3, -0.1, 0.7, 0.2, 0.0])
    rng = np.random.default_rng(5)
    idx = rng.integers(0, d.size, size=(50, d.size))
    loop = [d[i].mean() for i in idx]
    assert bootstrap_mean_ci(d, n_resamples=50, seed=5) == pytest.approx(
        tuple(np.quantile(loop, [0.025, 0.975]))
    )


def test_sign_test_hand_values() -> None:
    # 10 of 10 negative: p = 2 * 0.5**10
    neg, pos, p = sign_test(-np.arange(1, 11, dtype=float))
    assert (neg, pos) == (10, 0) and p == pytest.approx(2 * 0.5**10)
    # zeros are dropped; 1 vs 1 gives p = 1
    assert sign_test(np.array([0.0, -1.0, 1.0])) == (1, 1, pytest.approx(1.0))
    assert math.isnan(sign_test(np.zeros(3))[2])


def test_paired_compare_and_verdicts() -> None:
    a = np.array([1.0, 2.0, 3.0, 4.0])
    better = paired_compare(a - 0.5, a)
    assert better.n == 4 and better.mean_diff == pytest.approx(-0.5)
    assert (better.ci_low, better.ci_high) == pytest.approx((-0.5, -0.5))
    assert (better.n_a_lower, better.n_b_lower) == (4, 0) and better.direction == "a<b"
    worse = paired_compare(a + 0.5, a)
    mixed = paired_compare(np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    assert worse.direction == "a>b" and mixed.direction == "unclear"
    assert combine_verdicts([better, better]) == SUPPORTED
    assert combine_verdicts([better, worse]) == NOT_SUPPORTED
    assert combine_verdicts([better, mixed]) == INCONCLUSIVE
    assert combine_verdicts([better, None]) == INCONCLUSIVE
    assert combine_verdicts([]) == INCONCLUSIVE
    with pytest.raises(ValueError):
        paired_compare(np.zeros(2), np.zeros(3))


def test_compare_timings() -> None:
    fast = {"median": 1.0, "q1": 0.9, "q3": 1.1}
    slow = {"median": 2.0, "q1": 1.9, "q3": 2.1}
    wide = {"median": 1.5, "q1": 0.5, "q3": 2.5}
    assert compare_timings(fast, slow) == SUPPORTED
    assert compare_timings(slow, fast) == NOT_SUPPORTED
    assert compare_timings(fast, wide) == INCONCLUSIVE
    assert compare_timings(None, slow) == INCONCLUSIVE
    assert compare_timings({"median": 1.0}, {"median": 2.0}) == SUPPORTED


def test_tolerance() -> None:
    assert relative_difference(1.2, 1.0) == pytest.approx(0.2)
    assert outside_tolerance(1.2, 1.0, 0.10) is True
    assert outside_tolerance(1.05, 1.0, 0.10) is False
    assert outside_tolerance(1.10, 1.0, 0.10) is False  # on the boundary: not flagged
    assert outside_tolerance(float("nan"), 1.0, 0.10) is None
