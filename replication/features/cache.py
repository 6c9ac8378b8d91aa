"""Atomic on-disk cache of the union base energies, one float32 ``.npy`` per image.

A file is named by the sha256 of (image identity, grid shape, ``settings.key()``), so a changed
image, grid or setting (or a new :data:`~replication.features.cues.FEATURE_VERSION`) never
reuses a stale entry. Files are written to a temporary name in the same folder, fsynced and
``os.replace``-d into place: a killed run leaves no half file. A file that fails to load or has
the wrong shape or dtype is recomputed.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from replication.errors import DataError
from replication.features.cues import UNION, FeatureSettings
from replication.features.layout import Layout

__all__ = [
    "CachedEnergies",
    "cache_path",
    "ensure_cached",
    "entry_key",
    "load_energies",
    "open_energies",
]


def entry_key(image_path: Path, grid_shape: tuple[int, int], settings: FeatureSettings) -> str:
    """sha256 hex of the image's identity, the grid shape and ``settings.key()``.

    The identity is :func:`replication.data.identity.file_sha256` (every byte of the file,
    memoised by its path, size, mtime and inode), the same that the data fingerprint and the
    Gram key use; after :func:`~replication.data.make3d.open_dataset` with a warm scan cache
    it is known without reading the image.
    """
    from replication.data.identity import file_sha256

    try:
        image = file_sha256(image_path)
    except OSError as exc:
        raise DataError(f"{image_path}: cannot read image ({exc})") from exc
    grid = f"{int(grid_shape[0])}x{int(grid_shape[1])}"
    text = f"image={image}|grid={grid}|{_settings_key(settings)}"
    return hashlib.sha256(text.encode()).hexdigest()


@functools.lru_cache(maxsize=64)
def _settings_key(settings: FeatureSettings) -> str:
    """``settings.key()``, once per distinct (frozen, hashable) settings: a data set's keys
    are computed for hundreds of images with one settings object."""
    return settings.key()


def cache_path(cache_dir: Path, key: str) -> Path:
    """Where the entry ``key`` lives."""
    return Path(cache_dir) / f"{key}.npy"


def _expected_shape(grid_shape, settings: FeatureSettings) -> tuple[int, ...]:
    return (
        len(settings.scales),
        int(grid_shape[0]),
        int(grid_shape[1]),
        Layout.union(settings).n_base,
    )


def _is_complete(path: Path, shape: tuple[int, ...]) -> bool:
    """Whether ``path`` holds a whole float32 array of ``shape``, from its header and size only.

    Checking entries this way (instead of loading them) keeps a warm-cache run to one read.
    """
    try:
        with open(path, "rb") as f:
            ok = _header_matches(f, shape)
            offset = f.tell()
        size = path.stat().st_size
    except (OSError, ValueError, EOFError):
        return False
    return ok and size == offset + int(np.prod(shape)) * 4


def _header_matches(f, shape: tuple[int, ...]) -> bool:
    """Read the ``.npy`` header of the open file ``f``: a C-order float32 array of ``shape``?

    ``f`` is left at the first data byte when it is. A header byte for byte as ``np.save``
    writes it for such an array is recognised without parsing it (numpy's parser evaluates
    the header's text, some 30 times as long as comparing its bytes; a Gram pass reads a few
    rows of every image for every grid row); any other header is parsed.
    """
    expected = _saved_header(tuple(int(n) for n in shape))
    if f.read(len(expected)) == expected:
        return True
    f.seek(0)
    version = np.lib.format.read_magic(f)
    read_header = (
        np.lib.format.read_array_header_1_0
        if version == (1, 0)
        else np.lib.format.read_array_header_2_0
    )
    hshape, fortran, dtype = read_header(f)
    return tuple(hshape) == tuple(shape) and dtype == np.float32 and not fortran


@functools.lru_cache(maxsize=16)
def _saved_header(shape: tuple[int, ...]) -> bytes:
    """The magic and header ``np.save`` writes for a C-order float32 array of ``shape``."""
    import io

    buf = io.BytesIO()
    d = {"descr": np.lib.format.dtype_to_descr(np.dtype(np.float32)), "fortran_order": False,
         "shape": shape}  # fmt: skip
    np.lib.format.write_array_header_1_0(buf, d)
    return buf.getvalue()


def _write_atomic(path: Path, arr: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem[:16]}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.save(f, arr, allow_pickle=False)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _compute(dataset, stem: str, settings: FeatureSettings) -> np.ndarray:
    from replication.features.energies import base_energies

    return base_energies(dataset.load_image(stem), dataset.grid_shape, UNION, settings)


def _work(dataset, stem: str, settings: FeatureSettings, path: str) -> str:
    """Worker process: compute one image's union energies, write them, return the stem only.

    One thread per worker (the workers are the parallelism).
    """
    import cv2
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    with threadpool_limits(1):
        _write_atomic(Path(path), _compute(dataset, stem, settings))
    return stem


def _image_paths(dataset, stems: Sequence[str]) -> list[Path]:
    by_stem = {p.stem: p for p in dataset.pairs}
    missing = [s for s in stems if s not in by_stem]
    if missing:
        raise DataError(f"stem(s) not in the data set: {', '.join(missing[:5])}")
    return [Path(by_stem[s].image) for s in stems]


def ensure_cached(
    dataset,
    stems: Sequence[str],
    settings: FeatureSettings,
    cache_dir: Path,
    workers: int | None = None,
    progress: bool = True,
) -> tuple[list[Path], int, int]:
    """Compute and store the missing (or corrupt) entries of ``stems``.

    Returns
    -------
    (paths, n_computed, n_cached)
        The cache file of each stem (in ``stems`` order), and how many were computed vs found.
    """
    cache_dir = Path(cache_dir)
    stems = list(stems)
    shape = _expected_shape(dataset.grid_shape, settings)
    paths = [
        cache_path(cache_dir, entry_key(p, dataset.grid_shape, settings))
        for p in _image_paths(dataset, stems)
    ]
    todo = [(s, p) for s, p in zip(stems, paths, strict=True) if not _is_complete(p, shape)]
    n_workers = max(1, int(workers or os.cpu_count() or 1))
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc="features", unit="img", disable=not sys.stderr.isatty())
    try:
        if n_workers == 1 or len(todo) <= 1:
            for s, p in todo:
                _write_atomic(p, _compute(dataset, s, settings))
                if bar is not None:
                    bar.update()
        elif todo:
            from joblib import Parallel, delayed

            jobs = Parallel(
                n_jobs=min(n_workers, len(todo)), backend="loky", return_as="generator_unordered"
            )
            for _ in jobs(delayed(_work)(dataset, s, settings, str(p)) for s, p in todo):
                if bar is not None:
                    bar.update()
    finally:
        if bar is not None:
            bar.close()
    return paths, len(todo), len(stems) - len(todo)


def load_energies(
    dataset,
    stems: Sequence[str],
    settings: FeatureSettings,
    cache_dir: Path,
    workers: int | None = None,
    progress: bool = True,
) -> np.ndarray:
    """Union base energies of ``stems``, from the cache (computing what is missing).

    Parameters
    ----------
    dataset
        A Make3D data set (``grid_shape``, ``pairs`` with ``.stem``/``.image``, ``load_image``).
    stems : sequence of str
    settings : FeatureSettings
    cache_dir : Path
    workers : int, optional
        Processes for missing entries (default ``os.cpu_count()``; 1 = in this process).
    progress : bool
        Show a tqdm bar while computing.

    Returns
    -------
    np.ndarray of float32, shape (N, S, R, C, 36)
        In ``stems`` order.
    """
    paths, _, _ = ensure_cached(dataset, stems, settings, cache_dir, workers, progress)
    shape = _expected_shape(dataset.grid_shape, settings)
    out = np.empty((len(paths), *shape), np.float32)
    for i, (stem, p) in enumerate(zip(stems, paths, strict=True)):
        if not _read_into(p, out[i]):  # removed or damaged meanwhile: recompute here
            out[i] = _compute(dataset, stem, settings)
            _write_atomic(p, out[i])
    return out


def _read_into(path: Path, out: np.ndarray) -> bool:
    """Read the entry at ``path`` straight into ``out`` (C-contiguous float32); False if it is
    missing, unreadable, or not a float32 array of ``out``'s shape (one copy, not two)."""
    try:
        with open(path, "rb") as f:
            if not _header_matches(f, out.shape):
                return False
            buf = memoryview(out).cast("B")
            return f.readinto(buf) == buf.nbytes and not f.read(1)
    except (OSError, ValueError, EOFError):
        return False


