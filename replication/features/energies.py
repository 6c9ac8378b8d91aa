"""Per-patch filter energies at several scales: ``sum over a patch of |I * F_n|^k``.

Layout of :func:`base_energies`'s output ``E`` (float32, shape (S, R, C, B)): scale, grid row,
grid column, base energy. The base-energy axis is ordered by bank (canonical order
``laws_y, haze_cbcr, nb_y, canny_y``, only the requested ones), then filter within the bank,
then the power k (``settings.powers``).

Geometry
--------
Patch ``(r, c)`` covers image rows ``[er[r], er[r+1])`` and columns ``[ec[c], ec[c+1])`` with
``er = np.round(np.linspace(0, H, R + 1)).astype(int)`` (``ec`` likewise with W, C). At scale
``s`` the uint8 RGB image is down-sampled with ``cv2.resize(..., INTER_AREA)`` to
``(round(W / s), round(H / s))`` (at least 1 pixel), converted to YCbCr and filtered again; the
scale-s energy of patch ``(r, c)`` sums the down-sampled response over the window covering the
scale-1 patches ``r-h..r+h``, ``c-h..c+h`` (``h = (s - 1) // 2``, clamped to the grid), whose
pixel edges are ``np.round(er * H_s / H)`` and ``np.round(ec * W_s / W)``.

Filtering is *correlation* with the masks of :mod:`replication.features.filters`, with the
border of ``settings.padding``. Canny runs on the uint8 Y channel
(:func:`replication.features.color.y_uint8`) after optional Gaussian smoothing.

Implementation: the image is processed in horizontal strips of about 64 K pixels (so that every
intermediate map stays in the L2 cache); each strip is padded by 2 context rows, filtered
(Laws: OpenCV horizontal pass + numpy vertical pass; NB1/NB4 separable; the other NB masks
``cv2.filter2D``), raised to the powers and summed into its grid-row bands with a small 0/1
matrix product. Column bands use ``np.add.reduceat`` (or a sparse 0/1 matrix at coarse scales,
where bands are short or empty); windows at scales > 1 are separable box sums. Canny runs on the
whole image. No Python loop runs over pixels or patches (loops run over strips, filters and
scales).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator

import cv2
import numpy as np
from scipy import sparse

from replication.errors import ConfigError
from replication.features.color import check_rgb_image, transform_matrix, y_uint8
from replication.features.cues import BANKS, FeatureSettings, check_banks
from replication.features.filters import (
    LAWS_VECTORS,
    NB_SCALE,
    averaging_mask,
    cv2_border,
    nevatia_babu_masks,
)

__all__ = [
    "band_edges",
    "base_energies",
    "canny_response",
    "grid_edges",
    "scaled_shape",
]

_PAD = 2  # vertical context rows of a strip: radius of the largest (5x5) mask
_STRIP_PIXELS = 1 << 16  # target pixels per strip (one float32 map ~ 256 KB)


def grid_edges(n_pixels: int, n_cells: int) -> np.ndarray:
    """Patch edges along one axis: ``np.round(np.linspace(0, n_pixels, n_cells + 1))``.

    Returns
    -------
    np.ndarray of int, shape (n_cells + 1,)
    """
    return np.round(np.linspace(0, n_pixels, n_cells + 1)).astype(int)


def scaled_shape(shape: tuple[int, int], scale: int) -> tuple[int, int]:
    """(H_s, W_s) of the image down-sampled by ``scale``: ``round(H / s)``, ``round(W / s)``, >= 1."""
    h, w = shape
    if scale == 1:
        return h, w
    return max(1, round(h / scale)), max(1, round(w / scale))


def band_edges(edges: np.ndarray, n_full: int, n_scaled: int) -> np.ndarray:
    """Scale-1 patch edges mapped into a down-sampled axis: ``np.round(edges * n_s / n)``."""
    edges = np.asarray(edges)
    if n_full == n_scaled:
        return edges.astype(int)
    return np.round(edges * n_scaled / n_full).astype(int)


def canny_response(
    y8: np.ndarray, settings: FeatureSettings, border: int | None = None
) -> np.ndarray:
    """The Canny "filter" output on a uint8 Y image.

    Parameters
    ----------
    y8 : np.ndarray of uint8, shape (H, W)
    settings : FeatureSettings
    border : int, optional
        OpenCV border type of the Gaussian smoothing (default: from ``settings.padding``).

    Returns
    -------
    np.ndarray of float32, shape (H, W)
        0/1 edge map (``canny_output="binary"``), or the 3x3 Sobel gradient magnitude on the
        edges and 0 elsewhere (``"magnitude"``).
    """
    cs = settings.canny
    border = cv2_border(settings.padding) if border is None else border
    img = y8
    if cs.blur_sigma > 0:
        img = cv2.GaussianBlur(y8, (0, 0), cs.blur_sigma, borderType=border)
    edges = cv2.Canny(img, cs.low, cs.high, apertureSize=3, L2gradient=cs.l2)
    if cs.output == "binary":
        return (edges > 0).astype(np.float32)
    dx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    mag = cv2.magnitude(dx, dy) if cs.l2 else cv2.add(cv2.absdiff(dx, 0), cv2.absdiff(dy, 0))
    mag[edges == 0] = 0.0
    return mag


# ---------------------------------------------------------------------------------------------
# filter plans: the kernels of the requested banks, applied strip by strip


class _Plan:
    """Precomputed kernels of the requested banks (built once per call)."""

    def __init__(self, banks: tuple[str, ...], settings: FeatureSettings) -> None:
        self.banks = banks
        self.settings = settings
        self.border = cv2_border(settings.padding)
        self.laws_rows = dict(LAWS_VECTORS)
        avg = averaging_mask()
        self.avg_col = np.ascontiguousarray(avg[:, 1] / avg[:, 1].sum())
        self.avg_row = np.ascontiguousarray(avg[1] / avg[1].sum())
        # NB1 and NB4 are separable: (column, row) pairs with exact symmetric taps
        edge = np.array([-1.0, -1.0, 0.0, 1.0, 1.0], np.float32) * np.float32(100 / NB_SCALE)
        ones = np.ones(5, np.float32)
        self.nb = list(nevatia_babu_masks())
        self.nb[0] = (ones, edge)
        self.nb[3] = (-edge, ones)
        need = set()
        for b in banks:
            need.update(BANKS[b].channels)
        self.float_channels = tuple(
            c for c in ("Y", "Cb", "Cr") if c in need and (c != "Y" or self.y_float_needed)
        )
        self.matrices = [transform_matrix((c,)) for c in self.float_channels]
        self.n_filters = sum(BANKS[b].n_filters for b in banks)

    @property
    def y_float_needed(self) -> bool:
        return "laws_y" in self.banks or "nb_y" in self.banks

    def responses(
        self, strip_u8: np.ndarray, canny: np.ndarray | None
    ) -> Iterator[tuple[np.ndarray, bool]]:
        """Yield every filter response of a padded strip, in base-energy order.

        Parameters
        ----------
        strip_u8 : np.ndarray of uint8, shape (n + 2 * _PAD, W, 3)
            Image rows with ``_PAD`` context rows above and below.
        canny : np.ndarray of float32, shape (n, W), or None
            The strip's rows of the whole-image Canny map.

        Yields
        ------
        (response, binary)
            ``response`` float32 (n, W): the valid rows; ``binary`` is True for a 0/1 map.
        """
        b = self.border
        n = strip_u8.shape[0] - 2 * _PAD
        planes = {}
        if self.float_channels:
            f = strip_u8.astype(np.float32)
            for c, m in zip(self.float_channels, self.matrices, strict=True):
                planes[c] = cv2.transform(f, m).reshape(strip_u8.shape[:2])
        for bank in self.banks:
            if bank == "laws_y":
                yield from ((r, False) for r in self._laws(planes["Y"], n))
            elif bank == "haze_cbcr":
                for c in ("Cb", "Cr"):
                    src = planes[c][_PAD - 1 : _PAD + n + 1]
                    r = cv2.sepFilter2D(src, cv2.CV_32F, self.avg_row, self.avg_col, borderType=b)
                    yield r[1:-1], False
            elif bank == "nb_y":
                y = planes["Y"]
                for m in self.nb:
                    if isinstance(m, tuple):
                        r = cv2.sepFilter2D(y, cv2.CV_32F, m[1], m[0], borderType=b)
                    else:
                        r = cv2.filter2D(y, cv2.CV_32F, m, borderType=b)
                    yield r[_PAD : _PAD + n], False
            elif bank == "canny_y":
                yield canny, self.settings.canny_output == "binary"

    def _laws(self, y: np.ndarray, n: int) -> Iterator[np.ndarray]:
        """Laws responses (n, W) of a padded Y strip: horizontal pass by OpenCV, vertical by numpy.

        With ``a`` a horizontally filtered map and ``P = a[i-1] + a[i+1]``:
        vertical L3 = P + 2 a[i], E3 = a[i+1] - a[i-1], S3 = 2 a[i] - P.
        """
        src = y[_PAD - 1 : _PAD + n + 1]
        horiz = [
            cv2.filter2D(src, cv2.CV_32F, self.laws_rows[name][None, :], borderType=self.border)
            for name in ("L3", "E3", "S3")
        ]
        pair = [np.add(h[:-2], h[2:]) for h in horiz]
        for col in ("L3", "E3", "S3"):
            for h, p in zip(horiz, pair, strict=True):
                mid = h[1:-1]
                if col == "L3":
                    yield cv2.scaleAdd(mid, 2.0, p)
                elif col == "E3":
                    yield np.subtract(h[2:], h[:-2])
                else:
                    yield cv2.addWeighted(mid, 2.0, p, -1.0, 0.0)


def _border_rows(rows: np.ndarray, n: int, padding: str) -> np.ndarray:
    """Map row indices outside [0, n) inside, as OpenCV's border of ``padding`` does."""
    if padding == "replicate":
        return np.clip(rows, 0, n - 1)
    # BORDER_REFLECT (cba|abc): period 2n
    j = np.mod(rows, 2 * n)
    return np.where(j >= n, 2 * n - 1 - j, j)


