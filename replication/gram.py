"""The shared normal equations: one union Gram per training set, cached, built in one pass.

Every variant of a run solves a sub-block of the union Gram of its training set (all banks'
features), so a sweep over variants costs one Gram per training set. The training sets of a
sweep (five split seeds, and Train400 whole for the Test134 protocol) are drawn from the same
images, so :func:`prepare` builds all of them in one pass over the images
(:func:`replication.normal_equations.split_statistics`); the Hydra jobs then only solve, predict and score.
A run whose Gram is not cached builds its own (:func:`training_statistics`).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import stat
import sys
import time
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from replication.cache_keys import bucket_key, gram_key
from replication.normal_equations import (
    RowStatistics,
    group_order,
    split_statistics,
    target_transform,
)

log = logging.getLogger(__name__)

__all__ = ["build_statistics", "gram_path", "load_targets", "prepare", "training_statistics"]


def gram_path(cache_dir: Path, key: str) -> Path:
    """Where the union Gram with ``key`` is cached."""
    return Path(cache_dir) / "gram" / f"{key}.npz"


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive lock file, so parallel jobs build each shared cache entry once."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


#: The statistics this process read last and the identity of the file they came from (path,
#: device, inode, size, modification and change times, from the handle they were read through):
#: the jobs of a sweep that one process runs one after another (a split seed's variants, next
#: to each other in the sweep) solve sub-blocks of the same Gram.
_last_read: list = [None]


def _read(path: Path) -> tuple[RowStatistics | None, bool]:
    """The statistics cached at ``path`` (None if there are none, or they do not load), their
    arrays read-only, and whether they are the last call's (the file is still the one read then:
    not read again). Whatever else it returns, the statistics read before are let go."""
    try:
        # non-blocking: opening a named pipe for reading would wait for a writer
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError:
        _last_read[0] = None
        return None, False
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):  # a folder, a pipe, a device: not a cached Gram
        os.close(fd)
        _last_read[0] = None
        return None, False
    with os.fdopen(fd, "rb") as f:
        ident = (str(path.absolute()), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns,
                 st.st_ctime_ns)  # fmt: skip
        last = _last_read[0]
        if last is not None and last[0] == ident:
            return last[1], True
        _last_read[0] = None  # never two Grams held at once
        try:
            stats = RowStatistics.load(f)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            log.warning("unreadable Gram cache %s: rebuilding it", path)
            return None, False
    stats.freeze()  # shared by the jobs that read it
    _last_read[0] = (ident, stats)
    return stats, False


def load_targets(dataset, stems: Iterable[str], target: str) -> tuple[np.ndarray, np.ndarray]:
    """Regression targets and validity of ``stems``.

    Returns
    -------
    y : np.ndarray of float64, shape (N, R, C)
        ``target_transform(depth)`` on valid patches, 0 elsewhere.
    valid : np.ndarray of bool, shape (N, R, C)
    """
    pairs = [dataset.load_depth(s) for s in stems]
    depth = np.stack([p[0] for p in pairs])
    valid = np.stack([p[1] for p in pairs])
    y = np.zeros(depth.shape)
    y[valid] = target_transform(depth[valid].astype(np.float64), target)
    return y, valid


def _bar(progress: bool, desc: str):
    if not progress or not sys.stderr.isatty():
        return None
    from tqdm.auto import tqdm

    return lambda it: tqdm(it, desc=desc, unit="row")


def build_statistics(
    dataset,
    sets: list[tuple[str, ...]],
    settings,
    target: str,
    cache_dir: Path | str,
    workers: int | None = None,
    progress: bool = True,
    base_index: np.ndarray | None = None,
) -> list[RowStatistics]:
    """Normal equations of several training sets of ``dataset`` in one pass.

    Parameters
    ----------
    dataset : Make3DDataset
    sets : list of tuple of str
        The training stems of each set.
    settings : FeatureSettings
    target : {"log", "linear"}
    cache_dir : Path or str
        The cache folder (its ``features/`` holds the energies).
    workers : int, optional
        Processes for energies not yet cached.
    progress : bool
    base_index : np.ndarray of int, optional
        Base energies to use (default: the union of all banks).

    Returns
    -------
    list of RowStatistics
        In ``sets`` order. Every set's products are shifted by the data set's first image, so a
        set's statistics do not depend on the other sets of the pass (see
        :func:`replication.normal_equations.split_statistics`).
    """
    from replication.features.cache import open_energies

    stems = sorted(set().union(*sets))
    member = np.array([[s in set(t) for s in stems] for t in sets], bool)
    order = group_order(member)  # in group order: chunks are then contiguous
    stems = [stems[i] for i in order]
    member = member[:, order]
    y, valid = load_targets(dataset, stems, target)
    features = Path(cache_dir) / "features"
    if base_index is not None and len(base_index) == 0:  # a bias-only model: no energies
        shape = (len(stems), len(settings.scales), *dataset.grid_shape, 0)
        energies, ref, base_index = (
            np.zeros(shape, np.float32),
            np.zeros(shape[1:], np.float32),
            None,
        )
    else:
        # read from the cache in row bands: never every image's energies in memory at once
        energies = open_energies(dataset, stems, settings, features, workers, progress)
        first = dataset.stems()[0]
        ref = (
            energies.image(stems.index(first))
            if first in stems
            else open_energies(dataset, [first], settings, features, 1, False).image(0)
        )
    return split_statistics(
        energies,
        y,
        valid,
        member,
        base_index,
        settings.scales,
        _bar(progress, "normal equations"),
        reference=ref,
    )


#: Suffix of the cache key of a bias-only model's statistics (no energies: targets only).
BIAS_ONLY = "-bias"


def statistics_path(
    cfg: Mapping[str, Any], cache_dir: Path, fingerprint: str, train, bias_only: bool = False
) -> Path:
    """Where a training set's statistics are cached: its union Gram, or (``bias_only``) the
    statistics of its targets alone."""
    return gram_path(
        cache_dir, gram_key(cfg, fingerprint, train) + (BIAS_ONLY if bias_only else "")
    )


def _base_index(bias_only: bool) -> np.ndarray | None:
    """``build_statistics``' base energies: none for a bias-only model, else the union."""
    return np.zeros(0, np.intp) if bias_only else None


