"""Discover and read Make3D image/depth pairs.

A pair is ``img-<stem>.jpg`` (or .jpeg/.png) and ``depth_sph_corr-<stem>.mat``, found anywhere
under the data set folder: flat, or in the archives' sub-folders (Train400Img/, Train400Depth/,
Test134/, Test134Depth/, Gridlaserdata/ ...). :func:`open_dataset` checks every file cheaply
(see :mod:`replication.data.validate`) and returns the valid pairs.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from replication.data import fingerprint as fp
from replication.data.validate import (
    DEPTH_CHANNEL,
    FileProblem,
    check_image_file,
    check_max_depth,
    image_marker_problem,
    majority,
    read_categories,
    read_position_grid,
    valid_depth_mask,
)
from replication.errors import ConfigError, DataError

IMAGE_RE = re.compile(r"^img-(?P<stem>.+)\.(?:jpe?g|png)$", re.IGNORECASE)
DEPTH_RE = re.compile(r"^depth_sph_corr-(?P<stem>.+)\.mat$", re.IGNORECASE)
CATEGORIES_FILE = "categories.csv"
DEFAULT_CATEGORY = "all"
ON_BAD = ("raise", "skip")


class Pair(NamedTuple):
    """One valid image/depth pair of the data set."""

    stem: str
    image: Path
    depth: Path
    category: str


@dataclass(frozen=True)
class BadFile:
    """A file left out of the data set, and why.

    ``level`` is "error" for a file that is unusable and "warning" for a problem that does not
    remove any pair (a categories.csv row naming a stem that is not in the data).
    """

    path: Path
    reason: str
    level: str = "error"

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


# --- reading one file ---------------------------------------------------------------------


def load_image(path: Path | str) -> np.ndarray:
    """Read an image file into RGB pixels.

    EXIF orientation is ignored, as MATLAB's ``imread`` (used by the Make3D code) does, so
    the pixels keep the orientation of the stored JPEG frame.

    Parameters
    ----------
    path : Path or str
        A JPEG or PNG file.

    Returns
    -------
    np.ndarray
        uint8, shape (H, W, 3), channels R, G, B.

    Raises
    ------
    DataError
        The file is missing, truncated, or cannot be decoded (a ``FileProblem`` with ``path``
        and ``reason``).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FileProblem(path, f"cannot read the file ({exc.strerror or exc})") from exc
    problem = image_marker_problem(raw[:64], raw[-4096:])
    if problem is not None:
        raise FileProblem(path, problem)
    bgr = cv2.imdecode(
        np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION
    )
    if bgr is None:
        raise FileProblem(path, "OpenCV cannot decode the image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def load_depth(path: Path | str, max_depth: float = 81.9) -> tuple[np.ndarray, np.ndarray]:
    """Read the Euclidean depth grid of a Make3D depth file.

    Parameters
    ----------
    path : Path or str
        A ``depth_sph_corr-<stem>.mat`` file holding ``Position3DGrid`` (R, C, 4).
    max_depth : float
        Depths above this many metres are invalid (the laser's maximum range).

    Returns
    -------
    depth : np.ndarray
        float32, shape (R, C), metres: ``Position3DGrid[:, :, 3]`` as stored (invalid cells
        keep their stored value).
    valid : np.ndarray
        bool, shape (R, C): finite, > 0 and <= ``max_depth``.

    Raises
    ------
    DataError
        Not a MAT file, no ``Position3DGrid``, not 3-D, or fewer than 4 channels.
    ConfigError
        ``max_depth`` is not a positive number.
    """
    max_depth = check_max_depth(max_depth)
    grid = read_position_grid(Path(path))
    stored = grid[:, :, DEPTH_CHANNEL]
    return stored.astype(np.float32), valid_depth_mask(stored, max_depth)


# --- the data set -------------------------------------------------------------------------


@dataclass
class Make3DDataset:
    """The valid pairs of a Make3D-layout folder.

    Attributes
    ----------
    root : Path
        The data set folder.
    pairs : list of Pair
        Valid pairs, sorted by stem.
    skipped : list of BadFile
        Files left out (only with ``on_bad="skip"``), then warning-level entries (level
        "warning", e.g. a categories.csv row for a stem not in the data), which removed
        nothing.
    grid_shape : tuple of int
        (R, C), the depth grid shape every pair shares.
    image_shape : tuple of int
        (H, W) in pixels, the image size every pair shares.
    fingerprint : str
        sha256 hex of the valid pairs' files (see :mod:`replication.data.fingerprint`).
    categories : dict of str to str
        stem -> environment name; "all" for every stem without a categories file.
    max_depth : float
        Depth validity limit (m) used by :meth:`load_depth`.
    """

    root: Path
    pairs: list[Pair]
    skipped: list[BadFile]
    grid_shape: tuple[int, int]
    image_shape: tuple[int, int]
    fingerprint: str
    categories: dict[str, str]
    max_depth: float = 81.9
    _by_stem: dict[str, Pair] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._by_stem = {p.stem: p for p in self.pairs}

    def __len__(self) -> int:
        return len(self.pairs)

    def stems(self) -> list[str]:
        """The stems of the valid pairs, sorted."""
        return [p.stem for p in self.pairs]

    def pair(self, stem: str) -> Pair:
        """The pair of ``stem``; DataError when the data set has no such stem."""
        try:
            return self._by_stem[stem]
        except KeyError:
            raise DataError(
                f"stem {stem!r} is not a valid pair of the data set {self.root}"
            ) from None

    def load_image(self, stem: str) -> np.ndarray:
        """RGB image of ``stem``: uint8, shape (H, W, 3)."""
        return load_image(self.pair(stem).image)

    def load_depth(self, stem: str) -> tuple[np.ndarray, np.ndarray]:
        """Depth grid of ``stem``: float32 (R, C) metres and bool (R, C) valid mask."""
        return load_depth(self.pair(stem).depth, max_depth=self.max_depth)

    @property
    def warnings(self) -> list[BadFile]:
        """The warning-level entries of ``skipped`` (they removed no pair)."""
        return [b for b in self.skipped if b.level == "warning"]

    def environments(self) -> dict[str, int]:
        """Number of valid pairs per category, largest first (ties by name)."""
        counts: dict[str, int] = {}
        for p in self.pairs:
            counts[p.category] = counts.get(p.category, 0) + 1
        return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


@dataclass
class StemRecord:
    """Everything the checks found about one stem (used by open_dataset and verify)."""

    stem: str
    images: list[Path] = field(default_factory=list)
    depths: list[Path] = field(default_factory=list)
    category: str | None = None
    image_shape: tuple[int, int] | None = None  # set when the image passed its check
    grid_shape: tuple[int, int] | None = None  # set when the depth file passed its check
    digest: fp.PairDigest | None = None
    problems: list[BadFile] = field(default_factory=list)

    @property
    def image(self) -> Path | None:
        return self.images[0] if self.images else None

    @property
    def depth(self) -> Path | None:
        return self.depths[0] if self.depths else None

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass
class Scan:
    """Result of :func:`scan_dataset`: one record per stem, sorted, and data-set warnings."""

    root: Path
    records: list[StemRecord]
    warnings: list[BadFile]
    image_shape: tuple[int, int] | None
    grid_shape: tuple[int, int] | None


def discover(root: Path) -> dict[str, StemRecord]:
    """Find every image and depth file under ``root`` (recursively), grouped by stem.

    Hidden folders are not searched; symbolic links to folders are followed once.

    Returns
    -------
    dict of str to StemRecord
        stem -> record with its ``images`` and ``depths`` (more than one of either is a
        duplicate, reported by :func:`scan_dataset`), sorted by stem.
    """
    records: dict[str, StemRecord] = {}
    seen: set[str] = set()
    for folder, dirs, files in os.walk(root, followlinks=True):
        real = os.path.realpath(folder)
        if real in seen:  # a symlink loop, or a folder reached twice through links
            dirs[:] = []
            continue
        seen.add(real)
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(files):
            if m := IMAGE_RE.match(name):
                records.setdefault(m["stem"], StemRecord(m["stem"])).images.append(
                    Path(folder) / name
                )
            elif m := DEPTH_RE.match(name):
                records.setdefault(m["stem"], StemRecord(m["stem"])).depths.append(
                    Path(folder) / name
                )
    return dict(sorted(records.items()))


def _resolve_categories(
    root: Path, categories: Path | str | Mapping[str, str] | None
) -> tuple[dict[str, str] | None, str]:
    """The stem -> category mapping (None without one) and a name for messages."""
    if isinstance(categories, Mapping):
        return {str(k): str(v).strip() for k, v in categories.items()}, "the categories mapping"
    if categories is None:
        path = root / CATEGORIES_FILE
        if not path.is_file():
            return None, ""
    else:
        path = Path(categories)
    return read_categories(path), str(path)


def _check_record(record: StemRecord, max_depth: float) -> None:
    """Run the per-file checks of one stem; append what is wrong to ``record.problems``."""
    stem = record.stem
    for files in (record.images, record.depths):
        for f in files if len(files) > 1 else []:
            others = ", ".join(str(o) for o in files if o != f)
            record.problems.append(BadFile(f, f"stem {stem} appears twice (also {others})"))
    if not record.images:
        record.problems.append(
            BadFile(record.depths[0], f"no image img-{stem}.jpg for this depth file")
        )
    if not record.depths:
        record.problems.append(
            BadFile(record.images[0], f"no depth file depth_sph_corr-{stem}.mat for this image")
        )
    if len(record.images) == 1:
        try:
            record.image_shape = check_image_file(record.images[0])
        except FileProblem as exc:
            record.problems.append(BadFile(exc.path, exc.reason))
    if len(record.depths) == 1:
        path = record.depths[0]
        try:
            raw = path.read_bytes()
            grid = read_position_grid(path, raw)
        except OSError as exc:
            record.problems.append(BadFile(path, f"cannot read the file ({exc.strerror or exc})"))
        except FileProblem as exc:
            record.problems.append(BadFile(exc.path, exc.reason))
        else:
            if not valid_depth_mask(grid[:, :, DEPTH_CHANNEL], max_depth).any():
                record.problems.append(
                    BadFile(path, f"no valid depth (every cell NaN/inf, <= 0 or > {max_depth:g} m)")
                )
            else:
                record.grid_shape = (int(grid.shape[0]), int(grid.shape[1]))
            if record.image_shape is not None:
                record.digest = fp.pair_digest(stem, record.images[0], path, raw)


def scan_dataset(
    root: Path | str,
    categories: Path | str | Mapping[str, str] | None = None,
    max_depth: float = 81.9,
) -> Scan:
    """Check every file under ``root`` without decoding images; report per stem.

    Parameters
    ----------
    root : Path or str
        The data set folder.
    categories : Path, str or mapping, optional
        ``categories.csv`` path, or a stem -> category mapping; default
        ``root/categories.csv`` when it exists, else every stem is "all".
    max_depth : float
        Depths above this many metres are invalid.

    Returns
    -------
    Scan
        Records sorted by stem (``ok`` when nothing is wrong) and warning-level entries.

    Raises
    ------
    DataError
        ``root`` is missing or not a folder, holds no Make3D file at all, or the categories
        file is unusable.
    """
    root = Path(root)
    max_depth = check_max_depth(max_depth)
    if not root.exists():
        raise DataError(f"data set folder {root} does not exist")
    if not root.is_dir():
        raise DataError(f"data set path {root} is not a folder")
    mapping, cat_source = _resolve_categories(root, categories)
    records = discover(root)
    if not records:
        raise DataError(
            f"no Make3D image/depth pairs found in {root} "
            "(expected img-<stem>.jpg and depth_sph_corr-<stem>.mat, flat or in sub-folders)"
        )
    for record in records.values():
        _check_record(record, max_depth)

    # One data set has one image size and one grid shape: the majority wins.
    for attr, what in (("image_shape", "image size (H, W)"), ("grid_shape", "depth grid (R, C)")):
        shapes = {s: getattr(r, attr) for s, r in records.items() if getattr(r, attr) is not None}
        common = majority(shapes)
        for stem, shape in shapes.items():
            if shape != common:
                r = records[stem]
                path = r.images[0] if attr == "image_shape" else r.depths[0]
                r.problems.append(
                    BadFile(path, f"{what} {shape} differs from the data set's {common}")
                )

    warnings: list[BadFile] = []
    for stem, r in records.items():
        if mapping is None:
            r.category = DEFAULT_CATEGORY
            continue
        r.category = mapping.get(stem)
        target = r.image or r.depth
        if r.category is None:
            r.problems.append(BadFile(target, f"stem {stem} has no row in {cat_source}"))
        elif not r.category:
            r.problems.append(BadFile(target, f"stem {stem} has an empty category in {cat_source}"))
    if mapping is not None:
        cat_path = Path(cat_source) if cat_source != "the categories mapping" else root
        for stem in mapping:
            if stem not in records:
                warnings.append(
                    BadFile(cat_path, f"names stem {stem}, which is not in the data", "warning")
                )
    good = [r for r in records.values() if r.ok]
    return Scan(
        root=root,
        records=list(records.values()),
        warnings=warnings,
        image_shape=majority({r.stem: r.image_shape for r in good}),
        grid_shape=majority({r.stem: r.grid_shape for r in good}),
    )


def open_dataset(
    root: Path | str,
    on_bad: str = "raise",
    categories: Path | str | Mapping[str, str] | None = None,
    max_depth: float = 81.9,
) -> Make3DDataset:
    """Open a Make3D-layout folder and check every file in it.

    The checks are cheap (no image is decoded; each JPEG's markers and frame header are read,
    each depth file is loaded): truncated or unreadable images, images of a size other than
    the majority, depth files without ``Position3DGrid`` or of the wrong rank/channels, grids
    of a shape other than the majority, depth grids with no valid cell, images without depth
    and depth without image, stems found twice, stems without a category.

    Parameters
    ----------
    root : Path or str
        The data set folder, flat or with the archives' sub-folders.
    on_bad : {"raise", "skip"}
        "raise": one DataError listing every bad file and why. "skip": leave bad pairs out
        and list them in ``skipped``.
    categories : Path, str or mapping, optional
        ``categories.csv`` (columns stem, category), or a stem -> category mapping; default
        ``root/categories.csv`` when it exists, else every stem is "all".
    max_depth : float
        Depths above this many metres are invalid (laser maximum).

    Returns
    -------
    Make3DDataset

    Raises
    ------
    ConfigError
        ``on_bad`` or ``max_depth`` is invalid.
    DataError
        ``root`` is missing or empty, the categories file is unusable, a file is bad (with
        ``on_bad="raise"``), or no valid pair is left.
    """
    if on_bad not in ON_BAD:
        raise ConfigError(f"on_bad must be 'raise' or 'skip', got {on_bad!r}")
    max_depth = check_max_depth(max_depth)
    scan = scan_dataset(root, categories=categories, max_depth=max_depth)
    bad = [b for r in scan.records for b in r.problems]
    good = [r for r in scan.records if r.ok]
    if bad and (on_bad == "raise" or not good):
        lines = "\n".join(f"  {b.path}: {b.reason}" for b in bad)
        hint = " (dataset.on_bad=skip leaves them out)" if on_bad == "raise" and good else ""
        head = f"{scan.root}: {len(bad)} problem(s) in the data set{hint}"
        if not good:
            head = f"{scan.root}: no valid image/depth pair; {len(bad)} problem(s)"
        raise DataError(f"{head}:\n{lines}")
    assert scan.image_shape is not None and scan.grid_shape is not None
    pairs = [Pair(r.stem, r.images[0], r.depths[0], r.category or DEFAULT_CATEGORY) for r in good]
    return Make3DDataset(
        root=scan.root,
        pairs=pairs,
        skipped=bad + scan.warnings,
        grid_shape=scan.grid_shape,
        image_shape=scan.image_shape,
        fingerprint=fp.combine(r.digest for r in good if r.digest is not None),
        categories={p.stem: p.category for p in pairs},
        max_depth=max_depth,
    )
