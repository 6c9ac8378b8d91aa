"""A claim is decided only on evidence it can bear: enough images, CI and sign test agreeing.

Every input is tiny and checked by hand (rliable style): constant differences have a
zero-width bootstrap interval at their value; the sign test over n units with k of one sign
has p = 2 * P(X >= max(k, n - k)), X ~ Binomial(n, 1/2).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from replication.report import tables
from replication.report.stats import (
    ALPHA,
    BOOTSTRAP_MIN,
    DECISION_RULE,
    DISAGREE,
    INCONCLUSIVE,
    MIN_IMAGES,
    NO_DIFFERENCE,
    NOT_SUPPORTED,
    SIGN_TEST_MIN,
    SUPPORTED,
    TOO_FEW,
    combine_verdicts,
    paired_compare,
    paired_compare_images,
)


def _stems(n: int) -> list[str]:
    return [f"img{i:02d}" for i in range(n)]


def test_minimum_is_derived_from_the_tests() -> None:
    # a two-sided sign test at 0.05 rejects at all only when 2 * 0.5**n < 0.05: n = 6
    # (2 / 64 = 0.031; n = 5 gives 2 / 32 = 0.0625)
    assert ALPHA == 0.05 and SIGN_TEST_MIN == 6
    assert MIN_IMAGES == max(SIGN_TEST_MIN, BOOTSTRAP_MIN) == 10
    assert f"at least {MIN_IMAGES} distinct images" in DECISION_RULE
    assert f"cannot reject below {SIGN_TEST_MIN}" in DECISION_RULE


def test_one_image_tested_three_times_decides_nothing() -> None:
    """The issue's input: three seeds of one image, a visibly lower error each time."""
    res = paired_compare_images(["x"] * 3, np.array([0.50, 0.51, 0.52]), np.full(3, 0.6))
    # one image, mean difference (-0.10 - 0.09 - 0.08) / 3 = -0.09; its bootstrap interval
    # has zero width at -0.09; the sign test over one unit has p = 1
    assert (res.n, res.n_pairs) == (1, 3)
    assert (res.ci_low, res.ci_high) == pytest.approx((-0.09, -0.09))
    assert res.p_sign == pytest.approx(1.0)
    assert res.direction == "unclear" and res.outcome == TOO_FEW
    assert res.reason == f"too few images: n=1 < {MIN_IMAGES}"
    # two such comparisons (two environments) were once enough for "supported"
    strict = paired_compare_images(["x"] * 3, np.array([0.50, 0.51, 0.52]), np.full(3, 0.6),
                                   confidence=1 - ALPHA / 2)  # fmt: skip
    assert combine_verdicts([res, res], [strict, strict]) == INCONCLUSIVE


@pytest.mark.parametrize("n", [1, 2, 5, 6, 9])
def test_below_the_minimum_even_a_perfect_difference_is_undecided(n: int) -> None:
    res = paired_compare_images(_stems(n), np.zeros(n), np.ones(n))
    assert (res.ci_low, res.ci_high) == (-1.0, -1.0) and res.n_a_lower == n
    assert res.p_sign == pytest.approx(2 * 0.5**n)  # < 0.05 from n = 6 on
    assert res.outcome == TOO_FEW and combine_verdicts([res]) == INCONCLUSIVE


def test_at_the_minimum_agreeing_tests_decide() -> None:
    n = MIN_IMAGES
    better = paired_compare_images(_stems(n), np.zeros(n), np.ones(n))
    worse = paired_compare_images(_stems(n), np.ones(n), np.zeros(n))
    # CI [-1, -1]; sign: 10 of 10, p = 2 / 1024
    assert better.p_sign == pytest.approx(2 / 1024) and better.outcome == "a<b"
    assert worse.outcome == "a>b"
    # at 0.05 / 2 the sign test's p = 2 / 1024 still rejects: a contradiction of two
    worse2 = paired_compare_images(_stems(n), np.ones(n), np.zeros(n), confidence=1 - ALPHA / 2)
    better2 = paired_compare_images(_stems(n), np.zeros(n), np.ones(n), confidence=1 - ALPHA / 2)
    assert combine_verdicts([better, better], [better2, better2]) == SUPPORTED
    assert combine_verdicts([better, worse], [better2, worse2]) == NOT_SUPPORTED
    assert better.reason.startswith("a<b: CI [-1, -1] and sign p=0.002 agree")


