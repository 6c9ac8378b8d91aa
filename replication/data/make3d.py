"""Discover and read Make3D image/depth pairs, and which Make3D set each belongs to.

A pair is ``img-<stem>.jpg`` (or .jpeg/.png) and ``depth_sph_corr-<stem>.mat``, found anywhere
under the data set folder: flat, or in the archives' folders (``Train400Img/``,
``Train400Depth/``, ``Test134/``, ``Gridlaserdata/``). Each pair is in ``train400`` or
``test134``: by the archive folder it was found in, else by the Test134 name list shipped with
the package (``test134_stems.txt``), else ``train400``. :func:`open_dataset` checks every file
(see :mod:`replication.data.validate`: images are decoded strictly, depth files loaded) and
returns the usable pairs; per-file results and each file's identity (sha256 of all its bytes,
:mod:`replication.data.identity`) are cached by the file's path, size, modification time and
inode, so each file is read and decoded once, and a sweep's jobs scan a folder once.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import sys
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np

from replication.data import fingerprint as fp
from replication.data import identity
from replication.data.make3d_spec import (
    DEPTH_CHANNEL,
    DEPTH_RE,
    IMAGE_RE,
    LASER_MAX_M,
    SET_FOLDERS,
    SETS,
    TEST134,
    TRAIN400,
)
from replication.data.validate import (
    FileProblem,
    check_max_depth,
    decode_image,
    image_is_grayscale,
    majority,
    make3d_layout_problem,
    read_categories,
    read_position_grid,
    valid_depth_mask,
)
from replication.errors import ConfigError, DataError

log = logging.getLogger(__name__)

CATEGORIES_FILE = "categories.csv"
DEFAULT_CATEGORY = "all"
#: Environment of a stem that a categories file leaves without a label.
UNLABELLED = "unlabelled"
#: How the notice about such a stem ends (``data verify`` folds these into one line).
UNLABELLED_NOTE = f"counted as {UNLABELLED!r}"
#: The warning about a greyscale image (a data-set warning: it removes no pair).
GREY_NOTE = (
    "greyscale image (one colour component): decoded as R = G = B, so its Cb and Cr are "
    "constant and the haze features (the averaging filter on Cb, Cr) carry no information"
)
ON_BAD = ("raise", "skip")
#: File the synthetic generator writes last into a complete set: marks the data as synthetic.
SYNTHETIC_MARKER = "synthetic.json"
#: Bumped when what the per-file scan cache stores changes (2: strict decode, full-file sha256,
#: entries by resolved path with the inode in the stamp; 3: a grid needs exactly 4 channels).
SCAN_CACHE_VERSION = "3"
#: Threads of the per-file checks (the JPEG decoder, sha256 and file reads release the GIL).
CHECK_THREADS = 4


@cache
def test134_stems() -> frozenset[str]:
    """The 134 stems of Make3D's Test134 set (package data ``test134_stems.txt``)."""
    text = resources.files("replication.data").joinpath("test134_stems.txt").read_text("utf-8")
    stems = frozenset(
        line.strip() for line in text.splitlines() if line.strip() and not line.startswith("#")
    )
    if len(stems) != TEST134.size:  # the shipped list is part of the package: a bug, not input
        raise AssertionError(f"test134_stems.txt holds {len(stems)} stems, not {TEST134.size}")
    return stems


def misfiled_test134_reason(stem: str) -> str:
    """Why a stem of the Test134 list whose files lie in the Train400 folders is not used."""
    return (
        f"stem {stem} is on Make3D's Test134 list, but its files lie in the Train400 folders: "
        f"never trained on (left out of both split protocols); move them to "
        f"{TEST134.image_dir}/ and {TEST134.depth_dir}/ to test on it"
    )


def normalize_label(label: str) -> str:
    """An environment label as a name: lower case, non-alphanumerics as ``_``.

    ``"Forest & Campus"`` -> ``"forest_campus"``, ``" Indoor"`` -> ``"indoor"``.
    """
    return re.sub(r"[^0-9a-z]+", "_", str(label).strip().lower()).strip("_")


class Pair(NamedTuple):
    """One valid image/depth pair of the data set."""

    stem: str
    image: Path
    depth: Path
    category: str
    subset: str = TRAIN400.name


