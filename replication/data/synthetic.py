"""Embedded synthetic data set in the Make3D layout (for tests, CI and offline development).

Each image is an independently seeded random scene (forest, campus, forest_campus or indoor),
ray cast through the Make3D camera; see ``docs/synthetic.md`` and
:mod:`replication.data.scenes`. Output in ``out``:

- ``img-<stem>.jpg``: JPEG, ``image_size`` = (H, W), written from BGR with ``cv2``.
- ``depth_sph_corr-<stem>.mat``: MATLAB v5, one variable ``Position3DGrid`` float64
  (R, C, 4): Y (down), X (right), projective depth Z, Euclidean depth d, metres; rays with no
  laser return (sky, farther than 81.9 m) hold d = 81.9 m, the laser maximum.
- ``categories.csv`` (``stem,category``) and ``synthetic.json`` (the parameters), the latter
  written last: its presence means the set is complete.

The same ``seed`` gives byte-identical files whatever the number of workers.
"""

from __future__ import annotations

import csv
import io
import json
import multiprocessing
import os
import re
import sys
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import scipy.io

from replication.data.scenes import (
    CATEGORIES,
    GENERATOR_VERSION,
    MAKE3D_GRID_SHAPE,
    MAKE3D_IMAGE_SIZE,
    MAKE3D_INTRINSICS,
    MAX_DEPTH,
    NO_RETURN_DEPTH,
    Scene,
    noise_bank,
    render_bgr,
    sample_scene,
    texture_atlas,
)
from replication.errors import ConfigError

__all__ = [
    "CATEGORIES",
    "MAX_DEPTH",
    "NO_RETURN_DEPTH",
    "category_of",
    "render_scene",
    "scene_for",
    "stem_of",
    "synthesize",
]

_STEM_RE = re.compile(r"^syn\d{4,}-(" + "|".join(CATEGORIES) + r")$")
_MAT_HEADER = b"MATLAB 5.0 MAT-file, written by replication.data.synthetic"


def category_of(index: int) -> str:
    """Environment of image ``index``: the four categories in turn (index modulo 4)."""
    return CATEGORIES[index % len(CATEGORIES)]


def stem_of(index: int, n: int) -> str:
    """File stem of image ``index`` of ``n``, e.g. ``syn0007-indoor`` (Make3D-like, sortable)."""
    width = max(4, len(str(n - 1)))
    return f"syn{index:0{width}d}-{category_of(index)}"


def _rng(index: int, seed: int) -> np.random.Generator:
    # One independent stream per (seed, index): no dependence on worker count or order.
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(index,)))


def scene_for(
    index: int,
    seed: int,
    image_size: tuple[int, int] = MAKE3D_IMAGE_SIZE,
    category: str | None = None,
) -> Scene:
    """The random scene of image ``index`` for ``seed`` (geometry, light, haze, airlight)."""
    category = category_of(index) if category is None else category
    if category not in CATEGORIES:
        raise ConfigError(f"unknown category {category!r}; expected one of {', '.join(CATEGORIES)}")
    return sample_scene(_rng(index, seed), category, image_size)


