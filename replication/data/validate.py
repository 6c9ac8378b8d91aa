"""Per-file checks of a Make3D data set (no knowledge of the data set as a whole).

An image is judged by its start/end markers and frame header (:func:`check_image_file`, no
pixel decode) and by a strict decode (:func:`decode_image`, the one decoder of the package: a
JPEG whose entropy-coded data the decoder has to warn about is refused); a depth file by its
``Position3DGrid`` variable.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections import Counter
from collections.abc import Hashable, Mapping
from pathlib import Path
from typing import IO, TypeVar

import cv2
import numpy as np
import scipy.io
import simplejpeg

from replication.data.make3d_spec import GRID_CHANNELS, GRID_SHAPE, GRID_VARIABLE
from replication.errors import ConfigError, DataError

T = TypeVar("T", bound=Hashable)

JPEG_SOI = b"\xff\xd8"
JPEG_EOI = b"\xff\xd9"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_IEND = b"IEND\xaeB`\x82"
# Some writers pad files after the end marker; that padding is harmless.
_PADDING = b"\x00 \t\r\n\x0b\x0c"
# Bytes read from the end of a file to find its end marker behind any padding.
_TAIL_BYTES = 4096
# Frame-header markers SOF0..SOF15 (C4 = DHT, C8 = JPG, CC = DAC are not frame headers).
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


class FileProblem(DataError):
    """One file is unusable; carries the file and the reason separately.

    Parameters
    ----------
    path : Path
        The offending file.
    reason : str
        What is wrong with it, without the file name.
    """

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = Path(path)
        self.reason = reason


# --- images -------------------------------------------------------------------------------


def image_marker_problem(head: bytes, tail: bytes) -> str | None:
    """Return why an image's start/end markers are wrong, or None when they look whole.

    OpenCV decodes a truncated JPEG into a half-grey image without complaint, so truncation is
    detected here instead: a JPEG must start with SOI (FF D8) and end with EOI (FF D9), a PNG
    must start with its signature and end with the IEND chunk; trailing zero/whitespace padding
    is allowed.

    Parameters
    ----------
    head : bytes
        The first bytes of the file (at least 8).
    tail : bytes
        The last bytes of the file (a few KiB is plenty).
    """
    if not head:
        return "empty file"
    end = tail.rstrip(_PADDING)
    if head.startswith(JPEG_SOI):
        return None if end.endswith(JPEG_EOI) else "truncated JPEG: no end-of-image marker (FF D9)"
    if head.startswith(PNG_SIGNATURE):
        return None if end.endswith(PNG_IEND) else "truncated PNG: no IEND chunk at the end"
    return f"not a JPEG or PNG file (starts with {head[:4].hex(' ')})"


def _jpeg_frame_size(f: IO[bytes]) -> tuple[int, int] | str:
    """Walk the JPEG marker segments from byte 2 to the frame header; (H, W) or a reason."""
    f.seek(2)
    for _ in range(10_000):  # a real header has a few dozen segments; bound a corrupt one
        if f.read(1) != b"\xff":
            return f"corrupt JPEG header: no marker at byte {f.tell() - 1}"
        code = f.read(1)
        while code == b"\xff":  # fill bytes before a marker
            code = f.read(1)
        if not code:
            return "truncated JPEG header"
        marker = code[0]
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # stand-alone markers carry no length
            continue
        if marker in (0xD9, 0xDA):
            return "JPEG has no frame header (SOF) before its image data"
        raw_len = f.read(2)
        if len(raw_len) < 2 or int.from_bytes(raw_len, "big") < 2:
            return "corrupt JPEG header: bad segment length"
        length = int.from_bytes(raw_len, "big")
        if marker in _JPEG_SOF:
            sof = f.read(5)
            if len(sof) < 5:
                return "truncated JPEG frame header"
            height, width = int.from_bytes(sof[1:3], "big"), int.from_bytes(sof[3:5], "big")
            if height == 0 or width == 0:
                return f"JPEG frame header gives size {width} x {height} px"
            return height, width
        f.seek(length - 2, os.SEEK_CUR)
    return "corrupt JPEG header: too many segments"


def _header_shape(path: Path, head: bytes, f: IO[bytes]) -> tuple[int, int]:
    """(H, W) from the PNG IHDR chunk in ``head`` or the JPEG frame header read from ``f``."""
    if head.startswith(PNG_SIGNATURE):
        if head[12:16] != b"IHDR" or len(head) < 24:
            raise FileProblem(path, "corrupt PNG: no IHDR chunk first")
        shape: tuple[int, int] | str = (
            int.from_bytes(head[20:24], "big"),
            int.from_bytes(head[16:20], "big"),
        )
    else:
        shape = _jpeg_frame_size(f)
    if isinstance(shape, str):
        raise FileProblem(path, shape)
    return shape


def check_image_file(path: Path) -> tuple[int, int]:
    """Cheap check of an image file: end markers and frame header, no pixel decode.

    Parameters
    ----------
    path : Path
        A JPEG or PNG file.

    Returns
    -------
    tuple of int
        (H, W), the image size in pixels from the JPEG SOF or PNG IHDR header.

    Raises
    ------
    FileProblem
        The file cannot be read, is truncated, or is not a JPEG/PNG.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(64)
            f.seek(max(0, size - _TAIL_BYTES))
            problem = image_marker_problem(head, f.read())
            if problem is not None:
                raise FileProblem(path, problem)
            return _header_shape(path, head, f)
    except OSError as exc:
        raise FileProblem(path, f"cannot read the file ({exc.strerror or exc})") from exc


