"""Small statistics for the report: mean +/- sd, paired bootstrap CI, sign test, verdicts.

The unit of resampling of a claim is the test *image*. A sweep's split seeds draw their test
sets from the same pool of images, so one image can be tested under several seeds; its paired
values under those seeds are not independent draws. Each image's values are therefore averaged
over the seeds that tested it, one unit per distinct image: :func:`paired_compare_pooled_rms`
(the claims: the RMS error pooled over patches, each distinct image's squared errors and
patches averaged over its seeds) and :func:`paired_compare_images` (the mean of per-image
differences, :func:`image_differences`) bootstrap and sign-test those units.

A comparison decides a direction only on evidence it can bear (:data:`DECISION_RULE`): at least
:data:`MIN_IMAGES` distinct images, and the bootstrap CI and the sign test agreeing at level
:data:`ALPHA`; otherwise it is "unclear" and :attr:`PairedResult.reason` says why.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest

SUPPORTED = "supported"
NOT_SUPPORTED = "not supported"
INCONCLUSIVE = "inconclusive"

#: Two-sided level of both tests of a comparison: the bootstrap CI has coverage 1 - ALPHA and
#: the sign test must give p < ALPHA.
ALPHA = 0.05
#: Smallest number of units at which a two-sided sign test at ALPHA can reject at all: with n
#: units the smallest p is 2 * 0.5**n (every difference of one sign), below 0.05 from n = 6.
SIGN_TEST_MIN = next(n for n in range(1, 64) if 2 * 0.5**n < ALPHA)
#: Below about ten units a percentile bootstrap of a mean is unreliable: it resamples too few
#: values, so its interval is too narrow (one image gives a zero-width interval).
BOOTSTRAP_MIN = 10
#: Fewest distinct images a comparison needs to decide a direction: both tests must be usable.
MIN_IMAGES = max(SIGN_TEST_MIN, BOOTSTRAP_MIN)
#: Outcomes of one comparison (:attr:`PairedResult.outcome`): decided, or why not.
TOO_FEW = "too few images"
DISAGREE = "CI and sign test disagree"
NO_DIFFERENCE = "no difference shown"
OUTCOMES = ("a<b", "a>b", TOO_FEW, DISAGREE, NO_DIFFERENCE)
#: The decision rule in words, for the report (derived from the constants above).
DECISION_RULE = (
    f"a comparison says *a < b* only if it has at least {MIN_IMAGES} distinct images (a "
    f"two-sided sign test at {ALPHA:g} cannot reject below {SIGN_TEST_MIN}, and a percentile "
    f"bootstrap of a mean over fewer than {BOOTSTRAP_MIN} units is unreliable) and both tests "
    f"agree at the {ALPHA:g} level: the {100 * (1 - ALPHA):g}% bootstrap CI lies below 0 and "
    f"the sign test gives p < {ALPHA:g} with more images where a is lower (*a > b* the same "
    "way round); otherwise the comparison is undecided and says why (too few images, the CI "
    "and the sign test disagree, or neither shows a difference)"
)


@dataclass(frozen=True)
class MeanSD:
    """Mean, sample standard deviation (ddof=1; NaN for one value) and count of finite values."""

    mean: float
    sd: float
    n: int

    def format(self, digits: int = 3) -> str:
        """Return ``"m ± sd (n=k)"``, ``"m (n=1)"`` or ``"missing"``."""
        if self.n == 0:
            return "missing"
        if self.n == 1 or not np.isfinite(self.sd):
            return f"{self.mean:.{digits}f} (n=1)"
        return f"{self.mean:.{digits}f} ± {self.sd:.{digits}f} (n={self.n})"


def mean_sd(values: Iterable[float]) -> MeanSD:
    """Return mean and sample sd of the finite entries of ``values`` (shape (n,))."""
    x = np.asarray(list(values), dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return MeanSD(float("nan"), float("nan"), 0)
    sd = float(np.std(x, ddof=1)) if x.size > 1 else float("nan")
    return MeanSD(float(np.mean(x)), sd, int(x.size))


def bootstrap_mean_ci(
    diff: np.ndarray, n_resamples: int = 2000, confidence: float = 1.0 - ALPHA, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean of paired differences.

    Parameters
    ----------
    diff : np.ndarray
        Shape (n,): one difference per pair (NaNs are dropped).
    n_resamples : int
        Bootstrap resamples, drawn all at once (an (n_resamples, n) index array).
    confidence : float
        Two-sided coverage, e.g. 0.95.
    seed : int
        Seed of ``numpy.random.default_rng``: the same input gives the same interval.

    Returns
    -------
    (low, high) : tuple of float
        NaN, NaN for an empty input.
    """
    d = np.asarray(diff, dtype=float)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, d.size, size=(n_resamples, d.size))
    means = d[idx].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def sign_test(diff: np.ndarray) -> tuple[int, int, float]:
    """Two-sided sign test of paired differences (zeros dropped).

    Parameters
    ----------
    diff : np.ndarray
        Shape (n,).

    Returns
    -------
    (n_negative, n_positive, p_value) : tuple
        ``p_value`` is ``scipy.stats.binomtest(n_negative, n_negative + n_positive, 0.5)``,
        NaN when every difference is zero or the input is empty.
    """
    d = np.asarray(diff, dtype=float)
    d = d[np.isfinite(d)]
    neg, pos = int(np.sum(d < 0)), int(np.sum(d > 0))
    if neg + pos == 0:
        return neg, pos, float("nan")
    return neg, pos, float(binomtest(neg, neg + pos, 0.5).pvalue)


