"""Download, verify and unpack the Make3D archives.

Layout under ``DEST``::

    DEST/.partial/<name>         download in progress (resumed with an HTTP Range request)
    DEST/.partial/<name>.meta.json  the server's ETag/Last-Modified, sent back as If-Range
    DEST/archives/<name>         complete, size- and hash-checked archive
    DEST/.extracted/<name>.json  marker: the archive with this SHA-256 has been unpacked
    DEST/manifest.json           url, size, sha256, member count and fetch time per archive
    DEST/Train400Img/ ...        the archives' own top folders

Running again with everything present does no network request and does not unpack again;
delete a marker to force unpacking that archive again.
Only the standard library talks HTTP (:mod:`urllib.request`) and reads archives
(:mod:`tarfile`).
"""

from __future__ import annotations

import gzip
import hashlib
import json
import logging
import lzma
import os
import re
import sys
import tarfile
import time
import urllib.error
import urllib.parse
import urllib.request
import zlib
from dataclasses import dataclass
from datetime import UTC, datetime
from http.client import HTTPException
from importlib import resources
from pathlib import Path, PurePosixPath
from typing import Any

import yaml
from tqdm import tqdm

from replication import __version__
from replication.errors import ConfigError, DataError

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_ARCHIVES", "DEFAULT_BACKOFF", "Archive", "fetch", "fetch_main", "load_archives"]

#: Package resource holding the default archive list.
DEFAULT_ARCHIVES = "make3d_archives.yaml"

#: Seconds before the first retry of a failed download; doubles on each further failure.
DEFAULT_BACKOFF = 1.0

_CHUNK = 1 << 20
_USER_AGENT = f"make3d-replication/{__version__} (+urllib)"
# Statuses worth another attempt: server trouble, not a wrong URL.
_TRANSIENT_STATUS = frozenset({408, 425, 429, 500, 502, 503, 504})
_CONTENT_RANGE = re.compile(r"^\s*bytes\s+(?:(\d+)-(\d+)|\*)/(\d+|\*)\s*$", re.IGNORECASE)
_SHA256 = re.compile(r"^[0-9a-f]{64}$")
_ARCHIVE_KEYS = frozenset({"name", "url", "size", "sha256", "extract"})
# tarfile extraction filters arrived in 3.11.4; older interpreters rely on _check_member alone.
_FILTER: dict[str, Any] = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}
# Errors that mean "this file is not a readable gzip/tar archive".
_CORRUPT = (tarfile.ReadError, tarfile.CompressionError, gzip.BadGzipFile, EOFError, zlib.error)
_CORRUPT += (lzma.LZMAError,)
_FILTER_ERROR: Any = getattr(tarfile, "FilterError", ())


@dataclass(frozen=True)
class Archive:
    """One downloadable archive.

    Parameters
    ----------
    name : str
        Local file name under ``DEST/archives/`` (no directory part).
    url : str
        ``http://`` or ``https://`` address of the archive.
    size : int or None
        Exact size in bytes, if known.
    sha256 : str or None
        Lower-case hex SHA-256, if known.
    extract : bool
        Unpack the archive into ``DEST`` after download.
    """

    name: str
    url: str
    size: int | None = None
    sha256: str | None = None
    extract: bool = True

    def __post_init__(self) -> None:
        name = self.name
        if (
            not isinstance(name, str)
            or not name
            or name in {".", ".."}
            or "/" in name
            or "\\" in name
            or "\0" in name
        ):
            raise ConfigError(f"archive name {name!r} must be a plain file name")
        _check_url(self.url, f"archive {name}")
        if self.size is not None and (
            isinstance(self.size, bool) or not isinstance(self.size, int) or self.size < 0
        ):
            raise ConfigError(
                f"archive {name}: size must be a byte count or null, not {self.size!r}"
            )
        if self.sha256 is not None:
            if not isinstance(self.sha256, str) or not _SHA256.match(self.sha256.lower()):
                raise ConfigError(
                    f"archive {name}: sha256 must be 64 hex digits or null, not {self.sha256!r}"
                )
            # Frozen dataclass: normalise the case through object.__setattr__.
            object.__setattr__(self, "sha256", self.sha256.lower())
        if not isinstance(self.extract, bool):
            raise ConfigError(f"archive {name}: extract must be true or false")


class _Transient(Exception):
    """A download attempt failed in a way another attempt may fix."""


# --------------------------------------------------------------------------- archive list


def _check_url(url: object, what: str) -> None:
    if not isinstance(url, str):
        raise ConfigError(f"{what}: url must be a string, not {url!r}")
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in {"http", "https"} or not parts.netloc:
        raise ConfigError(f"{what}: {url!r} is not an http:// or https:// URL")


