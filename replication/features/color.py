"""Studio-range ITU-R BT.601 YCbCr, as MATLAB's ``rgb2ycbcr`` computes it on uint8 images.

With R, G, B scaled to [0, 1]::

    Y  =  16 +  65.481 R + 128.553 G +  24.966 B
    Cb = 128 -  37.797 R -  74.203 G + 112.000 B
    Cr = 128 + 112.000 R -  93.786 G -  18.214 B

No mean is subtracted; Cb and Cr keep their +128 offset. (OpenCV's ``COLOR_RGB2YCrCb`` is a
different, full-range transform.)
"""

from __future__ import annotations

import cv2
import numpy as np

from replication.errors import DataError

__all__ = [
    "YCBCR_MATRIX",
    "YCBCR_OFFSET",
    "check_rgb_image",
    "rgb_to_ycbcr",
    "transform_matrix",
    "y_uint8",
]

#: Rows Y, Cb, Cr; columns R, G, B (for R, G, B in [0, 1]).
YCBCR_MATRIX = np.array(
    [
        [65.481, 128.553, 24.966],
        [-37.797, -74.203, 112.000],
        [112.000, -93.786, -18.214],
    ]
)
#: Offsets of Y, Cb, Cr.
YCBCR_OFFSET = np.array([16.0, 128.0, 128.0])

_CHANNELS = ("Y", "Cb", "Cr")


def check_rgb_image(image: np.ndarray) -> np.ndarray:
    """Validate an RGB image: uint8, shape (H, W, 3) with H, W >= 1.

    Raises
    ------
    DataError
        On a wrong dtype or shape.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3 or 0 in image.shape:
        raise DataError(
            f"expected a uint8 RGB image of shape (H, W, 3), got {image.dtype} {image.shape}"
        )
    return image


def transform_matrix(channels: tuple[str, ...] = _CHANNELS) -> np.ndarray:
    """The ``cv2.transform`` matrix taking uint8-valued RGB (0-255) to the given channels.

    Returns
    -------
    np.ndarray of float32, shape (len(channels), 4)
        ``[coefficients / 255, offset]`` per output channel.
    """
    rows = [_CHANNELS.index(c) for c in channels]
    m = np.hstack([YCBCR_MATRIX[rows] / 255.0, YCBCR_OFFSET[rows, None]])
    return m.astype(np.float32)


def rgb_to_ycbcr(image: np.ndarray, channels: tuple[str, ...] = _CHANNELS) -> np.ndarray:
    """Convert a uint8 RGB image to studio-range YCbCr in float32.

    Parameters
    ----------
    image : np.ndarray of uint8, shape (H, W, 3)
        RGB (not BGR).
    channels : tuple of {"Y", "Cb", "Cr"}
        Which channels to return, in this order.

    Returns
    -------
    np.ndarray of float32, shape (H, W, len(channels))
        Y in [16, 235], Cb and Cr in [16, 240] (0-255 units, unrounded).
    """
    image = check_rgb_image(image)
    out = cv2.transform(image.astype(np.float32), transform_matrix(channels))
    return out.reshape(image.shape[0], image.shape[1], len(channels))


def y_uint8(image: np.ndarray) -> np.ndarray:
    """The Y channel rounded to uint8 (input of the Canny detector).

    Computed by ``cv2.transform`` on the uint8 image (OpenCV's saturating rounding). It equals
    MATLAB's ``rgb2ycbcr`` on uint8 (exact round-half-up) except, rarely, by 1 where Y lies
    within about 1e-5 of a half-integer.

    Parameters
    ----------
    image : np.ndarray of uint8, shape (H, W, 3)

    Returns
    -------
    np.ndarray of uint8, shape (H, W)
    """
    image = check_rgb_image(image)
    return cv2.transform(image, transform_matrix(("Y",))).reshape(image.shape[:2])