@dataclass(frozen=True)
class PairedResult:
    """Paired comparison of per-image errors, difference = a - b (negative: a is lower).

    Attributes
    ----------
    n : int
        Number of resampling units: distinct images for :func:`paired_compare_images`, pairs
        for :func:`paired_compare`.
    mean_diff : float
        The compared difference over all units: the mean of the units' differences
        (:func:`paired_compare`, :func:`paired_compare_images`) or the difference of the pooled
        RMS errors (:func:`paired_compare_pooled_rms`).
    ci_low, ci_high : float
        Percentile bootstrap CI of ``mean_diff``.
    n_a_lower, n_b_lower : int
        Units where a (b) has the lower error.
    p_sign : float
        Two-sided sign-test p-value over the units.
    n_pairs : int
        The (seed, image) pairs the units were made from (equal to ``n`` for plain pairs).
    alpha : float
        The level both tests were taken at: the CI has coverage ``1 - alpha``, the sign test
        must give ``p < alpha`` (:data:`ALPHA`, or ``ALPHA / k`` for one of k comparisons of
        a claim checked against it: :func:`combine_verdicts`).
    """

    n: int
    mean_diff: float
    ci_low: float
    ci_high: float
    n_a_lower: int
    n_b_lower: int
    p_sign: float
    n_pairs: int = -1
    alpha: float = ALPHA

    def __post_init__(self) -> None:
        if self.n_pairs < 0:
            object.__setattr__(self, "n_pairs", self.n)

    def _ci_says(self) -> str:
        if self.ci_high < 0:
            return "a<b"
        if self.ci_low > 0:
            return "a>b"
        return "unclear"

    def _sign_says(self) -> str:
        if not (math.isfinite(self.p_sign) and self.p_sign < self.alpha):
            return "unclear"
        if self.n_a_lower > self.n_b_lower:
            return "a<b"
        return "a>b" if self.n_b_lower > self.n_a_lower else "unclear"

    @property
    def direction(self) -> str:
        """``"a<b"``, ``"a>b"`` or ``"unclear"``, by :data:`DECISION_RULE`.

        A direction needs ``n >= MIN_IMAGES`` and the CI (below or above 0) and the sign test
        (p < :attr:`alpha`, the majority on that side) saying the same.
        """
        if self.n < MIN_IMAGES:
            return "unclear"
        ci, sign = self._ci_says(), self._sign_says()
        return ci if ci == sign else "unclear"

    @property
    def outcome(self) -> str:
        """:attr:`direction` when decided, else why not: one of :data:`OUTCOMES`."""
        if self.n < MIN_IMAGES:
            return TOO_FEW
        d, c, s = self.direction, self._ci_says(), self._sign_says()
        if d != "unclear":
            return d
        return NO_DIFFERENCE if c == s else DISAGREE

    @property
    def reason(self) -> str:
        """:attr:`outcome` in words, e.g. ``"too few images: n=3 < 10"``."""
        ci = f"CI [{self.ci_low:+.3g}, {self.ci_high:+.3g}]"
        sign = f"sign p={self.p_sign:.2g}" if math.isfinite(self.p_sign) else "sign p undefined"
        out = self.outcome
        if out == TOO_FEW:
            return f"too few images: n={self.n} < {MIN_IMAGES}"
        if out == DISAGREE:
            return (f"CI and sign test disagree: {ci} says {self._ci_says()}, {sign} says "
                    f"{self._sign_says()} (n={self.n})")  # fmt: skip
        if out == NO_DIFFERENCE:
            return f"no difference shown: {ci} spans 0, {sign} (n={self.n})"
        return f"{out}: {ci} and {sign} agree (n={self.n})"


