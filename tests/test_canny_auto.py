"""``features.canny_thresholds=matlab_auto``: MATLAB's automatic Canny thresholds, per image.

MATLAB's ``edge(I, 'canny')`` without thresholds divides the gradient magnitude by its maximum,
takes ``imhist(., 64)`` (bins centred on ``0, 1/63, ..., 1``), and sets the high threshold to
the first bin whose cumulative count exceeds ``0.7 * H * W``, divided by 64; the low one is
``0.4`` times the high one. Here the rule runs on the gradient ``cv2.Canny`` uses (3x3 Sobel of
the smoothed uint8 Y, L1 or L2), in its units. Smoke, refusals, shapes and dtypes, thresholds
computed by hand, exact ties at a threshold, properties, and the feature cache key.
"""

from __future__ import annotations

import hashlib
import json
import math
import re

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from replication.config import compose_plain
from replication.errors import ConfigError
from replication.features.cache import entry_key
from replication.features.cues import FEATURE_VERSION, UNION, FeatureSettings
from replication.features.energies import (
    MATLAB_HIST_BINS,
    MATLAB_PERCENT_NOT_EDGES,
    MATLAB_THRESHOLD_RATIO,
    base_energies,
    canny_response,
    matlab_auto_bin,
    matlab_auto_thresholds,
)
from replication.features.filters import CANNY_THRESHOLD_RULES, CannySettings

AUTO = {"canny_thresholds": "matlab_auto", "canny_low": None, "canny_high": None}
LOW_HIGH = re.escape("features.canny_low/canny_high")  # what the refusals name
RULE = re.escape("features.canny_thresholds")
#: ``FeatureSettings().key()`` of FEATURE_VERSION 3, as the key was computed before
#: ``canny_thresholds`` existed (the digest without that field; version 2's was
#: 1413b33500530eab0c2a): a key changes only with the version or a setting.
DEFAULT_KEY = "9515184ffe7fe19124d3"
#: The same for ``features=make3d_code`` (version 2: 908465027eac3b3fb6ff).
MAKE3D_CODE_KEY = "d0272c2f2889c552ba23"


def auto(**kw) -> FeatureSettings:
    return FeatureSettings(**AUTO, **kw)