def test_ci_below_zero_but_sign_test_not_significant() -> None:
    """Seven images much lower, three slightly higher: the mean says a<b, the count does not.

    Bootstrap: a resample's mean is >= 0 only if it draws no -1 at all (9 x 0.01 < 1), with
    probability 0.3**10 = 6e-6, so the 97.5% quantile is below 0. Sign test: 7 of 10,
    p = 2 * (120 + 45 + 10 + 1) / 1024 = 0.34375.
    """
    d = np.r_[np.full(7, -1.0), np.full(3, 0.01)]
    res = paired_compare(d, np.zeros(10))
    assert res.ci_high < 0
    assert res.p_sign == pytest.approx(352 / 1024)
    assert res.outcome == DISAGREE and res.direction == "unclear"
    assert "CI and sign test disagree" in res.reason and "says a<b" in res.reason
    assert combine_verdicts([res]) == INCONCLUSIVE


def test_sign_test_significant_but_ci_spans_zero() -> None:
    """Nine images slightly lower, one much higher.

    Sign test: 9 of 10, p = 2 * (10 + 1) / 1024 = 0.0215 < 0.05 (a<b). Bootstrap: a resample
    without the +1 (probability 0.9**10 = 0.35 > 0.025) has mean -0.01, so the 2.5% quantile
    is -0.01; one with it (0.65) has a mean >= -0.009 + 0.1 > 0, so the 97.5% quantile is > 0.
    """
    d = np.r_[np.full(9, -0.01), 1.0]
    res = paired_compare(d, np.zeros(10))
    assert res.p_sign == pytest.approx(22 / 1024)
    assert res.ci_low == pytest.approx(-0.01) and res.ci_high > 0
    assert res.outcome == DISAGREE and combine_verdicts([res]) == INCONCLUSIVE


def test_no_difference() -> None:
    d = np.r_[np.full(5, -1.0), np.full(5, 1.0)]  # sign p = 1, CI around 0
    res = paired_compare(d, np.zeros(10))
    assert res.ci_low < 0 < res.ci_high and res.p_sign == pytest.approx(1.0)
    assert res.outcome == NO_DIFFERENCE and combine_verdicts([res]) == INCONCLUSIVE


def _frame(n_images: int, envs: tuple[str, ...]) -> pd.DataFrame:
    """Per-image rows of two variants: haze lower by 0.1 on every image of every env."""
    rows = []
    for env in envs:
        for i in range(n_images):
            for cue, v in (("haze", 1.0), ("texture_energy", 1.1)):
                rows.append({"cue": cue, "features": "default", "protocol": "random",
                             "seed": 0, "stem": f"{env}{i}", "category": env,
                             "rms_ln": v, "n_patches": 100})  # fmt: skip
    return pd.DataFrame(rows)


def test_report_verdict_and_evidence_say_why(monkeypatch: pytest.MonkeyPatch) -> None:
    """_rms_verdict over a hand-made per-image frame: two environments of a one-claim paper."""
    from replication.report.published import Claim, load_published

    pub = load_published()
    paper = next(iter(pub.papers))
    envs = ("forest", "campus")
    monkeypatch.setitem(pub.papers[paper], "environments", list(envs))
    claim = Claim(id="t", paper=paper, kind="rms_lower", a="haze", others=("texture_energy",),
                  text="Haze is lower", where="here")  # fmt: skip
    few = _frame(2, envs)
    verdict, evidence, detail = tables._rms_verdict(pub, claim, few, "default")
    assert verdict == INCONCLUSIVE
    assert f"2 too few images: n=2, 2 < {MIN_IMAGES}" in evidence
    assert all(r["Decision"].startswith("too few images: n=2") for r in detail[:2])
    enough = _frame(MIN_IMAGES, envs)
    verdict, evidence, detail = tables._rms_verdict(pub, claim, enough, "default")
    assert verdict == SUPPORTED and evidence.startswith("2 of 2 environment comparisons show a<b")
    assert detail[0]["Decision"].startswith("a<b")