def training_statistics(
    cfg: Mapping[str, Any],
    dataset,
    train: tuple[str, ...],
    settings,
    timer=None,
    bias_only: bool = False,
) -> RowStatistics:
    """The union Gram of one run's training set: from the cache, or built and cached.

    With ``bias_only``, the statistics of the targets alone (a bias-only model's), cached
    under their own key.

    Parameters
    ----------
    cfg : mapping
        The run's resolved configuration (its key, cache folder, workers, progress).
    dataset : Make3DDataset
    train : tuple of str
        Training stems.
    settings : FeatureSettings
    timer : StageTimer, optional
        Times ``gram_cache_read`` (looking for the cached statistics and reading them),
        ``gram_reused`` instead when they are the ones this process read last, and ``gram``
        (building them).
    """
    cache_dir = Path(cfg.get("cache_dir", ".cache"))
    path = statistics_path(cfg, cache_dir, dataset.fingerprint, train, bias_only)
    timed = timer or (lambda name: contextlib.nullcontext())
    with _locked(path.with_suffix(".lock")):
        w0, c0 = time.perf_counter(), time.process_time()
        stats, reused = _read(path)
        if timer is not None:
            name = "gram_reused" if reused else "gram_cache_read"
            timer.add(name, time.perf_counter() - w0, time.process_time() - c0)
        if stats is not None:
            return stats
        with timed("gram"):
            (stats,) = build_statistics(
                dataset,
                [tuple(train)],
                settings,
                cfg["model"].get("target", "log"),
                cache_dir,
                cfg.get("workers"),
                bool(cfg.get("progress", True)),
                base_index=_base_index(bias_only),
            )
        stats.save(path)
        return stats


