"""The 19-block context design: order, indices, names, batch form."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from replication.errors import ConfigError
from replication.features.context import column_means, row_design, rows_design
from replication.features.cues import CUES, FeatureSettings
from replication.features.layout import Layout
from tests import reference_features as ref


def _energies(rng, shape=(3, 9, 11, 36)):
    return rng.random(shape).astype(np.float32)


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


def test_feature_index_selects_the_cue_columns_of_the_union_design():
    rng = np.random.default_rng(1)
    e = _energies(rng)
    union = Layout.union()
    for cue in CUES.values():
        lay = Layout.of(cue.banks)
        idx, bi = lay.feature_index(union), lay.base_index(union)
        for r in (0, 4, 8):
            np.testing.assert_array_equal(row_design(e, r)[:, idx], row_design(e[..., bi], r))
            np.testing.assert_array_equal(row_design(e, r, bi), row_design(e[..., bi], r))


@pytest.mark.parametrize(
    ("scales", "powers"), [((1, 3), (1, 2)), ((1,), (1, 2)), ((1, 3, 9), (1, 2, 3))]
)
def test_design_width_follows_the_layout_on_other_settings(scales, powers):
    s = FeatureSettings(scales=scales, powers=powers)
    lay, union = Layout.of(("haze_cbcr", "nb_y"), s), Layout.union(s)
    rng = np.random.default_rng(3)
    e = rng.random((len(scales), 9, 11, union.n_base)).astype(np.float32)
    x = row_design(e, 4, lay.base_index(union), scales)
    assert x.shape == (11, lay.n_features)
    np.testing.assert_array_equal(x, row_design(e, 4, scales=scales)[:, lay.feature_index(union)])
    np.testing.assert_allclose(
        x, ref.row_design(e[..., lay.base_index(union)], 4, scales), rtol=1e-6
    )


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


@settings(max_examples=25, deadline=None)
@given(
    n_rows=st.integers(4, 14),
    scales=st.sampled_from([(1,), (1, 3), (1, 3, 9)]),
    extra=st.lists(st.integers(0, 20), min_size=3, max_size=3),
    seed=st.integers(0, 2**16),
)
def test_a_row_window_holds_what_each_design_reads(n_rows, scales, extra, seed):
    """Rows taken in order: every design from the window equals the design from the whole
    array; with 2 s + 1 slots each row of each scale is read once, with 3 at most 3 per row."""
    from replication.features.context import RowWindow

    rng = np.random.default_rng(seed)
    energies = rng.random((3, len(scales), n_rows, 5, 2), dtype=np.float32)
    cm = column_means(energies)
    reads = []

    def read(si, r, out):
        reads.append((si, r))
        out[...] = energies[:, si, r]

    slots = [3 + e for e in extra[: len(scales)]]
    window = RowWindow(3, 5, 2, scales, n_rows, read, slots)
    for r in range(n_rows):
        window.advance(r)
        assert window.holds(r, scales)
        np.testing.assert_array_equal(
            rows_design(window, r, None, scales, cm), rows_design(energies, r, None, scales, cm)
        )
        part = window.images(1, 3)  # a chunk of images sees the same rows
        np.testing.assert_array_equal(
            rows_design(part, r, None, scales, cm[1:3]),
            rows_design(energies[1:3], r, None, scales, cm[1:3]),
        )
    for si, s in enumerate(scales):
        mine = [r for k, r in reads if k == si]
        if window.slots[si] == min(2 * s + 1, n_rows):
            assert sorted(mine) == list(range(n_rows))  # a rolling window: each row once
        assert len(mine) <= 3 * n_rows
    assert window.row_reads == len(reads)


def test_a_row_window_clamps_its_slots():
    from replication.features.context import RowWindow

    w = RowWindow(1, 2, 1, (1, 3, 9), 12, lambda si, r, out: None, [1, 100, 5])
    assert w.slots == [3, 7, 5]  # at least 3, at most 2 s + 1
    assert RowWindow(1, 2, 1, (9,), 6, lambda si, r, out: None).slots == [6]  # at most R
