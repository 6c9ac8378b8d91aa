"""One linear least-squares model per patch row, solved from the normal equations.

Each grid row ``r`` gets its own parameters (Saxena, Chung & Ng 2005): the statistics of a patch
depend on its height in the image. For row ``r`` we solve

    theta_r = argmin sum_i (y_i - b_r - z_i' theta_r)^2 + lam * n_r * |theta_r|^2

over the valid training patches ``i`` of that row, where ``y`` is ln(depth) (or depth) and ``z``
the features standardised with the row's training mean and standard deviation (so the tiny ridge
``lam`` means the same thing for every feature and the bias is simply the mean target). The ridge
keeps rank-deficient designs finite and reproducible: the Canny variant's binary edge map has
identical k=1 and k=2 columns.

Because standardisation is per column, the normal equations of any subset of columns are a
sub-block of the full Gram matrix. :func:`replication.normal_equations.split_statistics` is
therefore computed once over the union of all variants' features, and :func:`solve_rows` splits
it for each variant.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg
from scipy.linalg import lapack

from replication.atomic import save_npz
from replication.errors import ModelError
from replication.normal_equations import RowStatistics, inverse_target

__all__ = ["PREDICT_CHUNK", "RowModels", "solve_rows"]

#: Images predicted at once (:meth:`RowModels.predict_energies`). One: an image's float64
#: energies (14 MB on the Make3D grid) stay in the last-level cache from their conversion to the
#: products that read them; eight at a time (110 MB) took 1.5-1.9 x as long. Each image's
#: arithmetic is the same whatever the chunk. A caller that streams images reads them in chunks
#: of this size.
PREDICT_CHUNK = 1
#: Significant digits kept of a row's condition estimate: LAPACK's estimate (``dpocon``) of the
#: same factor differs in its last bits from one process to the next (it depends on where its
#: workspace lands in memory), so a run records it rounded, the same in every process.
COND_DIGITS = 6


def _rounded(x: float, digits: int = COND_DIGITS) -> float:
    """``x`` to ``digits`` significant digits (inf and NaN as they are, and ``x`` itself where
    rounding would overflow to inf)."""
    if not np.isfinite(x):
        return float(x)
    r = float(f"{x:.{digits - 1}e}")
    return r if np.isfinite(r) else float(x)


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
        Condition number of each row's ridged system, to :data:`COND_DIGITS` significant
        digits: LAPACK's 1-norm estimate from its Cholesky factor; where that factorisation
        fails, the ratio of the largest to the smallest kept eigenvalue (2-norm); 1 for a row
        without features or patches, inf for a singular system.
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
        # standardisation folded into the weights; centring first keeps float32 products
        # accurate to ~1e-6 of ln depth without a float64 copy of the design
        w = (self.theta[r] / self.scale[r]).astype(np.float32)
        y = (x - self.mean[r].astype(np.float32)) @ w + self.bias[r]
        return self._to_depth(y)

    def _to_depth(self, y: np.ndarray) -> np.ndarray:
        """Regression target -> depth in metres, clipped to the training range if recorded."""
        d = inverse_target(y, self.meta.get("target", "log"))
        lo, hi = self.meta.get("depth_range", (None, None))
        return d if lo is None else np.clip(d, lo, hi)

    def predict_bias(self, n_images: int, n_cols: int) -> np.ndarray:
        """Depth grids (N, R, C) float32 metres of a bias-only model (no features)."""
        if self.n_features:
            raise ModelError(f"model has {self.n_features} features: it needs energies")
        y = np.broadcast_to(self.bias[None, :, None], (n_images, self.n_rows, n_cols))
        return self._to_depth(y).astype(np.float32)

    def predict_energies(
        self,
        energies: np.ndarray,
        scales: Sequence[int] = (1, 3, 9),
        base_index: np.ndarray | None = None,
    ) -> np.ndarray:
        """Depth grids straight from base energies, without building any design matrix.

        The model is linear in its 19 blocks, and each block is the base energies shifted by
        whole patches, so every row's prediction is a handful of (k*C, B) x (B, 3) products of
        the energy rows themselves, with the left/right shifts applied to the products.

        Parameters
        ----------
        energies : np.ndarray of float32, shape (N, S, R, C, B)
            Base energies (a cue's own, or the union with ``base_index`` selecting the cue's).
        scales : sequence of int
            Scale factors of the S axis.
        base_index : np.ndarray of int, optional

        Returns
        -------
        np.ndarray of float32, shape (N, R, C)
            Depth in metres, clipped to the training range.
        """
        from replication.features.context import column_means
        from replication.features.layout import POSITIONS, n_blocks

        n_img, n_s, n_r, n_c = energies.shape[:4]
        if n_s != len(scales):
            raise ModelError(f"energies have {n_s} scales, expected {len(scales)} ({scales})")
        idx = None if base_index is None else np.asarray(base_index, dtype=np.intp)
        n_b = energies.shape[-1] if idx is None else idx.size
        n_blk = n_blocks(scales)
        if self.n_features != n_blk * n_b:
            raise ModelError(
                f"model expects {self.n_features} features per patch, energies give "
                f"{n_blk} blocks x {n_b} = {n_blk * n_b}"
            )
        w_all = self.theta / self.scale  # weights on raw features, (R, F)
        offset = self.bias - np.einsum("rf,rf->r", self.mean, w_all)
        w_all = w_all.reshape(n_r, n_blk, n_b)
        n_pos = len(POSITIONS)
        slf, lft, rgt, up, down = (
            POSITIONS.index(p) for p in ("self", "left", "right", "up", "down")
        )
        cols = np.arange(n_c)
        w_col = w_all[:, n_pos * n_s :].reshape(n_r, -1)  # (R, 4 B): the column blocks
        # Per scale, the five weight vectors that read each energy row a: its own row's
        # self/left/right, the "up" of row a + s and the "down" of row a - s (the same for every
        # image, so built once).
        w5s = []
        for si, s in enumerate(scales):
            b0, s_in = n_pos * si, min(s, n_r)
            w5 = np.zeros((n_r, n_b, 5))
            w5[:, :, :3] = w_all[:, [b0 + slf, b0 + lft, b0 + rgt]].transpose(0, 2, 1)
            w5[: n_r - s_in, :, 3] = w_all[s_in:, b0 + up]
            w5[s_in:, :, 4] = w_all[: n_r - s_in, b0 + down]
            w5s.append(w5)
        y = np.empty((n_img, n_r, n_c))
        step = PREDICT_CHUNK
        for i in range(0, n_img, step):
            e = energies[i : i + step]
            # np.take: numpy's fancy indexing of a short last axis is ~4x slower
            e = np.ascontiguousarray(e if idx is None else np.take(e, idx, axis=-1), np.float64)
            k = e.shape[0]
            # All rows at once: (C, B) x (B, 5) products of each energy row with its five weight
            # vectors, batched over images and rows; shifts by whole patches then move the
            # products, not the energies. Rows within s of an edge read the edge row.
            acc = np.empty((k, n_r, n_c))
            acc[:] = offset[None, :, None]
            for si, s in enumerate(scales):
                b0, s_in = n_pos * si, min(s, n_r)
                es = e[:, si]  # (k, R, C, B)
                p = np.matmul(es, w5s[si])  # (k, R, C, 5)
                acc += p[..., 0]
                acc += p[:, :, np.maximum(cols - s, 0), 1]
                acc += p[:, :, np.minimum(cols + s, n_c - 1), 2]
                acc[:, s_in:] += p[:, : n_r - s_in, :, 3]
                acc[:, : n_r - s_in] += p[:, s_in:, :, 4]
                acc[:, :s_in] += (es[:, 0] @ w_all[:s_in, b0 + up].T).transpose(0, 2, 1)
                acc[:, n_r - s_in :] += (es[:, -1] @ w_all[n_r - s_in :, b0 + down].T).transpose(
                    0, 2, 1
                )
            cm = column_means(e).transpose(0, 2, 1, 3).reshape(k, n_c, -1)  # (k, C, 4 B)
            acc += (cm @ w_col.T).transpose(0, 2, 1)
            y[i : i + step] = acc
        return self._to_depth(y).astype(np.float32)

    def save(self, path: Path) -> Path:
        """Write one ``.npz`` with arrays and JSON metadata, atomically."""
        path = Path(path)
        save_npz(
            path,
            mean=self.mean,
            scale=self.scale,
            theta=self.theta,
            bias=self.bias,
            rank=self.rank,
            cond=self.cond,
            n_train=self.n_train,
            meta=np.array(json.dumps(self.meta, sort_keys=True)),
        )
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
        return theta, int(rank), _rounded(w[-1] / w[keep][0]) if keep.any() else float("inf")
    theta = scipy.linalg.cho_solve((c, low), b, check_finite=False)
    anorm = float(np.max(np.sum(np.abs(a), axis=0)))
    rcond, _ = lapack.dpocon(c, anorm, uplo="L")
    return theta, int(rank), _rounded(1.0 / rcond) if rcond > 0 else float("inf")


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