def _rebase(url: str, base_url: str) -> str:
    """Replace everything before the file name of ``url`` with ``base_url``."""
    file_name = urllib.parse.urlsplit(url).path.rsplit("/", 1)[-1]
    return base_url.rstrip("/") + "/" + file_name


def load_archives(path: Path | str | None = None, base_url: str | None = None) -> list[Archive]:
    """Read an archive list from YAML.

    Parameters
    ----------
    path : Path, str or None
        YAML file holding either a list of archives or a mapping with an ``archives`` list;
        each archive has ``name``, ``url`` and optionally ``size``, ``sha256``, ``extract``.
        ``None`` reads the package's default Make3D list.
    base_url : str or None
        If given, each URL's scheme, host and path up to the file name are replaced by this
        prefix (a mirror, or a test server).

    Returns
    -------
    list of Archive

    Raises
    ------
    ConfigError
        The file is missing, not YAML, or an entry is invalid.
    """
    if path is None:
        source = f"<package replication.data>/{DEFAULT_ARCHIVES}"
        text = resources.files("replication.data").joinpath(DEFAULT_ARCHIVES).read_text("utf-8")
    else:
        source = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read archive list {source}: {exc.strerror or exc}") from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"archive list {source} is not valid YAML: {exc}") from exc
    if isinstance(doc, dict):
        doc = doc.get("archives")
    if not isinstance(doc, list) or not doc:
        raise ConfigError(f"archive list {source} must hold a non-empty list under 'archives'")
    if base_url is not None:
        _check_url(base_url, "--base-url")

    archives: list[Archive] = []
    for i, entry in enumerate(doc):
        where = f"archive list {source}, entry {i + 1}"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: expected a mapping with name and url")
        unknown = set(entry) - _ARCHIVE_KEYS
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(map(str, unknown)))}")
        if "name" not in entry or "url" not in entry:
            raise ConfigError(f"{where}: 'name' and 'url' are required")
        try:
            archive = Archive(
                name=entry["name"],
                url=entry["url"],
                size=entry.get("size"),
                sha256=entry.get("sha256"),
                extract=entry.get("extract", True),
            )
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from exc
        if base_url is not None:
            archive = Archive(
                archive.name,
                _rebase(archive.url, base_url),
                archive.size,
                archive.sha256,
                archive.extract,
            )
        archives.append(archive)
    names = [a.name for a in archives]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(f"archive list {source}: duplicate name(s) {', '.join(dupes)}")
    return archives


# --------------------------------------------------------------------------- small helpers


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    """Write JSON atomically so an interrupted run never leaves half a manifest."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        # A damaged manifest or marker only costs a re-check, never wrong data.
        log.warning("ignoring unreadable %s: %s", path, exc)
        return None
    return doc if isinstance(doc, dict) else None


def _show_progress(progress: bool) -> bool:
    return progress and sys.stderr.isatty()


# --------------------------------------------------------------------------- download


def _parse_content_range(value: str | None) -> tuple[int | None, int | None]:
    """Return (first byte, total) of a ``Content-Range`` header; None where absent or ``*``."""
    m = _CONTENT_RANGE.match(value or "")
    if not m:
        return None, None
    first = int(m.group(1)) if m.group(1) is not None else None
    total = int(m.group(3)) if m.group(3) != "*" else None
    return first, total


def _int_header(value: str | None) -> int | None:
    try:
        return int(value) if value is not None else None
    except ValueError:
        return None


def _meta_path(part: Path) -> Path:
    """Sidecar of a partial download holding the server's validator for If-Range."""
    return part.with_name(part.name + ".meta.json")


def _save_validator(part: Path, headers: Any) -> None:
    etag = headers.get("ETag")
    # If-Range only accepts a strong ETag; a weak one is useless, so use the date instead.
    validator = etag if etag and not etag.startswith("W/") else headers.get("Last-Modified")
    meta = _meta_path(part)
    try:
        if validator:
            _write_json(meta, {"validator": validator})
        else:
            meta.unlink(missing_ok=True)
    except OSError as exc:
        raise DataError(f"cannot write {meta}: {exc}") from exc