def image_header(path: Path, raw: bytes) -> tuple[int, int]:
    """:func:`check_image_file` on the bytes ``raw`` of the image file ``path`` (in memory)."""
    problem = image_marker_problem(raw[:64], raw[-_TAIL_BYTES:])
    if problem is not None:
        raise FileProblem(path, problem)
    return _header_shape(path, raw[:64], io.BytesIO(raw))


def image_is_grayscale(raw: bytes) -> bool:
    """Whether an image's header declares one (grey) colour component, read without decoding.

    JPEG: the frame header's colour space (via ``simplejpeg.decode_jpeg_header``); PNG: IHDR
    colour type 0 or 4 (grey, grey + alpha). False for anything else or unreadable headers.
    """
    if raw.startswith(PNG_SIGNATURE):
        return len(raw) > 25 and raw[25] in (0, 4)
    try:
        return simplejpeg.decode_jpeg_header(raw)[2] == "Gray"
    except ValueError:
        return False


def decode_image(path: Path, raw: bytes) -> np.ndarray:
    """Decode the image file ``path``, whose bytes are ``raw``, strictly into RGB pixels.

    The one decoder of the package (the data check and the features both use it). JPEG:
    libjpeg-turbo through ``simplejpeg`` with ``strict=True``, so a warning of the decoder
    ("Corrupt JPEG data: premature end of data segment", which OpenCV only prints) refuses the
    file; restart markers, fill bytes before markers, COM and APPn segments are accepted as
    libjpeg accepts them. The pixels equal OpenCV's ``imdecode`` (+ BGR -> RGB) bit for bit on
    good files (tested). EXIF orientation is ignored, as MATLAB's ``imread`` (used by the
    Make3D code) does. Greyscale JPEGs are expanded to three equal channels. PNG: OpenCV.

    Parameters
    ----------
    path : Path
        The file, for messages.
    raw : bytes
        Its contents.

    Returns
    -------
    np.ndarray
        uint8, shape (H, W, 3), channels R, G, B; (H, W) equals the header's.

    Raises
    ------
    FileProblem
        Truncated, not a JPEG/PNG, or the decoder refuses or warns about the data.
    """
    shape = image_header(path, raw)  # the clearer message for truncation and bad headers
    if raw.startswith(JPEG_SOI):
        try:
            rgb = simplejpeg.decode_jpeg(raw, colorspace="RGB", strict=True)
        except ValueError as exc:
            why = re.sub(r"^tj\w+\(\):\s*", "", str(exc)).strip()
            raise FileProblem(path, f"corrupt JPEG data: the decoder reports {why!r}") from None
    else:
        bgr = cv2.imdecode(
            np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION
        )
        if bgr is None:
            raise FileProblem(path, "OpenCV cannot decode the PNG image")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if rgb.shape[:2] != shape:
        raise FileProblem(path, f"decodes to {rgb.shape[:2]} px, the header says {shape}")
    return rgb


