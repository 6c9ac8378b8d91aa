"""One linear least-squares model per patch row, fitted through the normal equations.

Each grid row ``r`` gets its own parameters (Saxena, Chung & Ng 2005): the statistics of a patch
depend on its height in the image. For row ``r`` we solve

    theta_r = argmin sum_i (y_i - b_r - z_i' theta_r)^2 + lam * n_r * |theta_r|^2

over the valid training patches ``i`` of that row, where ``y`` is ln(depth) (or depth) and ``z``
the features standardised with the row's training mean and standard deviation (so the tiny ridge
``lam`` means the same thing for every feature and the bias is simply the mean target). The ridge
keeps rank-deficient designs finite and reproducible: the Canny variant's binary edge map has
identical k=1 and k=2 columns.

Because standardisation is per column, the normal equations of any subset of columns are a
sub-block of the full Gram matrix. :func:`row_statistics` is therefore computed once over the
union of all variants' features, and :func:`solve_rows` splits it for each variant.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg
from scipy.linalg import lapack

from replication.errors import ModelError

_CHUNK = 4096  # rows per float32 GEMM before the float64 accumulation (bounds rounding)


@dataclass
class RowStatistics:
    """Sufficient statistics of every row's least-squares problem.

    Attributes
    ----------
    n : np.ndarray of int64, shape (R,)
        Valid training patches per row.
    mean, scale : np.ndarray of float64, shape (R, F)
        Per-row feature mean and standard deviation (1 where a feature is constant).
    gram : np.ndarray of float64, shape (R, F, F)
        ``Z'Z`` of the standardised features.
    zty : np.ndarray of float64, shape (R, F)
        ``Z'(y - ybar)``.
    ybar, yy : np.ndarray of float64, shape (R,)
        Mean target and ``sum (y - ybar)^2``.
    """

    n: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    gram: np.ndarray
    zty: np.ndarray
    ybar: np.ndarray
    yy: np.ndarray

    @property
    def n_features(self) -> int:
        return int(self.mean.shape[1])

    def save(self, path: Path) -> None:
        """Write to ``path`` (.npz) atomically."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, **{k: getattr(self, k) for k in _STAT_FIELDS})
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> RowStatistics:
        with np.load(path) as z:
            return cls(**{k: z[k] for k in _STAT_FIELDS})


_STAT_FIELDS = ("n", "mean", "scale", "gram", "zty", "ybar", "yy")


def target_transform(depth: np.ndarray, target: str) -> np.ndarray:
    """Depth in metres -> regression target (``"log"``: ln depth, ``"linear"``: metres)."""
    if target == "log":
        return np.log(depth)
    if target == "linear":
        return np.asarray(depth, dtype=np.float64)
    raise ValueError(f"unknown target {target!r}: use 'log' or 'linear'")


def inverse_target(y: np.ndarray, target: str) -> np.ndarray:
    """Regression target -> depth in metres."""
    return np.exp(y) if target == "log" else np.asarray(y)


def _one_row(x: np.ndarray, y: np.ndarray) -> tuple:
    """Statistics of one row: x (n, F) float32, y (n,) float64."""
    n, f = x.shape
    if n == 0:
        return 0, np.zeros(f), np.ones(f), np.zeros((f, f)), np.zeros(f), 0.0, 0.0
    mean = x.mean(axis=0, dtype=np.float64)
    # two-pass variance in float64 over chunks: float32 sums of squares of energies lose digits
    var = np.zeros(f)
    for i in range(0, n, _CHUNK):
        d = x[i : i + _CHUNK].astype(np.float64) - mean
        var += np.einsum("ij,ij->j", d, d)
    scale = np.sqrt(var / n)
    scale[~(scale > 0)] = 1.0
    ybar = float(y.mean())
    yc = y - ybar
    gram = np.zeros((f, f))
    zty = np.zeros(f)
    m32 = mean.astype(np.float32)
    inv32 = (1.0 / scale).astype(np.float32)
    for i in range(0, n, _CHUNK):
        z = (x[i : i + _CHUNK] - m32) * inv32
        gram += z.T @ z
        zty += z.T.astype(np.float64) @ yc[i : i + _CHUNK]
    return n, mean, scale, gram, zty, ybar, float(yc @ yc)


def row_statistics(
    design: Callable[[int], tuple[np.ndarray, np.ndarray]], n_rows: int, progress=None
) -> RowStatistics:
    """Accumulate every row's normal equations.

    Parameters
    ----------
    design : callable
        ``design(r) -> (x, y)``: the valid training patches of row ``r``, ``x`` float32
        (n_r, F) features, ``y`` float64 (n_r,) targets.
    n_rows : int
        Number of grid rows R.
    progress : callable, optional
        Wraps the row iterator (e.g. ``tqdm``).

    Returns
    -------
    RowStatistics
    """
    rows = range(n_rows)
    parts = [_one_row(*design(r)) for r in (progress(rows) if progress else rows)]
    n, mean, scale, gram, zty, ybar, yy = (np.array(p) for p in zip(*parts, strict=True))
    return RowStatistics(n.astype(np.int64), mean, scale, gram, zty, ybar, yy)


