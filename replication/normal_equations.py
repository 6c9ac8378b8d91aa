"""The normal equations of the per-row least-squares models, built in one pass over the images.

For every patch row and every training set of a sweep, :func:`split_statistics` gathers the
sufficient statistics (:class:`RowStatistics`: ``Z'Z``, ``Z'y``, means, scales, counts) of that
row's regression of the target on the standardised context design. The solver and the predictor
that use them are in :mod:`replication.model`.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from types import SimpleNamespace

import numpy as np

# loaded here, not where it is used: threadpool_limits only limits the BLAS libraries already
# loaded when it is entered, and a dgemm on more threads than one rounds differently
from scipy.linalg.blas import dgemm

from replication.atomic import save_npz

_CHUNK = 4096  # design rows per float32 GEMM in the reference path (tests/reference_model.py)
_IMAGES_PER_CHUNK = 12  # images whose designs are assembled at once (one GEMM per image)
_BAND_BYTES = 768 << 20  # energies read at once by split_statistics from a row-band source
_WINDOW_BYTES = 512 << 20  # the row windows of all worker processes of a pass, together
_PROCESS_MIN_IMAGES = 32  # fewer images: rows in threads (worker start-up would dominate)


@dataclass
class RowStatistics:
    """Sufficient statistics of every row's least-squares problem.

    Attributes
    ----------
    n : np.ndarray of int64, shape (R,)
        Valid training patches per row.
    mean, scale : np.ndarray of float64, shape (R, F)
        Per-row feature mean and standard deviation (1 where a feature is constant).
    gram : np.ndarray of float64, shape (R, F, F)
        ``Z'Z`` of the standardised features.
    zty : np.ndarray of float64, shape (R, F)
        ``Z'(y - ybar)``.
    ybar, yy : np.ndarray of float64, shape (R,)
        Mean target and ``sum (y - ybar)^2``.
    ymin, ymax : np.ndarray of float64, shape (R,)
        Smallest and largest target per row (NaN for a row without patches): the training
        depth range that predictions are clipped to.
    """

    n: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    gram: np.ndarray
    zty: np.ndarray
    ybar: np.ndarray
    yy: np.ndarray
    ymin: np.ndarray
    ymax: np.ndarray

    @property
    def n_features(self) -> int:
        return int(self.mean.shape[1])

    def save(self, path: Path) -> None:
        """Write to ``path`` (.npz) atomically."""
        save_npz(path, **{k: getattr(self, k) for k in _STAT_FIELDS})

    def freeze(self) -> None:
        """Make every array read-only (for statistics that several users share)."""
        for k in _STAT_FIELDS:
            getattr(self, k).setflags(write=False)

    @classmethod
    def load(cls, path) -> RowStatistics:
        """Read from ``path`` (.npz), or a binary file open on one."""
        with np.load(path) as z:
            return cls(**{k: z[k] for k in _STAT_FIELDS})


_STAT_FIELDS = ("n", "mean", "scale", "gram", "zty", "ybar", "yy", "ymin", "ymax")


def target_transform(depth: np.ndarray, target: str) -> np.ndarray:
    """Depth in metres -> regression target (``"log"``: ln depth, ``"linear"``: metres)."""
    if target == "log":
        return np.log(depth)
    if target == "linear":
        return np.asarray(depth, dtype=np.float64)
    raise ValueError(f"unknown target {target!r}: use 'log' or 'linear'")


def inverse_target(y: np.ndarray, target: str) -> np.ndarray:
    """Regression target -> depth in metres."""
    return np.exp(y) if target == "log" else np.asarray(y)


def _finish(n, shift, yshift, gram, s1, szy, sy, syy) -> tuple:
    """Centred, standardised statistics from sums over data shifted by (shift, yshift)."""
    f = shift.shape[0]
    if n == 0:
        return 0, np.zeros(f), np.ones(f), np.zeros((f, f)), np.zeros(f), 0.0, 0.0
    d = s1 / n
    mean = shift + d
    gram = gram - np.outer(s1, d)
    zty = szy - s1 * (sy / n)
    ybar = yshift + sy / n
    yy = syy - sy * sy / n
    scale = np.sqrt(np.maximum(np.diag(gram), 0.0) / n)
    # constant columns (exactly, or up to float32 rounding) carry nothing
    const = ~(scale > 1e-6 * np.maximum(np.abs(mean), 1e-30))
    scale[const] = 1.0
    gram[const, :] = 0.0
    gram[:, const] = 0.0
    zty[const] = 0.0
    gram /= np.outer(scale, scale)
    zty /= scale
    return n, mean, scale, gram, zty, ybar, yy


def _stack(parts: list[tuple], ymin=None, ymax=None) -> RowStatistics:
    """Per-row :func:`_finish` tuples (and the target's range, NaN if not given) as one object."""
    n, mean, scale, gram, zty, ybar, yy = (np.array(p) for p in zip(*parts, strict=True))
    nan = np.full(len(parts), np.nan)
    return RowStatistics(
        n.astype(np.int64),
        mean,
        scale,
        gram,
        zty,
        ybar,
        yy,
        nan if ymin is None else np.asarray(ymin, dtype=np.float64),
        nan if ymax is None else np.asarray(ymax, dtype=np.float64),
    )


def membership_groups(memberships: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Images grouped by which splits train on them.

    Parameters
    ----------
    memberships : np.ndarray of bool, shape (K, N)
        ``memberships[k, i]``: split k trains on image i.

    Returns
    -------
    list of (images, splits)
        One entry per distinct column of ``memberships`` that some split uses: the image
        indices (int, ascending) sharing that membership and the split indices that train on
        them. Every image of every split is in exactly one group.
    """
    m = np.asarray(memberships, dtype=bool)
    patterns, inverse = np.unique(m.T, axis=0, return_inverse=True)
    groups = []
    for g, pattern in enumerate(patterns):
        if pattern.any():
            groups.append((np.flatnonzero(inverse.ravel() == g), np.flatnonzero(pattern)))
    return groups


def group_order(memberships: np.ndarray) -> np.ndarray:
    """Image order that makes every :func:`membership_groups` group contiguous (stable).

    Returns
    -------
    np.ndarray of int, shape (N,)
    """
    m = np.asarray(memberships, dtype=bool)
    _, inverse = np.unique(m.T, axis=0, return_inverse=True)
    return np.argsort(inverse.ravel(), kind="stable")


class ArrayEnergies:
    """Base energies held in memory: the source :func:`split_statistics` reads an array through.

    Parameters
    ----------
    energies : np.ndarray of float32, shape (N, S, R, C, B)
    """

    def __init__(self, energies: np.ndarray):
        self.array = np.asarray(energies)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.array.shape)

    def image(self, i: int) -> np.ndarray:
        """Image ``i``'s energies, (S, R, C, B)."""
        return self.array[i]

    def take(self, order: np.ndarray) -> ArrayEnergies:
        """The images in ``order`` (a copy)."""
        return ArrayEnergies(self.array[order])

    def column_means(self, base_index: np.ndarray | None) -> np.ndarray:
        """:func:`replication.features.context.column_means` of every image, (N, 4, C, B')."""
        from replication.features import context

        return context.column_means(self.array, base_index)

    def bands(self, scales: Sequence[int], budget: int) -> list[tuple[int, int]]:
        """Row bands to read at once: all rows (the array is in memory already)."""
        return [(0, self.array.shape[2])]

    def band(self, r0: int, r1: int, scales: Sequence[int]):
        """The rows the designs of grid rows ``[r0, r1)`` read (views)."""
        from replication.features.context import Band

        return Band.whole(self.array)


@dataclass
class _Pass:
    """What every row of one :func:`split_statistics` pass shares (read-only in the threads)."""

    target: np.ndarray  # (N, R, C) float64
    valid: np.ndarray  # (N, R, C) bool
    groups: list  # membership_groups
    chunks: list  # (group, first image, stop): contiguous images of one group
    col_means: np.ndarray  # (N, 4, C, B')
    reference: np.ndarray  # (S, R, C, B)
    ref_means: np.ndarray  # (1, 4, C, B')
    base_index: np.ndarray | None
    scales: tuple
    n_features: int
    step: int
    dtype: type

    @property
    def width(self) -> int:
        """Design columns, a ones column and the target."""
        return self.n_features + 2


def _chunks(groups: list, step: int) -> list[tuple[int, int, int]]:
    """Runs of at most ``step`` contiguous images of one group: (group, first, stop)."""
    return [
        (g, int(images[i]), int(images[min(i + step, images.size) - 1]) + 1)
        for g, (images, _) in enumerate(groups)
        for i in range(0, images.size, step)
    ]


def _shift(p: _Pass, band_ref, r: int) -> np.ndarray:
    """The common shift of row ``r``'s float64 sums: the reference image's mean design row,
    with 0 for the ones column and the target; float64 (F + 2,)."""
    from replication.features.context import rows_design

    x = rows_design(band_ref, r, p.base_index, p.scales, p.ref_means)
    return np.concatenate([x.mean(0, dtype=np.float64), [0.0, 0.0]])


def _design_chunk(p: _Pass, band, r: int, i0: int, i1: int, buf: np.ndarray) -> tuple:
    """Row ``r``'s design of images ``i0 .. i1 - 1``, a ones column and the target, in ``buf``,
    and each image's valid mean (its shift: :func:`_add_products` centres it).

    Returns
    -------
    (x, mu, m)
        ``x`` float (k, C, F + 2): the rows, zero on invalid patches; ``mu`` (k, F + 2) each
        image's shift (rounded to the GEMM's precision, 0 for the ones column); ``m`` bool
        (k, C) the valid patches.
    """
    from replication.features.context import rows_design

    f, u = p.n_features, buf[: i1 - i0]
    rows_design(band.images(i0, i1), r, p.base_index, p.scales, p.col_means[i0:i1], u[..., :f])
    u[..., f] = 1.0
    u[..., f + 1] = p.target[i0:i1, r]
    m = p.valid[i0:i1, r]
    if not m.all():
        u[~m] = 0.0  # invalid patches: zero rows, in the means and in the products
    # each image is centred on its own valid mean, so the float32 products see the smallest
    # values (column by column, so a column's shift does not depend on the others); the
    # offsets go back in exactly in _add_products. Summed over the patch axis, which is not
    # the innermost: one float64 sum per column, patch after patch.
    mu = u.sum(axis=1, dtype=np.float64)
    mu = (mu / np.maximum(m.sum(axis=1), 1)[:, None]).astype(p.dtype)
    mu[:, f] = 0.0  # the ones column stays one
    return u, mu, m


def _add_products(acc: np.ndarray, x, mu, m, a: np.ndarray, prod: np.ndarray) -> None:
    """``acc += sum_j (u_j + a_j)' (u_j + a_j)`` over the images j of a chunk, in float64, with
    ``u_j`` image j's valid rows centred on ``mu_j``.

    Parameters
    ----------
    acc : np.ndarray of float64, shape (F + 2, F + 2)
    x, mu, m
        A chunk's rows (zero on invalid patches), shifts and valid patches
        (:func:`_design_chunk`); column F of ``x`` is the ones column. ``x`` is centred in
        place.
    a : np.ndarray of float64, shape (k, F + 2)
        Each image's offset from the common shift (0 for the ones column).
    prod : np.ndarray, shape (F + 2, F + 2)
        Reused product buffer.

    Notes
    -----
    One GEMM per image: the image is the unit of the float32 arithmetic, so a set's rounding
    does not depend on which images (of other sets) share its chunks; its product goes into
    the float64 sum while it is still in cache. With ``c_j = u_j' 1`` (the ones column of the
    product) the offsets add ``a_j c_j' + c_j a_j' + n_j a_j a_j'``, exactly in float64.
    """
    f1 = acc.shape[0] - 2  # the ones column
    c = np.empty((x.shape[0], acc.shape[0]))
    for j in range(x.shape[0]):
        u = x[j]  # centred image by image, so that the GEMM reads it from cache
        u -= mu[j]
        if not m[j].all():
            u[~m[j]] = 0.0  # invalid patches stay zero rows
        np.matmul(u.T, u, out=prod)
        np.add(acc, prod, out=acc)
        c[j] = prod[:, f1]
    n_i = m.sum(axis=1)
    # the offsets as one symmetric rank-2k update L'R + R'L (L = a, R = c + n a / 2), added
    # in place by the GEMM (beta = 1); acc.T is acc's memory in Fortran order, and the update
    # is symmetric, so adding it there adds it to acc
    r = c + a * (n_i[:, None] / 2.0)
    out = dgemm(1.0, np.vstack([a, r]), np.vstack([r, a]), beta=1.0, c=acc.T, trans_a=1,
                overwrite_c=1)  # fmt: skip
    if not np.shares_memory(out, acc):  # BLAS worked on a copy: take its result
        acc[...] = out.T


def _row_buffers(p: _Pass, n_cols: int, n_sets: int) -> SimpleNamespace:
    """The buffers one thread or worker reuses for every row of a pass (:func:`_row_sums`,
    :func:`_set_parts`): ``design`` (step, C, F + 2) and ``prod`` (F + 2, F + 2) in the GEMM's
    precision, ``acc`` (G, F + 2, F + 2) and ``sums`` (K, (F + 2)^2) float64.

    ``acc`` is over 100 MB for a sweep's 30 groups: allocated afresh for every row, its pages
    would be mapped and zeroed by the kernel again for every row.
    """
    w = p.width
    return SimpleNamespace(
        design=np.empty((p.step, n_cols, w), p.dtype),
        prod=np.empty((w, w), p.dtype),
        acc=np.empty((len(p.groups), w, w)),
        sums=np.empty((n_sets, w * w)),
    )


def _row_sums(p: _Pass, band, band_ref, r: int, bufs) -> tuple[np.ndarray, np.ndarray]:
    """Per group, row ``r``'s sums of outer products of [design, 1, target] shifted by the
    common shift, and the shift: (G, F + 2, F + 2) float64 in ``bufs.acc`` (valid until the
    next row on these buffers), and (F + 2,)."""
    shift = _shift(p, band_ref, r)
    acc = bufs.acc
    acc.fill(0.0)
    for g, i0, i1 in p.chunks:
        x, mu, m = _design_chunk(p, band, r, i0, i1, bufs.design)
        a = mu.astype(np.float64) - shift
        a[:, p.n_features] = 0.0
        _add_products(acc[g], x, mu, m, a, bufs.prod)
    return acc, shift


def _set_parts(p: _Pass, acc: np.ndarray, shift: np.ndarray, n_sets: int,
               out: np.ndarray | None = None) -> list[tuple]:  # fmt: skip
    """Each set's :func:`_finish` tuple of one row, from the sums of the groups it trains on
    (``out``: a float64 (K, (F + 2)^2) buffer for the sets' sums)."""
    f = p.n_features
    # every set's sums at once: (K, G) membership @ (G, (F + 2)^2), one read of the groups' sums
    member = np.zeros((n_sets, len(p.groups)))
    for i, (_, sets) in enumerate(p.groups):
        member[sets, i] = 1.0
    sums = np.matmul(member, acc.reshape(len(p.groups), -1), out=out)
    sums = sums.reshape(n_sets, *acc.shape[1:])
    out = []
    for k in range(n_sets):
        g = sums[k]
        n = round(g[f, f])
        if n == 0:
            out.append(_finish(0, np.zeros(f), 0.0, None, None, None, 0.0, 0.0))
            continue
        out.append(
            _finish(n, shift[:f], 0.0, g[:f, :f], g[:f, f], g[:f, f + 1], g[f, f + 1],
                    g[f + 1, f + 1])
        )  # fmt: skip
    return out


_PART_FIELDS = ("n", "mean", "scale", "gram", "zty", "ybar", "yy")  # _finish's order


def _part_shapes(n_rows: int, f: int) -> dict[str, tuple[tuple[int, ...], type]]:
    """Shape and dtype of each :data:`_PART_FIELDS` array of one set."""
    return {
        "n": ((n_rows,), np.int64),
        "mean": ((n_rows, f), np.float64),
        "scale": ((n_rows, f), np.float64),
        "gram": ((n_rows, f, f), np.float64),
        "zty": ((n_rows, f), np.float64),
        "ybar": ((n_rows,), np.float64),
        "yy": ((n_rows,), np.float64),
    }


class _Collect:
    """Every set's statistics, written row by row into preallocated arrays (no stacked copy):
    in memory, or (``folder``) ``.npy`` files that worker processes open and fill
    (:meth:`files`)."""

    def __init__(self, n_sets: int, n_rows: int, f: int, folder: Path | None = None,
                 mode: str = "w+"):  # fmt: skip
        self.shape, self.folder = (n_sets, n_rows, f), folder
        shapes = _part_shapes(n_rows, f)
        if folder is None:
            self.sets = [{k: np.zeros(*v) for k, v in shapes.items()} for _ in range(n_sets)]
        else:
            self.sets = [
                {
                    k: np.lib.format.open_memmap(
                        Path(folder) / f"{i}-{k}.npy", mode, *v[::-1] if mode == "w+" else ()
                    )
                    for k, v in shapes.items()
                }
                for i in range(n_sets)
            ]
        if mode == "w+":
            for d in self.sets:
                d["scale"][...] = 1.0

    def files(self, mode: str) -> _Collect:
        """The same ``.npy`` files opened again (e.g. ``"r+"`` in a worker, ``"r"`` after)."""
        return _Collect(*self.shape, folder=self.folder, mode=mode)

    def __getstate__(self):  # a worker gets the file names, never the arrays
        if self.folder is None:
            raise TypeError("an in-memory _Collect is not sent to other processes")
        return {"shape": self.shape, "folder": self.folder}

    def __setstate__(self, state):
        self.shape, self.folder, self.sets = state["shape"], state["folder"], None

    def flush(self) -> None:
        for d in self.sets:
            for a in d.values():
                if isinstance(a, np.memmap):
                    a.flush()

    def put(self, r: int, parts: list[tuple]) -> None:
        for d, part in zip(self.sets, parts, strict=True):
            for name, v in zip(_PART_FIELDS, part, strict=True):
                d[name][r] = v

    def result(self, target: np.ndarray, valid: np.ndarray, memberships) -> list[RowStatistics]:
        """The sets' statistics, with each set's target range per row (NaN without patches)."""
        with np.errstate(invalid="ignore"):
            lo = np.where(valid, target, np.inf).min(axis=2)  # (N, R)
            hi = np.where(valid, target, -np.inf).max(axis=2)
        out = []
        for k, d in enumerate(self.sets):
            ymin = lo[memberships[k]].min(axis=0, initial=np.inf)
            ymax = hi[memberships[k]].max(axis=0, initial=-np.inf)
            empty = ~np.isfinite(ymin)
            ymin[empty], ymax[empty] = np.nan, np.nan
            out.append(RowStatistics(**d, ymin=ymin, ymax=ymax))
        return out


def _fill_rows(p: _Pass, src, rows: tuple[int, int], out: _Collect, window_bytes: int) -> None:
    """A worker process's part of a pass: grid rows ``[r0, r1)`` into ``out``'s files.

    The rows are taken in order through a :class:`~replication.features.context.RowWindow` of
    about ``window_bytes``; the arithmetic of every row is that of the in-process path.
    """
    from threadpoolctl import threadpool_limits

    from replication.features import context

    with threadpool_limits(limits=1):
        window = src.window(p.scales, window_bytes)
        band_ref = context.Band.whole(p.reference[None])
        sets = out.files("r+")
        n_sets = len(sets.sets)
        bufs = _row_buffers(p, src.shape[3], n_sets)
        try:
            for r in range(*rows):
                window.advance(r)
                acc, shift = _row_sums(p, window, band_ref, r, bufs)
                sets.put(r, _set_parts(p, acc, shift, n_sets, bufs.sums))
        finally:
            window.close()
        sets.flush()


def _in_processes(
    p: _Pass, src, n_sets: int, n_proc: int, progress, window_bytes: int, where: str
) -> _Collect:
    """Every row's statistics, the rows split into ``n_proc`` contiguous spans, one worker
    process each (joblib's loky) with a row window of ``window_bytes / n_proc`` (but at least 3
    rows per scale), writing into ``.npy`` files in the folder ``where``."""
    import shutil
    import tempfile

    from joblib import Parallel, delayed
    from joblib.externals.loky.backend import resource_tracker

    n_r = src.shape[2]
    spans = [(int(a[0]), int(a[-1]) + 1) for a in np.array_split(np.arange(n_r), n_proc) if a.size]
    folder = Path(tempfile.mkdtemp(prefix="replication-gram-", dir=where))
    # removed by loky's resource tracker if this process dies before the finally below: after
    # a SIGKILL, only once the orphaned workers have exited too (joblib's idle timeout, ~5 min)
    resource_tracker.register(str(folder), "folder")
    try:
        out = _Collect(n_sets, n_r, p.n_features, folder)
        budget = window_bytes // len(spans)
        jobs = Parallel(n_jobs=len(spans), backend="loky", return_as="generator")
        done = jobs(delayed(_fill_rows)(p, src, span, out, budget) for span in spans)

        def rows():  # a span's rows count once its worker is done
            for (r0, r1), _ in zip(spans, done, strict=True):
                yield from range(r0, r1)

        for _ in progress(rows()) if progress else rows():
            pass
        return out.files("r")  # the files stay mapped after their folder is gone
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        resource_tracker.unregister(str(folder), "folder")


def _statistics_folder(n_sets: int, n_rows: int, f: int) -> str | None:
    """Where worker processes can write a pass's statistics: shared memory (``/dev/shm``) if it
    has room for them (and 10 % more), else the temporary folder if it has room for them twice
    over (the Gram files saved from them may go to the same disk, and sparse files claim their
    space only as they are written); None if neither has."""
    import shutil
    import tempfile

    size = n_sets * sum(
        int(np.prod(shape)) * np.dtype(dt).itemsize
        for shape, dt in _part_shapes(n_rows, f).values()
    )
    for d, need in (("/dev/shm", 1.1 * size), (tempfile.gettempdir(), 2.2 * size)):
        try:
            if Path(d).is_dir() and shutil.disk_usage(d).free >= need:
                return d
        except OSError:
            continue
    return None


def _map_rows(fn, rows, n_threads: int):
    """``fn`` over ``rows``, in order, on ``n_threads`` threads with one-thread BLAS each."""
    if n_threads <= 1:
        yield from map(fn, rows)
        return
    with ThreadPoolExecutor(n_threads) as pool:
        yield from pool.map(fn, rows)


def split_statistics(
    energies,
    target: np.ndarray,
    valid: np.ndarray,
    memberships: np.ndarray,
    base_index: np.ndarray | None = None,
    scales: Sequence[int] = (1, 3, 9),
    progress=None,
    reference: np.ndarray | None = None,
    images_per_chunk: int = _IMAGES_PER_CHUNK,
    dtype: type = np.float32,
    band_bytes: int = _BAND_BYTES,
    processes: int | None = None,
    window_bytes: int = _WINDOW_BYTES,
) -> list[RowStatistics]:
    """Every row's normal equations for several training sets at once, in one pass.

    The training sets (e.g. the five split seeds of a sweep, and Train400 whole) are drawn from
    the same images. Each image's design products are computed once and added to every set
    that trains on it, so the cost is one pass over the union of the images, not one per set.

    Parameters
    ----------
    energies : np.ndarray of float32, shape (N, S, R, C, B), or an energy source
        Base energies of the union of the training images; or an object that reads them in
        row bands (:class:`ArrayEnergies`' methods; e.g.
        :class:`replication.features.cache.CachedEnergies`).
    target : np.ndarray of float64, shape (N, R, C)
        Regression target of every patch (any finite value where invalid).
    valid : np.ndarray of bool, shape (N, R, C)
    memberships : np.ndarray of bool, shape (K, N)
        ``memberships[k, i]``: training set k uses image i.
    base_index : np.ndarray of int, optional
        Base-energy columns to use (default all).
    scales : sequence of int
        Scale factors of the S axis.
    progress : callable, optional
        Wraps the row iterator.
    reference : np.ndarray of float32, shape (S, R, C, B), optional
        Energies of the image whose per-row design mean is the shift of every product (default
        the first image). Pass the data set's first image, so that a set gets bit-identical
        float32 products whichever other sets share the pass.
    images_per_chunk : int
        Images whose designs are assembled at once.
    dtype : numpy dtype
        Precision of the per-image products (float32: twice as fast; they are summed in
        float64 either way). float64 serves to check identities without rounding noise.
    band_bytes : int
        Energies read at once from a source that reads row bands (bytes), in this process.
    processes : int, optional
        Worker processes for a source read from the cache (one per BLAS thread by default, for
        at least 32 images); each takes a contiguous span of rows and reads them through a
        row window (:class:`~replication.features.context.RowWindow`), and writes its rows'
        statistics into files in ``/dev/shm`` (or the temporary folder: the first with room;
        with neither, the rows run in threads here). Every row's arithmetic is the same
        whatever the number of processes, on one BLAS thread each.
    window_bytes : int
        The row windows of all worker processes together (bytes); each keeps at least 3 rows
        per scale whatever its share.

    Returns
    -------
    list of RowStatistics
        One per training set, in ``memberships`` order.

    Notes
    -----
    The design rows of an image are written into a reused buffer with two extra columns, a one
    and the target, minus the image's mean; one GEMM per image gives ``X'X``, ``X'1``, ``n``,
    ``X'y``, ``1'y`` and ``y'y`` at once (invalid patches are zeroed rows), and the offsets to
    a common shift go back in exactly in float64 (:func:`_add_products`). The unit of the
    float32 arithmetic is the image, with a shift that does not depend on the sets, so the
    rounding of a set's statistics does not depend on how the images were grouped: only the
    order of the float64 sums does (differences of order 1e-16 relative).
    """
    from replication.features import context
    from replication.features.layout import n_blocks

    src = energies if hasattr(energies, "band") else ArrayEnergies(energies)
    memberships = np.asarray(memberships, dtype=bool)
    n_img, n_r = src.shape[0], src.shape[2]
    if memberships.ndim != 2 or memberships.shape[1] != n_img:
        raise ValueError(f"memberships must be (K, {n_img}), got {memberships.shape}")
    if n_img == 0:
        raise ValueError("no training images")
    ref = src.image(0) if reference is None else np.asarray(reference)
    order = group_order(memberships)
    if not np.array_equal(order, np.arange(n_img)):
        # groups must be contiguous so that chunks are views: reorder (callers that load many
        # images pass them in group_order already)
        src, target, valid = src.take(order), target[order], valid[order]
        memberships = memberships[:, order]
    groups = membership_groups(memberships)
    step = max(1, int(images_per_chunk))
    col_means = src.column_means(base_index)
    p = _Pass(
        target, valid, groups, _chunks(groups, step), col_means, ref,
        context.column_means(ref[None], base_index), base_index, tuple(scales),
        col_means.shape[-1] * n_blocks(scales), step, dtype,
    )  # fmt: skip
    # The design assembly is single-threaded NumPy; the GEMM is BLAS. Rather than one row at a
    # time with a multi-threaded GEMM (cores idle during assembly), run as many rows at once as
    # BLAS had threads, each with one-thread GEMMs: in worker processes when the energies come
    # from the cache (threads of one process sharing the rows ran barely faster than one
    # thread, each NumPy operation slower with the other thread busy), else in threads (NumPy
    # and BLAS release the GIL).
    from threadpoolctl import threadpool_info, threadpool_limits

    n_threads = max([q.get("num_threads", 1) for q in threadpool_info()] or [1])
    n_proc = (n_threads if n_img >= _PROCESS_MIN_IMAGES else 1) if processes is None else processes
    n_proc = min(int(n_proc), n_r)
    if hasattr(src, "window") and n_proc > 1:
        where = _statistics_folder(memberships.shape[0], n_r, p.n_features)
        if where is not None:
            out = _in_processes(p, src, memberships.shape[0], n_proc, progress, window_bytes, where)
            return out.result(target, valid, memberships)

    out = _Collect(memberships.shape[0], n_r, p.n_features)
    band_ref = context.Band.whole(ref[None])
    local = threading.local()

    def one(band, r: int) -> int:
        if not hasattr(local, "bufs"):  # reused buffers, one set per thread
            local.bufs = _row_buffers(p, src.shape[3], memberships.shape[0])
        acc, shift = _row_sums(p, band, band_ref, r, local.bufs)
        out.put(r, _set_parts(p, acc, shift, memberships.shape[0], local.bufs.sums))
        return r

    def rows():
        for r0, r1 in src.bands(p.scales, band_bytes):  # a band's energies, then its rows
            yield from _map_rows(partial(one, src.band(r0, r1, p.scales)), range(r0, r1), n_threads)

    with threadpool_limits(limits=1) if n_threads > 1 else contextlib.nullcontext():
        for _ in progress(rows()) if progress else rows():
            pass
    return out.result(target, valid, memberships)


def energy_row_statistics(
    energies: np.ndarray,
    target: np.ndarray,
    valid: np.ndarray,
    base_index: np.ndarray | None = None,
    scales: Sequence[int] = (1, 3, 9),
    progress=None,
    reference: np.ndarray | None = None,
    dtype: type = np.float32,
) -> RowStatistics:
    """Every row's normal equations over all of ``energies``' images (one training set).

    :func:`split_statistics` with a single set that uses every image; same parameters.
    """
    everyone = np.ones((1, energies.shape[0]), bool)
    return split_statistics(
        energies, target, valid, everyone, base_index, scales, progress, reference, dtype=dtype
    )[0]