def _read_rows(path: Path, shape: tuple[int, ...], si: int, lo: int, out: np.ndarray) -> bool:
    """Read grid rows ``lo .. lo + len(out) - 1`` of scale index ``si`` of the entry at ``path``
    (a float32 ``shape`` = (S, R, C, B) array) into ``out`` (C-contiguous); False if the entry
    is missing, unreadable, or not a whole array of ``shape``."""
    try:
        with open(path, "rb") as f:
            start = _data_start(f, shape)
            return start is not None and _read_span(f, start, shape, si, lo, out)
    except (OSError, ValueError, EOFError):
        return False


def _data_start(f, shape: tuple[int, ...]) -> int | None:
    """The first data byte of the entry open as ``f`` if it is a whole float32 array of
    ``shape`` (its header and its size), else None."""
    if not _header_matches(f, shape):
        return None
    start = f.tell()
    return start if os.fstat(f.fileno()).st_size == start + int(np.prod(shape)) * 4 else None


def _read_span(f, start: int, shape: tuple[int, ...], si: int, lo: int, out: np.ndarray) -> bool:
    """:func:`_read_rows` from the entry open as ``f`` whose data begin at byte ``start``;
    False if it ends first."""
    row_bytes = int(np.prod(shape[2:])) * 4
    f.seek(start + (si * shape[1] + lo) * row_bytes)
    buf = memoryview(out).cast("B")
    got = 0
    while got < buf.nbytes:  # a raw read may return less than asked
        n = f.readinto(buf[got:])
        if not n:
            return False
        got += n
    return True


