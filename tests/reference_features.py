"""Slow, plainly written reference of the feature pipeline (for the tests only).

Independent of the fast path in everything but OpenCV's ``cv2.resize`` (INTER_AREA, the
specified down-sampling), ``cv2.GaussianBlur`` + ``cv2.Canny`` (the specified edge detector) and
the uint8 Y of the Canny input. Colour in float64 from the published coefficients, filtering by
``scipy.ndimage.correlate`` (correlation, like ``cv2.filter2D``), energies, windows, neighbours
and column blocks by explicit loops.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from replication.features.cues import BANKS, UNION, FeatureSettings
from replication.features.filters import averaging_mask, laws_masks, nevatia_babu_masks

SCIPY_MODE = {"replicate": "nearest", "reflect": "reflect"}
CV2_BORDER = {"replicate": cv2.BORDER_REPLICATE, "reflect": cv2.BORDER_REFLECT}


def ycbcr(image: np.ndarray) -> np.ndarray:
    """float64 (H, W, 3) Y, Cb, Cr from uint8 RGB, MATLAB rgb2ycbcr formula."""
    rgb = image.astype(np.float64) / 255.0
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    y = 16 + 65.481 * r + 128.553 * g + 24.966 * b
    cb = 128 - 37.797 * r - 74.203 * g + 112.000 * b
    cr = 128 + 112.000 * r - 93.786 * g - 18.214 * b
    return np.stack([y, cb, cr], axis=-1)


def y_uint8_matlab(image: np.ndarray) -> np.ndarray:
    """Exact MATLAB uint8 Y (round half up), by integer arithmetic."""
    r, g, b = (image[..., i].astype(np.int64) for i in range(3))
    n = 16 * 255000 + 65481 * r + 128553 * g + 24966 * b  # 255000 * Y
    return ((n + 127500) // 255000).astype(np.uint8)


def y_uint8_cv2(image: np.ndarray) -> np.ndarray:
    m = np.array([[65.481, 128.553, 24.966, 16 * 255.0]], np.float32) / 255.0
    m[0, 3] = 16.0
    return cv2.transform(image, m).reshape(image.shape[:2])


def responses(image: np.ndarray, banks, settings: FeatureSettings) -> list[np.ndarray]:
    """Filter responses (float64 (H, W) each) of the banks, in base order (without powers)."""
    mode = SCIPY_MODE[settings.padding]
    ycc = ycbcr(image)
    y = ycc[..., 0]
    out = []
    for bank in UNION:
        if bank not in banks:
            continue
        if bank == "laws_y":
            out += [ndimage.correlate(y, m.astype(np.float64), mode=mode) for m in laws_masks()]
        elif bank == "haze_cbcr":
            avg = averaging_mask().astype(np.float64)
            out += [ndimage.correlate(ycc[..., i], avg, mode=mode) for i in (1, 2)]
        elif bank == "nb_y":
            out += [
                ndimage.correlate(y, m.astype(np.float64), mode=mode) for m in nevatia_babu_masks()
            ]
        elif bank == "canny_y":
            out.append(canny(image, settings))
    return out


def canny(image: np.ndarray, settings: FeatureSettings) -> np.ndarray:
    y8 = y_uint8_cv2(image)
    if settings.canny_blur_sigma > 0:
        y8 = cv2.GaussianBlur(
            y8, (0, 0), settings.canny_blur_sigma, borderType=CV2_BORDER[settings.padding]
        )
    edges = cv2.Canny(y8, settings.canny_low, settings.canny_high, L2gradient=settings.canny_l2)
    on = (edges > 0).astype(np.float64)
    if settings.canny_output == "binary":
        return on
    sx = np.array([[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]], np.float64)
    f = y8.astype(np.float64)
    dx = ndimage.correlate(f, sx, mode="nearest")
    dy = ndimage.correlate(f, sx.T, mode="nearest")
    mag = np.hypot(dx, dy) if settings.canny_l2 else np.abs(dx) + np.abs(dy)
    return mag * on


def edges_of(n: int, k: int) -> list[int]:
    return [int(v) for v in np.round(np.linspace(0, n, k + 1))]


def energies(image: np.ndarray, grid_shape, banks, settings: FeatureSettings) -> np.ndarray:
    """float64 (S, R, C, B) by loops over scales, patches, filters and powers."""
    h, w = image.shape[:2]
    n_r, n_c = grid_shape
    er, ec = edges_of(h, n_r), edges_of(w, n_c)
    n_f = sum(BANKS[b].n_filters for b in banks)
    powers = settings.powers
    out = np.zeros((len(settings.scales), n_r, n_c, n_f * len(powers)))
    for si, s in enumerate(settings.scales):
        if s == 1:
            img = image
        else:
            size = (max(1, round(w / s)), max(1, round(h / s)))
            img = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        hs, ws = img.shape[:2]
        resp = responses(img, banks, settings)
        half = (s - 1) // 2
        for r in range(n_r):
            lo_r, hi_r = max(r - half, 0), min(r + half, n_r - 1)
            y0 = int(np.round(er[lo_r] * hs / h))
            y1 = int(np.round(er[hi_r + 1] * hs / h))
            for c in range(n_c):
                lo_c, hi_c = max(c - half, 0), min(c + half, n_c - 1)
                x0 = int(np.round(ec[lo_c] * ws / w))
                x1 = int(np.round(ec[hi_c + 1] * ws / w))
                for fi, rmap in enumerate(resp):
                    window = np.abs(rmap[y0:y1, x0:x1])
                    for pi, p in enumerate(powers):
                        out[si, r, c, fi * len(powers) + pi] = np.sum(window**p)
    return out


def row_design(energy: np.ndarray, row: int, scales=(1, 3, 9)) -> np.ndarray:
    """(C, n_blocks * B) by loops: per scale self/left/right/up/down, then 4 column means."""
    n_s, n_r, n_c, n_b = energy.shape
    segments = np.array_split(np.arange(n_r), 4)
    out = np.zeros((n_c, (5 * n_s + 4) * n_b))
    for c in range(n_c):
        blocks = []
        for si, s in enumerate(scales):
            blocks.append(energy[si, row, c])
            blocks.append(energy[si, row, max(c - s, 0)])
            blocks.append(energy[si, row, min(c + s, n_c - 1)])
            blocks.append(energy[si, max(row - s, 0), c])
            blocks.append(energy[si, min(row + s, n_r - 1), c])
        for seg in segments:
            acc = np.zeros(n_b)
            for r in seg:
                acc += energy[0, r, c]
            blocks.append(acc / len(seg))
        out[c] = np.concatenate(blocks)
    return out