def paired_compare(
    a: np.ndarray,
    b: np.ndarray,
    n_resamples: int = 2000,
    confidence: float = 1.0 - ALPHA,
    seed: int = 0,
) -> PairedResult:
    """Compare paired errors ``a`` and ``b`` (both shape (n,), same pairing order).

    Every pair is one resampling unit: use this only when the pairs are independent (one
    split); across split seeds use :func:`paired_compare_images`.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired arrays differ in shape: {a.shape} vs {b.shape}")
    d = a - b
    d = d[np.isfinite(d)]
    lo, hi = bootstrap_mean_ci(d, n_resamples, confidence, seed)
    neg, pos, p = sign_test(d)
    mean = float(d.mean()) if d.size else float("nan")
    return PairedResult(int(d.size), mean, lo, hi, neg, pos, p, alpha=1.0 - confidence)


@dataclass(frozen=True)
class ImageDifferences:
    """Paired differences averaged per image over the seeds that tested it.

    Attributes
    ----------
    stems : tuple of str
        Distinct images, sorted.
    diff : np.ndarray
        Shape (n_images,): mean over that image's (seed, image) pairs of a - b.
    n_seeds : np.ndarray
        Shape (n_images,) int: how many pairs (seeds) each image had.
    """

    stems: tuple[str, ...]
    diff: np.ndarray
    n_seeds: np.ndarray

    @property
    def n_images(self) -> int:
        """Number of distinct images."""
        return len(self.stems)

    @property
    def n_pairs(self) -> int:
        """Number of (seed, image) pairs the means were made from."""
        return int(self.n_seeds.sum())


def _per_image_means(
    keys: np.ndarray, *values: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Group (seed, image) pairs by image: the distinct images (sorted), how many pairs each
    had, and each of ``values`` (shape (n_pairs,)) averaged over an image's pairs."""
    uniq, inverse = np.unique(keys.astype(str), return_inverse=True)
    counts = np.bincount(inverse, minlength=uniq.size)
    means = [np.bincount(inverse, weights=v, minlength=uniq.size) / counts for v in values]
    return uniq, counts, means