class CachedEnergies:
    """The union energies of some images, read from the feature cache a band of rows at a time.

    What :func:`replication.normal_equations.split_statistics` reads instead of an array of
    every image's energies (400 images x 7.3 MB): only the rows one band of grid rows needs.
    An entry removed or damaged meanwhile is recomputed and rewritten.

    Parameters
    ----------
    dataset
        The data set (for recomputing an entry).
    stems : sequence of str
    settings : FeatureSettings
    paths : sequence of Path
        Each stem's cache entry.
    """

    def __init__(self, dataset, stems: Sequence[str], settings: FeatureSettings, paths):
        self.dataset, self.stems, self.settings = dataset, list(stems), settings
        self.paths = [Path(p) for p in paths]
        self.grid = _expected_shape(dataset.grid_shape, settings)  # (S, R, C, B)

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self.stems), *self.grid)

    def _repair(self, i: int) -> np.ndarray:
        e = _compute(self.dataset, self.stems[i], self.settings)
        _write_atomic(self.paths[i], e)
        return e

    def image(self, i: int) -> np.ndarray:
        """Image ``i``'s energies, float32 (S, R, C, B)."""
        out = np.empty(self.grid, np.float32)
        return out if _read_into(self.paths[i], out) else self._repair(i)

    def images(self, i0: int, i1: int, out: np.ndarray | None = None) -> np.ndarray:
        """Images ``i0 .. i1 - 1``'s energies, float32 (i1 - i0, S, R, C, B), read into ``out``
        (a reused buffer with at least ``i1 - i0`` images; default a new array)."""
        k = i1 - i0
        if out is None:
            out = np.empty((k, *self.grid), np.float32)
        elif out.shape[1:] != self.grid or out.shape[0] < k or out.dtype != np.float32:
            raise ValueError(f"out must hold {k} images of {self.grid} float32, got {out.shape}")
        out = out[:k]
        for j, i in enumerate(range(i0, i1)):
            if not _read_into(self.paths[i], out[j]):  # removed or damaged meanwhile
                out[j] = self._repair(i)
        return out

    def take(self, order) -> CachedEnergies:
        """The images in ``order`` (no energies are read)."""
        order = [int(i) for i in order]
        return CachedEnergies(
            self.dataset, [self.stems[i] for i in order], self.settings,
            [self.paths[i] for i in order],
        )  # fmt: skip

    def column_means(self, base_index) -> np.ndarray:
        """:func:`replication.features.context.column_means` of every image, reading one
        image's scale-1 grid at a time; float32 (N, 4, C, B')."""
        from replication.features import context

        buf = np.empty(self.grid[1:], np.float32)
        means = []
        for i, path in enumerate(self.paths):
            if not _read_rows(path, self.grid, 0, 0, buf):
                buf[:] = self._repair(i)[0]
            means.append(context.column_means(buf[None, None], base_index)[0])
        return np.stack(means)

    def bands(self, scales: Sequence[int], budget: int) -> list[tuple[int, int]]:
        """Bands of grid rows ``[r0, r1)`` whose energies (with their neighbours' rows) take
        about ``budget`` bytes or less (at least one row per band)."""
        n_s, n_r, n_c, n_b = self.grid
        row_bytes = max(1, len(self.stems) * n_c * n_b * 4)  # one grid row of one scale
        halo = 2 * sum(min(int(s), n_r) for s in scales)
        step = max(1, (int(budget) // row_bytes - halo) // max(n_s, 1))
        return [(r, min(r + step, n_r)) for r in range(0, n_r, step)]

    def band(self, r0: int, r1: int, scales: Sequence[int]):
        """The energies the designs of grid rows ``[r0, r1)`` read, as a
        :class:`~replication.features.context.Band`."""
        from replication.features.context import Band, band_rows

        _, n_r, n_c, n_b = self.grid
        spans = [band_rows(r0, r1, s, n_r) for s in scales]
        parts = [np.empty((len(self.stems), hi - lo, n_c, n_b), np.float32) for lo, hi in spans]
        for i, path in enumerate(self.paths):
            for si, (lo, hi) in enumerate(spans):
                if not _read_rows(path, self.grid, si, lo, parts[si][i]):
                    parts[si][i] = self._repair(i)[si, lo:hi]
        return Band(parts, [lo for lo, _ in spans], n_r)

    def window(self, scales: Sequence[int], budget: int):
        """A :class:`~replication.features.context.RowWindow` over these images, for grid rows
        taken in order: a rolling window (each row read once) for as many scales as fit in
        ``budget`` bytes, smallest scale first, 3 slots for the others."""
        from replication.features.context import RowWindow

        _, n_r, n_c, n_b = self.grid
        row_bytes = max(1, len(self.stems) * n_c * n_b * 4)  # one row of one scale
        slots = [3] * len(scales)
        for si in sorted(range(len(scales)), key=lambda i: scales[i]):
            wider = [*slots[:si], 2 * int(scales[si]) + 1, *slots[si + 1 :]]
            if sum(wider) * row_bytes <= budget:
                slots = wider

        entries = _OpenEntries(self.paths, self.grid)

        def read(si: int, r: int, out: np.ndarray) -> None:
            for i in range(len(self.paths)):
                if not entries.read_rows(i, si, r, out[i]):
                    entries.forget(i)  # the repaired entry is a new file: opened anew
                    out[i] = self._repair(i)[si, r]

        return RowWindow(len(self.stems), n_c, n_b, scales, n_r, read, slots, entries.close)


class _OpenEntries:
    """Cache entries kept open for many reads of a few rows each (a row window reads one row
    of one scale of every image at a time: opening the file and checking its header each time
    cost five times the read).

    An entry is checked as :func:`_read_rows` checks it (header, size) when it is opened; a read
    that comes up short afterwards fails. At most half the process's open-file limit is kept
    open (minus a margin); entries beyond it are opened for each read. :meth:`close` closes
    them all.
    """

    def __init__(self, paths: Sequence[Path], shape: tuple[int, ...]):
        self.paths, self.shape = list(paths), tuple(shape)
        self.files: dict[int, tuple[Any, int]] = {}  # i -> (file, first data byte)
        try:
            import resource

            soft = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
            soft = 1 << 16 if soft == resource.RLIM_INFINITY else soft
        except (ImportError, OSError, ValueError):
            soft = 256
        self.keep = max(0, soft // 2 - 64)

    def _file(self, i: int) -> tuple[Any, int] | None:
        """Entry ``i`` open and checked, and its first data byte (None: not a whole entry)."""
        if i in self.files:
            return self.files[i]
        try:
            f = open(self.paths[i], "rb", buffering=0)  # noqa: SIM115 (kept open: close())
        except OSError:
            return None
        try:
            start = _data_start(f, self.shape)
        except (OSError, ValueError, EOFError):
            start = None
        if start is None:
            f.close()
            return None
        self.files[i] = (f, start)
        return self.files[i]

    def read_rows(self, i: int, si: int, lo: int, out: np.ndarray) -> bool:
        """:func:`_read_rows` of entry ``i``, through its open file when it is kept open."""
        if len(self.files) >= self.keep and i not in self.files:
            return _read_rows(self.paths[i], self.shape, si, lo, out)
        opened = self._file(i)
        if opened is None:
            return False
        try:
            return _read_span(*opened, self.shape, si, lo, out)
        except (OSError, ValueError):
            return False

    def forget(self, i: int) -> None:
        """Close entry ``i`` (it is about to be rewritten)."""
        opened = self.files.pop(i, None)
        if opened is not None:
            opened[0].close()

    def close(self) -> None:
        for i in list(self.files):
            self.forget(i)


def open_energies(
    dataset,
    stems: Sequence[str],
    settings: FeatureSettings,
    cache_dir: Path,
    workers: int | None = None,
    progress: bool = True,
) -> CachedEnergies:
    """:func:`load_energies` without loading: the missing entries are computed, the rest is
    read in row bands when used (:class:`CachedEnergies`)."""
    paths, _, _ = ensure_cached(dataset, stems, settings, cache_dir, workers, progress)
    return CachedEnergies(dataset, stems, settings, paths)