@dataclass(frozen=True)
class BadFile:
    """A file left out of the data set, or a notice about one, and why.

    ``level`` is "error" for a file that is unusable and "warning" for a problem that removes
    no pair (a second identical copy, a label row naming a stem not in the data, a stem
    without a label). ``stem`` and ``subset`` name the pair concerned, when there is one.
    """

    path: Path
    reason: str
    level: str = "error"
    stem: str | None = None
    subset: str | None = None

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


# --- reading one file ---------------------------------------------------------------------


def load_image(path: Path | str) -> np.ndarray:
    """Read an image file into RGB pixels with the package's one strict decoder.

    See :func:`~replication.data.validate.decode_image`: a JPEG the decoder warns about is
    refused; EXIF orientation is ignored, as MATLAB's ``imread`` (used by the Make3D code)
    does, so the pixels keep the orientation of the stored JPEG frame.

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
        The file is missing, truncated, corrupt or cannot be decoded (a ``FileProblem`` with
        ``path`` and ``reason``).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FileProblem(path, f"cannot read the file ({exc.strerror or exc})") from exc
    return decode_image(path, raw)


def load_depth(
    path: Path | str, max_depth: float = LASER_MAX_M, make3d_layout: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Read the Euclidean depth grid of a Make3D depth file.

    Parameters
    ----------
    path : Path or str
        A ``depth_sph_corr-<stem>.mat`` file holding ``Position3DGrid`` (R, C, 4).
    max_depth : float
        Depths above this many metres are invalid (the laser's maximum range).
    make3d_layout : bool
        Refuse a grid not in Make3D's layout (first axis 4, more rows than columns; see
        :func:`~replication.data.validate.make3d_layout_problem`); False for a synthetic set.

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
        Not a MAT file, no ``Position3DGrid``, not 3-D, not exactly 4 channels, or (with
        ``make3d_layout``) axis-reversed or transposed.
    ConfigError
        ``max_depth`` is not a positive number.
    """
    max_depth = check_max_depth(max_depth)
    grid = read_position_grid(Path(path), make3d_layout=make3d_layout)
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
        Valid pairs, sorted by stem; each knows its set (``train400`` or ``test134``).
    skipped : list of BadFile
        Files left out (only with ``on_bad="skip"``), then warning-level entries (level
        "warning": a second identical copy, a label for a stem not in the data, a stem
        without a label, a greyscale image, a Test134-list stem in the Train400 folders),
        which removed nothing (the last are kept out of every split: :meth:`held_out`).
    grid_shape : tuple of int
        (R, C), the depth grid shape every pair shares.
    image_shape : tuple of int
        (H, W) in pixels, the image size every pair shares.
    fingerprint : str
        sha256 hex of the valid pairs' files, every byte of each (see
        :mod:`replication.data.fingerprint`).
    categories : dict of str to str
        stem -> environment name; "all" for every stem without a categories file.
    max_depth : float
        Depth validity limit (m) used by :meth:`load_depth`.
    labelled : bool
        Whether a categories file (or mapping) gave the environments.
    kind : str
        ``"synthetic"`` when the folder was written by :mod:`replication.synthetic` (it holds
        the generator's ``synthetic.json``), else ``"make3d"``.
    """

    root: Path
    pairs: list[Pair]
    skipped: list[BadFile]
    grid_shape: tuple[int, int]
    image_shape: tuple[int, int]
    fingerprint: str
    categories: dict[str, str]
    max_depth: float = LASER_MAX_M
    labelled: bool = False
    kind: str = "make3d"
    _by_stem: dict[str, Pair] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._by_stem = {p.stem: p for p in self.pairs}

    def __len__(self) -> int:
        return len(self.pairs)

    def stems(self, subset: str | None = None) -> list[str]:
        """The stems of the valid pairs (of one set, ``train400`` or ``test134``), sorted."""
        if subset is not None and subset not in SETS:
            raise ConfigError(f"unknown Make3D set {subset!r}; use one of {', '.join(SETS)}")
        return [p.stem for p in self.pairs if subset is None or p.subset == subset]

    def subsets(self) -> dict[str, int]:
        """Valid pairs per Make3D set, e.g. ``{"train400": 400, "test134": 134}``."""
        return {name: len(self.stems(name)) for name in SETS}

    def missing(self, subset: str | None = None) -> dict[str, str]:
        """Stems of ``subset`` that the data set cannot use, with the reason.

        The skipped pairs of that set; for ``test134`` (and ``None``) also the stems of the
        Test134 list found in the Train400 folders (:meth:`held_out`), and for ``test134``
        every name of the Test134 list that is not in the folder at all, when the folder
        holds real Test134 stems.
        """
        out = {
            b.stem: b.reason
            for b in self.skipped
            if b.level == "error" and b.stem and (subset is None or b.subset == subset)
        }
        if subset in (None, TEST134.name):
            out |= self.held_out()
        if subset == TEST134.name:
            found = {p.stem for p in self.pairs} | set(out)
            names = test134_stems()
            if found & names:
                out |= {s: "not in the data set folder" for s in sorted(names - found)}
        return dict(sorted(out.items()))

    def held_out(self) -> dict[str, str]:
        """Valid pairs no split may use, with the reason: the stems of Make3D's Test134 list
        whose files lie in the Train400 folders (so they count as ``train400``). Training on
        one would train on a test image; each is also a warning in ``skipped``."""
        names = test134_stems()
        return {
            p.stem: misfiled_test134_reason(p.stem)
            for p in self.pairs
            if p.subset == TRAIN400.name and p.stem in names
        }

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
        return load_depth(
            self.pair(stem).depth, max_depth=self.max_depth, make3d_layout=self.kind != "synthetic"
        )

    @property
    def warnings(self) -> list[BadFile]:
        """The warning-level entries of ``skipped`` (they removed no pair)."""
        return [b for b in self.skipped if b.level == "warning"]

    @property
    def labels_sha256(self) -> str:
        """sha256 hex of the stem -> environment mapping the data set was read with.

        The fingerprint covers the images and depth files only; two runs of one fingerprint
        whose labels differ (another ``categories.csv``) differ here, and the report refuses to
        pool them (labels drive the stratified split and every per-environment number).
        """
        blob = json.dumps(sorted(self.categories.items()), separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()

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
    subset: str = TRAIN400.name
    subset_from: str = "default"  # "folder", "name list" or "default"
    image_shape: tuple[int, int] | None = None  # set when the image passed its check
    image_gray: bool = False  # the image header declares one (grey) component
    grid_shape: tuple[int, int] | None = None  # set when the depth file passed its check
    digest: fp.PairDigest | None = None
    problems: list[BadFile] = field(default_factory=list)
    notices: list[BadFile] = field(default_factory=list)  # warning level

    @property
    def image(self) -> Path | None:
        return self.images[0] if self.images else None

    @property
    def depth(self) -> Path | None:
        return self.depths[0] if self.depths else None

    @property
    def ok(self) -> bool:
        return not self.problems

    def bad(self, path: Path, reason: str) -> None:
        """Record a problem that makes this pair unusable."""
        self.problems.append(BadFile(path, reason, "error", self.stem, self.subset))

    def notice(self, path: Path, reason: str) -> None:
        """Record a warning that removes nothing."""
        self.notices.append(BadFile(path, reason, "warning", self.stem, self.subset))


@dataclass
class Scan:
    """Result of :func:`scan_dataset`: one record per stem, sorted, and data-set warnings."""

    root: Path
    records: list[StemRecord]
    warnings: list[BadFile]
    image_shape: tuple[int, int] | None
    grid_shape: tuple[int, int] | None
    labelled: bool = False


def discover(root: Path) -> dict[str, StemRecord]:
    """Find every image and depth file under ``root`` (recursively), grouped by stem.

    Hidden folders are not searched; symbolic links to folders are followed once.

    Returns
    -------
    dict of str to StemRecord
        stem -> record with its ``images`` and ``depths`` (more than one of either is a
        duplicate, resolved by :func:`scan_dataset`), sorted by stem.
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


def folder_subset(root: Path, path: Path) -> str | None:
    """The Make3D set of the archive folder ``path`` lies in (the innermost one), or None."""
    try:
        parts = Path(path).relative_to(root).parts[:-1]
    except ValueError:
        parts = Path(path).parts[:-1]
    for part in reversed(parts):
        if part.lower() in SET_FOLDERS:
            return SET_FOLDERS[part.lower()]
    return None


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


# --- per-file checks, cached ------------------------------------------------------------


def _scan_store(root: Path, cache_dir: Path | None) -> identity.StampedStore:
    """The per-file check cache of one data set folder (in memory only without ``cache_dir``)."""
    if cache_dir is None:
        return identity.StampedStore(None, SCAN_CACHE_VERSION)
    key = hashlib.sha256(f"{SCAN_CACHE_VERSION}|{Path(root).resolve()}".encode()).hexdigest()
    return identity.StampedStore(Path(cache_dir) / f"{key[:24]}.json", SCAN_CACHE_VERSION)


def _check_image(path: Path) -> dict:
    """Strict decode and identity of one image, as plain values (read once, cached)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        return {"problem": f"cannot read the file ({exc.strerror or exc})"}
    result = {"size": len(raw), "sha256": identity.sha256_bytes(raw)}
    try:
        shape = decode_image(path, raw).shape[:2]
    except FileProblem as exc:
        return result | {"problem": exc.reason}
    return result | {"shape": [int(shape[0]), int(shape[1])], "gray": image_is_grayscale(raw)}


def _check_depth(path: Path) -> dict:
    """Grid check, identity and smallest positive depth of one depth file, as plain values."""
    try:
        raw = path.read_bytes()
        grid = read_position_grid(path, raw, make3d_layout=False)  # layout: by scan_dataset
    except OSError as exc:
        return {"problem": f"cannot read the file ({exc.strerror or exc})"}
    except FileProblem as exc:
        return {"problem": exc.reason}
    d = grid[:, :, DEPTH_CHANNEL]
    with np.errstate(invalid="ignore"):
        pos = d[np.isfinite(d) & (d > 0)]
    return {
        "shape": [int(grid.shape[0]), int(grid.shape[1])],
        "size": len(raw),
        "sha256": identity.sha256_bytes(raw),
        # the grid has a valid cell for max_depth m exactly when this is <= max_depth
        "min_depth": float(pos.min()) if pos.size else None,
    }


def _dedupe(record: StemRecord, attr: str) -> None:
    """Keep one of several copies of an image (or depth) file: identical copies are one file
    (noted), differing copies make the pair unusable (naming both)."""
    files: list[Path] = getattr(record, attr)
    if len(files) < 2:
        return
    first = files[0]
    h0 = identity.file_sha256(first)
    for other in files[1:]:
        if identity.file_sha256(other) == h0:
            record.notice(other, f"identical copy of {first}: used once")
        else:
            record.bad(other, f"stem {record.stem} appears twice with different contents "
                       f"(also {first}); keep one of the two")  # fmt: skip
    setattr(record, attr, [first])


def _place_record(record: StemRecord, root: Path) -> None:
    """The Make3D set of one stem, its duplicates and missing halves (no file is checked)."""
    stem = record.stem
    where = {p: folder_subset(root, p) for p in (*record.images, *record.depths)}
    found = {s for s in where.values() if s is not None}
    if len(found) == 1:
        record.subset, record.subset_from = found.pop(), "folder"
        if record.subset == TRAIN400.name and stem in test134_stems():
            record.notice(record.image or record.depth, misfiled_test134_reason(stem))
    elif not found and stem in test134_stems():
        record.subset, record.subset_from = TEST134.name, "name list"
    elif found:
        shown = ", ".join(f"{p} ({s})" for p, s in where.items() if s)
        record.bad(record.image or record.depth, f"files of stem {stem} lie in the folders of "
                   f"both Make3D sets: {shown}")  # fmt: skip
    _dedupe(record, "images")
    _dedupe(record, "depths")
    if not record.images:
        record.bad(record.depths[0], f"no image img-{stem}.jpg for this depth file")
    if not record.depths:
        record.bad(record.images[0], f"no depth file depth_sph_corr-{stem}.mat for this image")


def _apply_checks(
    record: StemRecord,
    image: dict | None,
    depth: dict | None,
    max_depth: float,
    make3d_layout: bool = True,
) -> None:
    """Record the per-file check results of one stem: problems, notices, shapes and its digest.

    With ``make3d_layout`` (every set but a synthetic one) a depth grid not in Make3D's layout
    (:func:`~replication.data.validate.make3d_layout_problem`) makes the pair unusable.
    """
    if image is not None:
        if "problem" in image:
            record.bad(record.images[0], image["problem"])
        else:
            record.image_shape = tuple(image["shape"])
            record.image_gray = bool(image.get("gray", False))
            if record.image_gray:
                record.notice(record.images[0], GREY_NOTE)
    if depth is not None:
        path = record.depths[0]
        layout = make3d_layout_problem((*depth["shape"], 4)) if "shape" in depth else None
        if "problem" in depth:
            record.bad(path, depth["problem"])
        elif make3d_layout and layout is not None:
            record.bad(path, layout)
        elif depth["min_depth"] is None or depth["min_depth"] > max_depth:
            record.bad(path, f"no valid depth (every cell NaN/inf, <= 0 or > {max_depth:g} m)")
        else:
            record.grid_shape = tuple(depth["shape"])
    if record.image_shape is not None and record.grid_shape is not None:
        record.digest = fp.PairDigest(
            record.stem, image["size"], depth["size"], image["sha256"], depth["sha256"]
        )


def _check_files(
    records: list[StemRecord], store: identity.StampedStore, progress: bool
) -> tuple[list[dict | None], list[dict | None]]:
    """The image and depth check results of every record (None where it has no such file),
    from ``store`` or computed in :data:`CHECK_THREADS` threads."""
    jobs = [(r.images[0], _check_image) for r in records if r.images]
    jobs += [(r.depths[0], _check_depth) for r in records if r.depths]
    found = [store.lookup(path) for path, _ in jobs]  # a warm cache: one stat per file
    todo = [job for job, hit in zip(jobs, found, strict=True) if hit is None]

    def one(job: tuple[Path, object]) -> dict:
        path, check = job
        return store.get(path, lambda: check(path))  # type: ignore[operator]

    if todo:
        from tqdm import tqdm

        with ThreadPoolExecutor(min(CHECK_THREADS, os.cpu_count() or 1, len(todo))) as pool:
            computed = iter(
                list(
                    tqdm(
                        pool.map(one, todo),
                        total=len(todo),
                        desc="checking files",
                        unit="file",
                        disable=not (progress and sys.stderr.isatty()),
                    )
                )
            )
        found = [next(computed) if hit is None else hit for hit in found]
        store.save()
    results = iter(found)
    images = [next(results) if r.images else None for r in records]
    depths = [next(results) if r.depths else None for r in records]
    return images, depths


def _match_labels(
    records: dict[str, StemRecord], mapping: dict[str, str] | None, source: str, root: Path
) -> list[BadFile]:
    """Give every record its environment; return data-set warnings (rows naming no stem of
    the data, labels no paper table uses).

    Labels are normalised (:func:`normalize_label`), so ``Forest`` and ``forest`` are one
    environment; stems match exactly, else case-insensitively. A stem without a (non-empty)
    label is in :data:`UNLABELLED`, with a notice. A label outside
    :func:`~replication.data.labels.known_labels` (``forrest``) is a warning naming the nearest
    known one.
    """
    from replication.data.labels import label_warning

    if mapping is None:
        for r in records.values():
            r.category = DEFAULT_CATEGORY
        return []
    folded = {k.lower(): k for k in mapping}
    used = set()
    for stem, r in records.items():
        key = stem if stem in mapping else folded.get(stem.lower())
        label = normalize_label(mapping[key]) if key is not None else ""
        if key is not None:
            used.add(key)
        target = r.image or r.depth
        if key is None:
            r.notice(target, f"stem {stem} has no row in {source}: {UNLABELLED_NOTE}")
        elif not label:
            r.notice(target, f"stem {stem} has an empty category in {source}: {UNLABELLED_NOTE}")
        r.category = label or UNLABELLED
    cat_path = Path(source) if source != "the categories mapping" else root
    out = [
        BadFile(cat_path, f"names stem {stem}, which is not in the data", "warning")
        for stem in mapping
        if stem not in used
    ]
    labels: dict[str, int] = {}
    for r in records.values():
        if r.category != UNLABELLED:
            labels[r.category] = labels.get(r.category, 0) + 1
    for label, n in sorted(labels.items()):
        text = label_warning(label, n, source)
        if text is not None:
            out.append(BadFile(cat_path, text, "warning"))
    return out


def scan_dataset(
    root: Path | str,
    categories: Path | str | Mapping[str, str] | None = None,
    max_depth: float = LASER_MAX_M,
    cache_dir: Path | str | None = None,
    progress: bool = True,
) -> Scan:
    """Check every file under ``root``, decoding every image strictly; report per stem.

    Parameters
    ----------
    root : Path or str
        The data set folder.
    categories : Path, str or mapping, optional
        ``categories.csv`` path, or a stem -> category mapping; default
        ``root/categories.csv`` when it exists, else every stem is "all".
    max_depth : float
        Depths above this many metres are invalid.
    cache_dir : Path or str, optional
        Folder of the per-file check cache (default: no cache; every file is read).
    progress : bool
        Show a progress bar of the file checks (only on a terminal).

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
        _place_record(record, root)
    store = _scan_store(root, None if cache_dir is None else Path(cache_dir))
    images, depths = _check_files(list(records.values()), store, progress)
    synthetic = (root / SYNTHETIC_MARKER).is_file()  # its generator writes (R, C, 4), any shape
    for record, image, depth in zip(records.values(), images, depths, strict=True):
        _apply_checks(record, image, depth, max_depth, make3d_layout=not synthetic)

    # One data set has one image size and one grid shape: the majority wins.
    for attr, what in (("image_shape", "image size (H, W)"), ("grid_shape", "depth grid (R, C)")):
        shapes = {s: getattr(r, attr) for s, r in records.items() if getattr(r, attr) is not None}
        common = majority(shapes)
        for stem, shape in shapes.items():
            if shape != common:
                r = records[stem]
                path = r.images[0] if attr == "image_shape" else r.depths[0]
                r.bad(path, f"{what} {shape} differs from the data set's {common}")

    warnings = _match_labels(records, mapping, cat_source, root)
    good = [r for r in records.values() if r.ok]
    return Scan(
        root=root,
        records=list(records.values()),
        warnings=warnings,
        image_shape=majority({r.stem: r.image_shape for r in good}),
        grid_shape=majority({r.stem: r.grid_shape for r in good}),
        labelled=mapping is not None,
    )


def open_dataset(
    root: Path | str,
    on_bad: str = "raise",
    categories: Path | str | Mapping[str, str] | None = None,
    max_depth: float = LASER_MAX_M,
    cache_dir: Path | str | None = None,
    progress: bool = True,
) -> Make3DDataset:
    """Open a Make3D-layout folder and check every file in it.

    Each image is decoded strictly and each depth file loaded, once per file version (the
    results are cached in ``cache_dir``). Refused: truncated, corrupt or unreadable images (a
    JPEG the decoder warns about is corrupt), images of a size other than the majority, depth
    files without ``Position3DGrid`` or of the wrong rank/channels (exactly 4, last), grids
    not in Make3D's layout (a first axis of 4, more rows than columns; not checked on a
    synthetic set), grids of a shape other than the majority, depth grids with no valid cell,
    images without depth and depth without image, a stem found twice with different contents,
    files of one stem in the folders of both Make3D sets. Identical copies count once; stems
    without a label are ``unlabelled``; greyscale images (constant Cb, Cr) and stems of the
    Test134 list found in the Train400 folders (never used by a split) are kept; all of these
    are listed as warnings.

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
    cache_dir : Path or str, optional
        Folder of the per-file check cache (default: no cache).
    progress : bool
        Show a progress bar of the file checks (only on a terminal).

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
    scan = scan_dataset(
        root, categories=categories, max_depth=max_depth, cache_dir=cache_dir, progress=progress
    )
    bad = [b for r in scan.records for b in r.problems]
    good = [r for r in scan.records if r.ok]
    if bad and (on_bad == "raise" or not good):
        lines = "\n".join(f"  {b.path}: {b.reason}" for b in bad)
        hint = " (dataset.on_bad=skip leaves them out)" if on_bad == "raise" and good else ""
        head = f"{scan.root}: {len(bad)} problem(s) in the data set{hint}"
        if not good:
            head = f"{scan.root}: no valid image/depth pair; {len(bad)} problem(s)"
        raise DataError(f"{head}:\n{lines}")
    for b in (n for r in scan.records for n in r.notices):
        log.info("%s", b)
    for b in scan.warnings:  # label rows naming no stem, labels no table uses: in metrics.json
        log.warning("%s", b)
    assert scan.image_shape is not None and scan.grid_shape is not None
    pairs = [
        Pair(r.stem, r.images[0], r.depths[0], r.category or DEFAULT_CATEGORY, r.subset)
        for r in good
    ]
    notices = [n for r in scan.records for n in r.notices]
    return Make3DDataset(
        root=scan.root,
        pairs=pairs,
        skipped=bad + notices + scan.warnings,
        grid_shape=scan.grid_shape,
        image_shape=scan.image_shape,
        fingerprint=fp.combine(r.digest for r in good if r.digest is not None),
        categories={p.stem: p.category for p in pairs},
        max_depth=max_depth,
        labelled=scan.labelled,
        kind="synthetic" if (scan.root / SYNTHETIC_MARKER).is_file() else "make3d",
    )
