"""One definition of an input file's identity: the sha256 of all of its bytes.

Everything that must know whether an input changed (the feature cache key, the data
fingerprint and hence the Gram key, the per-file scan cache) goes through this module, so they
cannot disagree about what "the same file" means.

Reading every byte of a 534-image data set on every run would cost seconds, so the hash is
memoised by the file's *stamp*: absolute path, byte size, modification time (ns) and inode
(of the file a symbolic link points to: ``stat`` follows links, so retargeting one is seen).

- In-process: :func:`file_sha256` remembers what it hashed, and every :class:`StampedStore` hit
  that carries a ``sha256`` is remembered too (so a run that opened its data set with a warm
  scan cache computes its feature keys without reading an image).
- Persistently: a :class:`StampedStore` is one JSON file of per-file results (the scan cache
  in ``<cache_dir>/scan/`` is one), reused only while a file's stamp is unchanged.

A stamp is trusted only when the file was last modified at least :data:`RACY_NS` before it
was read ("racy" files, as in git): a file rewritten within the file system's timestamp
granularity after being read (same size, same coarse mtime) would otherwise look unchanged. A
racy file is hashed again each time, never memoised.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from replication.atomic import write_json

log = logging.getLogger(__name__)

__all__ = [
    "RACY_NS",
    "STAMP_FORMAT",
    "Stamp",
    "StampedStore",
    "file_sha256",
    "forget",
    "sha256_bytes",
    "sha256_file",
    "stamp",
]

#: A file modified less than this long (ns) before it was read is not memoised: 2 s covers the
#: coarsest common timestamp granularity (FAT), and Linux's coarse-grained clock easily.
RACY_NS = 2_000_000_000
_CHUNK = 1 << 20


class Stamp(NamedTuple):
    """What identifies one version of a file without reading it.

    The change time is in it because the modification time is not enough: a file rewritten in
    place (same inode, same size) can be given its old modification time back (``cp -p``,
    ``tar`` extracting over it, ``touch -r``), but every write and every ``utime`` sets the
    change time to now.
    """

    path: str  # absolute (the entry's name; the numbers below are of the file it leads to)
    size: int  # bytes
    mtime_ns: int
    inode: int
    device: int
    ctime_ns: int


#: The format of the stamps a :class:`StampedStore` keeps (part of its version): 2 added the
#: device and the change time.
STAMP_FORMAT = "2"


def stamp(path: Path | str) -> Stamp:
    """The stamp of ``path`` (one ``stat``); OSError when it cannot be stat'ed."""
    absolute = os.path.abspath(path)
    st = os.stat(absolute)
    return Stamp(absolute, st.st_size, st.st_mtime_ns, st.st_ino, st.st_dev, st.st_ctime_ns)


def _settled(s: Stamp, read_at_ns: int) -> bool:
    """Whether ``s`` was last modified long enough before ``read_at_ns`` to be memoised.

    On the modification time only: a rewrite that puts the old modification time back changes
    the stamp's change time (unless it falls in the same tick of the kernel's clock as the
    read, a few milliseconds), and the change time of a file whose times were just set (a
    test's, an archive's) is now whatever its age.
    """
    return read_at_ns - s.mtime_ns >= RACY_NS


def sha256_bytes(raw: bytes | bytearray | memoryview) -> str:
    """The identity of a file whose bytes are ``raw``: sha256 hex (64 characters)."""
    return hashlib.sha256(raw).hexdigest()