def sobel_magnitude(img: np.ndarray, l2: bool) -> np.ndarray:
    """The gradient magnitude ``cv2.Canny`` thresholds, float64 (independent of the module)."""
    dx = cv2.Sobel(img, cv2.CV_64F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(img, cv2.CV_64F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    return np.hypot(dx, dy) if l2 else np.abs(dx) + np.abs(dy)


def literal_bin(mag: np.ndarray) -> int:
    """MATLAB's rule written out: imhist(mag / max, 64), cumsum, first bin > 0.7 * m * n."""
    peak = mag.max()
    if not peak > 0:
        return 0
    index = np.minimum(np.floor(mag / peak * 63 + 0.5).astype(int), 63)
    counts = np.bincount(index.ravel(), minlength=64)
    m, n = mag.shape
    return int(np.flatnonzero(np.cumsum(counts) > 0.7 * m * n)[0]) + 1


def two_steps(weak: int) -> np.ndarray:
    """10 x 40 uint8: 0 | 128 (columns 10..19) | 128 + weak: a strong and a weak vertical step.

    Sobel magnitude (no smoothing, L1 = L2): 4 * 128 = 512 on columns 9, 10 and 4 * weak on
    columns 19, 20, 0 elsewhere (90% of the pixels): the first bin already holds > 70%, so
    ``high = 512 / 64 = 8`` and ``low = 3.2``. A weak step of 2 (magnitude 8) sits exactly on
    the high threshold and is no edge; a step of 3 (magnitude 12) is one.
    """
    y = np.zeros((10, 40), np.uint8)
    y[:, 10:20] = 128
    y[:, 20:] = 128 + weak
    return y


# --- smoke -----------------------------------------------------------------------------------


def test_smoke():
    rng = np.random.default_rng(0)
    y = cv2.GaussianBlur(rng.integers(0, 256, (48, 64), dtype=np.uint8), (0, 0), 1.5)
    out = canny_response(y, auto())
    assert out.shape == y.shape and out.dtype == np.float32
    assert set(np.unique(out)) <= {0.0, 1.0} and out.any()


def test_the_constants_are_matlabs():
    assert (MATLAB_PERCENT_NOT_EDGES, MATLAB_THRESHOLD_RATIO, MATLAB_HIST_BINS) == (0.7, 0.4, 64)
    assert CANNY_THRESHOLD_RULES == ("fixed", "matlab_auto")


# --- refusals --------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["otsu", "Fixed", "", None, 1, ["matlab_auto"]])
def test_an_unknown_rule_is_refused_listing_the_valid_ones(value):
    with pytest.raises(ConfigError, match=RULE) as info:
        FeatureSettings(canny_thresholds=value)
    assert "fixed" in str(info.value) and "matlab_auto" in str(info.value)
    with pytest.raises(ConfigError, match=RULE):
        CannySettings(thresholds=value)


@pytest.mark.parametrize(
    ("low", "high"), [(50.0, 150.0), (None, 150.0), (50.0, None), (0, 0), ("null", None)]
)
def test_matlab_auto_refuses_thresholds_that_are_not_null(low, high):
    with pytest.raises(ConfigError, match=LOW_HIGH) as info:
        FeatureSettings(canny_thresholds="matlab_auto", canny_low=low, canny_high=high)
    assert "null" in str(info.value) and "matlab_auto" in str(info.value)
    with pytest.raises(ConfigError, match=LOW_HIGH):
        CannySettings(low=low, high=high, thresholds="matlab_auto")


@pytest.mark.parametrize(
    ("bad", "key"),
    [
        ({"canny_low": None}, "canny_low"),
        ({"canny_high": None}, "canny_high"),
        ({"canny_low": None, "canny_high": None}, "canny_low"),
        ({"canny_low": "50"}, "canny_low"),
        ({"canny_low": 200.0, "canny_high": 100.0}, "canny_low"),
    ],
)
def test_fixed_needs_numbers(bad, key):
    with pytest.raises(ConfigError, match=f"features.{key}"):
        FeatureSettings.from_mapping(bad)


@pytest.mark.parametrize(("low", "high"), [(None, 150.0), (50.0, None), (None, None)])
def test_fixed_canny_settings_need_numbers(low, high):
    with pytest.raises(ConfigError, match=LOW_HIGH):
        CannySettings(low=low, high=high)


def test_the_config_override_composes_and_the_default_is_fixed():
    assert compose_plain([])["features"]["canny_thresholds"] == "fixed"
    assert compose_plain(["features=make3d_code"])["features"]["canny_thresholds"] == "fixed"
    over = ["features.canny_thresholds=matlab_auto", "features.canny_low=null"]
    cfg = compose_plain([*over, "features.canny_high=null"])
    s = FeatureSettings.from_mapping(cfg["features"])
    assert (s.canny_thresholds, s.canny_low, s.canny_high) == ("matlab_auto", None, None)
    assert s.canny == CannySettings(low=None, high=None, thresholds="matlab_auto")
    with pytest.raises(ConfigError, match="set them to null"):
        FeatureSettings.from_mapping(compose_plain(over)["features"])


def test_the_threshold_function_needs_a_2d_magnitude():
    with pytest.raises(ValueError, match="2-D"):
        matlab_auto_bin(np.ones(5))
    with pytest.raises(ValueError, match="2-D"):
        matlab_auto_thresholds(np.ones((2, 2, 2)))


# --- shapes and dtypes -----------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (9, 1), (5, 13), (31, 17)])
@pytest.mark.parametrize("output", ["binary", "magnitude"])
@pytest.mark.parametrize("l2", [True, False])
def test_shape_and_dtype(shape, output, l2):
    y = np.random.default_rng(sum(shape)).integers(0, 256, shape, dtype=np.uint8)
    out = canny_response(y, auto(canny_output=output, canny_l2=l2))
    assert out.shape == shape and out.dtype == np.float32 and np.isfinite(out).all()
    assert (out >= 0).all()


def test_base_energies_under_matlab_auto():
    rng = np.random.default_rng(3)
    img = cv2.GaussianBlur(rng.integers(0, 256, (40, 56, 3), dtype=np.uint8), (0, 0), 1.0)
    e = base_energies(img, (4, 7), UNION, auto())
    assert e.shape == base_energies(img, (4, 7), UNION, FeatureSettings()).shape
    assert e.dtype == np.float32 and np.isfinite(e).all()


# --- thresholds by hand ----------------------------------------------------------------------


def test_a_ramp():
    # m / max = i / 9 falls in imhist bin floor(63 i / 9 + 0.5) = 7 i (0-based); the 8th
    # smallest value (i = 7, bin 49) is the first to make the count exceed 0.7 * 10 = 7
    mag = np.arange(10, dtype=np.float64).reshape(1, 10)
    assert matlab_auto_bin(mag) == 50
    assert matlab_auto_thresholds(mag) == (0.4 * (50 / 64 * 9), 50 / 64 * 9)  # 2.8125, 7.03125
    assert matlab_auto_bin(mag.reshape(2, 5)[:, ::-1]) == 50  # order and shape do not matter


def test_imhist_bins_are_centred_on_multiples_of_one_63rd():
    # 0.6 / 63 is nearer 1/63 than 0: bin 2 (uniform 64 bins of [0, 1] would say bin 1)
    mag = np.array([[0.6] * 8 + [63.0] * 2])
    assert matlab_auto_bin(mag) == 2
    assert matlab_auto_thresholds(mag) == pytest.approx((0.7875, 1.96875))


def test_the_count_must_exceed_70_percent():
    # 7 of 10 in the first bin is not more than 0.7 * 10: the high threshold is the last bin,
    # 64 / 64 of the maximum, which no pixel exceeds (MATLAB then finds no edge)
    assert matlab_auto_bin(np.array([[0.0] * 7 + [1.0] * 3])) == 64
    assert matlab_auto_thresholds(np.array([[0.0] * 7 + [1.0] * 3])) == (0.4, 1.0)
    assert matlab_auto_bin(np.array([[0.0] * 8 + [1.0] * 2])) == 1
    assert matlab_auto_thresholds(np.array([[0.0] * 8 + [1.0] * 2])) == (0.4 / 64, 1 / 64)


def test_a_flat_magnitude_has_no_threshold():
    assert matlab_auto_bin(np.zeros((3, 4))) == 0
    assert matlab_auto_thresholds(np.zeros((3, 4))) == (0.0, 0.0)


@pytest.mark.parametrize("l2", [True, False])
@pytest.mark.parametrize(("weak", "columns"), [(2, [9]), (3, [9, 19])])
def test_a_pixel_exactly_on_the_high_threshold_is_no_edge(l2, weak, columns):
    y = two_steps(weak)
    assert matlab_auto_thresholds(sobel_magnitude(y, l2)) == (3.2, 8.0)
    out = canny_response(y, auto(canny_blur_sigma=0.0, canny_l2=l2))
    assert sorted(set(np.nonzero(out)[1])) == columns  # one column per step (non-maximum
    assert int(out.sum()) == 10 * len(columns)  # suppression keeps one of the two)


def test_thresholds_follow_the_image_and_fixed_ones_do_not():
    y = np.zeros((10, 40), np.uint8)
    y[:, 20:] = 10  # Sobel magnitude 40 < the fixed low threshold 50
    assert not canny_response(y, FeatureSettings(canny_blur_sigma=0.0)).any()
    out = canny_response(y, auto(canny_blur_sigma=0.0))
    assert int(out.sum()) == 10 and set(np.nonzero(out)[1]) == {19}


@pytest.mark.parametrize("output", ["binary", "magnitude"])
@pytest.mark.parametrize("value", [0, 77, 255])
def test_a_flat_image_has_no_edges(output, value):
    y = np.full((12, 9), value, np.uint8)
    out = canny_response(y, auto(canny_output=output))
    assert out.dtype == np.float32 and out.shape == y.shape and not out.any()


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("l2", [True, False])
@pytest.mark.parametrize("sigma", [0.0, 1.0])
def test_the_same_as_cv2_canny_with_the_computed_thresholds(seed, l2, sigma):
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 256, (37, 53), dtype=np.uint8)
    if seed % 2:
        y = cv2.GaussianBlur(y, (0, 0), 2.0)
    img = cv2.GaussianBlur(y, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE) if sigma else y
    low, high = matlab_auto_thresholds(sobel_magnitude(img, l2))
    want = (cv2.Canny(img, low, high, L2gradient=l2) > 0).astype(np.float32)
    got = canny_response(y, auto(canny_l2=l2, canny_blur_sigma=sigma))
    np.testing.assert_array_equal(got, want)
    mag = canny_response(y, auto(canny_l2=l2, canny_blur_sigma=sigma, canny_output="magnitude"))
    np.testing.assert_array_equal(mag > 0, want > 0)


# --- properties ------------------------------------------------------------------------------

magnitudes = arrays(
    np.float64,
    st.tuples(st.integers(1, 12), st.integers(1, 12)),
    elements=st.one_of(st.just(0.0), st.floats(1e-3, 1e3)),  # no subnormals: exact scaling
)
integer_magnitudes = arrays(
    np.int64,
    st.tuples(st.integers(1, 12), st.integers(1, 12)),
    elements=st.integers(0, 40),
)


@settings(max_examples=200, deadline=None)
@given(st.one_of(magnitudes, integer_magnitudes))
def test_the_order_statistic_is_the_histogram_rule(mag):
    assert matlab_auto_bin(mag) == literal_bin(mag.astype(np.float64))


@settings(max_examples=100, deadline=None)
@given(magnitudes, st.sampled_from([0.25, 0.5, 2.0, 8.0]))
def test_thresholds_scale_with_the_magnitude(mag, c):
    # a power of two scales every value exactly: the same bins, thresholds times c
    low, high = matlab_auto_thresholds(mag)
    assert matlab_auto_thresholds(mag * c) == (low * c, high * c)


@settings(max_examples=200, deadline=None)
@given(st.one_of(magnitudes, integer_magnitudes))
def test_at_most_30_percent_lie_above_the_chosen_bin(mag):
    k = matlab_auto_bin(mag)
    if k == 0:
        assert not mag.any()
        return
    h, w = mag.shape
    index = np.floor(mag / mag.max() * 63 + 0.5)  # imhist's 0-based bin
    assert (index >= k).sum() < h * w - 0.7 * h * w  # fewer than 30% in the bins above k
    assert (index >= k - 1).sum() >= h * w - 0.7 * h * w  # ... but not without bin k
    _, high = matlab_auto_thresholds(mag)
    if k <= 32:  # k / 64 >= (k - 0.5) / 63, the top of bin k: fewer than 30% above high
        assert (mag > high * (1 + 1e-12)).sum() < 0.3 * h * w + 1e-9


def test_more_than_30_percent_can_lie_above_a_high_bin():
    # MATLAB divides the bin number by 64 though the bins are 1/63 apart: for k > 32 the
    # threshold k / 64 lies below the top of bin k, (k - 0.5) / 63
    mag = np.array([[0.0] * 6 + [0.785] * 3 + [1.0]])
    assert matlab_auto_bin(mag) == 50
    _, high = matlab_auto_thresholds(mag)
    assert high == 50 / 64 and (mag > high).mean() == 0.4


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.uint8, st.tuples(st.integers(3, 24), st.integers(3, 24))),
    st.booleans(),
)
def test_edges_pass_the_low_threshold_and_reach_a_high_one(y, l2):
    out = canny_response(y, auto(canny_blur_sigma=0.0, canny_l2=l2))
    assert out.dtype == np.float32 and set(np.unique(out)) <= {0.0, 1.0}
    mag = sobel_magnitude(y, l2)
    low, high = matlab_auto_thresholds(mag)
    edge = out > 0
    assert (mag[edge] > low - 1e-9).all()
    if edge.any():  # hysteresis: every edge is connected to a pixel above the high one
        n, labels = cv2.connectedComponents(edge.astype(np.uint8), connectivity=8)
        strong = set(np.unique(labels[edge & (mag > high + 1e-9)]))
        assert strong == set(range(1, n))