def image_differences(stems: Sequence[str], a: np.ndarray, b: np.ndarray) -> ImageDifferences:
    """Average the paired differences a - b of each image over its pairs.

    Parameters
    ----------
    stems : sequence of str
        Shape (n_pairs,): the image of each (seed, image) pair.
    a, b : np.ndarray
        Shape (n_pairs,): the two variants' errors of that image under that pair's seed.
        Pairs where either is not finite are dropped first.

    Returns
    -------
    ImageDifferences
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    keys = np.asarray([str(s) for s in stems], dtype=object)
    if not (a.shape == b.shape == keys.shape) or a.ndim != 1:
        raise ValueError(
            f"stems, a and b must share one 1-D shape: {keys.shape}, {a.shape}, {b.shape}"
        )
    d = a - b
    ok = np.isfinite(d)
    d, keys = d[ok], keys[ok]
    if d.size == 0:
        return ImageDifferences((), np.zeros(0), np.zeros(0, dtype=int))
    uniq, counts, (mean,) = _per_image_means(keys, d)
    return ImageDifferences(tuple(str(u) for u in uniq), mean, counts.astype(int))


def paired_compare_images(
    stems: Sequence[str],
    a: np.ndarray,
    b: np.ndarray,
    n_resamples: int = 2000,
    confidence: float = 1.0 - ALPHA,
    seed: int = 0,
) -> PairedResult:
    """Paired comparison with the image as the unit of resampling.

    Each image's differences a - b are first averaged over the seeds (pairs) that tested it
    (:func:`image_differences`); the percentile bootstrap CI of the mean (``n_resamples``
    resamples of the distinct images, ``numpy.random.default_rng(seed)``) and the two-sided
    sign test are then taken over those per-image means, so an image tested under five seeds
    counts once, not five times.

    Parameters
    ----------
    stems, a, b : see :func:`image_differences`.

    Returns
    -------
    PairedResult
        ``n`` = distinct images, ``n_pairs`` = (seed, image) pairs used.
    """
    img = image_differences(stems, a, b)
    lo, hi = bootstrap_mean_ci(img.diff, n_resamples, confidence, seed)
    neg, pos, p = sign_test(img.diff)
    mean = float(img.diff.mean()) if img.n_images else float("nan")
    return PairedResult(img.n_images, mean, lo, hi, neg, pos, p, img.n_pairs, 1.0 - confidence)


def paired_compare_pooled_rms(
    stems: Sequence[str],
    a: np.ndarray,
    b: np.ndarray,
    n_patches: np.ndarray,
    n_resamples: int = 2000,
    confidence: float = 1.0 - ALPHA,
    seed: int = 0,
) -> PairedResult:
    """Paired comparison of two RMS errors pooled over patches, the image as the unit.

    The compared quantity is an RMS error pooled over the test patches,
    ``sqrt(sum_i e_i / sum_i n_i)`` over the distinct images i, with ``e_i = n_i rms_i^2`` the
    image's sum of squared errors and ``n_i`` its patches, each averaged over the seeds (pairs)
    that tested the image: an image tested under five seeds counts once. (A table that averages
    each seed's pooled RMS over the seeds weighs an image by the seeds that tested it instead;
    the two agree when every image is tested once.) The difference is a's
    pooled RMS minus b's over the same images; the percentile bootstrap CI resamples the
    distinct images (``n_resamples`` resamples, ``numpy.random.default_rng(seed)``) and pools
    each resample afresh. The sign test is over the images' ``e_a - e_b``: the sign of an
    image's contribution to the pooled difference. An image with more patches weighs more, as
    it does in the pooled RMS; the mean of per-image RMS values can differ from it in sign.

    Parameters
    ----------
    stems : sequence of str
        Shape (n_pairs,): the image of each (seed, image) pair.
    a, b : np.ndarray
        Shape (n_pairs,): the two variants' RMS errors of that image under that seed.
    n_patches : np.ndarray
        Shape (n_pairs,): the patches the image's RMS is over (> 0).
    n_resamples, confidence, seed
        As in :func:`paired_compare_images`.

    Returns
    -------
    PairedResult
        ``n`` = distinct images, ``n_pairs`` = (seed, image) pairs used, ``mean_diff`` = the
        pooled RMS difference over all of them. Pairs with a non-finite value or no patches are
        dropped first.

    Raises
    ------
    ValueError
        If the four inputs do not share one 1-D shape.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    w = np.asarray(n_patches, dtype=float)
    keys = np.asarray([str(s) for s in stems], dtype=object)
    if not (a.shape == b.shape == w.shape == keys.shape) or a.ndim != 1:
        raise ValueError(
            f"stems, a, b and n_patches must share one 1-D shape: {keys.shape}, {a.shape}, "
            f"{b.shape}, {w.shape}"
        )
    ok = np.isfinite(a) & np.isfinite(b) & np.isfinite(w) & (w > 0)
    a, b, w, keys = a[ok], b[ok], w[ok], keys[ok]
    alpha = 1.0 - confidence
    if a.size == 0:
        nan = float("nan")
        return PairedResult(0, nan, nan, nan, 0, 0, nan, 0, alpha)
    uniq, _, (ea, eb, n) = _per_image_means(keys, w * a * a, w * b * b, w)

    def pooled_diff(idx: np.ndarray) -> np.ndarray:
        tot = n[idx].sum(axis=-1)
        return np.sqrt(ea[idx].sum(axis=-1) / tot) - np.sqrt(eb[idx].sum(axis=-1) / tot)

    rng = np.random.default_rng(seed)
    diffs = pooled_diff(rng.integers(0, uniq.size, size=(n_resamples, uniq.size)))
    lo, hi = np.quantile(diffs, [alpha / 2.0, 1.0 - alpha / 2.0])
    neg, pos, p = sign_test(ea - eb)
    mean = float(pooled_diff(np.arange(uniq.size)))
    return PairedResult(uniq.size, mean, float(lo), float(hi), neg, pos, p, int(a.size), alpha)