def _attempt(archive: Archive, part: Path, timeout: float, progress: bool) -> int | None:
    """Run one HTTP request, appending to or restarting ``part``.

    Returns the archive's total size as the server reported it (None if unknown). Raises
    :class:`_Transient` for failures worth retrying and :class:`DataError` otherwise.
    """
    offset = _size(part)
    headers = {"User-Agent": _USER_AGENT, "Accept-Encoding": "identity"}
    if offset:
        headers["Range"] = f"bytes={offset}-"
        # If-Range: should the remote file have changed since the partial download began,
        # the server sends the whole new file (200) instead of splicing two versions.
        validator = (_read_json(_meta_path(part)) or {}).get("validator")
        if isinstance(validator, str) and validator:
            headers["If-Range"] = validator
    request = urllib.request.Request(archive.url, headers=headers)
    try:
        response = urllib.request.urlopen(request, timeout=timeout)
    except urllib.error.HTTPError as exc:
        status, reason = exc.code, exc.reason
        content_range = exc.headers.get("Content-Range") if exc.headers else None
        exc.close()
        if status == 416 and offset:
            # Nothing left to send: either the partial file is already complete, or it is
            # longer than the remote file (which changed) and must start over.
            _, total = _parse_content_range(content_range)
            if total == offset:
                return total
            part.unlink(missing_ok=True)
            raise _Transient(f"HTTP 416 for a resume at byte {offset}; restarting") from exc
        if status in _TRANSIENT_STATUS:
            raise _Transient(f"HTTP {status} {reason}") from exc
        raise DataError(f"{archive.name}: {archive.url} answered HTTP {status} {reason}") from exc
    except (urllib.error.URLError, HTTPException, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        raise _Transient(f"cannot connect: {reason}") from exc

    with response:
        status = response.status
        length = _int_header(response.headers.get("Content-Length"))
        if status == 206 and offset:
            first, total = _parse_content_range(response.headers.get("Content-Range"))
            if first != offset:
                part.unlink(missing_ok=True)
                raise _Transient(f"server resumed at byte {first}, not {offset}; restarting")
            mode = "ab"
        elif status == 200:
            # The server ignored (or was not sent) a Range header: the body is the whole file.
            offset, total, mode = 0, length, "wb"
            _save_validator(part, response.headers)
        else:
            raise DataError(f"{archive.name}: {archive.url} answered unexpected HTTP {status}")
        if archive.size is not None and total is not None and total != archive.size:
            part.unlink(missing_ok=True)
            raise DataError(
                f"{archive.name}: {archive.url} reports {total} bytes but the archive list "
                f"expects {archive.size}"
            )

        received = 0
        bar = tqdm(
            total=total,
            initial=offset,
            unit="B",
            unit_scale=True,
            unit_divisor=1024,
            desc=archive.name,
            disable=not _show_progress(progress),
            leave=False,
        )
        try:
            with bar, part.open(mode) as out:
                while True:
                    try:
                        chunk = response.read(_CHUNK)
                    except (HTTPException, OSError) as exc:
                        raise _Transient(
                            f"connection lost after {offset + received} bytes: {exc}"
                        ) from exc
                    if not chunk:
                        break
                    out.write(chunk)
                    received += len(chunk)
                    bar.update(len(chunk))
        except OSError as exc:
            raise DataError(f"{archive.name}: cannot write {part}: {exc}") from exc
    # http.client returns b"" when the peer closes early instead of raising, so count.
    if length is not None and received < length:
        raise _Transient(f"connection closed after {offset + received} of {offset + length} bytes")
    return total


def _download(
    archive: Archive, part: Path, *, timeout: float, retries: int, backoff: float, progress: bool
) -> int | None:
    """Download ``archive`` into ``part`` (resuming), retrying transient failures."""
    failures = 0
    while True:
        before = _size(part)
        try:
            return _attempt(archive, part, timeout, progress)
        except _Transient as exc:
            # An attempt that got further is not part of a failure streak: a flaky link that
            # keeps cutting out still finishes, while a dead one gives up after `retries`.
            failures = 0 if _size(part) > before else failures + 1
            if failures > retries:
                raise DataError(
                    f"{archive.name}: download from {archive.url} failed ({retries} retries): {exc}"
                ) from exc
            delay = backoff * 2 ** max(failures - 1, 0)
            log.info("%s: %s; retrying in %.1f s", archive.name, exc, delay)
            time.sleep(min(delay, 30.0))


# --------------------------------------------------------------------------- extraction


def _within(path: str, root: str) -> bool:
    return path == root or os.path.commonpath([path, root]) == root


def _is_absolute(name: str) -> bool:
    return name.startswith(("/", "\\")) or bool(re.match(r"^[A-Za-z]:", name))


def _check_member(member: tarfile.TarInfo, root: str, archive_name: str) -> None:
    """Refuse a member that would write, or link, outside ``root`` (a resolved path)."""

    def refuse(why: str) -> DataError:
        return DataError(f"{archive_name}: refusing member {member.name!r}: {why}")

    name = member.name
    if _is_absolute(name):
        raise refuse("absolute path")
    if ".." in PurePosixPath(name.replace("\\", "/")).parts:
        raise refuse("'..' in path")
    target = os.path.realpath(os.path.join(root, name))
    if not _within(target, root):
        raise refuse("path leads outside the destination")
    if member.isdev():
        raise refuse("device or FIFO")
    if member.issym() or member.islnk():
        link = member.linkname
        if _is_absolute(link):
            raise refuse(f"link to absolute path {link!r}")
        # Symlinks resolve from the member's folder, hard links from the archive root; check
        # both the plain path and what the disk resolves it to.
        base = os.path.dirname(name) if member.issym() else ""
        lexical = os.path.normpath(os.path.join(base, link))
        resolved = os.path.realpath(os.path.join(root, lexical))
        if lexical == ".." or lexical.startswith(".." + os.sep) or not _within(resolved, root):
            raise refuse(f"link to {link!r} leads outside the destination")


def _extract(path: Path, dest: Path, archive_name: str) -> int:
    """Unpack ``path`` into ``dest`` after checking every member; return the member count.

    A file that is not a readable archive is deleted so the next run downloads it again.
    """
    root = os.path.realpath(dest)
    try:
        with tarfile.open(path, "r:*") as tf:
            # Read the whole member list first so nothing is written from a hostile archive.
            members = tf.getmembers()
            for member in members:
                _check_member(member, root, archive_name)
            tf.extractall(dest, members=members, **_FILTER)
    except DataError:
        raise
    except _FILTER_ERROR as exc:
        member = getattr(exc, "tarinfo", None)
        shown = member.name if member is not None else "?"
        raise DataError(f"{archive_name}: refusing member {shown!r}: {exc}") from exc
    except _CORRUPT as exc:
        path.unlink(missing_ok=True)
        raise DataError(
            f"{archive_name}: {path} is not a valid tar/gzip archive ({exc}); it was removed, "
            "run again to download it afresh"
        ) from exc
    except OSError as exc:
        raise DataError(f"{archive_name}: cannot extract {path} into {dest}: {exc}") from exc
    return len(members)


# --------------------------------------------------------------------------- orchestration


def _existing_digest(final: Path, archive: Archive, entry: dict[str, Any] | None) -> str | None:
    """Return the SHA-256 of an already-downloaded archive if it checks out, else None."""
    if not final.is_file():
        return None
    st = final.stat()
    if archive.size is not None and st.st_size != archive.size:
        return None
    recorded = entry.get("sha256") if entry else None
    if (
        entry
        and isinstance(recorded, str)
        and entry.get("size") == st.st_size
        and entry.get("mtime_ns") == st.st_mtime_ns
        and (archive.sha256 is None or archive.sha256 == recorded)
    ):
        # Unchanged since we hashed it: skip re-reading a large file.
        return recorded
    digest = _sha256(final)
    if archive.sha256 is not None and digest != archive.sha256:
        return None
    if archive.sha256 is None and isinstance(recorded, str) and digest != recorded:
        return None  # changed behind our back and nothing configured to vouch for it
    return digest


def _fetch_one(
    dest: Path,
    archive: Archive,
    manifest: dict[str, Any],
    manifest_path: Path,
    *,
    progress: bool,
    timeout: float,
    retries: int,
    backoff: float,
) -> None:
    entries: dict[str, Any] = manifest["archives"]
    entry = entries.get(archive.name)
    final = dest / "archives" / archive.name
    part = dest / ".partial" / archive.name
    marker = dest / ".extracted" / f"{archive.name}.json"

    digest = _existing_digest(final, archive, entry)
    if digest is None:
        if final.exists():
            log.warning("%s: %s fails verification; downloading again", archive.name, final)
            final.unlink()
        total = _download(
            archive, part, timeout=timeout, retries=retries, backoff=backoff, progress=progress
        )
        size = _size(part)
        if total is not None and size != total:
            part.unlink(missing_ok=True)
            raise DataError(
                f"{archive.name}: downloaded {size} bytes from {archive.url} but the server "
                f"announced {total}; the partial file was removed"
            )
        if archive.size is not None and size != archive.size:
            part.unlink(missing_ok=True)
            raise DataError(
                f"{archive.name}: downloaded {size} bytes from {archive.url} but the archive "
                f"list expects {archive.size}; the file was removed"
            )
        digest = _sha256(part)
        if archive.sha256 is not None and digest != archive.sha256:
            part.unlink(missing_ok=True)
            raise DataError(
                f"{archive.name}: SHA-256 mismatch for {archive.url}: expected "
                f"{archive.sha256}, got {digest}; the file was removed"
            )
        os.replace(part, final)
        _meta_path(part).unlink(missing_ok=True)
        st = final.stat()
        entry = {
            "url": archive.url,
            "size": st.st_size,
            "mtime_ns": st.st_mtime_ns,
            "sha256": digest,
            "members": None,
            "fetched": _now(),
            "extracted": None,
        }
        entries[archive.name] = entry
        _write_json(manifest_path, manifest)
    else:
        log.info("%s: already present and verified", archive.name)
        st = final.stat()
        entry = dict(entry or {})
        entry.update(url=archive.url, size=st.st_size, mtime_ns=st.st_mtime_ns, sha256=digest)
        entry.setdefault("fetched", _now())
        entry.setdefault("members", None)
        entry.setdefault("extracted", None)
        entries[archive.name] = entry

    if not archive.extract:
        return
    done = _read_json(marker)
    if done and done.get("sha256") == digest and isinstance(done.get("members"), int):
        entry["members"] = done["members"]
        entry["extracted"] = done.get("extracted", entry.get("extracted"))
        return
    try:
        members = _extract(final, dest, archive.name)
    except DataError:
        if not final.exists():  # corrupt and removed: forget it
            entries.pop(archive.name, None)
            _write_json(manifest_path, manifest)
        raise
    stamp = _now()
    _write_json(marker, {"sha256": digest, "members": members, "extracted": stamp})
    entry["members"] = members
    entry["extracted"] = stamp
    _write_json(manifest_path, manifest)


def fetch(
    dest: Path,
    archives: list[Archive],
    progress: bool = True,
    timeout: float = 60.0,
    retries: int = 3,
    *,
    backoff: float | None = None,
) -> Path:
    """Download, verify and unpack ``archives`` into ``dest``.

    Parameters
    ----------
    dest : Path
        Destination folder (created if missing).
    archives : list of Archive
        What to fetch, in order.
    progress : bool
        Show a tqdm bar per download (only when stderr is a terminal).
    timeout : float
        Socket timeout in seconds for each request.
    retries : int
        Further attempts after a transient failure (connection error, HTTP 5xx) that made no
        progress.
    backoff : float or None
        Seconds before the first retry; doubles on each further failure. ``None`` uses
        :data:`DEFAULT_BACKOFF`.

    Returns
    -------
    Path
        ``dest/manifest.json``.

    Raises
    ------
    DataError
        A download failed for good, a size or SHA-256 did not match, or an archive is corrupt
        or holds a member that would land outside ``dest``.
    """
    dest = Path(dest)
    if backoff is None:
        backoff = DEFAULT_BACKOFF
    if retries < 0:
        raise ConfigError(f"retries must be >= 0, not {retries}")
    names = [a.name for a in archives]
    if len(set(names)) != len(names):
        raise ConfigError("archive names must be unique")
    try:
        for sub in ("archives", ".partial", ".extracted"):
            (dest / sub).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"cannot create destination {dest}: {exc}") from exc

    manifest_path = dest / "manifest.json"
    old = _read_json(manifest_path) or {}
    entries = old.get("archives") if isinstance(old.get("archives"), dict) else {}
    manifest: dict[str, Any] = {"tool": "make3d-replication", "version": __version__}
    manifest["archives"] = {k: v for k, v in entries.items() if isinstance(v, dict)}
    for archive in archives:
        _fetch_one(
            dest,
            archive,
            manifest,
            manifest_path,
            progress=progress,
            timeout=timeout,
            retries=retries,
            backoff=backoff,
        )
    manifest["updated"] = _now()
    _write_json(manifest_path, manifest)
    return manifest_path


def fetch_main(
    dest: Path, archives_file: Path | str | None = None, base_url: str | None = None
) -> int:
    """Command-line entry: ``python -m replication data fetch``.

    Parameters
    ----------
    dest : Path
        Destination folder.
    archives_file : Path, str or None
        YAML archive list; ``None`` uses the built-in Make3D list.
    base_url : str or None
        Replace each URL's prefix before the file name (mirror or test server).

    Returns
    -------
    int
        0 on success (failures raise :class:`DataError` / :class:`ConfigError`).
    """
    archives = load_archives(archives_file, base_url=base_url)
    manifest_path = fetch(Path(dest), archives)
    manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    for archive in archives:
        entry = manifest["archives"].get(archive.name, {})
        members = entry.get("members")
        shown = "not extracted" if members is None else f"{members} members"
        print(f"{archive.name}: {entry.get('size')} bytes, sha256 {entry.get('sha256')}, {shown}")
    print(f"manifest: {manifest_path}")
    return 0