def render_scene(
    index: int,
    seed: int,
    image_size: tuple[int, int] = MAKE3D_IMAGE_SIZE,
    grid_shape: tuple[int, int] = MAKE3D_GRID_SHAPE,
    category: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Render image ``index`` of the set for ``seed``.

    Parameters
    ----------
    index, seed : int
        Image number and data-set seed; the scene depends on nothing else.
    image_size : (int, int)
        (H, W) in pixels.
    grid_shape : (int, int)
        (R, C) depth grid cells.
    category : str, optional
        Environment; default :func:`category_of` ``(index)``.

    Returns
    -------
    rgb : np.ndarray
        uint8 (H, W, 3), RGB, before JPEG compression.
    position3d : np.ndarray
        float64 (R, C, 4): Y (down), X (right), Z (projective depth), d (Euclidean depth), m.
    """
    _check_sizes(image_size, grid_shape)
    bgr, pos = render_bgr(scene_for(index, seed, image_size, category), grid_shape)
    return np.ascontiguousarray(bgr[:, :, ::-1]), pos


def _check_sizes(image_size: tuple[int, int], grid_shape: tuple[int, int]) -> None:
    for name, val in (("image_size", image_size), ("grid_shape", grid_shape)):
        if len(val) != 2 or any(int(v) != v or v < 1 for v in val):
            raise ConfigError(f"{name} must be two positive integers, got {val!r}")
    if grid_shape[0] > image_size[0] or grid_shape[1] > image_size[1]:
        raise ConfigError(
            f"grid_shape {tuple(grid_shape)} is larger than image_size {tuple(image_size)}"
        )


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def _mat_bytes(position3d: np.ndarray) -> bytes:
    buf = io.BytesIO()
    scipy.io.savemat(buf, {"Position3DGrid": position3d}, format="5", do_compression=False)
    data = bytearray(buf.getvalue())
    # scipy stamps the 116-byte text header with the current time; fix it for reproducibility.
    data[:116] = _MAT_HEADER.ljust(116, b" ")
    return bytes(data)


def _job(args: tuple[Path, int, int, int, tuple[int, int], tuple[int, int], int]) -> str:
    import cv2

    out, index, n, seed, image_size, grid_shape, quality = args
    stem = stem_of(index, n)
    bgr, pos = render_bgr(scene_for(index, seed, image_size), grid_shape)
    ok, jpg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - OpenCV failure
        raise RuntimeError(f"JPEG encoding failed for {stem}")
    _write_atomic(out / f"img-{stem}.jpg", jpg.tobytes())
    _write_atomic(out / f"depth_sph_corr-{stem}.mat", _mat_bytes(pos))
    return stem


def _init_worker(plane: int) -> None:
    import cv2

    cv2.setNumThreads(1)  # one process per core already
    texture_atlas()
    noise_bank(plane)


def _existing_stems(out: Path) -> Iterator[tuple[Path, str]]:
    for p in out.iterdir():
        for prefix, suffix in (("img-", ".jpg"), ("depth_sph_corr-", ".mat")):
            if p.name.startswith(prefix) and p.name.endswith(suffix):
                yield p, p.name[len(prefix) : -len(suffix)]


def is_complete(
    out: Path,
    n: int = 400,
    seed: int = 0,
    image_size: tuple[int, int] = MAKE3D_IMAGE_SIZE,
    grid_shape: tuple[int, int] = (55, 305),
    quality: int = 90,
) -> bool:
    """True when ``out`` holds a finished set made by this generator version with these settings.

    ``synthetic.json`` is written last, so its presence with matching parameters means every
    image and depth file of the set is there; ``make replicate`` uses this as its cache test.
    """
    try:
        meta = json.loads((Path(out) / "synthetic.json").read_text())
    except (OSError, ValueError):
        return False
    return (
        meta.get("version") == GENERATOR_VERSION
        and meta.get("n") == int(n)
        and meta.get("seed") == int(seed)
        and meta.get("image_size") == [int(v) for v in image_size]
        and meta.get("grid_shape") == [int(v) for v in grid_shape]
        and meta.get("jpeg_quality") == int(quality)
    )


def synthesize(
    out: Path,
    n: int = 400,
    seed: int = 0,
    image_size: tuple[int, int] = MAKE3D_IMAGE_SIZE,
    grid_shape: tuple[int, int] = MAKE3D_GRID_SHAPE,
    workers: int | None = None,
    quality: int = 90,
    progress: bool = True,
) -> Path:
    """Write a synthetic data set of ``n`` image/depth pairs in the Make3D layout.

    Parameters
    ----------
    out : Path
        Output folder (created). Files of an earlier synthetic set there are replaced; a folder
        holding other Make3D-layout files is refused.
    n : int
        Number of images, >= 1; environments in turn, so each gets n/4 (+1).
    seed : int
        Data-set seed, >= 0. Image ``i`` is drawn from ``SeedSequence(seed, spawn_key=(i,))``.
    image_size : (int, int)
        (H, W) pixels; the Make3D portrait 2272 x 1704 by default. The camera intrinsics are the
        Make3D ones scaled to this size.
    grid_shape : (int, int)
        (R, C) depth grid, at most the image size; 55 x 305 by default.
    workers : int, optional
        Processes (default ``os.cpu_count()``); 1 renders in this process. No effect on output.
    quality : int
        JPEG quality, 1-100.
    progress : bool
        Show a progress bar (only when stderr is a terminal).

    Returns
    -------
    Path
        ``out``.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ConfigError(f"n must be a positive integer, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    if (
        isinstance(quality, bool)
        or not isinstance(quality, int | np.integer)
        or not 1 <= quality <= 100
    ):
        raise ConfigError(f"quality must be an integer in 1..100, got {quality!r}")
    if workers is not None and (not isinstance(workers, int | np.integer) or workers < 1):
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    image_size = tuple(image_size)
    grid_shape = tuple(grid_shape)
    _check_sizes(image_size, grid_shape)
    n, seed, quality = int(n), int(seed), int(quality)
    image_size = (int(image_size[0]), int(image_size[1]))
    grid_shape = (int(grid_shape[0]), int(grid_shape[1]))

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    stems = [stem_of(i, n) for i in range(n)]
    wanted = set(stems)
    stale = []
    for path, stem in _existing_stems(out):
        if not _STEM_RE.match(stem):
            raise ConfigError(
                f"{out}: holds Make3D-layout files that are not synthetic ({path.name}); "
                "choose an empty folder"
            )
        if stem not in wanted:
            stale.append(path)
    # The marker goes first and comes back last, so a half-written set never looks complete.
    (out / "synthetic.json").unlink(missing_ok=True)
    for path in stale:
        path.unlink()

    workers = min(int(workers or os.cpu_count() or 1), n)
    jobs = [(out, i, n, seed, image_size, grid_shape, quality) for i in range(n)]
    from tqdm import tqdm

    bar = tqdm(
        total=n, desc="synthesize", unit="img", disable=not (progress and sys.stderr.isatty())
    )
    try:
        if workers == 1:
            for job in jobs:
                _job(job)
                bar.update()
        else:
            # "spawn": forking a process whose OpenCV thread pool is live can deadlock.
            with ProcessPoolExecutor(
                max_workers=workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker,
                initargs=(image_size[0] * image_size[1] * 3,),
            ) as pool:
                for _ in pool.map(_job, jobs, chunksize=1):
                    bar.update()
    finally:
        bar.close()

    lines = io.StringIO(newline="")
    writer = csv.writer(lines, lineterminator="\n")
    writer.writerow(["stem", "category"])
    for i, stem in enumerate(stems):
        writer.writerow([stem, category_of(i)])
    _write_atomic(out / "categories.csv", lines.getvalue().encode())

    counts = {c: sum(category_of(i) == c for i in range(n)) for c in CATEGORIES}
    fx, fy, cx, cy = MAKE3D_INTRINSICS
    sx, sy = image_size[1] / MAKE3D_IMAGE_SIZE[1], image_size[0] / MAKE3D_IMAGE_SIZE[0]
    meta = {
        "generator": "replication.data.synthetic",
        "version": GENERATOR_VERSION,
        "n": n,
        "seed": seed,
        "image_size": list(image_size),
        "grid_shape": list(grid_shape),
        "jpeg_quality": quality,
        "categories": counts,
        "intrinsics": {"fx": fx * sx, "fy": fy * sy, "cx": cx * sx, "cy": cy * sy},
        "max_depth_m": MAX_DEPTH,
        "no_return_depth_m": NO_RETURN_DEPTH,
        "position3d_channels": ["Y_down_m", "X_right_m", "Z_projective_m", "d_euclidean_m"],
    }
    _write_atomic(out / "synthetic.json", (json.dumps(meta, indent=2) + "\n").encode())
    return out
