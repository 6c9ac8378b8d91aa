"""Download, verify and unpack the Make3D archives.

Layout under ``DEST``::

    DEST/.partial/<name>            download in progress (resumed with an HTTP Range request)
    DEST/.partial/<name>.meta.json  the URL it comes from and the server's ETag/Last-Modified
                                    (sent back as If-Range)
    DEST/archives/<name>            complete, size- and hash-checked archive
    DEST/.extracted/<name>.json     marker: the archive with this SHA-256 has been unpacked (and
                                    the Make3D files it holds)
    DEST/manifest.json              per archive the URL used, size, sha256, members, fetch time;
                                    per Make3D set the image/depth/pair counts found
    DEST/Train400Img/ ...           the archives' folders (a flat archive gets its own folder
                                    through ``extract_to``)

Each archive has a list of URLs tried in order: a URL that answers 404/410 (or any other
non-transient error), keeps failing to connect after the retries, or sends bytes of the wrong
size or SHA-256 is recorded and the next URL is tried. Running again with everything present
does no network request and does not unpack again; delete a marker to force unpacking that
archive again. Only the standard library talks HTTP (:mod:`urllib.request`) and reads archives
(:mod:`tarfile`).
"""

from __future__ import annotations

import dataclasses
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
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from http.client import HTTPException
from importlib import resources
from pathlib import Path, PurePosixPath
from typing import Any

import yaml
from tqdm import tqdm

from replication import __version__
from replication.atomic import write_json, write_text
from replication.data.make3d_spec import DEPTH_RE, IMAGE_RE, SET_FOLDERS, SETS
from replication.errors import ConfigError, DataError

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_ARCHIVES",
    "DEFAULT_BACKOFF",
    "Archive",
    "fetch",
    "fetch_report",
    "load_archives",
    "pin_archives",
]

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
_ARCHIVE_KEYS = frozenset({"name", "url", "urls", "size", "sha256", "extract", "extract_to"})
# tarfile extraction filters arrived in 3.11.4; older interpreters rely on _check_member alone.
_FILTER: dict[str, Any] = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}
# Errors that mean "this file is not a readable gzip/tar archive".
_CORRUPT = (tarfile.ReadError, tarfile.CompressionError, gzip.BadGzipFile, EOFError, zlib.error)
_CORRUPT += (lzma.LZMAError,)
_FILTER_ERROR: Any = getattr(tarfile, "FilterError", ())
# Stems listed per line of the report before "...".
_REPORT_STEMS = 10


def _plain_name(value: object) -> bool:
    return (
        isinstance(value, str)
        and bool(value)
        and value not in {".", ".."}
        and not any(c in value for c in "/\\\0")
    )


@dataclass(frozen=True)
class Archive:
    """One downloadable archive.

    Parameters
    ----------
    name : str
        Local file name under ``DEST/archives/`` (no directory part).
    urls : str or sequence of str
        ``http://`` or ``https://`` addresses of the archive, tried in order (a single string
        is one URL); stored as a tuple.
    size : int or None
        Exact size in bytes, if known.
    sha256 : str or None
        Lower-case hex SHA-256, if known.
    extract : bool
        Unpack the archive after download.
    extract_to : str or None
        Folder under ``DEST`` to unpack into, for an archive whose files lie at its top level
        (``Train400Img.tar.gz``). An archive that already holds exactly this one top folder is
        unpacked into ``DEST`` instead, so either shape ends up in ``DEST/<extract_to>/``.
        ``None``: unpack into ``DEST`` (the archive holds its own folder).
    """

    name: str
    urls: tuple[str, ...]
    size: int | None = None
    sha256: str | None = None
    extract: bool = True
    extract_to: str | None = None

    def __post_init__(self) -> None:
        name = self.name
        if not _plain_name(name):
            raise ConfigError(f"archive name {name!r} must be a plain file name")
        urls = self.urls
        if isinstance(urls, str):
            urls = (urls,)
        elif isinstance(urls, list | tuple):
            urls = tuple(urls)
        else:
            raise ConfigError(f"archive {name}: urls must be a URL or a list of URLs, not {urls!r}")
        if not urls:
            raise ConfigError(f"archive {name}: needs at least one URL")
        for url in urls:
            _check_url(url, f"archive {name}")
        dupes = sorted({u for u in urls if urls.count(u) > 1})
        if dupes:
            raise ConfigError(f"archive {name}: URL listed twice: {', '.join(dupes)}")
        # Frozen dataclass: normalise through object.__setattr__.
        object.__setattr__(self, "urls", urls)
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
            object.__setattr__(self, "sha256", self.sha256.lower())
        if not isinstance(self.extract, bool):
            raise ConfigError(f"archive {name}: extract must be true or false")
        if self.extract_to is not None:
            if not _plain_name(self.extract_to):
                raise ConfigError(
                    f"archive {name}: extract_to must be a plain folder name, "
                    f"not {self.extract_to!r}"
                )
            if not self.extract:
                raise ConfigError(f"archive {name}: extract_to needs extract: true")

    @property
    def url(self) -> str:
        """The first URL of :attr:`urls`."""
        return self.urls[0]


