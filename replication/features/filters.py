"""Kernel factories: Laws' masks, the haze averaging mask, Nevatia-Babu masks, Canny settings.

Only the kernels live here; :mod:`replication.features.energies` applies them. Every 2-D mask is
meant for *correlation* (what ``cv2.filter2D`` and ``scipy.ndimage.correlate`` compute):
``out[y, x] = sum_ij mask[i, j] * img[y + i - a, x + j - a]`` with ``a`` the mask radius. The row
index ``i`` runs down the image. Sign and flip change nothing once ``|.|`` or ``(.)^2`` is taken,
but the fast path and the reference use the same convention so that they match exactly.

Scale factors: Laws' masks are the plain integer outer products (no 1/25.6 factor of the Make3D
code: a constant factor changes no least-squares fit), the averaging mask is normalised to sum 1,
and the Nevatia-Babu masks are divided by 2000 as in the Make3D code.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from replication.errors import ConfigError

__all__ = [
    "LAWS_NAMES",
    "LAWS_VECTORS",
    "NB_ANGLES",
    "NB_NAMES",
    "NB_SCALE",
    "PADDING_MODES",
    "CannySettings",
    "averaging_mask",
    "cv2_border",
    "laws_masks",
    "laws_separable",
    "nevatia_babu_masks",
    "scipy_mode",
    "separable_terms",
]

#: Laws' 1-D vectors: level, edge, spot.
LAWS_VECTORS: dict[str, np.ndarray] = {
    "L3": np.array([1.0, 2.0, 1.0], dtype=np.float32),
    "E3": np.array([-1.0, 0.0, 1.0], dtype=np.float32),
    "S3": np.array([-1.0, 2.0, -1.0], dtype=np.float32),
}

#: Names of the 9 Laws masks, in bank order: "<column vector><row vector>".
LAWS_NAMES: tuple[str, ...] = tuple(c + r for c in ("L3", "E3", "S3") for r in ("L3", "E3", "S3"))

#: Orientation in degrees of NB1..NB6.
NB_ANGLES: tuple[int, ...] = (0, 30, 60, 90, 120, 150)
#: Names of the Nevatia-Babu masks, in bank order.
NB_NAMES: tuple[str, ...] = tuple(f"NB{a}" for a in NB_ANGLES)
#: The Make3D code divides the integer Nevatia-Babu masks by this.
NB_SCALE = 2000.0

#: Border handling: option value -> (OpenCV border type, scipy.ndimage mode).
#: "replicate" repeats the edge pixel (aaa|abc); "reflect" mirrors including the edge (cba|abc).
PADDING_MODES: dict[str, tuple[int, str]] = {
    "replicate": (cv2.BORDER_REPLICATE, "nearest"),
    "reflect": (cv2.BORDER_REFLECT, "reflect"),
}


def _check_padding(padding: str) -> None:
    if padding not in PADDING_MODES:
        raise ConfigError(
            f"features.padding: {padding!r} is not one of {', '.join(sorted(PADDING_MODES))}"
        )


def cv2_border(padding: str) -> int:
    """OpenCV border type of a padding option (``"replicate"`` or ``"reflect"``)."""
    _check_padding(padding)
    return PADDING_MODES[padding][0]


def scipy_mode(padding: str) -> str:
    """``scipy.ndimage`` mode of a padding option (``"replicate"`` or ``"reflect"``)."""
    _check_padding(padding)
    return PADDING_MODES[padding][1]


def laws_separable() -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Laws' masks as separable pairs, in bank order.

    Returns
    -------
    list of (name, column, row)
        ``column`` and ``row`` are float32 (3,) vectors; the 2-D mask is
        ``np.outer(column, row)`` (column x row), so ``E3L3`` responds to horizontal edges.
    """
    out = []
    for name in LAWS_NAMES:
        col, row = LAWS_VECTORS[name[:2]], LAWS_VECTORS[name[2:]]
        out.append((name, col.copy(), row.copy()))
    return out


def laws_masks() -> np.ndarray:
    """Laws' nine 3x3 masks L3'L3, L3'E3, L3'S3, E3'L3, ..., S3'S3.

    Returns
    -------
    np.ndarray of float32, shape (9, 3, 3)
        ``masks[n] = outer(column_vector, row_vector)``, unscaled integers. All but ``L3L3``
        (index 0) sum to zero.
    """
    return np.stack([np.outer(c, r) for _, c, r in laws_separable()]).astype(np.float32)


