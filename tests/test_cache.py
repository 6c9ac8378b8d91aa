"""The atomic on-disk energy cache."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

import replication.features.cache as cache
from replication.features.cues import UNION, FeatureSettings
from replication.features.energies import base_energies


@dataclass
class FakePair:
    stem: str
    image: Path


@dataclass
class FakeDataset:
    """Stand-in for Make3DDataset: grid_shape, pairs, load_image(stem)."""

    root: Path
    pairs: list
    grid_shape: tuple = (6, 7)
    skipped: list = field(default_factory=list)

    @property
    def stems(self):
        return [p.stem for p in self.pairs]

    def load_image(self, stem):
        p = next(p for p in self.pairs if p.stem == stem)
        return cv2.imread(str(p.image), cv2.IMREAD_COLOR)[..., ::-1].copy()


def make_dataset(root: Path, n=3, size=(40, 50)) -> FakeDataset:
    rng = np.random.default_rng(0)
    pairs = []
    for i in range(n):
        img = cv2.GaussianBlur(rng.integers(0, 256, (*size, 3), dtype=np.uint8), (0, 0), 1)
        path = root / f"img-s{i}.jpg"
        cv2.imwrite(str(path), img)
        pairs.append(FakePair(f"s{i}", path))
    return FakeDataset(root, pairs)


@pytest.fixture
def ds(tmp_path):
    return make_dataset(tmp_path)


def test_load_energies_computes_and_caches(ds, tmp_path, monkeypatch):
    s = FeatureSettings()
    out = cache.load_energies(ds, ds.stems, s, tmp_path / "c", workers=1, progress=False)
    assert out.shape == (3, 3, 6, 7, 36) and out.dtype == np.float32
    for i, stem in enumerate(ds.stems):
        np.testing.assert_array_equal(
            out[i], base_energies(ds.load_image(stem), ds.grid_shape, UNION, s)
        )
    files = sorted((tmp_path / "c").iterdir())
    assert len(files) == 3 and all(f.suffix == ".npy" for f in files)

    def boom(*a, **k):
        raise AssertionError("recomputed a cached entry")

    monkeypatch.setattr(cache, "_compute", boom)
    again = cache.load_energies(ds, ds.stems[::-1], s, tmp_path / "c", workers=1, progress=False)
    np.testing.assert_array_equal(again, out[::-1])


def test_key_depends_on_settings_grid_and_bytes(ds, tmp_path):
    p = ds.pairs[0].image
    k = cache.entry_key(p, (6, 7), FeatureSettings())
    assert k != cache.entry_key(p, (6, 8), FeatureSettings())
    assert k != cache.entry_key(p, (6, 7), FeatureSettings(padding="reflect"))
    assert k != cache.entry_key(ds.pairs[1].image, (6, 7), FeatureSettings())
    assert k == cache.entry_key(p, (6, 7), FeatureSettings.from_mapping({}))


def test_corrupt_and_short_files_recomputed(ds, tmp_path):
    s = FeatureSettings()
    c = tmp_path / "c"
    good = cache.load_energies(ds, ds.stems, s, c, workers=1, progress=False)
    paths, _, _ = cache.ensure_cached(ds, ds.stems, s, c, workers=1, progress=False)
    paths[0].write_bytes(paths[0].read_bytes()[:100])  # truncated
    paths[1].write_bytes(b"garbage")
    np.save(paths[2], np.zeros((2, 2), np.float32))  # wrong shape
    _, computed, cached = cache.ensure_cached(ds, ds.stems, s, c, workers=1, progress=False)
    assert (computed, cached) == (3, 0)
    np.testing.assert_array_equal(
        cache.load_energies(ds, ds.stems, s, c, workers=1, progress=False), good
    )


def test_atomic_write_leaves_no_partial_file(tmp_path, monkeypatch):
    target = tmp_path / "x.npy"

    def fail(f, arr, allow_pickle=False):
        f.write(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(cache.np, "save", fail)
    with pytest.raises(KeyboardInterrupt):
        cache._write_atomic(target, np.zeros(3, np.float32))
    assert list(tmp_path.iterdir()) == []


def test_parallel_workers(ds, tmp_path):
    s = FeatureSettings()
    par = cache.load_energies(ds, ds.stems, s, tmp_path / "p", workers=2, progress=False)
    seq = cache.load_energies(ds, ds.stems, s, tmp_path / "q", workers=1, progress=False)
    np.testing.assert_array_equal(par, seq)
    assert not [f for f in (tmp_path / "p").iterdir() if f.suffix != ".npy"]


def test_unknown_stem(ds, tmp_path):
    from replication.errors import DataError

    with pytest.raises(DataError, match="nope"):
        cache.load_energies(ds, ["nope"], FeatureSettings(), tmp_path, workers=1, progress=False)


def test_extract_command(ds, tmp_path, monkeypatch, capsys):
    import replication.data.make3d as make3d
    from replication.cli import extract

    seen = {}

    def open_dataset(root, on_bad="raise"):
        seen["args"] = (root, on_bad)
        return ds

    monkeypatch.setattr(make3d, "open_dataset", open_dataset)
    assert extract(tmp_path, tmp_path / "c", workers=1, on_bad="skip") == 0
    assert seen["args"] == (tmp_path, "skip")
    assert "3 computed, 0 already cached" in capsys.readouterr().out
    assert extract(tmp_path, tmp_path / "c", workers=1) == 0
    assert "0 computed, 3 already cached" in capsys.readouterr().out


def _npy_header(arr: np.ndarray, version=None) -> bytes:
    import io

    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, version=version)
    return buf.getvalue()[: len(buf.getvalue()) - arr.nbytes]


def test_the_header_np_save_writes_is_recognised_without_parsing(monkeypatch, tmp_path):
    shape = (3, 5, 7, 36)
    p = tmp_path / "e.npy"
    np.save(p, np.zeros(shape, np.float32))

    def no_parse(*a, **k):
        raise AssertionError("parsed a header np.save wrote")

    monkeypatch.setattr(np.lib.format, "read_array_header_1_0", no_parse)
    with open(p, "rb") as f:
        assert cache._header_matches(f, shape)
        assert f.tell() == len(_npy_header(np.zeros(shape, np.float32)))
    out = np.empty((2, 7, 36), np.float32)
    assert cache._read_rows(p, shape, 1, 2, out)
    np.testing.assert_array_equal(out, 0.0)


@pytest.mark.parametrize(
    "arr, version, matches",
    [
        (np.zeros((3, 5, 7, 36), np.float32), None, True),
        (np.zeros((3, 5, 7, 36), np.float32), (2, 0), True),  # another version: parsed
        (np.zeros((3, 5, 7, 36), ">f4"), None, False),
        (np.zeros((3, 5, 7, 36), np.float64), None, False),
        (np.asfortranarray(np.zeros((3, 5, 7, 36), np.float32)), None, False),
        (np.zeros((3, 5, 7, 35), np.float32), None, False),
        (np.zeros((3, 5, 36, 7), np.float32), None, False),
    ],
)
def test_a_header_matches_exactly_when_it_describes_the_array(arr, version, matches):
    import io

    f = io.BytesIO(_npy_header(arr, version) + b"\0" * 8)
    assert cache._header_matches(f, (3, 5, 7, 36)) is matches
    if matches:  # left at the first data byte
        assert f.tell() == len(_npy_header(arr, version))


def _window_rows(window, n_rows: int, n_scales: int) -> np.ndarray:
    """Every row of every scale of every image, read through ``window`` in order."""
    rows = []
    for r in range(n_rows):
        window.advance(r)
        rows.append([window.row(si, r).copy() for si in range(n_scales)])
    return np.stack([np.stack(x, axis=1) for x in rows], axis=2)  # (N, S, R, C, B)


@pytest.mark.parametrize("keep", [None, 0, 2])  # all kept open, none, two of three
def test_a_row_window_reads_the_entries_and_repairs_one_damaged_meanwhile(ds, tmp_path, keep,
                                                                          monkeypatch):  # fmt: skip
    s = FeatureSettings()
    c = tmp_path / "c"
    good = cache.load_energies(ds, ds.stems, s, c, workers=1, progress=False)
    src = cache.open_energies(ds, ds.stems, s, c, workers=1, progress=False)
    opened = []
    real_init = cache._OpenEntries.__init__

    def init(self, *a):
        real_init(self, *a)
        if keep is not None:
            self.keep = keep
        opened.append(self)

    monkeypatch.setattr(cache._OpenEntries, "__init__", init)
    repairs = []
    real_repair = cache.CachedEnergies._repair
    monkeypatch.setattr(
        cache.CachedEnergies, "_repair", lambda self, i: repairs.append(i) or real_repair(self, i)
    )
    # entry 2 one float too long before the window opens it: not a whole entry
    src.paths[2].write_bytes(src.paths[2].read_bytes() + b"\0" * 4)
    window = src.window(s.scales, 1 << 30)
    window.advance(0)
    assert repairs == [2]
    assert len(opened[0].files) == (3 if keep is None else keep)
    # entry 1 damaged after the window opened it: its later rows are read short
    src.paths[1].write_bytes(src.paths[1].read_bytes()[:300])
    got = _window_rows(window, 6, len(s.scales))
    np.testing.assert_array_equal(got, good)
    assert repairs == [2, 1]  # each once: the rewritten entry is read, not repaired again
    assert cache._is_complete(src.paths[1], good.shape[1:])  # rewritten whole
    window.close()
    assert not opened[0].files
    with pytest.raises(RuntimeError, match="after close"):
        window.advance(0)  # rows long evicted: read again


def test_a_row_window_closes_its_files_when_a_row_fails(ds, tmp_path, monkeypatch):
    import replication.normal_equations as ne

    s = FeatureSettings()
    c = tmp_path / "c"
    cache.load_energies(ds, ds.stems, s, c, workers=1, progress=False)
    src = cache.open_energies(ds, ds.stems, s, c, workers=1, progress=False)
    opened = []
    real_init = cache._OpenEntries.__init__

    def init(self, *a):
        real_init(self, *a)
        opened.append(self)

    def row_sums(p, window, band_ref, r, bufs):
        if r == 1:
            raise RuntimeError("boom")
        return None, None

    monkeypatch.setattr(cache._OpenEntries, "__init__", init)
    monkeypatch.setattr(ne, "_row_sums", row_sums)
    monkeypatch.setattr(ne, "_row_buffers", lambda *a: SimpleNamespace(sums=None))
    monkeypatch.setattr(ne, "_set_parts", lambda *a: None)
    p = SimpleNamespace(scales=s.scales, reference=np.zeros((3, 6, 7, 36), np.float32))
    out = SimpleNamespace(files=lambda mode: SimpleNamespace(sets=[], put=lambda *a: None))
    with pytest.raises(RuntimeError, match="boom"):
        ne._fill_rows(p, src, (0, 3), out, 1 << 30)
    assert len(opened) == 1 and not opened[0].files