def sha256_file(path: Path | str) -> str:
    """sha256 hex of every byte of ``path``, read afresh (no memo); OSError if unreadable."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


# --- in-process memo ----------------------------------------------------------------------

_memo: dict[Stamp, str] = {}
_memo_lock = threading.Lock()


def _remember(s: Stamp, sha256: str, read_at_ns: int) -> None:
    if _settled(s, read_at_ns):
        with _memo_lock:
            _memo[s] = sha256


def _recall(s: Stamp) -> str | None:
    with _memo_lock:
        return _memo.get(s)


def forget() -> None:
    """Empty the in-process memo (tests; a long-lived process that wants to re-read files)."""
    with _memo_lock:
        _memo.clear()


def file_sha256(path: Path | str) -> str:
    """The identity of ``path``: sha256 hex of its full bytes, memoised by its :class:`Stamp`.

    Parameters
    ----------
    path : Path or str
        Any readable file.

    Returns
    -------
    str
        64 hex characters; equal to ``sha256_file(path)``.

    Raises
    ------
    OSError
        The file cannot be stat'ed or read.
    """
    before = stamp(path)
    hit = _recall(before)
    if hit is not None:
        return hit
    read_at = time.time_ns()
    digest = sha256_file(before.path)
    if stamp(path) == before:  # not changed while it was read
        _remember(before, digest, read_at)
    return digest


# --- persistent store ---------------------------------------------------------------------


class StampedStore:
    """Per-file results, persisted as one JSON file, each valid while its file's stamp holds.

    Parameters
    ----------
    path : Path or None
        The JSON file (None: an in-memory store that saves nothing).
    version : str
        Bumped by the owner when what an entry holds changes; a file of another version is
        ignored (and overwritten on :meth:`save`).

    Notes
    -----
    Entries are keyed by the absolute path and hold ``{"stamp": [size, mtime_ns, inode,
    device, ctime_ns], "result": {...}}`` (the :class:`Stamp` without its path; the store's
    version on disk includes :data:`STAMP_FORMAT`). A result with a ``"sha256"`` item (the file's identity, computed with
    :func:`sha256_bytes` of the bytes the result was computed from) also feeds the in-process
    memo of :func:`file_sha256`. Thread-safe: ``compute`` runs outside the lock.
    """

    def __init__(self, path: Path | None, version: str) -> None:
        self.path = None if path is None else Path(path)
        self.version = f"{version}+stamp{STAMP_FORMAT}"  # stores of older stamps are ignored
        self._entries: dict[str, dict] = {}
        self._dirty = False
        self._lock = threading.Lock()
        if self.path is None:
            return
        try:
            doc = json.loads(self.path.read_text(encoding="utf-8"))
            if isinstance(doc, dict) and doc.get("version") == self.version:
                self._entries = dict(doc.get("files") or {})
        except (OSError, ValueError):
            pass  # no store yet, or a damaged one: everything is computed again

    def _hit(self, s: Stamp) -> dict[str, Any] | None:
        with self._lock:
            hit = self._entries.get(s.path)
        if hit is None or hit.get("stamp") != list(s[1:]):
            return None
        result = hit["result"]
        if "sha256" in result:
            _remember(s, result["sha256"], time.time_ns())
        return result

    def lookup(self, path: Path | str) -> dict[str, Any] | None:
        """The stored result for ``path`` if its stamp is unchanged, else None (one ``stat``)."""
        try:
            return self._hit(stamp(path))
        except OSError:
            return None

    def get(self, path: Path | str, compute: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        """The stored result for ``path`` when its stamp is unchanged, else ``compute()``.

        ``compute`` must return plain JSON values. Its result is not stored (so it is computed
        again next time) when the file cannot be stat'ed, changes while being computed, or is
        racy (modified less than :data:`RACY_NS` before it was read).
        """
        try:
            before = stamp(path)
        except OSError:
            return compute()
        key, st = before.path, list(before[1:])
        hit = self._hit(before)
        if hit is not None:
            return hit
        read_at = time.time_ns()
        result = compute()
        try:
            unchanged = stamp(path) == before
        except OSError:
            unchanged = False
        if unchanged and _settled(before, read_at):
            with self._lock:
                self._entries[key] = {"stamp": st, "result": result}
                self._dirty = True
            if "sha256" in result:
                _remember(before, result["sha256"], read_at)
        return result

    def save(self) -> None:
        """Write the store atomically if anything was added (a failure only costs time)."""
        if self.path is None or not self._dirty:
            return
        with self._lock:
            doc = {"version": self.version, "files": dict(self._entries)}
            self._dirty = False
        try:
            write_json(self.path, doc, None)
        except OSError as exc:
            log.warning("cannot write the cache %s: %s", self.path, exc)