def averaging_mask() -> np.ndarray:
    """The haze "local averaging" mask: L3'L3 normalised to sum 1.

    Returns
    -------
    np.ndarray of float32, shape (3, 3)
        ``[[1, 2, 1], [2, 4, 2], [1, 2, 1]] / 16``.
    """
    return (laws_masks()[0] / 16.0).astype(np.float32)


def nevatia_babu_masks() -> np.ndarray:
    """The six 5x5 Nevatia-Babu compass masks at 0, 30, 60, 90, 120 and 150 degrees.

    NB1 has every row ``[-100, -100, 0, 100, 100]``; NB2 is the tabulated 30-degree mask;
    ``NB3 = -NB2.T``, ``NB4 = -NB1.T``, ``NB5 = -NB3[::-1]``, ``NB6 = NB5.T``. All are divided by
    :data:`NB_SCALE` (2000) and each sums to zero.

    Returns
    -------
    np.ndarray of float32, shape (6, 5, 5)
    """
    nb1 = np.tile(np.array([-100.0, -100.0, 0.0, 100.0, 100.0]), (5, 1))
    nb2 = np.array(
        [
            [-100.0, 32.0, 100.0, 100.0, 100.0],
            [-100.0, -78.0, 92.0, 100.0, 100.0],
            [-100.0, -100.0, 0.0, 100.0, 100.0],
            [-100.0, -100.0, -92.0, 78.0, 100.0],
            [-100.0, -100.0, -100.0, -32.0, 100.0],
        ]
    )
    nb3 = -nb2.T
    nb4 = -nb1.T
    nb5 = -nb3[::-1]
    nb6 = nb5.T
    return (np.stack([nb1, nb2, nb3, nb4, nb5, nb6]) / NB_SCALE).astype(np.float32)


def separable_terms(mask: np.ndarray, rtol: float = 1e-6) -> list[tuple[np.ndarray, np.ndarray]]:
    """Write a 2-D mask as a short sum of separable (column x row) terms via the SVD.

    Parameters
    ----------
    mask : np.ndarray, shape (k, k)
    rtol : float
        Singular values below ``rtol * s_max`` are dropped.

    Returns
    -------
    list of (column, row)
        float32 (k,) vectors with ``sum(outer(column, row)) ~= mask`` (exact for the integer
        masks here up to float32 rounding). NB1 and NB4 give one term.
    """
    u, s, vt = np.linalg.svd(np.asarray(mask, dtype=np.float64))
    keep = s > rtol * s[0]
    return [
        ((u[:, i] * s[i]).astype(np.float32), vt[i].astype(np.float32))
        for i in np.flatnonzero(keep)
    ]


@dataclass(frozen=True)
class CannySettings:
    """Settings of the single Canny "filter" on Y.

    Attributes
    ----------
    low, high : float
        Hysteresis thresholds of ``cv2.Canny`` on the uint8-rounded Y channel (0-255 units).
    blur_sigma : float
        Standard deviation in pixels of the Gaussian pre-smoothing (``cv2.GaussianBlur`` with
        ``ksize=(0, 0)``, on the uint8 Y channel); 0 means none.
    l2 : bool
        ``L2gradient`` of ``cv2.Canny`` (sqrt(dx^2 + dy^2) instead of |dx| + |dy|).
    output : {"binary", "magnitude"}
        ``"binary"``: the 0/1 edge map. ``"magnitude"``: the 3x3 Sobel gradient magnitude (same
        norm as ``l2``) where Canny marks an edge, 0 elsewhere (suppressed magnitude).
    """

    low: float = 50.0
    high: float = 150.0
    blur_sigma: float = 1.0
    l2: bool = True
    output: str = "binary"

    def __post_init__(self) -> None:
        if not (0.0 <= float(self.low) <= float(self.high)):
            raise ConfigError(
                f"features.canny_low/canny_high: need 0 <= low <= high, got {self.low}, {self.high}"
            )
        if not float(self.blur_sigma) >= 0.0:
            raise ConfigError(f"features.canny_blur_sigma: must be >= 0, got {self.blur_sigma}")
        if self.output not in ("binary", "magnitude"):
            raise ConfigError(
                f"features.canny_output: {self.output!r} is not one of binary, magnitude"
            )
