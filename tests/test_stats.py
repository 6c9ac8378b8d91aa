"""Statistics of the report on tiny, hand-checkable inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from replication.report.stats import (
    ALPHA,
    INCONCLUSIVE,
    MIN_IMAGES,
    NOT_SUPPORTED,
    SUPPORTED,
    TIMING_ROUNDS,
    bootstrap_mean_ci,
    combine_verdicts,
    compare_timing_rounds,
    image_differences,
    mean_sd,
    outside_tolerance,
    paired_compare,
    paired_compare_images,
    paired_compare_pooled_rms,
    relative_difference,
    sign_test,
)
from tests.benchmarks.interleave import interleaved_rounds

# 3 images x 2 seeds, by hand. Image A was tested under seeds 0 and 1, B under seed 0 only,
# C under seeds 0 and 1: five (seed, image) pairs from three distinct images.
#   pair            a     b     a - b
#   seed 0, A      1.0   1.2    -0.2
#   seed 0, B      2.0   2.1    -0.1
#   seed 0, C      3.2   3.0    +0.2
#   seed 1, A      1.0   1.4    -0.4
#   seed 1, C      3.4   3.0    +0.4
# per image: A (-0.2 - 0.4) / 2 = -0.3, B -0.1, C (+0.2 + 0.4) / 2 = +0.3
# mean over images: (-0.3 - 0.1 + 0.3) / 3 = -0.1 / 3; mean over pairs: -0.1 / 5 (not used)
HAND_STEMS = ["A", "B", "C", "A", "C"]
HAND_A = np.array([1.0, 2.0, 3.2, 1.0, 3.4])
HAND_B = np.array([1.2, 2.1, 3.0, 1.4, 3.0])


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
    a = np.arange(1.0, 11.0)  # ten pairs: MIN_IMAGES, so a direction can be decided
    better = paired_compare(a - 0.5, a)
    assert better.n == 10 and better.mean_diff == pytest.approx(-0.5)
    assert (better.ci_low, better.ci_high) == pytest.approx((-0.5, -0.5))
    # sign test: 10 of 10 lower, p = 2 * 0.5**10 < 0.05; CI below 0: both say a<b
    assert (better.n_a_lower, better.n_b_lower) == (10, 0) and better.direction == "a<b"
    worse = paired_compare(a + 0.5, a)
    mixed = paired_compare(np.r_[np.ones(5), np.zeros(5)], np.r_[np.zeros(5), np.ones(5)])
    assert worse.direction == "a>b" and mixed.direction == "unclear"

    def at_half(r):  # the same comparison at the Bonferroni level of two: ALPHA / 2
        return paired_compare(r.mean_diff + a, a, confidence=1 - ALPHA / 2)

    strict = [at_half(better), at_half(worse)]
    assert combine_verdicts([better, better], [strict[0]] * 2) == SUPPORTED
    assert combine_verdicts([better, worse], strict) == NOT_SUPPORTED
    mixed2 = paired_compare(np.r_[np.ones(5), np.zeros(5)], np.r_[np.zeros(5), np.ones(5)],
                            confidence=1 - ALPHA / 2)  # fmt: skip
    assert combine_verdicts([better, mixed], [strict[0], mixed2]) == INCONCLUSIVE
    assert combine_verdicts([better, None], [strict[0], None]) == INCONCLUSIVE
    assert combine_verdicts([]) == INCONCLUSIVE and combine_verdicts([worse]) == NOT_SUPPORTED
    with pytest.raises(ValueError, match=r"0\.05/2"):  # two comparisons, each at 0.05 only
        combine_verdicts([better, worse])
    with pytest.raises(ValueError, match=r"0\.05/2"):
        combine_verdicts([better, worse], [better, worse])
    with pytest.raises(ValueError):
        paired_compare(np.zeros(2), np.zeros(3))


def _drift(n: int) -> np.ndarray:
    """A machine that slows down by half over the rounds (the same for every variant)."""
    return 1.0 + 0.5 * np.arange(n) / n


def test_interleaved_timing_cancels_a_drift_back_to_back_timing_would_read_as_a_difference():
    n = TIMING_ROUNDS
    slow = _drift(n)
    a, b = 0.98 * slow, 1.00 * slow  # a 2 % faster in every round
    c = compare_timing_rounds(a, b)
    assert c.direction == "a<b" and c.ratio == pytest.approx(0.98)
    assert compare_timing_rounds(b, a).direction == "a>b"
    assert "in each half" in c.reason
    # the same times paired across the drift (a's slow rounds against b's fast ones) show none
    back_to_back = compare_timing_rounds(np.sort(a)[::-1], np.sort(b))
    assert back_to_back.direction != "a<b"


def test_interleaved_timing_needs_both_halves_to_agree():
    n = TIMING_ROUNDS
    h = n // 2
    # a 20 % faster in every round of the first half; in the second 1 % faster in half the
    # rounds and 1 % slower in the others: all rounds say a<b, the second half does not
    m = n - h
    second = np.array([0.99] * (m // 2) + [1.01] * (m - m // 2))
    a = np.r_[np.full(h, 0.8), second]
    b = np.ones(n)
    c = compare_timing_rounds(a, b)
    assert c.all_rounds.direction == "a<b" and c.first_half.direction == "a<b"
    assert c.second_half.direction == "unclear"
    assert c.direction == "unclear" and "halves say" in c.reason
    # noise with no difference
    rng = np.random.default_rng(0)
    noise = compare_timing_rounds(1 + 0.01 * rng.random(n), 1 + 0.01 * rng.random(n))
    assert noise.direction == "unclear" and noise.reason.startswith("undecided")


def test_interleaved_timing_refuses_bad_rounds():
    with pytest.raises(ValueError, match="shape"):
        compare_timing_rounds([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="positive"):
        compare_timing_rounds([1.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="positive"):
        compare_timing_rounds([1.0, float("nan")], [1.0, 1.0])


def test_too_few_rounds_decide_nothing():
    few = MIN_IMAGES - 1
    assert compare_timing_rounds(np.full(few, 0.5), np.ones(few)).direction == "unclear"


def test_interleaved_rounds_time_every_call_once_per_round_in_a_seeded_order():
    calls: list[str] = []
    funcs = {k: (lambda k=k: calls.append(k)) for k in "abc"}
    times = interleaved_rounds(funcs, rounds=4, seed=3, warmup=1)
    assert {k: len(v) for k, v in times.items()} == {"a": 4, "b": 4, "c": 4}
    assert all(t >= 0 for v in times.values() for t in v)
    rounds = [calls[i : i + 3] for i in range(0, len(calls), 3)]
    assert len(rounds) == 5 and all(sorted(r) == ["a", "b", "c"] for r in rounds)
    assert len({tuple(r) for r in rounds}) > 1  # the order changes between rounds
    calls2: list[str] = []
    interleaved_rounds({k: (lambda k=k: calls2.append(k)) for k in "abc"}, 4, seed=3)
    assert calls2 == calls
    with pytest.raises(ValueError):
        interleaved_rounds({}, 3)
    with pytest.raises(ValueError):
        interleaved_rounds(funcs, 0)


def test_tolerance() -> None:
    assert relative_difference(1.2, 1.0) == pytest.approx(0.2)
    assert outside_tolerance(1.2, 1.0, 0.10) is True
    assert outside_tolerance(1.05, 1.0, 0.10) is False
    assert outside_tolerance(1.10, 1.0, 0.10) is False  # on the boundary: not flagged
    assert outside_tolerance(float("nan"), 1.0, 0.10) is None


def test_image_differences_by_hand() -> None:
    img = image_differences(HAND_STEMS, HAND_A, HAND_B)
    assert img.stems == ("A", "B", "C")
    assert img.diff == pytest.approx([-0.3, -0.1, 0.3])
    assert img.n_seeds.tolist() == [2, 1, 2]
    assert (img.n_images, img.n_pairs) == (3, 5)
    # a pair with a missing error is dropped before averaging
    a = HAND_A.copy()
    a[3] = np.nan  # seed 1, A
    img = image_differences(HAND_STEMS, a, HAND_B)
    assert img.diff == pytest.approx([-0.2, -0.1, 0.3]) and img.n_pairs == 4
    empty = image_differences([], np.zeros(0), np.zeros(0))
    assert empty.n_images == 0 and empty.n_pairs == 0
    with pytest.raises(ValueError):
        image_differences(["A"], np.zeros(2), np.zeros(2))


def test_paired_compare_images_by_hand() -> None:
    res = paired_compare_images(HAND_STEMS, HAND_A, HAND_B, n_resamples=20000, seed=0)
    assert (res.n, res.n_pairs) == (3, 5)
    assert res.mean_diff == pytest.approx(-0.1 / 3)
    # sign test over the 3 images: 2 where a is lower, 1 where b is; p = P(|X - 1.5| >= 0.5)
    # for X ~ Binomial(3, 1/2) = 1
    assert (res.n_a_lower, res.n_b_lower) == (2, 1) and res.p_sign == pytest.approx(1.0)
    # Percentile bootstrap over 3 distinct values: of the 27 equally likely resamples, one is
    # (A, A, A) with mean -0.3 and one (C, C, C) with mean +0.3, each 1/27 = 3.7% > 2.5%, so
    # the 95% interval is exactly [-0.3, +0.3] once the resamples are many.
    assert (res.ci_low, res.ci_high) == pytest.approx((-0.3, 0.3))
    assert res.direction == "unclear"
    # the same with the pairs as units would count 5 observations (what the report no longer does)
    pairs = paired_compare(HAND_A, HAND_B)
    assert (pairs.n, pairs.n_pairs, pairs.n_a_lower, pairs.n_b_lower) == (5, 5, 3, 2)
    assert pairs.mean_diff == pytest.approx(-0.1 / 5)


def test_paired_compare_images_resamples_images() -> None:
    """The bootstrap resamples the per-image means, with the given seed."""
    img = image_differences(HAND_STEMS, HAND_A, HAND_B)
    res = paired_compare_images(HAND_STEMS, HAND_A, HAND_B, n_resamples=300, seed=7)
    assert (res.ci_low, res.ci_high) == bootstrap_mean_ci(img.diff, n_resamples=300, seed=7)
    again = paired_compare_images(HAND_STEMS, HAND_A, HAND_B, n_resamples=300, seed=7)
    assert again == res
    # one image counts once however many seeds tested it: repeating A's pairs changes nothing
    more = paired_compare_images([*HAND_STEMS, "A", "A"], np.r_[HAND_A, 1.0, 1.0],
                                 np.r_[HAND_B, 1.2, 1.4], n_resamples=300, seed=7)  # fmt: skip
    assert more.n == 3 and more.n_pairs == 7 and more.mean_diff == pytest.approx(res.mean_diff)


def test_paired_compare_images_clear_direction() -> None:
    stems = [f"s{i}" for i in range(10)] * 2  # ten images, each tested under two seeds
    better = paired_compare_images(stems, np.full(20, 1.0), np.full(20, 1.5))
    assert better.direction == "a<b" and better.n == 10 and better.n_pairs == 20
    assert (better.ci_low, better.ci_high) == pytest.approx((-0.5, -0.5))
    # the same pairs over three images: as clear a difference, too few images to decide
    few = paired_compare_images(["x", "y", "z"] * 2, np.full(6, 1.0), np.full(6, 1.5))
    assert few.n == 3 and few.direction == "unclear"
    none = paired_compare_images([], np.zeros(0), np.zeros(0))
    assert none.n == 0 and math.isnan(none.mean_diff) and none.direction == "unclear"


# ---------------------------------------------------------------- interleaved timing properties

_seconds = st.floats(min_value=1e-3, max_value=10.0, allow_nan=False)
_rounds = st.lists(st.tuples(_seconds, _seconds, st.floats(0.2, 5.0)), min_size=1, max_size=60)


@settings(max_examples=60, deadline=None)
@given(_rounds)
def test_a_slow_spell_shared_by_a_round_never_changes_the_decision(rounds) -> None:
    """Scaling both variants of a round by the same factor (the machine slowing down for that
    round) leaves every per-round log difference, so the decision, as it was."""
    a, b, slow = (np.array(x) for x in zip(*rounds, strict=True))
    plain, drifted = compare_timing_rounds(a, b), compare_timing_rounds(a * slow, b * slow)
    assert drifted.direction == plain.direction
    assert drifted.ratio == pytest.approx(plain.ratio, rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(_rounds)
def test_swapping_the_variants_swaps_the_decision(rounds) -> None:
    a, b, _ = (np.array(x) for x in zip(*rounds, strict=True))
    flip = {"a<b": "a>b", "a>b": "a<b", "unclear": "unclear"}
    ab, ba = compare_timing_rounds(a, b), compare_timing_rounds(b, a)
    assert ba.direction == flip[ab.direction]
    assert ab.ratio * ba.ratio == pytest.approx(1.0, rel=1e-9)


def test_one_contradiction_of_several_counts_only_at_the_bonferroni_level() -> None:
    """Twelve images, a higher on ten of them: the sign test gives p = 0.039 (< 0.05, not
    < 0.025), so it contradicts a one-comparison claim but not one of two comparisons."""
    b = np.arange(1.0, 13.0)
    a = b + np.r_[np.full(10, 0.5), -0.1, -0.1]
    one = paired_compare(a, b)
    assert one.p_sign == pytest.approx(2 * sum(math.comb(12, k) for k in range(11, 13)) / 2**12
                                       + 2 * math.comb(12, 10) / 2**12)  # fmt: skip
    assert one.direction == "a>b" and combine_verdicts([one]) == NOT_SUPPORTED
    strict = paired_compare(a, b, confidence=1 - ALPHA / 2)
    assert strict.alpha == pytest.approx(ALPHA / 2) and strict.direction == "unclear"
    fine = paired_compare(b - 0.5, b)
    fine_strict = paired_compare(b - 0.5, b, confidence=1 - ALPHA / 2)
    assert combine_verdicts([fine, one], [fine_strict, strict]) == INCONCLUSIVE


def test_pooled_rms_weighs_images_by_their_patches() -> None:
    """Image 1: one patch, a's error 1, b's 0; image 2: three patches, a's 0, b's 1. Pooled:
    a = sqrt(1 / 4) = 0.5, b = sqrt(3 / 4); the per-image means would tie."""
    res = paired_compare_pooled_rms(["p", "q"], np.array([1.0, 0.0]), np.array([0.0, 1.0]),
                                    np.array([1, 3]))  # fmt: skip
    assert res.mean_diff == pytest.approx(0.5 - math.sqrt(0.75))
    assert (res.n, res.n_pairs, res.n_a_lower, res.n_b_lower) == (2, 2, 1, 1)
    # seeds average an image's squared errors and patches before pooling: image p under two
    # seeds (errors 1 and 0 for a) counts once, with the mean of its squared-error sums
    twice = paired_compare_pooled_rms(["p", "p", "q"], np.array([1.0, 0.0, 0.0]),
                                      np.zeros(3), np.array([1, 1, 3]))  # fmt: skip
    assert (twice.n, twice.n_pairs) == (2, 3)
    assert twice.mean_diff == pytest.approx(math.sqrt(0.5 / 4))
    with pytest.raises(ValueError, match="one 1-D shape"):
        paired_compare_pooled_rms(["p"], np.zeros(1), np.zeros(1), np.ones(2))


def test_pooled_rms_can_reverse_the_mean_of_per_image_errors() -> None:
    """Sixty images: a's error 0.1 on 54 and 0.6 on 6, b's 0.2 on all. Per image a is lower
    on 54 (mean difference -0.05), but pooled a is sqrt((54 * 0.01 + 6 * 0.36) / 60) =
    sqrt(0.045) > 0.2: the comparison must not say a < b."""
    stems = [f"i{k}" for k in range(60)]
    a = np.r_[np.full(54, 0.1), np.full(6, 0.6)]
    b = np.full(60, 0.2)
    assert paired_compare_images(stems, a, b).direction == "a<b"  # the mean of per-image RMS
    res = paired_compare_pooled_rms(stems, a, b, np.full(60, 300))
    assert res.mean_diff == pytest.approx(math.sqrt(0.045) - 0.2)
    assert (res.n_a_lower, res.n_b_lower) == (54, 6) and res.direction != "a<b"