class _Transient(Exception):
    """A download attempt failed in a way another attempt may fix."""


class _UrlFailed(Exception):
    """This URL did not give the archive; the next one may (the message starts with a verb)."""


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
        each archive has ``name``, either ``urls`` (a list, tried in order) or ``url`` (one),
        and optionally ``size``, ``sha256``, ``extract`` and ``extract_to``. ``None`` reads the
        package's default Make3D list.
    base_url : str or None
        If given, the scheme, host and path up to the file name of every URL are replaced by
        this prefix (a mirror, or a test server); URLs that become equal are tried once.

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
            raise ConfigError(f"{where}: expected a mapping with name and urls")
        unknown = set(entry) - _ARCHIVE_KEYS
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(map(str, unknown)))}")
        if "url" in entry and "urls" in entry:
            raise ConfigError(f"{where}: give 'urls' (a list) or 'url' (one), not both")
        if "name" not in entry or ("url" not in entry and "urls" not in entry):
            raise ConfigError(f"{where}: 'name' and 'url' are required (or 'urls', a list)")
        urls = entry["urls"] if "urls" in entry else entry["url"]
        if "urls" in entry and (not isinstance(urls, list) or not urls):
            raise ConfigError(f"{where}: 'urls' must be a non-empty list of URLs")
        if "url" in entry and not isinstance(urls, str):
            raise ConfigError(f"{where}: 'url' must be one URL (use 'urls' for a list)")
        try:
            archive = Archive(
                name=entry["name"],
                urls=urls,
                size=entry.get("size"),
                sha256=entry.get("sha256"),
                extract=entry.get("extract", True),
                extract_to=entry.get("extract_to"),
            )
            if base_url is not None:
                rebased = dict.fromkeys(_rebase(u, base_url) for u in archive.urls)
                archive = dataclasses.replace(archive, urls=tuple(rebased))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from exc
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
    try:
        write_json(path, doc, indent=2, sort_keys=True)
    except OSError as exc:
        raise DataError(f"cannot write {path}: {exc}") from exc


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
    """Sidecar of a partial download: its URL and the server's validator for If-Range."""
    return part.with_name(part.name + ".meta.json")


def _discard(part: Path) -> None:
    part.unlink(missing_ok=True)
    _meta_path(part).unlink(missing_ok=True)


def _save_meta(part: Path, url: str, headers: Any) -> None:
    etag = headers.get("ETag")
    # If-Range only accepts a strong ETag; a weak one is useless, so use the date instead.
    validator = etag if etag and not etag.startswith("W/") else headers.get("Last-Modified")
    _write_json(_meta_path(part), {"url": url, "validator": validator or None})