# --- depth --------------------------------------------------------------------------------


def check_max_depth(max_depth: float) -> float:
    """Return ``max_depth`` as a float; ConfigError unless it is a positive finite number (m)."""
    try:
        value = float(max_depth)
    except (TypeError, ValueError):
        raise ConfigError(f"max_depth must be a number of metres, got {max_depth!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"max_depth must be a positive number of metres, got {max_depth!r}")
    return value


def make3d_layout_problem(shape: tuple[int, ...]) -> str | None:
    """Why a 3-D ``Position3DGrid`` of ``shape`` is not in Make3D's layout, or None.

    Make3D stores its grids as (rows, columns, 4) with far fewer rows than columns (55 x 305 x
    4). A grid whose first axis is 4 has its axes reversed (the order h5py reads a MATLAB v7.3
    file in: 4 x 305 x 55), and a grid with more rows than columns is transposed (305 x 55 x 4);
    either way channel 3 would not be the depth of the patch it stands for. Sizes other than 55
    x 305 are accepted (tests, small grids). Not applied to a synthetic set, whose generator
    writes (rows, columns, 4) by construction in any configured shape.
    """
    rows, cols = int(shape[0]), int(shape[1])
    if rows == GRID_CHANNELS:
        return (
            f"{GRID_VARIABLE} has shape {tuple(shape)}: a first axis of 4 means the axes are "
            f"reversed (channels first, as h5py reads MATLAB v7.3); expected (rows, columns, 4), "
            f"Make3D: {(*GRID_SHAPE, 4)}"
        )
    if rows > cols:
        return (
            f"{GRID_VARIABLE} has shape {tuple(shape)}: more rows than columns, so the grid looks "
            f"transposed; expected (rows, columns, 4) with no more rows than columns, Make3D: "
            f"{(*GRID_SHAPE, 4)}"
        )
    return None


def read_position_grid(
    path: Path, raw: bytes | None = None, make3d_layout: bool = True
) -> np.ndarray:
    """Read and check the ``Position3DGrid`` variable of a Make3D depth file.

    Parameters
    ----------
    path : Path
        The ``depth_sph_corr-<stem>.mat`` file (MATLAB v5).
    raw : bytes, optional
        The file's bytes, when the caller has read them already (saves a second read).
    make3d_layout : bool
        Also refuse a grid that is not in Make3D's layout (:func:`make3d_layout_problem`: a
        first axis of 4, more rows than columns). The data set scan checks that itself (it
        knows whether the set is synthetic) and passes False.

    Returns
    -------
    np.ndarray
        The grid as stored, shape (R, C, 4) (channels Y, X, Z, d in metres).

    Raises
    ------
    FileProblem
        Not a MAT file, no ``Position3DGrid``, not numeric, not 3-D, not exactly 4 channels in
        its last axis, empty, or (with ``make3d_layout``) axis-reversed or transposed.
    """
    path = Path(path)
    try:
        if raw is None:
            raw = path.read_bytes()
    except OSError as exc:
        raise FileProblem(path, f"cannot read the file ({exc.strerror or exc})") from exc
    if raw[:4] == b"\x89HDF" or b"MATLAB 7.3" in raw[:128]:
        raise FileProblem(path, "MATLAB v7.3 (HDF5) files are not supported; save with -v7")
    try:
        contents = scipy.io.loadmat(io.BytesIO(raw), variable_names=[GRID_VARIABLE])
    except Exception as exc:  # scipy raises many types (ValueError, MatReadError, zlib ...)
        raise FileProblem(path, f"not a readable MATLAB .mat file ({exc})") from None
    if GRID_VARIABLE not in contents:
        try:
            names = sorted(name for name, _, _ in scipy.io.whosmat(io.BytesIO(raw)))
        except Exception:
            names = []
        found = ", ".join(names) if names else "nothing"
        raise FileProblem(path, f"no {GRID_VARIABLE} variable (found: {found})")
    grid = contents[GRID_VARIABLE]
    if not (isinstance(grid, np.ndarray) and np.issubdtype(grid.dtype, np.number)):
        raise FileProblem(path, f"{GRID_VARIABLE} is not a numeric array")
    if grid.ndim != 3:
        raise FileProblem(
            path, f"{GRID_VARIABLE} has shape {grid.shape}; expected 3-D (rows, columns, 4)"
        )
    if grid.shape[2] != GRID_CHANNELS:
        reversed_hint = (
            " (a first axis of 4: the axes look reversed, channels first as h5py reads MATLAB v7.3)"
            if grid.shape[0] == GRID_CHANNELS
            else ""
        )
        raise FileProblem(
            path,
            f"{GRID_VARIABLE} has shape {grid.shape}: {grid.shape[2]} channels in its last axis; "
            f"expected exactly 4 (Y, X, Z, d){reversed_hint}, Make3D: {(*GRID_SHAPE, 4)}",
        )
    if grid.shape[0] == 0 or grid.shape[1] == 0:
        raise FileProblem(path, f"{GRID_VARIABLE} is empty, shape {grid.shape}")
    if make3d_layout and (problem := make3d_layout_problem(grid.shape)) is not None:
        raise FileProblem(path, problem)
    return grid


def valid_depth_mask(depth: np.ndarray, max_depth: float) -> np.ndarray:
    """Boolean mask of usable depths: finite, > 0 and <= ``max_depth`` (same shape as ``depth``).

    Call it on the stored (float64) values: after a cast to float32, 81.9 becomes 81.900002 and
    would fail ``<= 81.9``.
    """
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0) & (depth <= max_depth)


