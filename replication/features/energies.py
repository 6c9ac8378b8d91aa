"""Per-patch filter energies at several scales: the mean over a patch of ``|I * F_n|^k``.

Layout of :func:`base_energies`'s output ``E`` (float32, shape (S, R, C, B)): scale, grid row,
grid column, base energy. The base-energy axis is ordered by bank (canonical order
``laws_y, haze_cbcr, nb_y, canny_y``, only the requested ones), then filter within the bank,
then the power k (``settings.powers``).

Energies are *means*, not sums: on a 1704 x 2272 image the 55 x 305 grid has patches of 41-42 x
5-6 pixels (205-252 px, alternating column by column), and a sum would carry that area into
every feature. A mean is the same number for a patch of any size on a stationary texture.

Geometry
--------
Patch ``(r, c)`` covers image rows ``[er[r], er[r+1])`` and columns ``[ec[c], ec[c+1])`` with
``er = np.round(np.linspace(0, H, R + 1)).astype(int)`` (``ec`` likewise with W, C). At scale
``s`` the uint8 RGB image is down-sampled with ``cv2.resize(..., INTER_AREA)`` to
``(round(W / s), round(H / s))`` (at least 1 pixel), converted to YCbCr and filtered again; the
scale-s energy of patch ``(r, c)`` is the mean of ``|response|^k`` over the down-sampled pixels
of the window covering the scale-1 patches ``r-h..r+h``, ``c-h..c+h`` (``h = (s - 1) // 2``,
clamped to the grid), whose pixel edges are ``np.round(er * H_s / H)`` and
``np.round(ec * W_s / W)``: the window's sum divided by its pixel count. A window that covers no
pixel (only possible when the grid is finer than a down-sampled image) has energy 0.

Colour (:mod:`replication.features.color`): float YCbCr, or rounded to integers with
``settings.round_ycbcr``. Filtering is *correlation* with the masks of
:mod:`replication.features.filters` under ``settings.mask_scaling``, with the border of
``settings.padding`` (``valid_copy``: valid response, outermost rows and columns copied outward).
Canny runs on the uint8 Y channel (:func:`replication.features.color.y_uint8`, the exact rounded
Y whatever ``round_ycbcr`` says) after optional Gaussian smoothing with the border of
``settings.padding`` (replicate under ``valid_copy``), with fixed thresholds or, under
``canny_thresholds=matlab_auto``, thresholds chosen per image by MATLAB's rule
(:func:`matlab_auto_thresholds`).

Implementation: each scale is processed in horizontal strips made of whole patch-row bands (about
64 K pixels, so that every intermediate map stays in the L2 cache); each strip gets 2 context rows
above and below, is converted to YCbCr and filtered (Laws: OpenCV horizontal pass + vertical
combinations; NB1/NB4 as a horizontal pass and a 5-row sum; the other NB masks as NB1 or NB4 plus
a sparse 8-tap correction by ``cv2.filter2D``), with the masks of the ``plain`` scaling. Per
strip, the column sums of ``|r|^k`` over each row band are ``cv2.reduce`` calls (``REDUCE_SUM``
of ``|r|``, ``REDUCE_SUM2`` of ``|r|`` for k = 2, of ``r^2`` for k = 4), or, for strips of many
short bands (coarse scales), differences of float64 integral images. Under ``valid_copy`` the
border rows are copied on the strip's responses and the border columns on these column sums.
Column bands are then summed by small 0/1 matrix products over tiles of columns, the mask scale
factors are applied to the band sums as ``factor**k``, windows at scales > 1 are box sums of band
sums (``cv2.boxFilter`` in float64), and each window sum is divided by its pixel count. Canny runs
on the whole image. No Python loop runs over pixels or patches (loops run over strips, bands of a
strip, filters and scales).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import cv2
import numpy as np

from replication.errors import ConfigError
from replication.features.color import check_rgb_image, y_uint8, ycbcr_planes
from replication.features.cues import BANKS, FeatureSettings, check_banks
from replication.features.filters import (
    LAWS_VECTORS,
    NB_SCALE,
    averaging_gain,
    cv2_border,
    laws_gains,
    nb_decomposition,
)

__all__ = [
    "MATLAB_HIST_BINS",
    "MATLAB_PERCENT_NOT_EDGES",
    "MATLAB_THRESHOLD_RATIO",
    "band_edges",
    "base_energies",
    "canny_response",
    "grid_edges",
    "matlab_auto_bin",
    "matlab_auto_thresholds",
    "scaled_shape",
    "window_pixels",
]

_PAD = 2  # vertical context rows of a strip: radius of the largest (5x5) mask
_STRIP_PIXELS = 1 << 16  # target pixels per strip (one float32 map ~ 256 KB)
_MIN_STRIP_ROWS = 8  # every strip but a whole-image one has at least this many rows
_COLUMN_TILE = 16  # column bands per 0/1 matrix product in the column sums
_INTEGRAL_BANDS = 16  # strips of this many bands or more: integral images, not cv2.reduce
_CV_CHANNELS = 256  # channels per cv2.boxFilter call (OpenCV's limit is 512)

# kinds of filter outputs (every response is yielded as |r| >= 0)
_NONNEG, _BINARY = 1, 2

# MATLAB's ``edge(I, 'canny')`` without thresholds (its ``selectThresholds``): the high threshold
# is the first of 64 bins of ``imhist`` of the gradient magnitude divided by its maximum whose
# cumulative count exceeds PercentOfPixelsNotEdges of the pixels, divided by 64; the low one is
# ThresholdRatio times the high one.
#: MATLAB's ``PercentOfPixelsNotEdges``.
MATLAB_PERCENT_NOT_EDGES = 0.7
#: MATLAB's ``ThresholdRatio`` (low threshold / high threshold).
MATLAB_THRESHOLD_RATIO = 0.4
#: Bins of MATLAB's ``imhist(magGrad, 64)``.
MATLAB_HIST_BINS = 64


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


def _window_lengths(edges: np.ndarray, half: int) -> np.ndarray:
    """Pixels covered along one axis by the windows of bands ``i-half..i+half`` (clamped)."""
    n = len(edges) - 1
    i = np.arange(n)
    return edges[np.minimum(i + half, n - 1) + 1] - edges[np.maximum(i - half, 0)]


def window_pixels(row_edges: np.ndarray, col_edges: np.ndarray, half: int) -> np.ndarray:
    """Pixel count of every energy window: (R, C) int, the divisor of the window sums.

    Parameters
    ----------
    row_edges, col_edges : np.ndarray of int
        Band edges in the (down-sampled) image, as from :func:`band_edges`.
    half : int
        ``(s - 1) // 2`` at scale ``s``.
    """
    return np.outer(_window_lengths(row_edges, half), _window_lengths(col_edges, half))


def _auto_bin(compared: np.ndarray, squared: bool) -> int:
    """:func:`matlab_auto_bin` of a magnitude (``squared=False``) or of its square."""
    compared = np.asarray(compared)
    if compared.ndim != 2:
        raise ValueError(f"need a 2-D gradient magnitude, got shape {compared.shape}")
    h, w = compared.shape
    flat = compared.ravel()
    peak = float(flat.max()) if flat.size else 0.0
    if not peak > 0.0:
        return 0
    # The cumulative count first exceeds 0.7 * h * w (MATLAB's PercentOfPixelsNotEdges*m*n, in
    # that order) in the bin of the pixel of 0-based rank floor(0.7 * h * w) in sorted order:
    # the bin index is a non-decreasing function of the magnitude, so that one order statistic
    # gives the bin without a histogram.
    rank = math.floor(MATLAB_PERCENT_NOT_EDGES * h * w)
    value = float(np.partition(flat, rank)[rank])
    x = math.sqrt(value) / math.sqrt(peak) if squared else value / peak
    last = MATLAB_HIST_BINS - 1
    return min(math.floor(x * last + 0.5), last) + 1


def matlab_auto_bin(magnitude: np.ndarray) -> int:
    """The 1-based ``imhist`` bin of MATLAB's automatic high Canny threshold.

    MATLAB divides the gradient magnitude by its maximum and takes ``imhist(m, 64)``, whose
    bins (for a floating-point image in [0, 1]) are centred on ``0, 1/63, ..., 1``: bin ``p``
    (1-based) holds ``(p - 1.5) / 63 <= m < (p - 0.5) / 63``, i.e. the 0-based bin of ``m`` is
    ``floor(63 m + 0.5)``. The result is the first ``p`` whose cumulative count exceeds
    ``0.7 * H * W`` (:data:`MATLAB_PERCENT_NOT_EDGES`).

    Parameters
    ----------
    magnitude : np.ndarray, shape (H, W), any real dtype
        Gradient magnitude, >= 0, in any unit (only its ratios to the maximum matter).

    Returns
    -------
    int
        In ``1 .. 64``; 0 when the magnitude is all zeros (no threshold: no edges).

    Raises
    ------
    ValueError
        If ``magnitude`` is not 2-D.
    """
    return _auto_bin(magnitude, squared=False)


def matlab_auto_thresholds(magnitude: np.ndarray) -> tuple[float, float]:
    """MATLAB's automatic Canny thresholds for a gradient magnitude, in its own units.

    ``high = k / 64 * max(magnitude)`` with ``k = matlab_auto_bin(magnitude)``, and
    ``low = 0.4 * high`` (:data:`MATLAB_THRESHOLD_RATIO`): MATLAB's thresholds on the
    normalised magnitude, times the maximum. A pixel passes a threshold when its magnitude is
    strictly greater (as in MATLAB and ``cv2.Canny``).

    Parameters
    ----------
    magnitude : np.ndarray, shape (H, W), any real dtype
        Gradient magnitude, >= 0.

    Returns
    -------
    (low, high) : tuple of float
        In the units of ``magnitude``; ``(0.0, 0.0)`` for an all-zero magnitude.
    """
    k = matlab_auto_bin(magnitude)
    if k == 0:
        return 0.0, 0.0
    high = k / MATLAB_HIST_BINS * float(np.max(magnitude))
    return MATLAB_THRESHOLD_RATIO * high, high


def _sobel(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 3x3 Sobel derivatives ``cv2.Canny`` computes (replicate border), int16 (exact)."""
    dx = cv2.Sobel(img, cv2.CV_16S, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(img, cv2.CV_16S, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    return dx, dy


def _matlab_auto_canny_args(dx: np.ndarray, dy: np.ndarray, l2: bool) -> tuple[float, float] | None:
    """``cv2.Canny`` thresholds that apply MATLAB's automatic ones to this Sobel gradient.

    ``cv2.Canny`` keeps a pixel when its integer L1 magnitude, or its integer *squared* L2
    magnitude (it squares an L2 threshold itself), exceeds the floor of the threshold. So the
    thresholds are computed on that integer quantity ``c`` with maximum ``C`` (high:
    ``floor(k * C / 64)`` under L1, ``floor(k^2 * C / 64^2)`` under L2, in integers; low:
    from ``0.4 * k / 64`` as MATLAB has it) and passed as ``floor + 0.5`` (its square root
    under L2), halfway between two integers: ``c > floor + 0.5`` exactly when MATLAB's
    ``c / C > t`` (``sqrt(c / C) > t``), and no rounding of a square root moves a pixel
    across a threshold.

    Parameters
    ----------
    dx, dy : np.ndarray of int16, shape (H, W)
        :func:`_sobel` of the image ``cv2.Canny`` gets.
    l2 : bool
        ``L2gradient``.

    Returns
    -------
    (low, high) : tuple of float, or None
        Arguments for ``cv2.Canny``; None when the gradient is zero everywhere.
    """
    if l2:
        compared = np.square(dx, dtype=np.int32) + np.square(dy, dtype=np.int32)
    else:
        compared = cv2.add(cv2.absdiff(dx, 0), cv2.absdiff(dy, 0)).astype(np.int32)
    k = _auto_bin(compared, squared=l2)
    if k == 0:
        return None
    peak = int(compared.max())
    n = MATLAB_HIST_BINS
    high = (k * k * peak) // (n * n) if l2 else (k * peak) // n
    ratio = MATLAB_THRESHOLD_RATIO * (k / n)  # MATLAB's lowThresh on the normalised magnitude
    low = math.floor((ratio * ratio if l2 else ratio) * peak)
    if l2:
        return math.sqrt(low + 0.5), math.sqrt(high + 0.5)
    return low + 0.5, high + 0.5


def canny_response(
    y8: np.ndarray, settings: FeatureSettings, border: int | None = None
) -> np.ndarray:
    """The Canny "filter" output on a uint8 Y image.

    Under ``canny_thresholds="matlab_auto"`` the thresholds come from the image itself:
    MATLAB's rule (:func:`matlab_auto_thresholds`) on the gradient magnitude ``cv2.Canny``
    uses (3x3 Sobel of the smoothed uint8 Y, L1 or L2 per ``canny_l2``), in its units. An image
    whose gradient is zero everywhere has no edges. Only the threshold rule is MATLAB's: its
    gradient (derivative-of-Gaussian filters, sigma sqrt(2) in current releases, 1 in its 2003
    ``edge.m``) is not reproduced; ``canny_blur_sigma`` and the 3x3 Sobel stay as they are.

    Parameters
    ----------
    y8 : np.ndarray of uint8, shape (H, W)
    settings : FeatureSettings
    border : int, optional
        OpenCV border type of the Gaussian smoothing (default: from ``settings.padding``;
        replicate under ``valid_copy``).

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
    if cs.thresholds == "matlab_auto":
        args = _matlab_auto_canny_args(*_sobel(img), cs.l2)
        if args is None:
            return np.zeros(y8.shape, np.float32)
        low, high = args
    else:
        low, high = cs.low, cs.high
    edges = cv2.Canny(img, low, high, apertureSize=3, L2gradient=cs.l2)
    if cs.output == "binary":
        return (edges > 0).astype(np.float32)
    # float32 Sobel from OpenCV, as always: cv2.magnitude of the same values in other buffers
    # (e.g. the int16 ones converted) can differ in the last bit
    dx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    mag = cv2.magnitude(dx, dy) if cs.l2 else cv2.add(cv2.absdiff(dx, 0), cv2.absdiff(dy, 0))
    mag[edges == 0] = 0.0
    return mag


# ---------------------------------------------------------------------------------------------
# filter plans: the kernels of the requested banks, applied strip by strip


class _Plan:
    """Precomputed kernels, gains and output kinds of the requested banks (once per call)."""

    def __init__(self, banks: tuple[str, ...], settings: FeatureSettings) -> None:
        self.banks = banks
        self.settings = settings
        self.powers = settings.powers
        self.border = cv2_border(settings.padding)
        self.valid_copy = settings.padding == "valid_copy"
        self.laws_rows = dict(LAWS_VECTORS)
        self.avg = np.array([0.25, 0.5, 0.25], np.float32)  # L3 / 4: avg = outer(avg, avg)
        # NB1 = 5-row sum of a horizontal edge pass, NB4 = +2 rows - 2 rows of a horizontal box
        step = np.float32(100 / NB_SCALE)
        self.nb_edge_neg = np.array([[1.0, 1.0, 0.0, -1.0, -1.0]], np.float32) * step
        self.nb_box = np.ones((1, 5), np.float32) * step
        self.nb_rest = [
            (b, (s * r).astype(np.float32) if r.any() else None) for b, s, r in nb_decomposition()
        ]
        need = set()  # Canny reads the whole-image uint8 Y, not the strip planes
        for b in banks:
            if b != "canny_y":
                need.update(BANKS[b].channels)
        self.channels = tuple(c for c in ("Y", "Cb", "Cr") if c in need)
        gains, radius, kinds = [], [], []
        for b in banks:
            if b == "laws_y":
                gains += list(laws_gains(settings.mask_scaling))
                radius += [1] * 9
                kinds += [_NONNEG] * 9
            elif b == "haze_cbcr":
                gains += [averaging_gain(settings.mask_scaling)] * 2
                radius += [1, 1]
                kinds += [_NONNEG] * 2
            elif b == "nb_y":
                gains += [1.0] * 6
                radius += [2] * 6
                kinds += [_NONNEG] * 6
            elif b == "canny_y":
                gains.append(1.0)
                radius.append(0)
                kinds.append(_BINARY if settings.canny_output == "binary" else _NONNEG)
        self.radius = radius
        self.kinds = kinds
        self.n_filters = len(kinds)
        # energy factor of each base energy: gain ** k
        self.energy_gain = np.array([g**p for g in gains for p in self.powers], np.float64)

    def planes(self, strip_u8: np.ndarray) -> dict[str, np.ndarray]:
        """The YCbCr planes (float32, one per channel the strip filters read) of a strip."""
        out = ycbcr_planes(strip_u8, self.channels, self.settings.round_ycbcr)
        return dict(zip(self.channels, out, strict=True))

    def responses(self, planes: dict[str, np.ndarray], n: int) -> Iterator[np.ndarray]:
        """Yield ``|response|`` of every strip filter (all but Canny), in base-energy order.

        Parameters
        ----------
        planes : dict of str -> np.ndarray of float32, shape (n + 2 * _PAD, W)
            :meth:`planes` of the strip with ``_PAD`` context rows above and below.
        n : int
            Rows of the strip proper.

        Yields
        ------
        np.ndarray of float32, shape (n, W)
            ``|response|`` on the strip's rows (writable; no border copy applied yet).
        """
        b = self.border
        for bank in self.banks:
            if bank == "laws_y":
                yield from self._laws(planes["Y"], n)
            elif bank == "haze_cbcr":  # an average of Cb, Cr >= 16: positive
                for c in ("Cb", "Cr"):
                    src = planes[c][_PAD - 1 : _PAD + n + 1]
                    yield cv2.sepFilter2D(src, cv2.CV_32F, self.avg, self.avg, borderType=b)[1:-1]
            elif bank == "nb_y":
                yield from self._nevatia_babu(planes["Y"], n)

    def _laws(self, y: np.ndarray, n: int) -> Iterator[np.ndarray]:
        """|Laws responses| (n, W) of a padded Y strip: horizontal pass by OpenCV, vertical by
        numpy/OpenCV arithmetic.

        With ``a`` a horizontally filtered map and ``P = a[i-1] + a[i+1]``: vertical
        L3 = P + 2 a[i], E3 = a[i+1] - a[i-1] (as ``|.|`` directly by ``cv2.absdiff``),
        S3 = 2 a[i] - P. L3'L3 of Y > 0 is positive and needs no ``|.|``.
        """
        src = y[_PAD - 1 : _PAD + n + 1]
        horiz = [
            cv2.filter2D(src, cv2.CV_32F, self.laws_rows[name][None, :], borderType=self.border)
            for name in ("L3", "E3", "S3")
        ]
        pair = [np.add(h[:-2], h[2:]) for h in horiz]
        for col in ("L3", "E3", "S3"):
            for i, (h, p) in enumerate(zip(horiz, pair, strict=True)):
                mid = h[1:-1]
                if col == "L3":
                    r = cv2.scaleAdd(mid, 2.0, p)
                    yield r if i == 0 else np.abs(r, out=r)
                elif col == "E3":
                    yield cv2.absdiff(h[2:], h[:-2])
                else:
                    r = cv2.addWeighted(mid, 2.0, p, -1.0, 0.0)
                    yield np.abs(r, out=r)

    def _nevatia_babu(self, y: np.ndarray, n: int) -> Iterator[np.ndarray]:
        """The six |NB responses| (n, W) of a padded Y strip (n + 4 rows), in bank order.

        ``NBk = s * base + rest`` (:func:`~replication.features.filters.nb_decomposition`) with
        the base NB1 or NB4 built negated (``nbase = -base``), so ``|NBk| = |s rest - nbase|``
        is one ``cv2.absdiff`` of the sparse correction (kernel ``s * rest``) and ``nbase``.
        """
        b = self.border
        edge = cv2.filter2D(y, cv2.CV_32F, self.nb_edge_neg, borderType=b)
        pair = np.add(edge[:-1], edge[1:])
        nbase = {0: np.add(pair[0:n], pair[2 : n + 2])}
        nbase[0] += edge[4 : n + 4]  # -NB1: 5-row sum of the negated edge pass
        box = cv2.filter2D(y, cv2.CV_32F, self.nb_box, borderType=b)
        nbase[3] = np.add(box[3 : n + 3], box[4 : n + 4])  # -NB4: rows +1, +2 minus rows -1, -2
        nbase[3] -= box[0:n]
        nbase[3] -= box[1 : n + 1]
        for bi, kernel in self.nb_rest:
            if kernel is None:
                yield np.abs(nbase[bi])
                continue
            r = cv2.filter2D(y, cv2.CV_32F, kernel, borderType=b)[_PAD : _PAD + n]
            yield cv2.absdiff(r, nbase[bi], dst=r)


def _border_rows(rows: np.ndarray, n: int, padding: str) -> np.ndarray:
    """Map row indices outside [0, n) inside, as OpenCV's border of ``padding`` does."""
    if padding != "reflect":  # replicate, and valid_copy (whose border rows are overwritten)
        return np.clip(rows, 0, n - 1)
    # BORDER_REFLECT (cba|abc): period 2n
    j = np.mod(rows, 2 * n)
    return np.where(j >= n, 2 * n - 1 - j, j)


def _band_strips(row_edges: np.ndarray, width: int) -> list[tuple[int, int]]:
    """Group the row bands into strips of about _STRIP_PIXELS pixels: (first band, stop band).

    Every strip has at least _MIN_STRIP_ROWS rows unless it is the only one.
    """
    target = max(_MIN_STRIP_ROWS, _STRIP_PIXELS // max(width, 1))
    n_b = len(row_edges) - 1
    strips = []
    b0 = 0
    while b0 < n_b:
        b1 = b0 + 1
        while b1 < n_b and row_edges[b1] - row_edges[b0] < target:
            b1 += 1
        strips.append([b0, b1])
        b0 = b1
    while len(strips) > 1 and row_edges[strips[-1][1]] - row_edges[strips[-1][0]] < _MIN_STRIP_ROWS:
        last = strips.pop()
        strips[-1][1] = last[1]
    return [(a, b) for a, b in strips]


def _copy_edge_rows(resp: np.ndarray, a: int, y0: int, y1: int, h: int) -> None:
    """The rows of the ``valid_copy`` border, in place on a strip's response (image rows
    ``y0..y1``): rows within ``a`` of the top/bottom become copies of the first/last valid row.
    Along an axis of fewer than ``2a + 1`` pixels nothing is copied (replicate padding stands).

    The columns are copied later, on the row-band column sums (:func:`_copy_edge_columns`):
    a copied column's sum over any rows is the sum of the column it copies.
    """
    if a and h > 2 * a:
        if y0 < a:
            resp[: a - y0] = resp[a - y0]
        if y1 > h - a:
            resp[h - a - y0 :] = resp[h - a - 1 - y0]


def _copy_edge_columns(rows_sum: np.ndarray, radius: list[int], n_p: int) -> None:
    """The columns of the ``valid_copy`` border on row-band column sums (B, R, W), in place."""
    w = rows_sum.shape[2]
    for fi, a in enumerate(radius):
        if a and w > 2 * a:
            part = rows_sum[fi * n_p : (fi + 1) * n_p]
            part[:, :, :a] = part[:, :, a : a + 1]
            part[:, :, w - a :] = part[:, :, w - a - 1 : w - a]


def _accumulate(
    resp: np.ndarray,
    kind: int,
    powers,
    bands: list[tuple[int, int, int]],
    local: np.ndarray | None,
    dst: np.ndarray,
) -> None:
    """Write one strip's row-band column sums of ``resp**k`` (resp >= 0) into ``dst`` (P, R, W).

    ``bands``: (band, first local row, stop) of the strip's non-empty bands; ``local``: the
    local edges of its bands ``bands[0][0]..bands[-1][0]`` when it has many (integral images),
    else None. For a 0/1 map only ``dst[0]`` is written (the caller copies it).
    """
    if local is not None:
        b0 = bands[0][0]
        _integral_rows(resp, kind, powers, local, dst[:, b0 : b0 + len(local) - 1])
        return
    square = None
    for pi, p in enumerate(powers):
        if kind == _BINARY and pi:
            break
        if p == 1:
            src, op = resp, cv2.REDUCE_SUM
        elif p == 2:  # REDUCE_SUM2: sum of r^2 without a squaring pass
            src, op = resp, cv2.REDUCE_SUM2
        elif p == 4:
            square = np.square(resp) if square is None else square
            src, op = square, cv2.REDUCE_SUM2
        else:
            src, op = np.power(resp, p), cv2.REDUCE_SUM
        target = dst[pi]
        for j, lo, hi in bands:
            cv2.reduce(src[lo:hi], 0, op, dst=target[j : j + 1])


def _band_sums(
    image: np.ndarray,
    row_edges: np.ndarray,
    col_edges: np.ndarray,
    plan: _Plan,
) -> np.ndarray:
    """Sums of ``|response|^k`` over each band (row band x column band) of one image.

    Returns
    -------
    np.ndarray of float32, shape (R, C, B), B = filters x powers (unscaled masks)
    """
    h, w = image.shape[:2]
    settings = plan.settings
    n_p = len(plan.powers)
    n_r = len(row_edges) - 1
    with_canny = "canny_y" in plan.banks
    # the rounded Y planes of the strips are Canny's uint8 input: keep them
    keep_y = with_canny and settings.round_ycbcr and "Y" in plan.channels
    y8 = np.empty((h, w), np.uint8) if keep_y else None
    strips = []  # (y0, y1, bands, local)
    for b0, b1 in _band_strips(row_edges, w):
        y0, y1 = int(row_edges[b0]), int(row_edges[b1])
        if y1 == y0:
            continue
        bands = [
            (j, int(row_edges[j]) - y0, int(row_edges[j + 1]) - y0)
            for j in range(b0, b1)
            if row_edges[j + 1] > row_edges[j]
        ]
        local = None
        if len(bands) >= _INTEGRAL_BANDS:
            local = np.asarray(row_edges[bands[0][0] : bands[-1][0] + 2]) - y0
        strips.append((y0, y1, bands, local))
    # column sums of every row band: (base energy, row band, column)
    rows_sum = np.zeros((plan.n_filters * n_p, n_r, w), np.float32)
    if plan.channels:
        for y0, y1, bands, local in strips:
            n = y1 - y0
            if y0 < _PAD or y1 + _PAD > h:
                strip = image[_border_rows(np.arange(y0 - _PAD, y1 + _PAD), h, settings.padding)]
            else:
                strip = image[y0 - _PAD : y1 + _PAD]
            planes = plan.planes(strip)
            if keep_y:
                y8[y0:y1] = planes["Y"][_PAD : _PAD + n]
            for fi, resp in enumerate(plan.responses(planes, n)):
                if plan.valid_copy:
                    _copy_edge_rows(resp, plan.radius[fi], y0, y1, h)
                dst = rows_sum[fi * n_p : (fi + 1) * n_p]
                _accumulate(resp, plan.kinds[fi], plan.powers, bands, local, dst)
        if plan.valid_copy:
            _copy_edge_columns(rows_sum, plan.radius, n_p)
    if with_canny:
        fi = plan.n_filters - 1  # the last bank in canonical order
        kind = plan.kinds[fi]
        canny = canny_response(y_uint8(image) if y8 is None else y8, settings, plan.border)
        dst = rows_sum[fi * n_p : (fi + 1) * n_p]
        for y0, y1, bands, local in strips:
            _accumulate(canny[y0:y1], kind, plan.powers, bands, local, dst)
        if kind == _BINARY:
            dst[1:] = dst[0]
    return _column_sums(rows_sum, col_edges)


def _integral_rows(resp: np.ndarray, kind: int, powers, edges: np.ndarray, dst: np.ndarray) -> None:
    """Row-band column sums of ``resp**k`` (``resp >= 0``) for every power, from float64
    integral images: for strips of many short bands, one pass instead of a call per band
    (``cv2.integral2`` gives the sums of ``r`` and ``r^2`` together).

    ``edges``: local band edges (nb + 1,), empty bands allowed; ``dst``: (P, nb, W) float32.
    """
    sources = {1: (resp, 0), 2: (resp, 1)}
    if 4 in powers:
        sources[4] = (np.square(resp), 1)
    integrals: dict[int, tuple] = {}
    for pi, p in enumerate(powers):
        if kind == _BINARY:
            src, which = resp, 0
        elif p in sources:
            src, which = sources[p]
        else:
            src, which = np.power(resp, p), 0
        key = id(src)
        if key not in integrals:
            integrals[key] = cv2.integral2(src, sdepth=cv2.CV_64F, sqdepth=cv2.CV_64F)
        rows = integrals[key][which][edges]
        rows = rows[1:] - rows[:-1]
        dst[pi] = rows[:, 1:] - rows[:, :-1]


_BLAS: list = []  # the process's threadpoolctl controller, made on first use


def _one_blas_thread():
    """A context in which BLAS runs on one thread: an SGEMM's rounding depends on how many
    threads share it, and cached energies must not depend on the process that computed them."""
    if not _BLAS:
        from threadpoolctl import ThreadpoolController

        _BLAS.append(ThreadpoolController())
    return _BLAS[0].limit(limits=1, user_api="blas")


def _column_sums(rows_sum: np.ndarray, col_edges: np.ndarray) -> np.ndarray:
    """Sum (B, R, W) over the column bands: (R, C, B) float32; empty bands sum to 0.

    0/1 matrix products over tiles of _COLUMN_TILE consecutive column bands, on one BLAS
    thread whatever the caller's (:func:`_one_blas_thread`).
    """
    n_b, n_r, w = rows_sum.shape
    n_c = len(col_edges) - 1
    flat = rows_sum.reshape(n_b * n_r, w)
    out = np.zeros((n_b * n_r, n_c), np.float32)
    with _one_blas_thread():
        for c0 in range(0, n_c, _COLUMN_TILE):
            c1 = min(n_c, c0 + _COLUMN_TILE)
            x0, x1 = int(col_edges[c0]), int(col_edges[c1])
            if x1 == x0:
                continue
            label = np.searchsorted(col_edges[c0 : c1 + 1], np.arange(x0, x1), side="right")
            ind = np.zeros((x1 - x0, c1 - c0), np.float32)
            ind[np.arange(x1 - x0), label - 1] = 1.0
            np.matmul(flat[:, x0:x1], ind, out=out[:, c0:c1])
    return np.ascontiguousarray(out.reshape(n_b, n_r, n_c).transpose(1, 2, 0))


def _window_means(
    band: np.ndarray, row_edges: np.ndarray, col_edges: np.ndarray, h: int
) -> np.ndarray:
    """Mean energies (R, C, B) float32 of the windows of bands r-h..r+h, c-h..c+h (clamped).

    ``band`` holds the band sums (float32, all >= 0). Window sums are unnormalised box sums
    with a zero border (``cv2.boxFilter`` in float64, so clamped at the grid edge and free of
    running-sum cancellation), divided by the window's pixel count (0 where it has none).
    """
    area = window_pixels(row_edges, col_edges, h)
    inv = np.divide(1.0, area, out=np.zeros(area.shape), where=area > 0)
    if h == 0:
        return band * inv[:, :, None].astype(np.float32)
    k = 2 * h + 1
    sums = np.empty(band.shape, np.float64)
    for c0 in range(0, band.shape[2], _CV_CHANNELS):  # OpenCV images have <= 512 channels
        part = band[:, :, c0 : c0 + _CV_CHANNELS].astype(np.float64)
        box = cv2.boxFilter(part, -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)
        sums[:, :, c0 : c0 + _CV_CHANNELS] = box.reshape(part.shape)
    np.maximum(sums, 0.0, out=sums)  # rounding of the running sums, never below 0
    sums *= inv[:, :, None]
    return sums.astype(np.float32)


def base_energies(
    image: np.ndarray,
    grid_shape: tuple[int, int],
    banks: Iterable[str],
    settings: FeatureSettings | None = None,
) -> np.ndarray:
    """Per-patch mean energies of the requested banks at every scale.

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
        Each value is a mean of ``|I * F|^k`` over the pixels of a patch (scale 1) or of the
        window of s x s patches in the image down-sampled by s. Units: (0-255 intensity units x
        mask gain)^k; a 0/1 Canny map gives the fraction of edge pixels.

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
        br, bc = band_edges(er, h, hs), band_edges(ec, w, ws)
        band = _band_sums(img_s, br, bc, plan)
        band *= plan.energy_gain.astype(np.float32)
        out[si] = _window_means(band, br, bc, (s - 1) // 2)
    return out