def _attempt(archive: Archive, url: str, part: Path, timeout: float, progress: bool) -> int | None:
    """Run one HTTP request to ``url``, appending to or restarting ``part``.

    Returns the archive's total size as the server reported it (None if unknown). Raises
    :class:`_Transient` for failures worth retrying, :class:`_UrlFailed` when this URL will
    not give the archive, and :class:`DataError` for local trouble.
    """
    offset = _size(part)
    meta = _read_json(_meta_path(part)) or {}
    if offset and meta.get("url") not in (None, url):
        # Bytes from another server: never splice two sources into one file.
        log.info("%s: partial download came from %s; restarting from %s", archive.name,
                 meta.get("url"), url)  # fmt: skip
        _discard(part)
        offset, meta = 0, {}
    headers = {"User-Agent": _USER_AGENT, "Accept-Encoding": "identity"}
    if offset:
        headers["Range"] = f"bytes={offset}-"
        # If-Range: should the remote file have changed since the partial download began,
        # the server sends the whole new file (200) instead of splicing two versions.
        validator = meta.get("validator")
        if isinstance(validator, str) and validator:
            headers["If-Range"] = validator
    request = urllib.request.Request(url, headers=headers)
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
            _discard(part)
            raise _Transient(f"HTTP 416 for a resume at byte {offset}; restarting") from exc
        if status in _TRANSIENT_STATUS:
            raise _Transient(f"HTTP {status} {reason}") from exc
        raise _UrlFailed(f"answered HTTP {status} {reason}") from exc
    except (urllib.error.URLError, HTTPException, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        raise _Transient(f"cannot connect: {reason}") from exc

    with response:
        status = response.status
        length = _int_header(response.headers.get("Content-Length"))
        if status == 206 and offset:
            first, total = _parse_content_range(response.headers.get("Content-Range"))
            if first != offset:
                _discard(part)
                raise _Transient(f"server resumed at byte {first}, not {offset}; restarting")
            mode = "ab"
        elif status == 200:
            # The server ignored (or was not sent) a Range header: the body is the whole file.
            offset, total, mode = 0, length, "wb"
            _save_meta(part, url, response.headers)
        else:
            raise _UrlFailed(f"answered unexpected HTTP {status}")
        if archive.size is not None and total is not None and total != archive.size:
            _discard(part)
            raise _UrlFailed(f"reports {total} bytes but the archive list expects {archive.size}")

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


def _download_from(
    archive: Archive,
    url: str,
    part: Path,
    *,
    timeout: float,
    retries: int,
    backoff: float,
    progress: bool,
) -> str:
    """Download ``archive`` from ``url`` into ``part`` (resuming) and check it; return SHA-256.

    Transient failures are retried; :class:`_UrlFailed` says this URL did not give the archive.
    """
    failures = 0
    while True:
        before = _size(part)
        try:
            total = _attempt(archive, url, part, timeout, progress)
            break
        except _Transient as exc:
            # An attempt that got further is not part of a failure streak: a flaky link that
            # keeps cutting out still finishes, while a dead one gives up after `retries`.
            failures = 0 if _size(part) > before else failures + 1
            if failures > retries:
                raise _UrlFailed(f"failed after {retries} retries ({exc})") from exc
            delay = backoff * 2 ** max(failures - 1, 0)
            log.info("%s: %s: %s; retrying in %.1f s", archive.name, url, exc, delay)
            time.sleep(min(delay, 30.0))
    size = _size(part)
    if total is not None and size != total:
        _discard(part)
        raise _UrlFailed(f"sent {size} bytes but announced {total}")
    if archive.size is not None and size != archive.size:
        _discard(part)
        raise _UrlFailed(f"sent {size} bytes but the archive list expects {archive.size}")
    digest = _sha256(part)
    if archive.sha256 is not None and digest != archive.sha256:
        _discard(part)
        raise _UrlFailed(
            f"sent a file with SHA-256 {digest}, but the archive list expects {archive.sha256}"
        )
    if archive.extract and archive.sha256 is None:
        # A dead page often answers 200 with HTML; with no hash to vouch for the bytes, check
        # they at least open as an archive so the next URL gets its chance.
        problem = _not_an_archive(part)
        if problem is not None:
            _discard(part)
            raise _UrlFailed(f"sent a file that is not a valid tar/gzip archive ({problem})")
    return digest


def _is_corrupt(exc: BaseException) -> bool:
    """``exc``, raised while reading an archive, says its bytes are bad (not the disk).

    :mod:`bz2` reports a damaged stream as a bare :class:`OSError` with no ``errno``; a failing
    disk or a full one always sets ``errno``.
    """
    return isinstance(exc, _CORRUPT) or (type(exc) is OSError and exc.errno is None)


def _read_to_end(tf: tarfile.TarFile) -> None:
    """Read what is left of the archive's (compressed) stream, in chunks.

    :mod:`tarfile` stops at the tar's end-of-archive blocks, but real tars are padded (to
    10 KiB records) and the gzip trailer (CRC-32 and length), the bz2 stream CRC and the xz
    check and index come after that: without this read nothing checks them, and a flipped bit
    in the compressed data unpacks without an error as silently wrong bytes. After
    ``getmembers()`` only the padding and trailer are left, so this costs next to nothing.
    """
    stream = tf.fileobj
    if stream is None:
        return
    try:
        while stream.read(_CHUNK):
            pass
    except gzip.BadGzipFile as exc:
        # bytes after the last gzip member that are not another member (a host's padding, a
        # signature): gzip -t warns and ignores them, as bz2 and xz readers do. Every member
        # before them passed its CRC and length checks, and the tar ended inside them.
        if not str(exc).startswith("Not a gzipped file"):
            raise
        log.warning("%s: bytes after the end of its gzip stream ignored (%s)", tf.name, exc)


def _not_an_archive(path: Path) -> str | None:
    """Why ``path`` is not a readable tar archive, or None.

    Reads the first member, then the whole (compressed) stream to its end so the
    decompressor checks its CRC and length: bytes damaged in transit fail here, and the next
    URL gets its chance.
    """
    try:
        with tarfile.open(path, "r:*") as tf:
            tf.next()
            _read_to_end(tf)
    except (*_CORRUPT, OSError) as exc:
        if not _is_corrupt(exc):
            raise
        with path.open("rb") as f:
            head = f.read(16)
        return f"{exc}; it starts with {head!r}"
    return None


def _download(
    archive: Archive, part: Path, *, timeout: float, retries: int, backoff: float, progress: bool
) -> tuple[str, str, list[dict[str, str]]]:
    """Try the archive's URLs in order; return (URL used, SHA-256, failures before it).

    Raises
    ------
    DataError
        No URL gave the archive (the message names every URL and what it answered).
    """
    failed: list[dict[str, str]] = []
    for url in archive.urls:
        try:
            digest = _download_from(
                archive,
                url,
                part,
                timeout=timeout,
                retries=retries,
                backoff=backoff,
                progress=progress,
            )
        except _UrlFailed as exc:
            failed.append({"url": url, "error": str(exc)})
            if url != archive.urls[-1]:
                log.warning("%s: %s %s; trying the next URL", archive.name, url, exc)
            continue
        return url, digest, failed
    shown = "; ".join(f"{f['url']} {f['error']}" for f in failed)
    raise DataError(f"{archive.name}: no URL gave the archive ({len(failed)} tried): {shown}")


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


def _member_parts(name: str) -> tuple[str, ...]:
    return PurePosixPath(name.replace("\\", "/")).parts


def _into(members: Sequence[tarfile.TarInfo], archive: Archive) -> str:
    """Folder under DEST the archive's members go to: ``extract_to`` for a flat archive, else
    ``"."`` (also when the archive already holds exactly the ``extract_to`` folder)."""
    if archive.extract_to is None:
        return "."
    tops = {parts[0] for m in members if (parts := _member_parts(m.name))}
    return "." if tops == {archive.extract_to} else archive.extract_to


def _listing(members: Iterable[tarfile.TarInfo], into: str) -> dict[str, dict[str, list[str]]]:
    """Make3D stems per set among the regular files: ``{set: {"images": [...], "depths": [...]}}``.

    A file's set is that of the innermost archive folder on its path once unpacked (the folders
    of :data:`~replication.data.make3d_spec.SET_FOLDERS`); files in no such folder are under
    ``"other"``.
    """
    found: dict[str, dict[str, set[str]]] = {}
    for member in members:
        if not member.isfile():
            continue
        parts = _member_parts(member.name)
        if not parts:
            continue
        folders = ([] if into == "." else [into]) + list(parts[:-1])
        subset = next(
            (SET_FOLDERS[p.lower()] for p in reversed(folders) if p.lower() in SET_FOLDERS),
            "other",
        )
        if m := IMAGE_RE.match(parts[-1]):
            kind = "images"
        elif m := DEPTH_RE.match(parts[-1]):
            kind = "depths"
        else:
            continue
        found.setdefault(subset, {"images": set(), "depths": set()})[kind].add(m["stem"])
    return {s: {k: sorted(v) for k, v in kinds.items()} for s, kinds in sorted(found.items())}


def _read_members(path: Path, archive_name: str) -> list[tarfile.TarInfo]:
    """The member list of an archive; a file that is not a readable archive is deleted."""
    try:
        with tarfile.open(path, "r:*") as tf:
            members = tf.getmembers()
            _read_to_end(tf)  # check the compressed stream's CRC and length
            return members
    except (*_CORRUPT, OSError) as exc:
        if not _is_corrupt(exc):
            raise DataError(f"{archive_name}: cannot read {path}: {exc}") from exc
        path.unlink(missing_ok=True)
        raise DataError(
            f"{archive_name}: {path} is not a valid tar/gzip archive ({exc}); it was removed, "
            "run again to download it afresh"
        ) from exc


def _extract(
    path: Path, dest: Path, archive: Archive
) -> tuple[int, str, dict[str, dict[str, list[str]]]]:
    """Unpack ``path`` under ``dest`` after checking every member.

    Returns (member count, folder unpacked into relative to ``dest``, Make3D listing). A file
    that is not a readable archive, or whose compressed stream fails its CRC or length check,
    is deleted (before anything is written) so the next run downloads it again.
    """
    name = archive.name
    try:
        with tarfile.open(path, "r:*") as tf:
            # Read the whole member list first so nothing is written from a hostile archive,
            # then the rest of the stream so nothing is written from a damaged one either.
            members = tf.getmembers()
            _read_to_end(tf)
            into = _into(members, archive)
            target = dest if into == "." else dest / into
            root = os.path.realpath(target)
            for member in members:
                _check_member(member, root, name)
            target.mkdir(parents=True, exist_ok=True)
            tf.extractall(target, members=members, **_FILTER)
    except DataError:
        raise
    except _FILTER_ERROR as exc:
        member = getattr(exc, "tarinfo", None)
        shown = member.name if member is not None else "?"
        raise DataError(f"{name}: refusing member {shown!r}: {exc}") from exc
    except (*_CORRUPT, OSError) as exc:
        if not _is_corrupt(exc):
            raise DataError(f"{name}: cannot extract {path} into {dest}: {exc}") from exc
        path.unlink(missing_ok=True)
        raise DataError(
            f"{name}: {path} is not a valid tar/gzip archive ({exc}); it was removed, "
            "run again to download it afresh"
        ) from exc
    return len(members), into, _listing(members, into)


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


def _file_counts(listing: dict[str, dict[str, list[str]]] | None) -> dict[str, dict[str, int]]:
    return {s: {k: len(v) for k, v in kinds.items()} for s, kinds in (listing or {}).items()}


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
) -> dict[str, dict[str, list[str]]] | None:
    """Fetch, verify and unpack one archive; return its Make3D listing (None if unknown)."""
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
        url, digest, failed = _download(
            archive, part, timeout=timeout, retries=retries, backoff=backoff, progress=progress
        )
        os.replace(part, final)
        _meta_path(part).unlink(missing_ok=True)
        st = final.stat()
        entry = {
            "url": url,
            "failed_urls": failed,
            "size": st.st_size,
            "mtime_ns": st.st_mtime_ns,
            "sha256": digest,
            "members": None,
            "into": None,
            "files": {},
            "fetched": _now(),
            "extracted": None,
        }
        entries[archive.name] = entry
        _write_json(manifest_path, manifest)
    else:
        log.info("%s: already present and verified", archive.name)
        st = final.stat()
        entry = dict(entry or {})
        entry.update(size=st.st_size, mtime_ns=st.st_mtime_ns, sha256=digest)
        for key, default in (("url", None), ("failed_urls", []), ("members", None)):
            entry.setdefault(key, default)
        for key, default in (("into", None), ("files", {}), ("extracted", None)):
            entry.setdefault(key, default)
        entry.setdefault("fetched", _now())
        entries[archive.name] = entry

    if not archive.extract:
        try:
            members = _read_members(final, archive.name)
        except DataError:
            if not final.exists():
                entries.pop(archive.name, None)
                _write_json(manifest_path, manifest)
            raise
        listing = _listing(members, ".")
        entry["files"] = _file_counts(listing)
        return listing

    done = _read_json(marker)
    if (
        done
        and done.get("sha256") == digest
        and isinstance(done.get("members"), int)
        and done.get("extract_to") == archive.extract_to
    ):
        listing = done.get("listing")
        if not isinstance(listing, dict):  # a marker from before listings were kept
            listing = _listing(_read_members(final, archive.name), done.get("into") or ".")
            _write_json(marker, {**done, "listing": listing})
        entry.update(
            members=done["members"],
            into=done.get("into"),
            extracted=done.get("extracted", entry.get("extracted")),
            files=_file_counts(listing),
        )
        return listing
    try:
        members, into, listing = _extract(final, dest, archive)
    except DataError:
        if not final.exists():  # corrupt and removed: forget it
            entries.pop(archive.name, None)
            _write_json(manifest_path, manifest)
        raise
    stamp = _now()
    _write_json(
        marker,
        {
            "sha256": digest,
            "members": members,
            "extract_to": archive.extract_to,
            "into": into,
            "extracted": stamp,
            "listing": listing,
        },
    )
    entry.update(members=members, into=into, extracted=stamp, files=_file_counts(listing))
    _write_json(manifest_path, manifest)
    return listing


