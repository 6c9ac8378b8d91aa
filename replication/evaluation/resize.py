"""MATLAB ``imresize`` conventions for enlarging a 2-D map, as separable weight matrices.

MATLAB maps output pixel ``i`` (1-based) of an axis scaled by ``s = out / in`` to the input
coordinate ``u = i / s + 0.5 * (1 - 1 / s)`` (pixel centres aligned, not corners), then

- ``'nearest'``: takes input pixel ``floor(u + 0.5)`` (MATLAB's box kernel is closed on the
  left, so a tie goes to the higher index);
- ``'bilinear'``: weights input pixels ``floor(u)`` and ``floor(u) + 1`` with the triangle
  kernel ``1 - |u - j|``; outside the map MATLAB pads symmetrically, which for this kernel is
  the same as clamping to the edge pixel.

MATLAB widens the kernel (antialiasing) only when an axis shrinks (``s < 1``); this module only
enlarges (or keeps) an axis and refuses to shrink one, rather than approximate that filter.
For Make3D's 55 x 305 laser grid to the literature's 460 x 345 maps both axes enlarge
(55 -> 460 rows, 305 -> 345 columns), so no antialiasing applies.

OpenCV equivalents (checked in ``tests/test_evaluation.py``): ``INTER_NEAREST_EXACT`` takes
``floor((i0 + 0.5) / s)`` (0-based), which is MATLAB's 'nearest'; ``INTER_NEAREST`` takes
``floor(i0 / s)``, which is not. ``INTER_LINEAR`` on float input uses the same centre-aligned
coordinates and edge clamping as MATLAB's 'bilinear' when enlarging.
"""

from __future__ import annotations

import numpy as np

#: The interpolation rules supported (MATLAB's names).
METHODS = ("nearest", "bilinear")


def source_coordinates(n_in: int, n_out: int, scale: float | None = None) -> np.ndarray:
    """MATLAB's input coordinate (1-based) of every output pixel of one axis.

    Parameters
    ----------
    n_in, n_out : int
        Input and output length of the axis (``n_out >= n_in >= 1``).
    scale : float, optional
        ``s``; defaults to ``n_out / n_in`` (MATLAB's ``imresize(A, [rows cols])``). A scalar
        ``imresize(A, s)`` keeps ``s`` itself and makes ``ceil(s * n_in)`` pixels.

    Returns
    -------
    np.ndarray, shape (n_out,)
        ``u = i / s + 0.5 * (1 - 1 / s)`` for ``i = 1 .. n_out``.
    """
    s = n_out / n_in if scale is None else float(scale)
    i = np.arange(1, n_out + 1, dtype=np.float64)
    return i / s + 0.5 * (1.0 - 1.0 / s)


def axis_weights(n_in: int, n_out: int, method: str, scale: float | None = None) -> np.ndarray:
    """The (n_out, n_in) matrix that resizes one axis by MATLAB's rule (``scale`` as in
    :func:`source_coordinates`).

    Raises
    ------
    ValueError
        Unknown ``method``, or ``n_out < n_in`` (MATLAB would antialias; not implemented).
    """
    if method not in METHODS:
        raise ValueError(f"unknown resize method {method!r} (use {', '.join(METHODS)})")
    if n_in < 1 or n_out < n_in or (scale is not None and scale < 1):
        raise ValueError(
            f"resize from {n_in} to {n_out} pixels: only enlarging is implemented (MATLAB "
            "antialiases when it shrinks an axis)"
        )
    u = source_coordinates(n_in, n_out, scale)
    w = np.zeros((n_out, n_in))
    rows = np.arange(n_out)
    if method == "nearest":
        j = np.clip(np.floor(u + 0.5).astype(int), 1, n_in) - 1
        w[rows, j] = 1.0
        return w
    lo = np.floor(u)
    frac = u - lo
    for j, wt in ((lo, 1.0 - frac), (lo + 1, frac)):
        idx = np.clip(j.astype(int), 1, n_in) - 1  # symmetric padding == clamping here
        np.add.at(w, (rows, idx), wt)
    return w


class Resizer:
    """Resize (R, C) maps to one output size by one MATLAB rule (weights built once).

    Parameters
    ----------
    shape_in, shape_out : (int, int)
        Input grid and output map size, rows x columns.
    method : str
        ``"nearest"`` or ``"bilinear"``.
    """

    def __init__(self, shape_in: tuple[int, int], shape_out: tuple[int, int], method: str):
        self.shape_in, self.shape_out, self.method = tuple(shape_in), tuple(shape_out), method
        self._rows = axis_weights(shape_in[0], shape_out[0], method)
        self._cols = axis_weights(shape_in[1], shape_out[1], method)
        # 'nearest': the one input pixel each output pixel reads, per axis
        self._pick_rows, self._pick_cols = self._rows.argmax(axis=1), self._cols.argmax(axis=1)

    def __call__(self, a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Return the resized map, float64 of shape ``shape_out`` (into ``out`` if given)."""
        a = np.asarray(a, dtype=np.float64)
        if a.shape != self.shape_in:
            raise ValueError(f"expected a {self.shape_in} map, got {a.shape}")
        if out is None:
            out = np.empty(self.shape_out)
        if self.method == "nearest":
            # index, not multiply: a non-finite input value must not spread to its neighbours
            return np.take(np.take(a, self._pick_rows, axis=0), self._pick_cols, axis=1, out=out)
        # columns first: the few grid rows are enlarged after, a quarter of the products of
        # the other order for a 55 x 305 grid into a 460 x 345 map
        return np.matmul(self._rows, a @ self._cols.T, out=out)


def imresize(a: np.ndarray, shape_out: tuple[int, int], method: str) -> np.ndarray:
    """``imresize(a, shape_out, method)`` of MATLAB for a 2-D map that is enlarged.

    Parameters
    ----------
    a : np.ndarray, shape (R, C)
    shape_out : (int, int)
        Output rows and columns, each >= the input's.
    method : str
        ``"nearest"`` or ``"bilinear"``.

    Returns
    -------
    np.ndarray, float64, shape ``shape_out``
    """
    a = np.asarray(a)
    if a.ndim != 2:
        raise ValueError(f"expected a 2-D map, got shape {a.shape}")
    return Resizer(a.shape, tuple(shape_out), method)(a)
