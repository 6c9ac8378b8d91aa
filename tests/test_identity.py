"""One definition of an input's identity (replication.data.identity) and where it is used:
the feature cache key, the data fingerprint (hence the Gram key) and the scan cache."""

from __future__ import annotations

import hashlib
import os
import time

import pytest

from replication.data import identity
from replication.data.make3d import open_dataset
from replication.features.cache import entry_key
from replication.features.cues import FeatureSettings
from tests.make3d_fixtures import STEMS, backdate, write_dataset


@pytest.fixture(autouse=True)
def _fresh_memo():
    identity.forget()
    yield
    identity.forget()


def _count_reads(monkeypatch) -> list:
    """Record every full read of a file by the identity module."""
    calls: list = []
    real = identity.sha256_file

    def counting(path):
        calls.append(path)
        return real(path)

    monkeypatch.setattr(identity, "sha256_file", counting)
    return calls


def test_identity_is_the_sha256_of_every_byte(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(os.urandom(3 << 20))
    expected = hashlib.sha256(path.read_bytes()).hexdigest()
    assert identity.file_sha256(path) == identity.sha256_file(path) == expected
    assert identity.sha256_bytes(path.read_bytes()) == expected


def test_memo_hits_for_a_settled_file_and_misses_after_a_change(tmp_path, monkeypatch):
    path = tmp_path / "f.bin"
    path.write_bytes(b"x" * 1000)
    backdate(tmp_path)
    reads = _count_reads(monkeypatch)
    first = identity.file_sha256(path)
    assert identity.file_sha256(path) == first and len(reads) == 1  # memoised
    with open(path, "r+b") as f:  # one byte, same size, in place (same inode)
        f.seek(500)
        f.write(b"y")
    assert identity.file_sha256(path) != first and len(reads) == 2


def test_a_racy_file_is_never_memoised(tmp_path, monkeypatch):
    """Written just now: a rewrite within the timestamp granularity would keep size and mtime."""
    path = tmp_path / "f.bin"
    path.write_bytes(b"x" * 1000)
    reads = _count_reads(monkeypatch)
    identity.file_sha256(path)
    identity.file_sha256(path)
    assert len(reads) == 2


def test_a_replaced_file_with_the_same_size_and_mtime_is_seen_by_its_inode(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"a" * 1000)
    backdate(tmp_path)
    first = identity.file_sha256(path)
    st = path.stat()
    other = tmp_path / "g.bin"
    other.write_bytes(b"b" * 1000)
    os.utime(other, ns=(st.st_atime_ns, st.st_mtime_ns))
    os.replace(other, path)  # same size, same mtime, another inode
    assert path.stat().st_mtime_ns == st.st_mtime_ns and path.stat().st_size == st.st_size
    assert identity.file_sha256(path) == hashlib.sha256(b"b" * 1000).hexdigest() != first


def test_a_file_rewritten_in_place_with_its_old_mtime_is_read_again(tmp_path):
    """Same inode, same size, the modification time put back (``cp -p`` onto the file, ``tar``
    extracting over it): only the change time tells; the memo and the store must see it."""
    path = tmp_path / "f.bin"
    path.write_bytes(b"a" * 1000)
    backdate(tmp_path)
    store_file = tmp_path / "cache" / "store.json"
    store = identity.StampedStore(store_file, "7")

    def compute():
        return {"sha256": identity.sha256_bytes(path.read_bytes())}

    first = store.get(path, compute)["sha256"]
    store.save()
    assert identity.file_sha256(path) == first
    st = path.stat()
    time.sleep(0.01)  # past the kernel clock's tick, so the change time moves
    with open(path, "r+b") as f:  # in place: the inode stays
        f.write(b"b" * 1000)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    now = path.stat()
    assert (now.st_ino, now.st_size, now.st_mtime_ns) == (st.st_ino, st.st_size, st.st_mtime_ns)
    new = hashlib.sha256(b"b" * 1000).hexdigest()
    assert identity.file_sha256(path) == new != first
    assert identity.StampedStore(store_file, "7").get(path, compute)["sha256"] == new


def test_stamped_store_persists_and_feeds_the_memo(tmp_path, monkeypatch):
    path = tmp_path / "f.bin"
    path.write_bytes(b"z" * 100)
    backdate(tmp_path)
    store_file = tmp_path / "cache" / "store.json"
    calls = []

    def compute():
        calls.append(1)
        return {"sha256": identity.sha256_bytes(path.read_bytes()), "n": 1}

    store = identity.StampedStore(store_file, "7")
    assert store.get(path, compute)["n"] == 1
    store.save()
    identity.forget()
    again = identity.StampedStore(store_file, "7")  # another process, say
    assert again.get(path, compute)["n"] == 1 and len(calls) == 1
    reads = _count_reads(monkeypatch)
    assert identity.file_sha256(path) == hashlib.sha256(b"z" * 100).hexdigest()
    assert reads == []  # known from the store's entry
    assert identity.StampedStore(store_file, "8").get(path, compute) and len(calls) == 2


# --- where the identity is used -------------------------------------------------------------


def test_one_identity_for_fingerprint_scan_cache_and_feature_key(tmp_path, monkeypatch):
    """After opening the data set with a warm scan cache, neither the fingerprint nor the
    feature keys read an image; a changed image changes both."""
    write_dataset(tmp_path / "data")
    backdate(tmp_path / "data")
    cache = tmp_path / "scan"
    settings = FeatureSettings()
    cold = open_dataset(tmp_path / "data", cache_dir=cache)
    keys = {p.stem: entry_key(p.image, cold.grid_shape, settings) for p in cold.pairs}
    identity.forget()  # a new process
    import replication.data.make3d as make3d

    monkeypatch.setattr(make3d, "_check_image", lambda p: pytest.fail(f"re-checked {p}"))
    monkeypatch.setattr(make3d, "_check_depth", lambda p: pytest.fail(f"re-checked {p}"))
    reads = _count_reads(monkeypatch)
    warm = open_dataset(tmp_path / "data", cache_dir=cache)
    assert warm.fingerprint == cold.fingerprint
    assert {p.stem: entry_key(p.image, warm.grid_shape, settings) for p in warm.pairs} == keys
    assert reads == []
    monkeypatch.undo()
    image = warm.pair(STEMS[1]).image
    raw = bytearray(image.read_bytes())
    raw[len(raw) // 2] ^= 0x01  # same size; the new mtime is "now"
    image.write_bytes(bytes(raw))
    after = open_dataset(tmp_path / "data", cache_dir=cache, on_bad="skip")
    assert after.fingerprint != cold.fingerprint
    if STEMS[1] in after.stems():  # a flipped bit may still decode cleanly
        assert entry_key(image, after.grid_shape, settings) != keys[STEMS[1]]
