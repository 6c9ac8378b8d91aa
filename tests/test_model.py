"""Per-row least squares through the normal equations."""

import numpy as np
import pytest

from replication.errors import ModelError
from replication.model import RowModels, row_statistics, solve_rows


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
    np.testing.assert_allclose(union.theta, direct.theta, rtol=1e-6)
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


def test_bias_only_and_empty_rows():
    ys = [np.log(np.array([2.0, 8.0])), np.zeros(0)]
    model = solve_rows(
        row_statistics(lambda r: (np.zeros((len(ys[r]), 0), np.float32), ys[r]), 2)
    )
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