def _set_counts(
    listings: Sequence[tuple[str, dict[str, dict[str, list[str]]] | None]],
) -> dict[str, Any]:
    """Per Make3D set found in the archives: images, depth files and pairs against the size."""
    out: dict[str, Any] = {}
    for make_set in SETS.values():
        images: set[str] = set()
        depths: set[str] = set()
        image_archives: list[str] = []
        depth_archives: list[str] = []
        for name, listing in listings:
            kinds = (listing or {}).get(make_set.name) or {}
            if kinds.get("images"):
                images.update(kinds["images"])
                image_archives.append(name)
            if kinds.get("depths"):
                depths.update(kinds["depths"])
                depth_archives.append(name)
        if not images and not depths:
            continue
        found = len(images & depths)
        expected = make_set.size
        doc = {
            "expected": expected,
            "found": found,
            "images": len(images),
            "depths": len(depths),
            "complete": found == len(images) == len(depths) == expected,
            "image_archives": image_archives,
            "depth_archives": depth_archives,
            "images_without_depth": sorted(images - depths),
            "depths_without_image": sorted(depths - images),
        }
        if not doc["complete"]:
            log.info(
                "%s: %d pairs found (%d images, %d depth files); expected %d",
                make_set.name, found, len(images), len(depths), expected,
            )  # fmt: skip
        out[make_set.name] = doc
    return out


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
        What to fetch, in order; each archive's URLs are tried in order.
    progress : bool
        Show a tqdm bar per download (only when stderr is a terminal).
    timeout : float
        Socket timeout in seconds for each request.
    retries : int
        Further attempts on one URL after a transient failure (connection error, HTTP 5xx) that
        made no progress, before the next URL is tried.
    backoff : float or None
        Seconds before the first retry; doubles on each further failure. ``None`` uses
        :data:`DEFAULT_BACKOFF`.

    Returns
    -------
    Path
        ``dest/manifest.json``: per archive (``archives``) the URL used (``url``), the URLs
        that failed before it (``failed_urls``), ``size``, ``sha256``, ``members``, the folder
        unpacked into (``into``) and the Make3D files per set (``files``); the names fetched
        (``fetched``); per Make3D set (``sets``) ``expected``, ``found`` (stems with both an
        image and a depth file), ``images``, ``depths``, ``complete`` and the stems missing
        either file. A count other than the expected one is logged, not an error.

    Raises
    ------
    DataError
        No URL gave an archive, or an archive is corrupt or holds a member that would land
        outside ``dest``.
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
    listings = []
    for archive in archives:
        listing = _fetch_one(
            dest,
            archive,
            manifest,
            manifest_path,
            progress=progress,
            timeout=timeout,
            retries=retries,
            backoff=backoff,
        )
        listings.append((archive.name, listing))
    manifest["fetched"] = names
    manifest["sets"] = _set_counts(listings)
    manifest["updated"] = _now()
    _write_json(manifest_path, manifest)
    return manifest_path