def combine_verdicts(
    results: Sequence[PairedResult | None],
    corrected: Sequence[PairedResult | None] | None = None,
) -> str:
    """Verdict of a claim "a is lower than b" over its k comparisons (e.g. environments).

    Supported if every comparison exists and says ``a<b`` (:attr:`PairedResult.direction`, by
    :data:`DECISION_RULE`): all k must hold, so each is taken at :data:`ALPHA` (an
    intersection-union test needs no correction). Not supported if some comparison says
    ``a>b`` at ``ALPHA / k`` (Bonferroni: any one of k tests at ALPHA would contradict a true
    claim more often than ALPHA); ``corrected`` holds the same comparisons taken at that
    level. Inconclusive otherwise: a comparison undecided (too few images, CI and sign test
    disagree or both see no difference, or ``a>b`` only at ALPHA) or missing.

    Raises
    ------
    ValueError
        If k > 1 and ``corrected`` is not the k comparisons at ``ALPHA / k`` or below.
    """
    k = len(results)
    if corrected is None and k <= 1:
        corrected = results
    if (
        corrected is None
        or len(corrected) != k
        or any(r is not None and r.alpha > ALPHA / k * (1 + 1e-9) for r in corrected)
    ):
        raise ValueError(f"a claim of {k} comparisons needs them at the level {ALPHA:g}/{k} too")
    if any(r is not None and r.direction == "a>b" for r in corrected):
        return NOT_SUPPORTED
    if results and all(r is not None and r.direction == "a<b" for r in results):
        return SUPPORTED
    return INCONCLUSIVE


#: How a claim of several comparisons is decided, in words, for the report.
CLAIM_RULE = (
    "a claim of k comparisons is *supported* only if every one says a < b at the "
    f"{ALPHA:g} level (all must hold, so no correction is needed); *not supported* if some "
    f"comparison says a > b at the Bonferroni level {ALPHA:g}/k (its CI at 1 - {ALPHA:g}/k "
    f"above 0 and its sign test p < {ALPHA:g}/k): any one of k comparisons at {ALPHA:g} "
    f"would contradict a true claim more often than {ALPHA:g}; *inconclusive* otherwise"
)


#: Rounds of an interleaved timing (:func:`compare_timing_rounds`): each half of them must be
#: able to decide a direction on its own, with twice the :data:`MIN_IMAGES` units a decision
#: needs, since one depth map's time varies by 10-20 % from round to round on a small machine.
TIMING_ROUNDS = 4 * MIN_IMAGES
#: The clock an interleaved timing must be taken with (a name in :mod:`time`): the process's CPU
#: seconds, so that time spent waiting for a core another process holds does not count.
TIMING_CLOCK = "process_time"
#: The timing decision rule in words, for the report (derived from the constants above).
TIMING_RULE = (
    f"every variant is timed once per round (CPU seconds of the benchmark process, "
    f"`time.{TIMING_CLOCK}`, one thread), in a seeded random order within each of {TIMING_ROUNDS} rounds, so a slow "
    "spell of the machine falls on all variants alike; a "
    "comparison is the paired per-round difference of log times, decided by the rule of the "
    f"RMS claims with the round as the unit (at least {MIN_IMAGES} rounds, the bootstrap CI and "
    f"the sign test agreeing at {ALPHA:g}), and it says *a faster* or *b faster* only if all "
    f"rounds and each half of them ({TIMING_ROUNDS // 2} rounds, one after the other) decide "
    "the same way (variants are compared within one feature set's timing only)"
)


