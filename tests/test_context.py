"""The 19-block context design: order, indices, names, batch form."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from replication.errors import ConfigError
from replication.features.context import (
    N_BLOCKS,
    base_index,
    base_names,
    block_names,
    column_means,
    feature_index,
    feature_names,
    row_design,
    rows_design,
)
from replication.features.cues import CUES, UNION, FeatureSettings, n_features
from tests import reference_features as ref


def _energies(rng, shape=(3, 9, 11, 36)):
    return rng.random(shape).astype(np.float32)


def test_block_order_literal():
    assert N_BLOCKS == 19
    names = block_names()
    assert names[:5] == ["s1_self", "s1_left", "s1_right", "s1_up", "s1_down"]
    assert names[5] == "s3_self" and names[14] == "s9_down"
    assert names[15:] == ["col1", "col2", "col3", "col4"]


def test_block_contents():
    rng = np.random.default_rng(0)
    e = _energies(rng)
    r, c, b = 4, 5, 36
    x = row_design(e, r)
    assert x.shape == (11, 19 * b) and x.dtype == np.float32

    def blk(i):
        return x[c, i * b : (i + 1) * b]

    np.testing.assert_array_equal(blk(0), e[0, r, c])
    np.testing.assert_array_equal(blk(1), e[0, r, c - 1])
    np.testing.assert_array_equal(blk(2), e[0, r, c + 1])
    np.testing.assert_array_equal(blk(3), e[0, r - 1, c])
    np.testing.assert_array_equal(blk(4), e[0, r + 1, c])
    np.testing.assert_array_equal(blk(6), e[1, r, c - 3])
    np.testing.assert_array_equal(blk(9), e[1, r + 3, c])
    np.testing.assert_array_equal(blk(11), e[2, r, 0])  # clamped left
    np.testing.assert_array_equal(blk(12), e[2, r, 10])  # clamped right
    np.testing.assert_array_equal(blk(13), e[2, 0, c])  # clamped up
    np.testing.assert_array_equal(blk(14), e[2, 8, c])  # clamped down
    # 9 rows split 3, 2, 2, 2
    np.testing.assert_allclose(blk(15), e[0, 0:3, c].mean(0), rtol=1e-6)
    np.testing.assert_allclose(blk(18), e[0, 7:9, c].mean(0), rtol=1e-6)
    # column blocks are the same for every row
    np.testing.assert_array_equal(row_design(e, 0)[:, 15 * b :], x[:, 15 * b :])


@settings(max_examples=15, deadline=None)
@given(st.integers(4, 12), st.integers(1, 12), st.integers(1, 5), st.data())
def test_matches_reference(n_r, n_c, n_b, data):
    rng = np.random.default_rng(n_r * 100 + n_c)
    e = _energies(rng, (3, n_r, n_c, n_b))
    row = data.draw(st.integers(0, n_r - 1))
    np.testing.assert_allclose(row_design(e, row), ref.row_design(e, row), rtol=1e-6)


def test_feature_index_consistent():
    rng = np.random.default_rng(1)
    e = _energies(rng)
    for cue in CUES.values():
        idx = feature_index(cue.banks)
        bi = base_index(cue.banks)
        assert len(idx) == n_features(cue)
        for r in (0, 4, 8):
            np.testing.assert_array_equal(row_design(e, r)[:, idx], row_design(e[..., bi], r))
            np.testing.assert_array_equal(row_design(e, r, bi), row_design(e[..., bi], r))
    np.testing.assert_array_equal(base_index(UNION), np.arange(36))
    np.testing.assert_array_equal(base_index(("haze_cbcr",)), np.arange(18, 22))
    np.testing.assert_array_equal(base_index(("canny_y",)), [34, 35])


def test_names():
    s = FeatureSettings()
    for cue in CUES.values():
        names = feature_names(cue.banks, s)
        assert len(names) == n_features(cue) == len(set(names))
    union = feature_names(UNION, s)
    assert "s3_left_laws_y_E3L3_k2" in union
    idx = feature_index(("laws_y",))
    assert [union[i] for i in idx] == feature_names(("laws_y",), s)
    assert base_names(("haze_cbcr",)) == [
        "haze_cbcr_Cb_k1",
        "haze_cbcr_Cb_k2",
        "haze_cbcr_Cr_k1",
        "haze_cbcr_Cr_k2",
    ]


def test_rows_design_batch():
    rng = np.random.default_rng(2)
    batch = rng.random((3, 3, 6, 7, 8)).astype(np.float32)
    bi = np.array([1, 3, 5])
    x = rows_design(batch, 2, bi)
    assert x.shape == (3 * 7, 19 * 3)
    for i in range(3):
        np.testing.assert_array_equal(x[i * 7 : (i + 1) * 7], row_design(batch[i], 2, bi))
    means = column_means(batch, bi)
    assert means.shape == (3, 4, 7, 3)
    for r in range(6):
        np.testing.assert_array_equal(
            rows_design(batch, r, bi, col_means=means), rows_design(batch, r, bi)
        )
    with pytest.raises(ConfigError):
        rows_design(batch, 0, bi, col_means=means[:, :2])


def test_errors():
    e = np.zeros((3, 3, 5, 4), np.float32)
    with pytest.raises(ConfigError):
        row_design(e, 0)  # fewer than 4 grid rows
    e = np.zeros((3, 6, 5, 4), np.float32)
    with pytest.raises(ConfigError):
        row_design(e, 6)
    with pytest.raises(ConfigError):
        row_design(e, 0, scales=(1, 3))
    with pytest.raises(ConfigError):
        rows_design(e, 0)