# --------------------------------------------------------------------------- report and pin


def _stems_line(what: str, stems: Sequence[str]) -> str:
    shown = ", ".join(stems[:_REPORT_STEMS])
    more = f", ... ({len(stems) - _REPORT_STEMS} more)" if len(stems) > _REPORT_STEMS else ""
    return f"  {len(stems)} {what}: {shown}{more}"


def _in_set_order(sets: dict[str, Any]) -> list[tuple[str, Any]]:
    """``sets`` items with the Make3D sets first, in :data:`SETS` order (train400, test134)."""
    return sorted(
        sets.items(),
        key=lambda kv: (list(SETS).index(kv[0]) if kv[0] in SETS else len(SETS), kv[0]),
    )


def fetch_report(manifest: dict[str, Any]) -> list[str]:
    """The lines ``data fetch`` prints for a manifest written by :func:`fetch`.

    Per archive fetched: name, size, sha256, URL used, members (and each URL that failed
    before it); per Make3D set: images, depth files, pairs, and how that differs from the
    set's expected size (with the stems that miss a file).
    """
    entries = manifest.get("archives") or {}
    lines: list[str] = []
    for name in manifest.get("fetched") or list(entries):
        entry = entries.get(name) or {}
        members = entry.get("members")
        shown = "not extracted" if members is None else f"{members} members"
        url = entry.get("url") or "an earlier download"
        lines.append(
            f"{name}: {entry.get('size')} bytes, sha256 {entry.get('sha256')}, from {url}, {shown}"
        )
        for failed in entry.get("failed_urls") or []:
            lines.append(f"  tried first: {failed.get('url')} {failed.get('error')}")
    for set_name, counts in _in_set_order(manifest.get("sets") or {}):
        expected, found = counts.get("expected"), counts.get("found")
        line = (
            f"{set_name}: {counts.get('images')} images, {counts.get('depths')} depth files, "
            f"{found} pairs"
        )
        if counts.get("complete"):
            lines.append(f"{line} (as expected)")
        else:
            diff = found - expected if isinstance(found, int) and isinstance(expected, int) else 0
            lines.append(f"{line}: expected {expected}, found {found} ({diff:+d})")
        if counts.get("images_without_depth"):
            lines.append(_stems_line("image(s) without depth", counts["images_without_depth"]))
        if counts.get("depths_without_image"):
            lines.append(_stems_line("depth file(s) without image", counts["depths_without_image"]))
    return lines