@dataclass
class RowModels:
    """Fitted per-row linear models and what they were fitted on.

    Attributes
    ----------
    mean, scale, theta : np.ndarray of float64, shape (R, F)
        Standardisation and weights: ``y = ((x - mean) / scale) @ theta + bias``.
    bias : np.ndarray of float64, shape (R,)
    rank : np.ndarray of int64, shape (R,)
        Numerical rank of each row's (unridged) Gram matrix.
    cond : np.ndarray of float64, shape (R,)
        Condition number estimate of each row's ridged system (1-norm).
    n_train : np.ndarray of int64, shape (R,)
        Valid training patches per row.
    meta : dict
        cue, target, feature names, grid and image shape, data fingerprint, depth range, config.
    """

    mean: np.ndarray
    scale: np.ndarray
    theta: np.ndarray
    bias: np.ndarray
    rank: np.ndarray
    cond: np.ndarray
    n_train: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def n_features(self) -> int:
        return int(self.theta.shape[1])

    @property
    def n_rows(self) -> int:
        return int(self.theta.shape[0])

    def predict_row(self, r: int, x: np.ndarray) -> np.ndarray:
        """Depth in metres of the patches ``x`` (n, F) of row ``r``, clipped to the training range."""
        if x.shape[-1] != self.n_features:
            raise ModelError(
                f"model expects {self.n_features} features per patch, got {x.shape[-1]}"
            )
        z = (x.astype(np.float64) - self.mean[r]) / self.scale[r]
        y = z @ self.theta[r] + self.bias[r]
        lo, hi = self.meta.get("depth_range", (None, None))
        d = inverse_target(y, self.meta.get("target", "log"))
        if lo is not None:
            d = np.clip(d, lo, hi)
        return d

    def save(self, path: Path) -> Path:
        """Write one ``.npz`` with arrays and JSON metadata, atomically."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(
            tmp,
            mean=self.mean,
            scale=self.scale,
            theta=self.theta,
            bias=self.bias,
            rank=self.rank,
            cond=self.cond,
            n_train=self.n_train,
            meta=np.array(json.dumps(self.meta, sort_keys=True)),
        )
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: Path) -> RowModels:
        """Read a model written by :meth:`save`; raises ModelError naming the file."""
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"{path}: no such model file")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {
                    k: z[k] for k in ("mean", "scale", "theta", "bias", "rank", "cond", "n_train")
                }
                meta = json.loads(str(z["meta"]))
        except (OSError, ValueError, KeyError) as exc:
            raise ModelError(f"{path}: not a model file written by this tool ({exc})") from None
        return cls(**arrays, meta=meta)

    def check_layout(self, feature_names: Sequence[str]) -> None:
        """Raise ModelError unless ``feature_names`` is the layout the model was fitted on."""
        mine = self.meta.get("feature_names")
        if mine is not None and list(mine) != list(feature_names):
            raise ModelError(
                f"feature layout mismatch: model has {len(mine)} features "
                f"({self.meta.get('cue')}), data gives {len(feature_names)}"
            )


def _solve_one(g: np.ndarray, b: np.ndarray, n: int, ridge: float) -> tuple[np.ndarray, int, float]:
    f = g.shape[0]
    if f == 0 or n == 0:
        return np.zeros(f), 0, 1.0
    # numerical rank from a pivoted Cholesky of the unridged Gram matrix
    # the Gram matrix is accumulated from float32 products: relative noise ~1e-7
    tol = 1e-6 * max(float(np.max(np.diag(g))), 1.0)
    _, _, rank, _ = lapack.dpstrf(g.copy(), tol=tol, lower=True)
    a = g + (ridge * n) * np.eye(f)
    try:
        c, low = scipy.linalg.cho_factor(a, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        # float32 rounding left the ridged matrix slightly indefinite: minimum-norm solution over
        # the eigen-directions that are clearly positive
        w, v = np.linalg.eigh(a)
        keep = w > tol
        theta = v[:, keep] @ ((v[:, keep].T @ b) / w[keep])
        return theta, int(rank), float(w[-1] / w[keep][0]) if keep.any() else float("inf")
    theta = scipy.linalg.cho_solve((c, low), b, check_finite=False)
    anorm = float(np.max(np.sum(np.abs(a), axis=0)))
    rcond, _ = lapack.dpocon(c, anorm, uplo="L")
    return theta, int(rank), float(1.0 / rcond) if rcond > 0 else float("inf")


def solve_rows(
    stats: RowStatistics, index: np.ndarray | None = None, ridge: float = 1e-6, meta=None
) -> RowModels:
    """Per-row ridged least-squares solution over the feature columns ``index``.

    Parameters
    ----------
    stats : RowStatistics
        Statistics over F features.
    index : np.ndarray of int, shape (F',), optional
        Columns of ``stats`` to use, in the variant's feature order (default: all).
    ridge : float
        Ridge weight per training patch on the standardised features (``lam`` above).
    meta : dict, optional
        Stored with the model.

    Returns
    -------
    RowModels
        With F' features.
    """
    if ridge < 0:
        raise ValueError("ridge must be >= 0")
    idx = np.arange(stats.n_features) if index is None else np.asarray(index, dtype=np.intp)
    r_count = stats.n.shape[0]
    theta = np.zeros((r_count, idx.size))
    rank = np.zeros(r_count, np.int64)
    cond = np.ones(r_count)
    for r in range(r_count):
        g = stats.gram[r][np.ix_(idx, idx)]
        theta[r], rank[r], cond[r] = _solve_one(g, stats.zty[r][idx], int(stats.n[r]), ridge)
    # a row without training patches falls back to the mean target of all rows
    bias = stats.ybar.copy()
    empty = stats.n == 0
    if empty.any() and (~empty).any():
        bias[empty] = np.average(stats.ybar[~empty], weights=stats.n[~empty])
    return RowModels(
        mean=stats.mean[:, idx],
        scale=stats.scale[:, idx],
        theta=theta,
        bias=bias,
        rank=rank,
        cond=cond,
        n_train=stats.n.copy(),
        meta=dict(meta or {}),
    )
