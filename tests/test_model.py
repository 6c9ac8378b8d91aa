"""Per-row least squares through the normal equations."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from replication.errors import ModelError
from replication.model import RowModels, solve_rows
from replication.normal_equations import (
    energy_row_statistics,
    group_order,
    membership_groups,
    split_statistics,
)
from tests.reference_model import row_statistics


def _problem(seed=0, n=500, f=6, rows=3):
    rng = np.random.default_rng(seed)
    xs = [rng.normal(5.0, 2.0, (n, f)).astype(np.float32) for _ in range(rows)]
    w = rng.normal(size=(rows, f))
    ys = [x.astype(np.float64) @ w[r] + 1.5 * r + rng.normal(0, 0.01, n) for r, x in enumerate(xs)]
    return xs, ys


def test_matches_lstsq_per_row():
    xs, ys = _problem()
    stats = row_statistics(lambda r: (xs[r], ys[r]), 3)
    model = solve_rows(stats, ridge=0.0)
    for r in range(3):
        a = np.column_stack([np.ones(len(xs[r])), xs[r].astype(np.float64)])
        coef, *_ = np.linalg.lstsq(a, ys[r], rcond=None)
        np.testing.assert_allclose(model.predict_row(r, xs[r]), np.exp(a @ coef), rtol=1e-4)
    assert model.rank.tolist() == [6, 6, 6]


def test_subset_of_union_equals_direct_fit():
    xs, ys = _problem(seed=1)
    idx = np.array([4, 1, 2])
    union = solve_rows(row_statistics(lambda r: (xs[r], ys[r]), 3), idx, ridge=1e-6)
    direct = solve_rows(row_statistics(lambda r: (xs[r][:, idx], ys[r]), 3), ridge=1e-6)
    # float32 products: the same numbers up to rounding of a differently blocked update
    np.testing.assert_allclose(union.theta, direct.theta, rtol=1e-5)
    np.testing.assert_allclose(union.bias, direct.bias)


def test_duplicate_and_constant_columns_stay_finite():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(200, 2)).astype(np.float32)
    x = np.column_stack([x, x[:, :1], np.full(200, 3.0, np.float32)])  # copy + constant
    y = x[:, 0].astype(np.float64) * 2 + 1
    model = solve_rows(row_statistics(lambda r: (x, y), 1), ridge=1e-6)
    assert np.all(np.isfinite(model.theta))
    assert model.rank[0] == 2
    # the duplicated weight is shared equally between the identical columns
    assert model.theta[0, 0] == pytest.approx(model.theta[0, 2], rel=1e-6)
    assert model.theta[0, 3] == 0.0
    assert np.isfinite(model.cond[0]) and model.cond[0] > 1e3


def test_condition_estimates_are_recorded_to_their_significant_digits():
    from replication.model import COND_DIGITS, _rounded

    rng = np.random.default_rng(5)
    xs = [rng.normal(size=(300, 6)).astype(np.float32) * rng.uniform(0.1, 50, 6) for _ in range(4)]
    ys = [rng.normal(size=300) for _ in range(4)]
    model = solve_rows(row_statistics(lambda r: (xs[r], ys[r]), 4), ridge=1e-6)
    for c in model.cond:
        assert np.isfinite(c) and c >= 1.0
        assert c == float(f"{c:.{COND_DIGITS - 1}e}")
    # an estimate that differs in its last bits (as LAPACK's does between processes) is recorded
    # the same, unless it sits on a rounding boundary
    x = 123456.789012345
    assert (
        _rounded(x) == _rounded(np.nextafter(x, np.inf)) == _rounded(np.nextafter(x, 0)) == 123457.0
    )
    assert _rounded(np.inf) == np.inf


def test_bias_only_and_empty_rows():
    ys = [np.log(np.array([2.0, 8.0])), np.zeros(0)]
    model = solve_rows(row_statistics(lambda r: (np.zeros((len(ys[r]), 0), np.float32), ys[r]), 2))
    assert model.n_features == 0
    assert np.exp(model.bias[0]) == pytest.approx(4.0)  # geometric mean
    assert model.bias[1] == model.bias[0]  # an empty row falls back to the mean target
    assert model.predict_row(0, np.zeros((3, 0), np.float32)) == pytest.approx([4.0] * 3)


def test_linear_target_and_clipping():
    x = np.arange(10, dtype=np.float32)[:, None]
    y = 2.0 * x[:, 0] + 1.0
    model = solve_rows(
        row_statistics(lambda r: (x, y.astype(np.float64)), 1),
        ridge=0.0,
        meta={"target": "linear", "depth_range": [1.0, 19.0]},
    )
    assert model.predict_row(0, np.array([[3.0]], np.float32)) == pytest.approx([7.0])
    assert model.predict_row(0, np.array([[100.0]], np.float32)) == pytest.approx([19.0])


def test_save_load_roundtrip_and_errors(tmp_path):
    xs, ys = _problem(seed=3)
    meta = {"cue": "x", "feature_names": [f"f{i}" for i in range(6)], "target": "log"}
    model = solve_rows(row_statistics(lambda r: (xs[r], ys[r]), 3), meta=meta)
    path = model.save(tmp_path / "model.npz")
    back = RowModels.load(path)
    np.testing.assert_array_equal(back.theta, model.theta)
    assert back.meta == meta
    back.check_layout(meta["feature_names"])
    with pytest.raises(ModelError, match="layout mismatch"):
        back.check_layout(["f0"])
    with pytest.raises(ModelError, match="expects 6 features"):
        back.predict_row(0, np.zeros((2, 5), np.float32))
    with pytest.raises(ModelError, match="no such model"):
        RowModels.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="not a model file"):
        RowModels.load(bad)


def test_statistics_save_load(tmp_path):
    xs, ys = _problem(seed=4)
    stats = row_statistics(lambda r: (xs[r], ys[r]), 3)
    stats.save(tmp_path / "g.npz")
    back = type(stats).load(tmp_path / "g.npz")
    np.testing.assert_array_equal(back.gram, stats.gram)
    assert back.n.tolist() == [500, 500, 500]


def test_statistics_from_energies_match_the_explicit_design():
    """The fused chunked path equals statistics of the explicitly built, masked design."""
    from replication.features.context import column_means, rows_design

    rng = np.random.default_rng(5)
    energies = rng.random((40, 3, 6, 9, 4), dtype=np.float32) * 50 + 3
    valid = rng.random((40, 6, 9)) > 0.2
    valid[:, 2] = False  # a row without any valid patch
    y = rng.normal(2.0, 0.5, (40, 6, 9))
    cm = column_means(energies)

    def design(r):
        m = valid[:, r].reshape(-1)
        return rows_design(energies, r, col_means=cm)[m], y[:, r].reshape(-1)[m]

    direct = row_statistics(design, 6)
    fused = energy_row_statistics(energies, y, valid)
    assert fused.n.tolist() == direct.n.tolist() and fused.n[2] == 0
    np.testing.assert_allclose(fused.mean, direct.mean, rtol=1e-6)
    np.testing.assert_allclose(fused.gram, direct.gram, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(fused.zty, direct.zty, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(fused.ybar, direct.ybar, rtol=1e-7)  # target rides in float32
    a = solve_rows(fused, ridge=1e-6)
    b = solve_rows(direct, ridge=1e-6)
    x = rows_design(energies, 3, col_means=cm)
    np.testing.assert_allclose(a.predict_row(3, x), b.predict_row(3, x), rtol=1e-4)


def test_prediction_from_energies_equals_the_design_path():
    """The block-wise prediction equals predict_row on explicitly built designs."""
    from replication.features.context import column_means, rows_design

    rng = np.random.default_rng(6)
    energies = rng.random((30, 3, 6, 9, 4), dtype=np.float32) * 50 + 3
    valid = rng.random((30, 6, 9)) > 0.2
    y = rng.normal(2.0, 0.5, (30, 6, 9))
    model = solve_rows(energy_row_statistics(energies, y, valid), meta={"depth_range": [0.5, 80.0]})
    test = rng.random((3, 3, 6, 9, 4), dtype=np.float32) * 50 + 3
    got = model.predict_energies(test)
    cm = column_means(test)
    for r in range(6):
        want = model.predict_row(r, rows_design(test, r, col_means=cm)).reshape(3, 9)
        np.testing.assert_allclose(got[:, r], want, rtol=1e-4)
    # with a base-energy subset, as the experiment uses the union cache
    idx = np.array([0, 2])
    sub = solve_rows(energy_row_statistics(energies[..., idx], y, valid))
    np.testing.assert_allclose(
        sub.predict_energies(test, base_index=idx), sub.predict_energies(test[..., idx]), rtol=1e-6
    )
    with pytest.raises(ModelError, match="expects"):
        sub.predict_energies(test)


@pytest.mark.parametrize("chunk", [2, 5])
def test_a_prediction_does_not_depend_on_how_many_images_are_predicted_at_once(monkeypatch, chunk):
    import replication.model as model_module

    rng = np.random.default_rng(7)
    energies = rng.random((20, 3, 6, 9, 4), dtype=np.float32) * 50 + 3
    y = rng.normal(2.0, 0.5, (20, 6, 9))
    idx = np.array([0, 1, 3])
    model = solve_rows(energy_row_statistics(energies[..., idx], y, np.ones((20, 6, 9), bool)))
    test = rng.random((5, 3, 6, 9, 4), dtype=np.float32) * 50 + 3
    logs = []  # the float64 log depths, before they are rounded to float32 metres
    real = RowModels._to_depth
    monkeypatch.setattr(
        RowModels, "_to_depth", lambda self, y: logs.append(y.copy()) or real(self, y)
    )
    one = model.predict_energies(test, base_index=idx)
    monkeypatch.setattr(model_module, "PREDICT_CHUNK", chunk)
    many = model.predict_energies(test, base_index=idx)
    assert one.tobytes() == many.tobytes() and logs[0].tobytes() == logs[1].tobytes()  # same bits


def test_each_images_mean_is_the_patch_after_patch_float64_sum_of_its_valid_rows():
    """The shift of every image's products (``_design_chunk``), byte for byte: the valid rows'
    float64 sum in patch order (as ``np.einsum`` took it), over their count, in float32; the
    invalid rows are zero. The cached Grams were built with this arithmetic."""
    import replication.normal_equations as ne
    from replication.features.context import Band, column_means, rows_design

    rng = np.random.default_rng(8)
    k, n_r, n_c, n_b = 12, 4, 305, 4
    energies = rng.random((k, 3, n_r, n_c, n_b), dtype=np.float32) * 50 - 10
    valid = rng.random((k, n_r, n_c)) > 0.15
    valid[3, 2] = False  # an image without a valid patch in a row
    y = rng.normal(-1.0, 3.0, (k, n_r, n_c))
    cm = column_means(energies)
    f = cm.shape[-1] * 19
    groups = ne.membership_groups(np.ones((1, k), bool))
    p = ne._Pass(y, valid, groups, ne._chunks(groups, k), cm, energies[0], cm[:1], None,
                 (1, 3, 9), f, k, np.float32)  # fmt: skip
    for r in range(n_r):
        x, mu, _ = ne._design_chunk(
            p, Band.whole(energies), r, 0, k, np.empty((k, n_c, f + 2), np.float32)
        )
        u = np.empty((k, n_c, f + 2), np.float32)
        rows_design(energies, r, None, (1, 3, 9), cm, u[..., :f])
        u[..., f], u[..., f + 1] = 1.0, y[:, r]
        want = np.einsum("kcf,kc->kf", u, valid[:, r], dtype=np.float64)
        want = (want / np.maximum(valid[:, r].sum(axis=1), 1)[:, None]).astype(np.float32)
        want[:, f] = 0.0
        assert mu.tobytes() == want.tobytes()
        assert not x[~valid[:, r]].any()


def test_membership_groups_by_hand():
    m = np.array(
        [
            [1, 1, 0, 0, 1],  # set 0 trains on images 0, 1, 4
            [1, 0, 1, 0, 1],  # set 1 on 0, 2, 4
        ],
        bool,
    )
    groups = {tuple(img): tuple(sets) for img, sets in membership_groups(m)}
    assert groups == {(0, 4): (0, 1), (1,): (0,), (2,): (1,)}  # image 3 is in no set
    order = group_order(m)
    assert sorted(order) == list(range(5))
    pos = {i: k for k, i in enumerate(order)}
    assert abs(pos[0] - pos[4]) == 1  # each group contiguous


@pytest.mark.parametrize("scales", [(1, 3, 9), (1, 3), (1,)])
def test_one_pass_for_several_sets_equals_one_fit_per_set(scales):
    rng = np.random.default_rng(7)
    n = 23
    energies = rng.random((n, len(scales), 10, 9, 3), dtype=np.float32) * 40 + 2
    valid = rng.random((n, 10, 9)) > 0.15
    y = rng.normal(2.0, 0.5, (n, 10, 9))
    member = rng.random((4, n)) < 0.6
    member[3] = True  # one set trains on everything
    together = split_statistics(
        energies, y, valid, member, scales=scales, reference=energies[0], images_per_chunk=3
    )
    for k in range(4):
        idx = np.flatnonzero(member[k])
        alone = energy_row_statistics(
            energies[idx], y[idx], valid[idx], scales=scales, reference=energies[0]
        )
        # the same float32 products, summed in float64 in another grouping: equal to ~1e-15
        np.testing.assert_array_equal(together[k].n, alone.n)
        for name in ("mean", "scale", "gram", "zty", "ybar", "yy", "ymin", "ymax"):
            np.testing.assert_allclose(
                getattr(together[k], name), getattr(alone, name), rtol=1e-12, atol=1e-9
            )


@pytest.mark.parametrize("scales", [(1, 3), (1,)])
def test_fast_paths_equal_the_reference_on_other_scales(scales):
    """Normal equations and prediction from energies against explicit designs, scales != 3."""
    from replication.features.context import column_means, rows_design

    rng = np.random.default_rng(8)
    energies = rng.random((20, len(scales), 6, 9, 5), dtype=np.float32) * 50 + 3
    valid = rng.random((20, 6, 9)) > 0.2
    y = rng.normal(2.0, 0.5, (20, 6, 9))
    cm = column_means(energies)

    def design(r):
        m = valid[:, r].reshape(-1)
        return rows_design(energies, r, None, scales, cm)[m], y[:, r].reshape(-1)[m]

    fused = energy_row_statistics(energies, y, valid, scales=scales)
    direct = row_statistics(design, 6)
    np.testing.assert_allclose(fused.gram, direct.gram, rtol=1e-4, atol=1e-3)
    model = solve_rows(fused, meta={"depth_range": [0.5, 80.0]})
    got = model.predict_energies(energies[:3], scales)
    for r in range(6):
        x = rows_design(energies[:3], r, None, scales, cm[:3])
        np.testing.assert_allclose(got[:, r], model.predict_row(r, x).reshape(3, 9), rtol=1e-4)


def test_a_variant_solved_from_the_union_gram_equals_its_own_fit_in_float64():
    """Sharing the union Gram is an identity: no rounding, no difference."""
    rng = np.random.default_rng(9)
    energies = rng.random((25, 3, 6, 9, 6), dtype=np.float32) * 30 + 1
    valid = rng.random((25, 6, 9)) > 0.1
    y = rng.normal(2.0, 0.5, (25, 6, 9))
    everyone = np.ones((1, 25), bool)
    sub = np.array([1, 4, 5])
    (union,) = split_statistics(energies, y, valid, everyone, dtype=np.float64)
    (own,) = split_statistics(energies[..., sub], y, valid, everyone, dtype=np.float64)
    idx = (np.arange(19)[:, None] * 6 + sub[None, :]).ravel()
    a, b = solve_rows(union, idx), solve_rows(own)
    np.testing.assert_allclose(a.theta, b.theta, rtol=1e-9, atol=1e-12)
    test = energies[:4]
    np.testing.assert_allclose(
        a.predict_energies(test, base_index=sub), b.predict_energies(test[..., sub]), rtol=1e-9
    )


def _cached_problem(tmp_path, seed: int, n: int, grid: tuple[int, int]):
    """Random union energies of ``n`` images written as cache files, their targets, validity and
    3 training sets, and a :class:`CachedEnergies` over the files."""
    from types import SimpleNamespace

    from replication.features.cache import CachedEnergies
    from replication.features.cues import FeatureSettings

    rng = np.random.default_rng(seed)
    energies = rng.random((n, 3, *grid, 36), dtype=np.float32) * 20 + 1
    valid = rng.random((n, *grid)) > 0.2
    y = rng.normal(2.0, 0.5, (n, *grid))
    member = rng.random((3, n)) < 0.6
    paths = []
    for i in range(n):
        paths.append(tmp_path / f"{i}.npy")
        np.save(paths[-1], energies[i])
    src = CachedEnergies(
        SimpleNamespace(grid_shape=grid), [f"s{i}" for i in range(n)], FeatureSettings(), paths
    )
    return energies, valid, y, member, src


def test_statistics_read_from_the_cache_in_row_bands_equal_the_in_memory_pass(tmp_path):
    """Energies read a band of rows at a time from cache files give the same statistics as
    every image's energies in memory (the same per-image float32 products)."""

    n, grid = 11, (8, 9)
    # member is not in group order: the source is reordered
    energies, valid, y, member, src = _cached_problem(tmp_path, 10, n, grid)
    row_bytes = n * grid[1] * 36 * 4
    budget = row_bytes * (3 * 2 + 2 * (1 + 3 + 8))  # two rows per band, with their neighbours
    assert len(src.bands((1, 3, 9), budget)) == 4
    whole = split_statistics(energies, y, valid, member, reference=energies[0], images_per_chunk=4)
    banded = split_statistics(
        src, y, valid, member, reference=energies[0], images_per_chunk=4, band_bytes=budget
    )
    for a, b in zip(whole, banded, strict=True):
        for name in ("n", "mean", "scale", "gram", "zty", "ybar", "yy", "ymin", "ymax"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("window_bytes", [1, 1 << 30])  # 3 slots per scale; rolling windows
def test_statistics_from_worker_processes_equal_one_process(tmp_path, window_bytes):
    """Rows split over worker processes, each reading the cache through a row window, give the
    statistics of one process, bit for bit, whatever the number of processes."""
    energies, valid, y, member, src = _cached_problem(tmp_path, 11, 9, (11, 7))
    kw = {"reference": energies[0], "images_per_chunk": 4, "window_bytes": window_bytes}
    one = split_statistics(src, y, valid, member, processes=1, **kw)
    for k in (2, 3):
        many = split_statistics(src, y, valid, member, processes=k, **kw)
        for a, b in zip(one, many, strict=True):
            for name in ("n", "mean", "scale", "gram", "zty", "ybar", "yy", "ymin", "ymax"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# in a fresh interpreter, as prepare runs: scipy's BLAS is loaded with the module, so every
# pass (the first too) runs its float64 updates on one BLAS thread whatever OPENBLAS_NUM_THREADS
_SAME_BITS = """
import hashlib, sys
from types import SimpleNamespace
from pathlib import Path
import numpy as np
from replication.normal_equations import split_statistics
from replication.features.cache import CachedEnergies
from replication.features.cues import FeatureSettings

tmp = Path(sys.argv[1])
rng = np.random.default_rng(12)
n, grid = 24, (4, 30)
energies = rng.random((n, 3, *grid, 36), dtype=np.float32) * 20 + 1
valid = rng.random((n, *grid)) > 0.1
y = rng.normal(2.0, 0.5, (n, *grid))
member = np.ones((2, n), bool)
member[0, ::3] = False
paths = []
for i in range(n):
    paths.append(tmp / f"{i}.npy")
    np.save(paths[-1], energies[i])
src = CachedEnergies(SimpleNamespace(grid_shape=grid), [f"s{i}" for i in range(n)],
                     FeatureSettings(), paths)
for k in (1, 1, 2):
    st = split_statistics(src, y, valid, member, reference=energies[0], processes=k)
    print(hashlib.sha256(b"".join(s.gram.tobytes() + s.zty.tobytes() for s in st)).hexdigest())
"""


def test_every_pass_has_the_same_bits_with_several_blas_threads(tmp_path):
    import os
    import subprocess
    import sys

    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    res = subprocess.run(
        [sys.executable, "-c", _SAME_BITS, str(tmp_path)],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    hashes = res.stdout.split()
    assert len(hashes) == 3 and len(set(hashes)) == 1, hashes


@settings(max_examples=12, deadline=None)
@given(
    n_rows=st.integers(4, 12),
    n_cols=st.integers(1, 6),
    scales=st.sampled_from([(1,), (1, 3), (1, 3, 9)]),
    rows_per_band=st.integers(1, 5),
    seed=st.integers(0, 2**16),
)
def test_any_row_bands_give_the_in_memory_statistics(n_rows, n_cols, scales, rows_per_band, seed):
    """Whatever the band height, grid and scales, row bands read exactly what the designs need
    (border rows clamped) and give bit-identical statistics."""
    from replication.features.context import Band, band_rows
    from replication.normal_equations import ArrayEnergies

    rng = np.random.default_rng(seed)
    n = 5
    energies = rng.random((n, len(scales), n_rows, n_cols, 2), dtype=np.float32) * 9 + 1
    valid = rng.random((n, n_rows, n_cols)) > 0.2
    y = rng.normal(2.0, 0.5, (n, n_rows, n_cols))
    member = np.ones((2, n), bool)
    member[0, 0] = False

    class Banded(ArrayEnergies):  # the array, read a few rows at a time like the cache
        def bands(self, scales, budget):
            return [(r, min(r + rows_per_band, n_rows)) for r in range(0, n_rows, rows_per_band)]

        def band(self, r0, r1, scales):
            spans = [band_rows(r0, r1, s, n_rows) for s in scales]
            parts = [self.array[:, si, lo:hi].copy() for si, (lo, hi) in enumerate(spans)]
            return Band(parts, [lo for lo, _ in spans], n_rows)

    kw = {"scales": scales, "reference": energies[0], "images_per_chunk": 2}
    whole = split_statistics(energies, y, valid, member, **kw)
    banded = split_statistics(Banded(energies), y, valid, member, **kw)
    for a, b in zip(whole, banded, strict=True):
        for name in ("n", "mean", "scale", "gram", "zty", "ybar", "yy", "ymin", "ymax"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_worker_statistics_go_where_there_is_room_for_them(tmp_path, monkeypatch):
    # /dev/shm holds them with 10 % to spare; the temporary folder, whose disk may also take the
    # Gram files saved from them, only with room for them twice over; else no folder (threads)
    import shutil
    import tempfile
    from collections import namedtuple
    from pathlib import Path

    from replication import normal_equations as ne

    size = 2 * sum(
        int(np.prod(shape)) * np.dtype(dt).itemsize for shape, dt in ne._part_shapes(5, 7).values()
    )
    usage = namedtuple("usage", "total used free")
    free = {}
    monkeypatch.setattr(shutil, "disk_usage", lambda d: usage(0, 0, free[str(d)]))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    for shm, tmp, where in [
        (1.1 * size, 0, "/dev/shm"),
        (1.09 * size, 3 * size, str(tmp_path)),
        (1.09 * size, 2.2 * size, str(tmp_path)),
        (1.09 * size, 2.19 * size, None),
    ]:
        free.update({"/dev/shm": shm, str(tmp_path): tmp})
        if where == "/dev/shm" and not Path("/dev/shm").is_dir():
            continue
        assert ne._statistics_folder(2, 5, 7) == where, (shm, tmp)