# --- data-set level -----------------------------------------------------------------------


def read_categories(path: Path) -> dict[str, str]:
    """Read a ``categories.csv`` (columns ``stem,category``; other columns are ignored).

    Parameters
    ----------
    path : Path
        The CSV file, UTF-8 (a byte-order mark is allowed).

    Returns
    -------
    dict of str to str
        stem -> category, in file order; a row with an empty category maps to "".

    Raises
    ------
    DataError
        The file is missing or unreadable, lacks the two columns, or names a stem twice with
        different categories.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DataError(f"{path}: categories file does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read the categories file ({exc})") from None
    rows = csv.reader(io.StringIO(text))
    header = [h.strip().lower() for h in next(rows, [])]
    if "stem" not in header or "category" not in header:
        raise DataError(f"{path}: the first row must name the columns 'stem' and 'category'")
    i_stem, i_cat = header.index("stem"), header.index("category")
    mapping: dict[str, str] = {}
    for line, row in enumerate(rows, start=2):
        if not any(cell.strip() for cell in row):
            continue
        stem = row[i_stem].strip() if i_stem < len(row) else ""
        category = row[i_cat].strip() if i_cat < len(row) else ""
        if not stem:
            raise DataError(f"{path}: row {line} has no stem")
        if stem in mapping and mapping[stem] != category:
            raise DataError(
                f"{path}: row {line} gives stem {stem} category {category!r}, "
                f"an earlier row gave {mapping[stem]!r}"
            )
        mapping[stem] = category
    return mapping


def majority(values: Mapping[str, T]) -> T | None:
    """The most common value of ``values`` (ties: the one seen first); None when empty."""
    counts = Counter(values.values())
    return counts.most_common(1)[0][0] if counts else None