def pin_archives(manifest_path: Path | str, out_file: Path | str, archives: list[Archive]) -> Path:
    """Write an archive list (the format :func:`load_archives` reads) pinning exact bytes.

    Each archive gets the URL it was fetched from first, then its other URLs, and the size and
    SHA-256 recorded in the manifest, so ``--archives out_file`` fetches (and verifies) the
    same bytes again.

    Parameters
    ----------
    manifest_path : Path or str
        ``DEST/manifest.json`` written by :func:`fetch`.
    out_file : Path or str
        YAML file to write (atomically).
    archives : list of Archive
        The archives fetched (their ``extract``/``extract_to`` and further URLs are kept).

    Returns
    -------
    Path
        ``out_file``.

    Raises
    ------
    DataError
        The manifest is missing or unreadable, or an archive is not in it.
    """
    manifest_path, out_file = Path(manifest_path), Path(out_file)
    manifest = _read_json(manifest_path)
    if manifest is None or not isinstance(manifest.get("archives"), dict):
        raise DataError(f"cannot pin: {manifest_path} is missing or not a fetch manifest")
    items: list[dict[str, Any]] = []
    for archive in archives:
        entry = manifest["archives"].get(archive.name)
        if not isinstance(entry, dict) or not isinstance(entry.get("sha256"), str):
            raise DataError(f"cannot pin {archive.name}: it is not in {manifest_path}; fetch it")
        used = entry.get("url")
        urls = ([used] if used else []) + [u for u in archive.urls if u != used]
        item: dict[str, Any] = {
            "name": archive.name,
            "urls": urls,
            "size": entry.get("size"),
            "sha256": entry["sha256"],
        }
        if not archive.extract:
            item["extract"] = False
        if archive.extract_to is not None:
            item["extract_to"] = archive.extract_to
        items.append(item)
    sets = manifest.get("sets") or {}
    counts = ", ".join(f"{s} {c.get('found')} pairs" for s, c in _in_set_order(sets)) or "none"
    header = (
        f"# Pinned archive list written by make3d-replication {__version__} on {_now()}\n"
        f"# from {manifest_path} (Make3D pairs found: {counts}).\n"
        "# Fetch exactly these bytes again with:\n"
        f"#   python -m replication data fetch --dest DIR --archives {out_file.name}\n"
    )
    body = yaml.safe_dump({"archives": items}, sort_keys=False, default_flow_style=False)
    try:
        write_text(out_file, header + body)
    except OSError as exc:
        raise DataError(f"cannot write {out_file}: {exc}") from exc
    return out_file