@dataclass(frozen=True)
class TimingComparison:
    """Interleaved paired timing of a against b, by :data:`TIMING_RULE`.

    Attributes
    ----------
    all_rounds, first_half, second_half : PairedResult
        Paired comparisons of log seconds (a - b) over all rounds and over each half in time.
    ratio : float
        exp of the mean log difference over all rounds: a's time as a fraction of b's.
    """

    all_rounds: PairedResult
    first_half: PairedResult
    second_half: PairedResult
    ratio: float

    @property
    def direction(self) -> str:
        """``"a<b"`` (a faster), ``"a>b"`` or ``"unclear"``: all three must decide alike."""
        d = {self.all_rounds.direction, self.first_half.direction, self.second_half.direction}
        return d.pop() if len(d) == 1 else "unclear"

    @property
    def reason(self) -> str:
        """The decision in words, e.g. ``"a<b over all 40 rounds and in each half"``."""
        n = self.all_rounds.n
        halves = f"{self.first_half.direction} then {self.second_half.direction}"
        if self.direction != "unclear":
            return f"{self.direction} over all {n} rounds and in each half"
        if self.all_rounds.direction == "unclear":
            return f"undecided over all {n} rounds ({self.all_rounds.reason}); halves: {halves}"
        return f"{self.all_rounds.direction} over all {n} rounds, but the halves say {halves}"


def compare_timing_rounds(
    a: Sequence[float],
    b: Sequence[float],
    n_resamples: int = 2000,
    seed: int = 0,
    alpha: float = ALPHA,
) -> TimingComparison:
    """Compare two variants timed in the same interleaved rounds (seconds, round order).

    Parameters
    ----------
    a, b : sequence of float
        Shape (n_rounds,): the seconds of a and of b in each round, in the order the rounds ran.
    n_resamples, seed : int
        Of the bootstrap (:func:`bootstrap_mean_ci`).
    alpha : float
        The level of each part's tests (:attr:`PairedResult.alpha`).

    Returns
    -------
    TimingComparison

    Raises
    ------
    ValueError
        If the rounds differ in number, or a time is not finite and positive.
    """
    ta = np.asarray(a, dtype=float)
    tb = np.asarray(b, dtype=float)
    if ta.shape != tb.shape or ta.ndim != 1:
        raise ValueError(f"interleaved rounds differ in shape: {ta.shape} vs {tb.shape}")
    if not (np.all(np.isfinite(ta)) and np.all(np.isfinite(tb)) and ta.min(initial=1) > 0
            and tb.min(initial=1) > 0):  # fmt: skip
        raise ValueError("interleaved round times must be finite and positive seconds")
    la, lb = np.log(ta), np.log(tb)
    h = ta.size // 2

    def part(sl: slice) -> PairedResult:
        return paired_compare(la[sl], lb[sl], n_resamples, 1.0 - alpha, seed)

    whole = part(slice(None))
    ratio = float(np.exp(whole.mean_diff)) if ta.size else float("nan")
    return TimingComparison(whole, part(slice(0, h)), part(slice(h, None)), ratio)


def relative_difference(replicated: float, published: float) -> float:
    """Return (replicated - published) / published (NaN if either is missing or published is 0)."""
    if replicated is None or published is None or not np.isfinite(replicated) or published == 0:
        return float("nan")
    return (replicated - published) / published


def outside_tolerance(replicated: float, published: float, tolerance: float) -> bool | None:
    """True if ``replicated`` is more than ``tolerance`` (relative) away from ``published``.

    None when the replicated value is missing.
    """
    r = relative_difference(replicated, published)
    if not np.isfinite(r):
        return None
    return bool(abs(r) > tolerance + 1e-12)
