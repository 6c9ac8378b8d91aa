"""The 19-block context design of SCN: each patch, its 4 neighbours at 3 scales, 4 column blocks.

Block order (``b`` = block index, features ``j = b * B' + base``): for each scale ``s`` in
``scales`` order (1, 3, 9) the five blocks ``self, left, right, up, down``, where the neighbours
are the scale-s energies ``E[s_idx, clamp(r -/+ s), clamp(c -/+ s)]`` (up = r - s, left = c - s,
clamped at the grid border); then 4 column blocks: the grid rows are split into 4 near-equal
segments (``np.array_split``, top to bottom) and block ``col<q>`` is the mean over segment q's
rows of the scale-1 energies of the patch's column (the same for every row).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from replication.errors import ConfigError
from replication.features.cues import BANKS, N_BLOCKS, UNION, FeatureSettings, check_banks

__all__ = [
    "N_BLOCKS",
    "POSITIONS",
    "base_index",
    "base_names",
    "block_names",
    "column_means",
    "feature_index",
    "feature_names",
    "row_design",
    "rows_design",
]

#: Positions per scale, in block order.
POSITIONS: tuple[str, ...] = ("self", "left", "right", "up", "down")
#: Number of column blocks.
N_COLUMN_BLOCKS = 4
DEFAULT_SCALES: tuple[int, ...] = (1, 3, 9)


def block_names(scales: Iterable[int] = DEFAULT_SCALES) -> list[str]:
    """Names of the blocks in order: ``s1_self, s1_left, ..., s9_down, col1, ..., col4``."""
    names = [f"s{s}_{p}" for s in scales for p in POSITIONS]
    return names + [f"col{q + 1}" for q in range(N_COLUMN_BLOCKS)]


def base_names(banks: Iterable[str], powers: Iterable[float] = (1, 2)) -> list[str]:
    """Names of the base energies of ``banks`` (canonical order), e.g. ``laws_y_E3L3_k2``."""
    powers = tuple(powers)
    return [f"{b}_{f}_k{p:g}" for b in check_banks(banks) for f in BANKS[b].filters for p in powers]


def feature_names(banks: Iterable[str], settings: FeatureSettings | None = None) -> list[str]:
    """Names of the design columns, ``"<block>_<base>"``, e.g. ``s3_left_laws_y_E3L3_k2``."""
    settings = settings or FeatureSettings()
    bases = base_names(banks, settings.powers)
    return [f"{blk}_{b}" for blk in block_names(settings.scales) for b in bases]


def base_index(
    banks: Iterable[str], union_banks: Iterable[str] = UNION, n_powers: int = 2
) -> np.ndarray:
    """Positions of the base energies of ``banks`` among those of ``union_banks``.

    Returns
    -------
    np.ndarray of int, shape (B',)
        So that ``E_union[..., base_index(banks)]`` equals ``base_energies(..., banks)``.
    """
    union_banks = check_banks(union_banks)
    banks = check_banks(banks)
    missing = [b for b in banks if b not in union_banks]
    if missing:
        raise ConfigError(f"bank(s) {', '.join(missing)} not in {', '.join(union_banks)}")
    idx, start = [], 0
    for b in union_banks:
        width = BANKS[b].n_filters * n_powers
        if b in banks:
            idx.extend(range(start, start + width))
        start += width
    return np.asarray(idx, dtype=np.intp)


def feature_index(
    banks: Iterable[str],
    union_banks: Iterable[str] = UNION,
    n_blocks: int = N_BLOCKS,
    n_powers: int = 2,
) -> np.ndarray:
    """Columns of the union design that form a cue's design, in the cue's design order.

    ``row_design(E_union, r)[:, feature_index(banks)] ==
    row_design(E_union[..., base_index(banks)], r)``.

    Returns
    -------
    np.ndarray of int, shape (n_blocks * B',)
    """
    union_banks = check_banks(union_banks)
    sub = base_index(banks, union_banks, n_powers)
    n_union = sum(BANKS[b].n_filters for b in union_banks) * n_powers
    return (np.arange(n_blocks)[:, None] * n_union + sub[None, :]).ravel()


def _check(energies: np.ndarray, ndim: int, row: int, scales) -> tuple[int, int]:
    if energies.ndim != ndim:
        raise ConfigError(f"energies must have {ndim} dimensions, got shape {energies.shape}")
    n_s, n_r = energies.shape[-4], energies.shape[-3]
    if n_s != len(scales):
        raise ConfigError(f"energies have {n_s} scales but scales={tuple(scales)}")
    if n_r < N_COLUMN_BLOCKS:
        raise ConfigError(f"the grid needs at least {N_COLUMN_BLOCKS} rows, got {n_r}")
    if not 0 <= int(row) < n_r:
        raise ConfigError(f"row {row} outside the grid's {n_r} rows")
    return n_r, energies.shape[-2]


def column_means(energies: np.ndarray, base_index: np.ndarray | None = None) -> np.ndarray:
    """The 4 column blocks of every image, for reuse across the rows of one batch.

    Parameters
    ----------
    energies : np.ndarray of float32, shape (N, S, R, C, B)
    base_index : np.ndarray of int, shape (B',), optional

    Returns
    -------
    np.ndarray of float32, shape (N, 4, C, B')
        Mean over each of the 4 row segments (``np.array_split``) of the scale-1 energies.
    """
    e1 = np.asarray(energies)[:, 0]
    if base_index is not None:
        e1 = e1[..., np.asarray(base_index, dtype=np.intp)]
    if e1.shape[1] < N_COLUMN_BLOCKS:
        raise ConfigError(f"the grid needs at least {N_COLUMN_BLOCKS} rows, got {e1.shape[1]}")
    segs = np.array_split(np.arange(e1.shape[1]), N_COLUMN_BLOCKS)
    return np.stack(
        [e1[:, seg].mean(axis=1, dtype=np.float64).astype(np.float32) for seg in segs], axis=1
    )


def rows_design(
    energies: np.ndarray,
    row: int,
    base_index: np.ndarray | None = None,
    scales: Iterable[int] = DEFAULT_SCALES,
    col_means: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Design matrix of one grid row for a batch of images.

    Parameters
    ----------
    energies : np.ndarray of float32, shape (N, S, R, C, B)
        Base energies (:func:`replication.features.energies.base_energies` per image).
    row : int
        Grid row r.
    base_index : np.ndarray of int, shape (B',), optional
        Base-energy columns to use (a cue's subset of the union); default all.
    scales : sequence of int
        The scale factors of the S axis (neighbour shift s at scale s).
    col_means : np.ndarray of float32, shape (N, 4, C, B'), optional
        :func:`column_means` of the same ``energies`` and ``base_index``, computed once per
        batch instead of once per row (they do not depend on the row).
    out : np.ndarray of float32, shape (N, C, n_blocks * B'), optional
        Where to write (may be a column slice of a wider buffer); avoids a fresh allocation.

    Returns
    -------
    np.ndarray of float32, shape (N * C, n_blocks * B')
        Image-major rows (image 0's C patches first); ``n_blocks = 5 * S + 4`` (19).
    """
    scales = tuple(int(s) for s in scales)
    energies = np.asarray(energies)
    n_r, n_c = _check(energies, 5, row, scales)
    idx = None if base_index is None else np.asarray(base_index, dtype=np.intp)

    def pick(a: np.ndarray) -> np.ndarray:
        # select base columns after slicing the row: never copy the whole batch
        return a if idx is None else a[..., idx]

    n_img = energies.shape[0]
    n_b = energies.shape[-1] if idx is None else idx.size
    if col_means is None:
        col_means = column_means(energies, idx)
    elif col_means.shape != (n_img, N_COLUMN_BLOCKS, n_c, n_b):
        raise ConfigError(
            f"col_means has shape {col_means.shape}, expected {(n_img, N_COLUMN_BLOCKS, n_c, n_b)}"
        )
    n_blocks = 5 * len(scales) + N_COLUMN_BLOCKS
    if out is None:
        out = np.empty((n_img, n_c, n_blocks * n_b), np.float32)
    if out.shape != (n_img, n_c, n_blocks * n_b) or (out.size and out.strides[-1] != out.itemsize):
        raise ValueError(f"out must be ({n_img}, {n_c}, {n_blocks * n_b}) with unit last stride")
    flat = out
    out = np.lib.stride_tricks.as_strided(
        flat, (n_img, n_c, n_blocks, n_b), (*flat.strides[:2], n_b * flat.itemsize, flat.itemsize)
    )
    cols = np.arange(n_c)
    for si, s in enumerate(scales):
        up, down = max(row - s, 0), min(row + s, n_r - 1)
        left, right = np.maximum(cols - s, 0), np.minimum(cols + s, n_c - 1)
        e_row = pick(energies[:, si, row])  # (N, C, B')
        out[:, :, 5 * si] = e_row
        out[:, :, 5 * si + 1] = e_row[:, left]
        out[:, :, 5 * si + 2] = e_row[:, right]
        out[:, :, 5 * si + 3] = pick(energies[:, si, up])
        out[:, :, 5 * si + 4] = pick(energies[:, si, down])
    out[:, :, 5 * len(scales) :] = col_means.transpose(0, 2, 1, 3)
    return flat.reshape(n_img * n_c, n_blocks * n_b) if flat.flags.c_contiguous else flat


def row_design(
    energies: np.ndarray,
    row: int,
    base_index: np.ndarray | None = None,
    scales: Iterable[int] = DEFAULT_SCALES,
) -> np.ndarray:
    """Design matrix of one grid row of one image.

    Parameters
    ----------
    energies : np.ndarray of float32, shape (S, R, C, B)
    row : int
    base_index : np.ndarray of int, shape (B',), optional
    scales : sequence of int

    Returns
    -------
    np.ndarray of float32, shape (C, n_blocks * B')
        Column ``j = block * B' + base``; blocks in the order of the module docstring.
    """
    energies = np.asarray(energies)
    _check(energies, 4, row, tuple(scales))
    return rows_design(energies[None], row, base_index, scales)