def _strips(n_rows: int, width: int) -> list[tuple[int, int]]:
    """Split rows [0, n_rows) into strips of about _STRIP_PIXELS pixels: (first row, stop)."""
    target = max(8, _STRIP_PIXELS // max(width, 1))
    n = max(1, round(n_rows / target))
    cuts = np.round(np.linspace(0, n_rows, n + 1)).astype(int)
    return [(int(a), int(b)) for a, b in itertools.pairwise(cuts) if b > a]


def _band_energies(
    image: np.ndarray,
    row_edges: np.ndarray,
    col_edges: np.ndarray,
    plan: _Plan,
) -> np.ndarray:
    """Sums of |response|^k over each band (row band x column band) of one image.

    Returns
    -------
    np.ndarray of float32, shape (R, C, B), B = filters x powers
    """
    h, w = image.shape[:2]
    settings = plan.settings
    powers = settings.powers
    n_f = plan.n_filters
    n_r = len(row_edges) - 1
    canny = None
    if "canny_y" in plan.banks:
        canny = canny_response(y_uint8(image), settings, plan.border)

    n_p = len(powers)
    rows_sum = np.zeros((n_r, n_f * n_p, w), np.float32)
    # band of every image row (rows of empty bands never occur)
    row_band = np.searchsorted(row_edges, np.arange(h), side="right") - 1
    for y0, y1 in _strips(h, w):
        n = y1 - y0
        idx = _border_rows(np.arange(y0 - _PAD, y1 + _PAD), h, settings.padding)
        strip = image[idx] if (y0 < _PAD or y1 + _PAD > h) else image[y0 - _PAD : y1 + _PAD]
        # band membership of the strip's rows: (bands b0..b1-1, n)
        b0, b1 = int(row_band[y0]), int(row_band[y1 - 1]) + 1
        ind = np.zeros((b1 - b0, n), np.float32)
        ind[row_band[y0:y1] - b0, np.arange(n)] = 1.0
        tmp = np.empty((n_p, n, w), np.float32)
        resp_iter = plan.responses(strip, None if canny is None else canny[y0:y1])
        for fi, (resp, binary) in enumerate(resp_iter):
            target = rows_sum[b0:b1, fi * n_p : (fi + 1) * n_p]
            if binary:  # |e|^k == e for a 0/1 map: one sum serves every power
                target += np.matmul(ind, resp)[:, None, :]
                continue
            for pi, p in enumerate(powers):
                if p == 1:
                    np.abs(resp, out=tmp[pi])
                elif p == 2:
                    np.square(resp, out=tmp[pi])
                else:
                    np.power(np.abs(resp, out=tmp[pi]), p, out=tmp[pi])
            # (bands, n) @ (P, n, W) -> (P, bands, W)
            target += np.matmul(ind, tmp).transpose(1, 0, 2)
    # column bands; empty bands (possible at coarse scales) sum to zero
    n_c = len(col_edges) - 1
    if w >= 4 * n_c:  # long segments: reduceat is fastest
        out = np.add.reduceat(rows_sum, np.minimum(col_edges[:-1], w - 1), axis=2)
        empty = col_edges[1:] == col_edges[:-1]
        if empty.any():
            out[:, :, empty] = 0.0
    else:  # short or empty segments: sparse 0/1 (W, C) membership matrix
        label = np.searchsorted(col_edges, np.arange(w), side="right") - 1
        member = sparse.csr_matrix((np.ones(w, np.float32), (np.arange(w), label)), shape=(w, n_c))
        out = (rows_sum.reshape(-1, w) @ member).reshape(n_r, -1, n_c)
    return np.ascontiguousarray(out.transpose(0, 2, 1))


def _box_sums(x: np.ndarray, h: int, axis: int) -> np.ndarray:
    """Sums over ``i-h..i+h`` along ``axis``, clamped to the array (float32, terms >= 0)."""
    n = x.shape[axis]
    moved = np.moveaxis(x, axis, 0)
    pad = np.zeros((n + 2 * h, *moved.shape[1:]), np.float32)
    pad[h : h + n] = moved
    acc = pad[0:n].copy()
    for d in range(1, 2 * h + 1):
        acc += pad[d : d + n]
    return np.moveaxis(acc, 0, axis)


def _window_sums(band: np.ndarray, h: int) -> np.ndarray:
    """Sum (R, C, B) band energies over windows of bands r-h..r+h, c-h..c+h, clamped.

    Separable box sums of the zero-padded array (float32; all terms >= 0, so no cancellation).
    """
    if h == 0:
        return band
    return np.ascontiguousarray(_box_sums(_box_sums(band, h, 0), h, 1))


def base_energies(
    image: np.ndarray,
    grid_shape: tuple[int, int],
    banks: Iterable[str],
    settings: FeatureSettings | None = None,
) -> np.ndarray:
    """Per-patch energies of the requested banks at every scale.

    Parameters
    ----------
    image : np.ndarray of uint8, shape (H, W, 3)
        RGB image.
    grid_shape : (R, C)
        Patch grid (rows down, columns across); need not divide (H, W); ``R <= H``, ``C <= W``.
    banks : iterable of str
        Bank names (any order; output follows the canonical order); empty gives B = 0.
    settings : FeatureSettings, optional
        Defaults to ``FeatureSettings()``.

    Returns
    -------
    np.ndarray of float32, shape (S, R, C, B)
        ``S = len(settings.scales)``, ``B = sum(filters of banks) * len(settings.powers)``.
        Energies at scale s > 1 are window sums over s x s patches (larger than at scale 1).
        Units: (0-255 intensity units x mask gain)^k summed over pixels of the scaled image.

    Raises
    ------
    DataError
        On a non-uint8 or non-RGB image.
    ConfigError
        On unknown banks or a grid finer than the image.
    """
    image = check_rgb_image(image)
    settings = settings or FeatureSettings()
    banks = check_banks(banks)
    try:
        n_r, n_c = (int(v) for v in grid_shape)
    except (TypeError, ValueError):
        raise ConfigError(f"grid_shape must be (rows, cols), got {grid_shape!r}") from None
    h, w = image.shape[:2]
    if not (1 <= n_r <= h and 1 <= n_c <= w):
        raise ConfigError(f"grid {n_r}x{n_c} does not fit an image of {h}x{w} pixels")
    plan = _Plan(banks, settings)
    n_b = plan.n_filters * len(settings.powers)
    out = np.zeros((len(settings.scales), n_r, n_c, n_b), np.float32)
    if n_b == 0:
        return out
    image = np.ascontiguousarray(image)
    er, ec = grid_edges(h, n_r), grid_edges(w, n_c)
    for si, s in enumerate(settings.scales):
        if s == 1:
            img_s = image
        else:
            hs, ws = scaled_shape((h, w), s)
            img_s = cv2.resize(image, (ws, hs), interpolation=cv2.INTER_AREA)
        hs, ws = img_s.shape[:2]
        band = _band_energies(img_s, band_edges(er, h, hs), band_edges(ec, w, ws), plan)
        out[si] = _window_sums(band, (s - 1) // 2)
    return out