# --- cache key -------------------------------------------------------------------------------


def test_the_fixed_key_is_the_key_of_before():
    assert FEATURE_VERSION == "3"
    assert FeatureSettings().key() == DEFAULT_KEY
    assert FeatureSettings(canny_thresholds="fixed").key() == DEFAULT_KEY
    default = compose_plain([])["features"]
    make3d_code = compose_plain(["features=make3d_code"])["features"]
    assert FeatureSettings.from_mapping(default).key() == DEFAULT_KEY
    assert FeatureSettings.from_mapping(make3d_code).key() == MAKE3D_CODE_KEY


@pytest.mark.parametrize("kw", [{}, {"canny_output": "magnitude"}, {"padding": "reflect"}])
def test_the_fixed_key_is_the_digest_without_the_field(kw):
    s = FeatureSettings(**kw)
    d = s.to_dict()
    assert d["canny_thresholds"] == "fixed"
    del d["canny_thresholds"]
    payload = json.dumps({"version": FEATURE_VERSION, **d}, sort_keys=True, separators=(",", ":"))
    assert s.key() == hashlib.sha256(payload.encode()).hexdigest()[:20]


def test_matlab_auto_changes_the_key():
    keys = {
        FeatureSettings().key(),
        auto().key(),
        auto(canny_l2=False).key(),
        auto(canny_blur_sigma=0.0).key(),
        auto(canny_output="magnitude").key(),
        FeatureSettings(canny_low=10.0, canny_high=30.0).key(),
    }
    assert len(keys) == 6
    assert auto().to_dict()["canny_thresholds"] == "matlab_auto"
    assert auto().key() == auto().key()


def test_the_cache_entry_key_follows(tmp_path):
    image = tmp_path / "a.jpg"
    image.write_bytes(b"not really a jpeg")
    fixed = entry_key(image, (3, 4), FeatureSettings())
    assert entry_key(image, (3, 4), FeatureSettings(canny_thresholds="fixed")) == fixed
    assert entry_key(image, (3, 4), auto()) != fixed


def test_features_differ_between_the_rules():
    rng = np.random.default_rng(5)
    img = cv2.GaussianBlur(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), (0, 0), 1.2)
    a = base_energies(img, (4, 8), ("canny_y",), FeatureSettings())
    b = base_energies(img, (4, 8), ("canny_y",), auto())
    assert not np.array_equal(a, b)
    assert math.isfinite(float(b.sum()))