def _save_all(items: list[tuple[Path, RowStatistics]]) -> None:
    """Save each statistics to its path, two at a time: a pass's dozen Grams of 200 MB each took
    about 1.5 times as long one after another (each write waits for its fsync)."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(min(2, max(len(items), 1))) as pool:
        list(pool.map(lambda item: item[1].save(item[0]), items))


@dataclass
class PrepareSummary:
    """What :func:`prepare` did: Grams built and found, jobs without a shared Gram."""

    built: int
    cached: int
    not_shared: int
    images: int  # distinct training images of the passes (an image of several passes counts once)
    passes: list[int] = field(default_factory=list)  # images of each pass that reads energies


def prepare(cfgs: list[dict], progress: bool = True) -> PrepareSummary:
    """Build the union Grams of many runs' training sets, one pass per set of energies.

    Runs that share everything but their split (the same data, features and target) form one
    bucket; each bucket's missing Grams come from one :func:`split_statistics` pass over the
    union of its training images. Also computes the features of every image any run tests on,
    so the runs find everything cached.

    Parameters
    ----------
    cfgs : list of dict
        Resolved, validated configurations of the runs (e.g. every job of a sweep).
    progress : bool
        Progress bars on a terminal.

    Returns
    -------
    PrepareSummary
    """
    from replication.data.splits import protocol_split
    from replication.features.cache import ensure_cached
    from replication.features.cues import FeatureSettings, get_cue
    from replication.features.layout import Layout
    from replication.inputs import prepare_dataset

    datasets: dict[str, Any] = {}
    buckets: dict[str, dict] = {}
    not_shared = cached = 0  # runs that build their own Gram; Grams found in the cache
    test_stems: dict[str, tuple[Any, Any, Path, set[str]]] = {}
    for cfg in cfgs:
        ds_key = repr(sorted(cfg["dataset"].items()))
        if ds_key not in datasets:
            datasets[ds_key] = prepare_dataset(cfg["dataset"], progress, cfg.get("cache_dir"))
        dataset = datasets[ds_key]
        settings = FeatureSettings.from_mapping(cfg.get("features") or {})
        split = protocol_split(dataset, cfg["split"])
        cache_dir = Path(cfg.get("cache_dir", ".cache"))
        # a bias-only model needs no features, only its targets' statistics
        bias_only = not Layout.of(get_cue(cfg["cue"]["name"]).banks, settings).n_features
        if not bias_only:
            tkey = f"{cache_dir}|{settings.key()}|{dataset.root}"
            test_stems.setdefault(tkey, (dataset, settings, cache_dir, set()))[3].update(split.test)
        if not cfg["model"].get("share_gram", True):
            not_shared += 1
            continue
        path = statistics_path(cfg, cache_dir, dataset.fingerprint, split.train, bias_only)
        b = buckets.setdefault(
            f"{cache_dir}|{bucket_key(cfg, dataset.fingerprint)}|{bias_only}",
            {"cfg": cfg, "dataset": dataset, "settings": settings, "sets": {},
             "base_index": _base_index(bias_only)},
        )  # fmt: skip
        b["sets"].setdefault(path, tuple(split.train))
    built, passes = 0, []
    images: dict[str, set[str]] = {}  # distinct images read, per data set
    for b in buckets.values():
        todo = {p: t for p, t in b["sets"].items() if not p.is_file()}
        cached += len(b["sets"]) - len(todo)
        if not todo:
            continue
        cfg = b["cfg"]
        stats = build_statistics(
            b["dataset"],
            list(todo.values()),
            b["settings"],
            cfg["model"].get("target", "log"),
            cfg.get("cache_dir", ".cache"),
            cfg.get("workers"),
            progress,
            base_index=b["base_index"],
        )
        _save_all(list(zip(todo, stats, strict=True)))
        del stats  # before the next pass: never two passes' statistics in memory
        built += len(todo)
        images.setdefault(str(b["dataset"].root), set()).update(*todo.values())
        if b["base_index"] is None:
            passes.append(len(set().union(*todo.values())))
    for dataset, settings, cache_dir, stems in test_stems.values():
        ensure_cached(dataset, sorted(stems), settings, cache_dir / "features", None, progress)
    n_images = sum(len(v) for v in images.values())
    return PrepareSummary(built, cached, not_shared, n_images, passes)
