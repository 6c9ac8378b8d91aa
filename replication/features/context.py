"""The context design of SCN, assembled from base energies: each patch, its 4 neighbours at every
scale, 4 column blocks (19 blocks with 3 scales).

The block order and names are defined in :mod:`replication.features.layout`. Contents: for each
scale ``s`` the blocks ``self, left, right, up, down`` are the scale-s energies
``E[s_idx, clamp(r -/+ s), clamp(c -/+ s)]`` (up = r - s, left = c - s, clamped at the grid
border); the 4 column blocks split the grid rows into 4 near-equal segments
(``np.array_split``, top to bottom) and block ``col<q>`` is the mean over segment q's rows of the
scale-1 energies of the patch's column (the same for every row).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from replication.errors import ConfigError
from replication.features.layout import N_COLUMN_BLOCKS, POSITIONS, n_blocks

__all__ = ["Band", "RowWindow", "band_rows", "column_means", "row_design", "rows_design"]

DEFAULT_SCALES: tuple[int, ...] = (1, 3, 9)


def _check(energies, ndim: int, row: int, scales) -> tuple[int, int]:
    if isinstance(energies, Band):
        n_s, n_r, n_c = len(energies.parts), energies.n_rows, energies.parts[0].shape[-2]
        if not energies.holds(int(row), scales):
            raise ValueError(f"row {row}: its neighbours are not all in the band")
    else:
        if energies.ndim != ndim:
            raise ConfigError(f"energies must have {ndim} dimensions, got shape {energies.shape}")
        n_s, n_r, n_c = energies.shape[-4], energies.shape[-3], energies.shape[-2]
    if n_s != len(scales):
        raise ConfigError(f"energies have {n_s} scales but scales={tuple(scales)}")
    if n_r < N_COLUMN_BLOCKS:
        raise ConfigError(f"the grid needs at least {N_COLUMN_BLOCKS} rows, got {n_r}")
    if not 0 <= int(row) < n_r:
        raise ConfigError(f"row {row} outside the grid's {n_r} rows")
    return n_r, n_c


def band_rows(r0: int, r1: int, scale: int, n_rows: int) -> tuple[int, int]:
    """Grid rows ``[lo, hi)`` that the design of rows ``[r0, r1)`` reads at one scale: the rows
    themselves and their up/down neighbours ``scale`` rows away (clamped at the border)."""
    return max(int(r0) - int(scale), 0), min(int(r1) + int(scale), int(n_rows))


class Band:
    """Some grid rows of N images' energies, per scale: what the designs of a band of rows read.

    Parameters
    ----------
    parts : list of np.ndarray of float32, shape (N, h_s, C, B)
        Per scale, grid rows ``lo[s] .. lo[s] + h_s - 1``.
    lo : sequence of int
        First grid row held at each scale.
    n_rows : int
        Rows R of the whole grid (neighbours are clamped to it).
    """

    def __init__(self, parts: list[np.ndarray], lo, n_rows: int):
        self.parts, self.lo, self.n_rows = list(parts), tuple(int(v) for v in lo), int(n_rows)

    @classmethod
    def whole(cls, energies: np.ndarray) -> Band:
        """Every row of ``energies`` (N, S, R, C, B), as views."""
        return cls([energies[:, s] for s in range(energies.shape[1])], [0] * energies.shape[1],
                   energies.shape[2])  # fmt: skip

    @property
    def n_images(self) -> int:
        return int(self.parts[0].shape[0])

    def images(self, i0: int, i1: int) -> Band:
        """Images ``i0 .. i1 - 1`` (views)."""
        return Band([p[i0:i1] for p in self.parts], self.lo, self.n_rows)

    def holds(self, row: int, scales) -> bool:
        """Whether the band has every row the design of grid row ``row`` reads."""
        return all(
            self.lo[si] <= lo and hi <= self.lo[si] + self.parts[si].shape[1]
            for si, s in enumerate(scales)
            for lo, hi in [band_rows(row, row + 1, s, self.n_rows)]
        )

    def row(self, si: int, r: int) -> np.ndarray:
        """Grid row ``r`` of scale index ``si``: (N, C, B) view."""
        return self.parts[si][:, r - self.lo[si]]


def _read_after_close(si: int, r: int, out: np.ndarray) -> None:
    raise RuntimeError("row window read after close()")


class RowWindow(Band):
    """The rows of each scale that the designs of grid rows taken in order read, held in a few
    slots and read as they are first needed.

    The design of grid row r reads rows ``r - s``, ``r`` and ``r + s`` of scale s (clamped).
    With ``2 s + 1`` slots a scale's rows form a rolling window and each is read once; with
    fewer (at least 3) a row can be read again later, for less memory. A slot is reused for the
    lowest row held that the current row does not read: rows only move down.

    Parameters
    ----------
    n_images, n_cols, n_base : int
        N, C and B of the energies.
    scales : sequence of int
    n_rows : int
        Rows R of the whole grid.
    read : callable
        ``read(si, r, out)`` writes grid row ``r`` of scale index ``si`` of every image into
        ``out`` (N, C, B) float32.
    slots : sequence of int, optional
        Slots per scale, each clamped to ``[3, 2 s + 1]`` and to R (default ``2 s + 1``).
    close : callable, optional
        Called by :meth:`close` (e.g. to close the files ``read`` keeps open).
    """

    def __init__(self, n_images: int, n_cols: int, n_base: int, scales, n_rows: int, read,
                 slots=None, close=None):  # fmt: skip
        self.scales = tuple(int(s) for s in scales)
        want = [2 * s + 1 for s in self.scales] if slots is None else [int(k) for k in slots]
        self.slots = [
            min(max(k, 3), 2 * s + 1, int(n_rows)) for k, s in zip(want, self.scales, strict=True)
        ]
        parts = [np.empty((n_images, k, n_cols, n_base), np.float32) for k in self.slots]
        super().__init__(parts, [0] * len(parts), n_rows)
        self._read, self._close = read, close
        self.where: list[dict[int, int]] = [{} for _ in parts]  # per scale: grid row -> slot
        self.row_reads = 0  # rows read so far (one row of one scale of every image each)

    def needs(self, row: int, si: int) -> set[int]:
        """Rows of scale index ``si`` the design of grid row ``row`` reads."""
        s, last = self.scales[si], self.n_rows - 1
        return {max(row - s, 0), row, min(row + s, last)}

    def advance(self, row: int) -> None:
        """Read the rows the design of grid row ``row`` needs that no slot holds."""
        for si in range(len(self.parts)):
            need, where = self.needs(row, si), self.where[si]
            for r in sorted(need - where.keys()):
                if len(where) < self.slots[si]:
                    slot = len(where)
                else:  # the lowest row held that this row does not read
                    old = min(k for k in where if k not in need)
                    slot = where.pop(old)
                self._read(si, r, self.parts[si][:, slot])
                where[r] = slot
                self.row_reads += 1

    def close(self) -> None:
        """Release what the reader holds; a later :meth:`advance` that must read raises."""
        if self._close is not None:
            self._close()
        self._read = _read_after_close

    def images(self, i0: int, i1: int) -> RowWindow:
        """Images ``i0 .. i1 - 1`` (views of the same slots)."""
        view = object.__new__(RowWindow)
        Band.__init__(view, [p[i0:i1] for p in self.parts], self.lo, self.n_rows)
        view.scales, view.slots, view.where, view._read = self.scales, self.slots, self.where, None
        view._close = None
        return view

    def holds(self, row: int, scales) -> bool:
        return all(self.needs(row, si) <= self.where[si].keys() for si in range(len(self.parts)))

    def row(self, si: int, r: int) -> np.ndarray:
        return self.parts[si][:, self.where[si][r]]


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
        e1 = np.take(e1, np.asarray(base_index, dtype=np.intp), axis=-1)
    if e1.shape[1] < N_COLUMN_BLOCKS:
        raise ConfigError(f"the grid needs at least {N_COLUMN_BLOCKS} rows, got {e1.shape[1]}")
    segs = np.array_split(np.arange(e1.shape[1]), N_COLUMN_BLOCKS)
    return np.stack(
        [e1[:, seg].mean(axis=1, dtype=np.float64).astype(np.float32) for seg in segs], axis=1
    )


def rows_design(
    energies: np.ndarray | Band,
    row: int,
    base_index: np.ndarray | None = None,
    scales: Iterable[int] = DEFAULT_SCALES,
    col_means: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Design matrix of one grid row for a batch of images.

    Parameters
    ----------
    energies : np.ndarray of float32, shape (N, S, R, C, B), or Band
        Base energies (:func:`replication.features.energies.base_energies` per image), or the
        rows of them that grid row ``row`` reads (then ``col_means`` is required).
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
        Image-major rows (image 0's C patches first); ``n_blocks`` from
        :func:`replication.features.layout.n_blocks` (19 with 3 scales).
    """
    scales = tuple(int(s) for s in scales)
    if not isinstance(energies, Band):
        energies = np.asarray(energies)
    n_r, n_c = _check(energies, 5, row, scales)
    idx = None if base_index is None else np.asarray(base_index, dtype=np.intp)

    def pick(a: np.ndarray) -> np.ndarray:
        # select base columns after slicing the row: never copy the whole batch
        return a if idx is None else np.take(a, idx, axis=-1)

    band = energies if isinstance(energies, Band) else Band.whole(energies)
    n_img = band.n_images
    n_b = band.parts[0].shape[-1] if idx is None else idx.size
    if col_means is None:
        if isinstance(energies, Band):
            raise ValueError("a band of rows needs the column means of the whole grid")
        col_means = column_means(energies, idx)
    elif col_means.shape != (n_img, N_COLUMN_BLOCKS, n_c, n_b):
        raise ConfigError(
            f"col_means has shape {col_means.shape}, expected {(n_img, N_COLUMN_BLOCKS, n_c, n_b)}"
        )
    n_blk = n_blocks(scales)
    if out is None:
        out = np.empty((n_img, n_c, n_blk * n_b), np.float32)
    if out.shape != (n_img, n_c, n_blk * n_b) or (out.size and out.strides[-1] != out.itemsize):
        raise ValueError(f"out must be ({n_img}, {n_c}, {n_blk * n_b}) with unit last stride")
    flat = out
    out = np.lib.stride_tricks.as_strided(
        flat, (n_img, n_c, n_blk, n_b), (*flat.strides[:2], n_b * flat.itemsize, flat.itemsize)
    )
    n_pos = len(POSITIONS)
    for si, s in enumerate(scales):
        rows = {"self": row, "left": row, "right": row}
        rows |= {"up": max(row - s, 0), "down": min(row + s, n_r - 1)}
        for pi, pos in enumerate(POSITIONS):
            e = pick(band.row(si, rows[pos]))  # (N, C, B')
            _shifted(out[:, :, n_pos * si + pi], e, {"left": -s, "right": s}.get(pos, 0))
    out[:, :, n_pos * len(scales) :] = col_means.transpose(0, 2, 1, 3)
    return flat.reshape(n_img * n_c, n_blk * n_b) if flat.flags.c_contiguous else flat


def _shifted(out: np.ndarray, e: np.ndarray, d: int) -> None:
    """``out[:, c] = e[:, clamp(c + d)]`` for (N, C, B') arrays, by slices (no gathered copy)."""
    n_c = e.shape[1]
    k = min(abs(d), n_c)  # columns that read the clamped edge
    if d == 0:
        out[...] = e
    elif d < 0:  # left: column c - |d|, the first column near the left edge
        out[:, k:] = e[:, : n_c - k]
        out[:, :k] = e[:, :1]
    else:  # right: column c + d, the last column near the right edge
        out[:, : n_c - k] = e[:, k:]
        out[:, n_c - k :] = e[:, n_c - 1 :]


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
        Column ``j = block * B' + base``; blocks in :mod:`~replication.features.layout` order.
    """
    energies = np.asarray(energies)
    _check(energies, 4, row, tuple(scales))
    return rows_design(energies[None], row, base_index, scales)
