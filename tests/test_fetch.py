"""Tests of replication.data.fetch against a real HTTP server on 127.0.0.1."""

from __future__ import annotations

import functools
import hashlib
import io
import json
import os
import random
import re
import tarfile
import threading
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest

from replication.cli import fetch as cli_fetch
from replication.cli import main
from replication.data import fetch as fetch_mod
from replication.data.fetch import (
    Archive,
    fetch,
    fetch_report,
    load_archives,
    pin_archives,
)
from replication.data.make3d import open_dataset
from replication.data.make3d_spec import TEST134, TRAIN400
from replication.errors import ConfigError, DataError
from tests.archive_fixtures import (
    TEST_DEPTH,
    TEST_IMG,
    TEST_STEMS,
    TRAIN_DEPTH,
    TRAIN_IMG,
    TRAIN_STEMS,
    build_make3d_archives,
)

# --------------------------------------------------------------------------- fixtures


def make_tar_gz(members: dict[str, bytes]) -> bytes:
    """Return a .tar.gz holding ``members`` (name -> content)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            info.mode = 0o644
            tf.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def make_tar_gz_raw(infos: list[tarfile.TarInfo]) -> bytes:
    """Return a .tar.gz of hand-made members (links, odd names); regular files get 3 bytes."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        for info in infos:
            if info.isreg():
                info.size = 3
                tf.addfile(info, io.BytesIO(b"bad"))
            else:
                tf.addfile(info)
    return buf.getvalue()


# Random-ish content that gzip cannot shrink, so a "cut mid-way" really is mid-way.
_NOISE = random.Random(0).randbytes(128 * 1024)
IMG_TGZ = make_tar_gz(
    {
        "Train400Img/img-a.jpg": b"\xff\xd8fake-jpeg-a" + _NOISE,
        "Train400Img/img-b.jpg": b"\xff\xd8fake-jpeg-b",
    }
)
DEPTH_TGZ = make_tar_gz({"Train400Depth/depth_sph_corr-a.mat": b"MATLAB 5.0 fake"})


@dataclass
class ServerState:
    """What the test server serves and what it saw."""

    files: dict[str, bytes] = field(default_factory=dict)
    requests: list[tuple[str, str | None]] = field(default_factory=list)
    # path -> bytes of body to send before dropping the connection (first request only)
    cut_once: dict[str, int] = field(default_factory=dict)
    cut_always: dict[str, int] = field(default_factory=dict)
    status: dict[str, int] = field(default_factory=dict)
    # path -> status to answer from the second request on
    status_later: dict[str, int] = field(default_factory=dict)
    etag: dict[str, str] = field(default_factory=dict)
    ignore_range: bool = False
    if_range: list[str | None] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def ranges(self, path: str) -> list[str | None]:
        return [r for p, r in self.requests if p == path]


class RangeHandler(BaseHTTPRequestHandler):
    """GET handler with ``Range: bytes=N-`` support and fault injection."""

    server: ThreadingHTTPServer

    def log_message(self, format: str, *args: object) -> None:  # keep test output quiet
        pass

    def do_GET(self) -> None:
        state: ServerState = self.server.state  # type: ignore[attr-defined]
        path = urlsplit(self.path).path
        rng = self.headers.get("Range")
        with state.lock:
            state.requests.append((path, rng))
            state.if_range.append(self.headers.get("If-Range"))
            cut = state.cut_once.pop(path, state.cut_always.get(path))
            status = state.status.get(path)
            if status is None and len(state.ranges(path)) > 1:
                status = state.status_later.get(path)
        if status is not None:
            self.send_error(status)
            return
        data = state.files.get(path)
        if data is None:
            self.send_error(404)
            return
        start = 0
        m = re.fullmatch(r"bytes=(\d+)-", rng or "")
        etag = state.etag.get(path)
        if_range = self.headers.get("If-Range")
        stale = if_range is not None and if_range != etag
        if m and not state.ignore_range and not stale:
            start = int(m.group(1))
            if start >= len(data):
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(data)}")
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        else:
            self.send_response(200)
        body = data[start:]
        self.send_header("Content-Type", "application/octet-stream")
        if etag:
            self.send_header("ETag", etag)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if cut is not None:
            # Announce the full length, send part of it, then hang up.
            self.wfile.write(body[:cut])
            self.wfile.flush()
            self.close_connection = True
            return
        self.wfile.write(body)


@pytest.fixture(autouse=True)
def _no_proxy(monkeypatch: pytest.MonkeyPatch) -> None:
    # A proxy from the environment would send 127.0.0.1 requests elsewhere.
    for var in ("http_proxy", "https_proxy", "all_proxy", "HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(fetch_mod, "DEFAULT_BACKOFF", 0.001)


@pytest.fixture
def server() -> Iterator[tuple[str, ServerState]]:
    state = ServerState(files={"/data/Train400Img.tar.gz": IMG_TGZ, "/data/depth.tgz": DEPTH_TGZ})
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), RangeHandler)
    httpd.daemon_threads = True
    httpd.state = state  # type: ignore[attr-defined]
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05})
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}", state
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(5)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _run(dest: Path, archives: list[Archive], **kw: object) -> Path:
    kw.setdefault("backoff", 0.001)
    return fetch(dest, archives, progress=False, timeout=5.0, **kw)  # type: ignore[arg-type]


def _img(base: str, **kw: object) -> Archive:
    return Archive("Train400Img.tar.gz", f"{base}/data/Train400Img.tar.gz", **kw)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- archive list


def test_default_archive_list() -> None:
    archives = load_archives()
    assert [a.name for a in archives] == [TRAIN_IMG, TRAIN_DEPTH, TEST_IMG, TEST_DEPTH]
    hosts = {
        TRAIN_IMG: "http://cs.stanford.edu/group/reconstruction3d/",
        TRAIN_DEPTH: "http://cs.stanford.edu/group/reconstruction3d/",
        TEST_IMG: "http://www.cs.cornell.edu/~asaxena/learningdepth/",
        TEST_DEPTH: "http://www.cs.cornell.edu/~asaxena/learningdepth/",
    }
    for a in archives:
        # The public evaluation code's host first, the make3d.cs.cornell.edu guess last.
        assert a.urls == (hosts[a.name] + a.name, f"http://make3d.cs.cornell.edu/data/{a.name}")
        assert a.url == a.urls[0]
        assert a.size is None and a.sha256 is None and a.extract
    # Only the flat archive gets a folder of its own.
    assert [a.extract_to for a in archives] == [TRAIN400.image_dir, None, None, None]


def test_base_url_replaces_prefix() -> None:
    archives = load_archives(base_url="http://127.0.0.1:9/mirror/make3d/")
    # Every URL of every archive is rebased; the now-equal URLs are tried once.
    assert [a.urls for a in archives] == [
        (f"http://127.0.0.1:9/mirror/make3d/{a.name}",) for a in archives
    ]
    assert archives[1].url == "http://127.0.0.1:9/mirror/make3d/Train400Depth.tgz"
    assert archives[0].extract_to == TRAIN400.image_dir
    with pytest.raises(ConfigError, match="base-url"):
        load_archives(base_url="ftp://example/")


def test_url_and_urls_keys(tmp_path: Path) -> None:
    path = tmp_path / "archives.yaml"
    path.write_text(
        "- {name: a.tgz, url: 'http://h/a.tgz'}\n"
        "- {name: b.tgz, urls: ['http://h/b.tgz', 'http://g/x/b.tgz'], extract_to: B}\n"
    )
    a, b = load_archives(path)
    assert a.urls == ("http://h/a.tgz",) and a.extract_to is None
    assert b.urls == ("http://h/b.tgz", "http://g/x/b.tgz") and b.extract_to == "B"
    assert Archive("c.tgz", "http://h/c.tgz").urls == ("http://h/c.tgz",)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("archives: [\n", "not valid YAML"),
        ("archives: []\n", "non-empty list"),
        ("- name: a.tgz\n", "'name' and 'url' are required"),
        ("- {name: a.tgz, url: 'http://h/a.tgz', colour: red}\n", "unknown key"),
        ("- {name: a.tgz, url: 'http://h/a.tgz', sha256: abc}\n", "sha256 must be 64 hex"),
        ("- {name: a.tgz, url: 'http://h/a.tgz', size: -1}\n", "size must be"),
        ("- {name: ../a.tgz, url: 'http://h/a.tgz'}\n", "plain file name"),
        ("- {name: a.tgz, url: 'file:///a.tgz'}\n", "not an http"),
        ("- {name: a.tgz, url: 'http://h/a'}\n- {name: a.tgz, url: 'http://h/b'}\n", "duplicate"),
        ("- {name: a.tgz, url: 'http://h/a', urls: ['http://h/b']}\n", "not both"),
        ("- {name: a.tgz, urls: []}\n", "non-empty list of URLs"),
        ("- {name: a.tgz, urls: 'http://h/a'}\n", "non-empty list of URLs"),
        ("- {name: a.tgz, url: ['http://h/a']}\n", "use 'urls' for a list"),
        ("- {name: a.tgz, urls: ['http://h/a', 'ftp://h/a']}\n", "not an http"),
        ("- {name: a.tgz, urls: ['http://h/a', 'http://h/a']}\n", "listed twice"),
        ("- {name: a.tgz, url: 'http://h/a', extract_to: ../up}\n", "plain folder name"),
        ("- {name: a.tgz, url: 'http://h/a', extract_to: A, extract: false}\n", "needs extract"),
    ],
)
def test_bad_archive_list(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "archives.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_archives(path)
    assert str(path) in str(info.value)


def test_missing_archive_list(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read archive list"):
        load_archives(tmp_path / "nope.yaml")


# --------------------------------------------------------------------------- downloads


def test_clean_download_extract_manifest(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    dest = tmp_path / "dest"
    archives = [
        _img(base, size=len(IMG_TGZ), sha256=_sha(IMG_TGZ)),
        Archive("Train400Depth.tgz", f"{base}/data/depth.tgz"),
    ]
    manifest_path = _run(dest, archives)

    assert manifest_path == dest / "manifest.json"
    assert (dest / "Train400Img/img-b.jpg").read_bytes() == b"\xff\xd8fake-jpeg-b"
    assert (dest / "Train400Depth/depth_sph_corr-a.mat").read_bytes() == b"MATLAB 5.0 fake"
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == IMG_TGZ
    assert not list((dest / ".partial").iterdir())

    manifest = json.loads(manifest_path.read_text())
    assert manifest["version"] == fetch_mod.__version__
    img = manifest["archives"]["Train400Img.tar.gz"]
    assert img["url"] == archives[0].url
    assert img["size"] == len(IMG_TGZ)
    assert img["sha256"] == _sha(IMG_TGZ)
    assert img["members"] == 2
    assert img["fetched"]
    assert manifest["archives"]["Train400Depth.tgz"]["sha256"] == _sha(DEPTH_TGZ)
    assert state.ranges("/data/Train400Img.tar.gz") == [None]


def test_resume_after_cut_connection(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    cut = len(IMG_TGZ) // 2
    state.cut_once["/data/Train400Img.tar.gz"] = cut
    dest = tmp_path / "dest"
    _run(dest, [_img(base)], retries=1)

    assert state.ranges("/data/Train400Img.tar.gz") == [None, f"bytes={cut}-"]
    assert _sha((dest / "archives/Train400Img.tar.gz").read_bytes()) == _sha(IMG_TGZ)
    assert (dest / "Train400Img/img-a.jpg").exists()


def test_resume_partial_from_earlier_run(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    dest = tmp_path / "dest"
    (dest / ".partial").mkdir(parents=True)
    (dest / ".partial/Train400Img.tar.gz").write_bytes(IMG_TGZ[:1000])
    _run(dest, [_img(base, sha256=_sha(IMG_TGZ))])
    assert state.ranges("/data/Train400Img.tar.gz") == ["bytes=1000-"]
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == IMG_TGZ


def test_resume_sends_if_range(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    state.etag["/data/Train400Img.tar.gz"] = '"v1"'
    state.cut_once["/data/Train400Img.tar.gz"] = 7000
    dest = tmp_path / "dest"
    _run(dest, [_img(base)], retries=0)
    assert state.ranges("/data/Train400Img.tar.gz") == [None, "bytes=7000-"]
    assert state.if_range == [None, '"v1"']
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == IMG_TGZ
    assert not list((dest / ".partial").iterdir())


def test_resume_of_changed_file_restarts(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    path = "/data/Train400Img.tar.gz"
    # Run 1 is cut off and then the server fails, leaving a partial download behind.
    state.etag[path] = '"v1"'
    state.cut_once[path] = 7000
    state.status_later[path] = 503
    dest = tmp_path / "dest"
    with pytest.raises(DataError, match="HTTP 503"):
        _run(dest, [_img(base)], retries=0)
    assert (dest / ".partial/Train400Img.tar.gz").stat().st_size == 7000
    # Run 2: the file changed on the server; If-Range makes it send the new one whole.
    state.status_later.clear()
    state.files[path], state.etag[path] = DEPTH_TGZ, '"v2"'
    _run(dest, [_img(base)])
    assert state.if_range[-1] == '"v1"'
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == DEPTH_TGZ


def test_partial_already_complete_gets_416(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    dest = tmp_path / "dest"
    (dest / ".partial").mkdir(parents=True)
    (dest / ".partial/Train400Img.tar.gz").write_bytes(IMG_TGZ)
    _run(dest, [_img(base)])
    assert state.ranges("/data/Train400Img.tar.gz") == [f"bytes={len(IMG_TGZ)}-"]
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == IMG_TGZ


def test_server_ignores_range(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    state.ignore_range = True
    state.cut_once["/data/Train400Img.tar.gz"] = 5000
    dest = tmp_path / "dest"
    _run(dest, [_img(base, sha256=_sha(IMG_TGZ))], retries=1)
    # The resume asked for a range, got 200 with the whole file, and restarted from zero.
    assert state.ranges("/data/Train400Img.tar.gz") == [None, "bytes=5000-"]
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == IMG_TGZ


def test_connection_always_cut_gives_up(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    state.ignore_range = True  # no progress is ever kept, so the retry budget runs out
    state.cut_always["/data/Train400Img.tar.gz"] = 5000
    with pytest.raises(DataError, match=r"Train400Img\.tar\.gz.*connection closed"):
        _run(tmp_path / "dest", [_img(base)], retries=2)
    # The first attempt made progress (0 -> 5000 bytes); then 1 + 2 retries that made none.
    assert len(state.ranges("/data/Train400Img.tar.gz")) == 4


def test_server_error_retries_then_fails(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    state.status["/data/Train400Img.tar.gz"] = 500
    with pytest.raises(DataError) as info:
        _run(tmp_path / "dest", [_img(base)], retries=2)
    msg = str(info.value)
    assert f"{base}/data/Train400Img.tar.gz" in msg and "HTTP 500" in msg
    assert len(state.ranges("/data/Train400Img.tar.gz")) == 3


def test_not_found_fails_without_retry(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    url = f"{base}/data/missing.tgz"
    with pytest.raises(DataError, match=r"HTTP 404") as info:
        _run(tmp_path / "dest", [Archive("missing.tgz", url)], retries=3)
    assert url in str(info.value)
    assert len(state.requests) == 1


def test_connection_refused(tmp_path: Path) -> None:
    # Bind a port and close it again so nothing listens there.
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/x.tgz"
    with pytest.raises(DataError, match=re.escape(url)):
        _run(tmp_path / "dest", [Archive("x.tgz", url)], retries=1)


def test_sha256_mismatch(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, _ = server
    wrong = "0" * 64
    dest = tmp_path / "dest"
    with pytest.raises(DataError) as info:
        _run(dest, [_img(base, sha256=wrong)])
    msg = str(info.value)
    assert "Train400Img.tar.gz" in msg and wrong in msg and _sha(IMG_TGZ) in msg
    assert not (dest / "archives/Train400Img.tar.gz").exists()
    assert not (dest / ".partial/Train400Img.tar.gz").exists()
    assert not (dest / "Train400Img").exists()


def test_size_mismatch(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, _ = server
    with pytest.raises(DataError, match=rf"reports {len(IMG_TGZ)} bytes.*expects 12"):
        _run(tmp_path / "dest", [_img(base, size=12)])


def test_corrupt_archive_removed(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    state.files["/data/bad.tar.gz"] = b"this is not a gzip file at all" * 10
    dest = tmp_path / "dest"
    archive = Archive("bad.tar.gz", f"{base}/data/bad.tar.gz")
    with pytest.raises(DataError, match=r"bad\.tar\.gz.*not a valid tar/gzip archive"):
        _run(dest, [archive])
    assert not (dest / "archives/bad.tar.gz").exists()
    # A re-run downloads it again rather than trusting the bad file.
    state.files["/data/bad.tar.gz"] = DEPTH_TGZ
    _run(dest, [archive])
    assert len(state.ranges("/data/bad.tar.gz")) == 2
    assert (dest / "Train400Depth/depth_sph_corr-a.mat").exists()


def test_truncated_gzip_is_corrupt(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    state.files["/data/trunc.tgz"] = IMG_TGZ[: len(IMG_TGZ) // 2]
    dest = tmp_path / "dest"
    with pytest.raises(DataError, match="not a valid tar/gzip archive"):
        _run(dest, [Archive("trunc.tgz", f"{base}/data/trunc.tgz")])
    assert not (dest / "archives/trunc.tgz").exists()
    # Refused as it arrives (the whole stream is read), so no manifest entry was ever made.
    manifest = dest / "manifest.json"
    assert not manifest.exists() or "trunc.tgz" not in json.loads(manifest.read_text())["archives"]


# --------------------------------------------------------------------------- damaged streams

_DAMAGED_MEMBER = "Train400Depth/depth_sph_corr-a.mat"
_DAMAGED_DATA = b"MATLAB 5.0 fake" + _NOISE
# The archive to damage: incompressible data, then a small member that compresses well. Sized
# so the tar's last 10 KiB record leaves ~6 KiB of padding after the end-of-archive block
# tarfile stops at: xz checks its block as soon as it decodes the block's end, which tarfile's
# 8 KiB read-ahead reaches when less is left (gzip and bz2 never check on their own).
_DAMAGED_MEMBERS = {_DAMAGED_MEMBER: _DAMAGED_DATA, "Train400Depth/b.txt": b"0.5 " * 1000}
# kind -> (archive name, tarfile write mode, what the decompressor says about the flipped bit)
_DAMAGE_KINDS = {
    "gz-data": ("depth.tgz", "w:gz", "CRC check failed"),
    "gz-crc": ("depth.tgz", "w:gz", "CRC check failed"),
    "gz-isize": ("depth.tgz", "w:gz", "Incorrect length of data produced"),
    "bz2-data": ("depth.tar.bz2", "w:bz2", "Invalid data stream"),
    "xz-data": ("depth.tar.xz", "w:xz", "Corrupt input data"),
}


def _flip(blob: bytes, pos: int) -> bytes:
    bad = bytearray(blob)
    bad[pos] ^= 0x04
    return bytes(bad)


@functools.cache
def _damaged(kind: str) -> tuple[str, bytes, bytes]:
    """(archive name, intact archive, the archive with one bit flipped) for ``kind``.

    The archive holds :data:`_DAMAGED_MEMBERS`, padded to 10 KiB records as ``tar`` writes it.
    ``gz-crc``/``gz-isize`` flip a bit of the gzip trailer's CRC-32/length; ``*-data`` one
    inside the compressed data,
    at the first byte from the middle on where the tar's member list still reads without an
    error, i.e. where tarfile alone notices nothing before extracting (bz2, whose flips scramble
    the rest of the block, then lists the first member only).
    """
    name, mode, _ = _DAMAGE_KINDS[kind]
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode=mode) as tf:
        for member, data in _DAMAGED_MEMBERS.items():
            info = tarfile.TarInfo(member)
            info.size, info.mode = len(data), 0o644
            tf.addfile(info, io.BytesIO(data))
    good = buf.getvalue()
    if kind == "gz-crc":
        return name, good, _flip(good, len(good) - 8)
    if kind == "gz-isize":
        return name, good, _flip(good, len(good) - 4)
    for pos in range(len(good) // 2, len(good) - 64):
        bad = _flip(good, pos)
        try:
            with tarfile.open(fileobj=io.BytesIO(bad), mode="r:*") as tf:
                names = tf.getnames()
        except Exception:  # tarfile notices this flip: try the next byte
            continue
        if names[:1] == [_DAMAGED_MEMBER]:
            return name, good, bad
    raise AssertionError(f"no flip in {kind} that tarfile's member list misses")


def _assert_unpacked(dest: Path) -> None:
    for member, data in _DAMAGED_MEMBERS.items():
        assert (dest / member).read_bytes() == data


_KINDS = pytest.mark.parametrize("kind", list(_DAMAGE_KINDS))


@_KINDS
def test_damaged_stream_refused_on_download(
    tmp_path: Path, server: tuple[str, ServerState], kind: str
) -> None:
    base, state = server
    name, good, bad = _damaged(kind)
    state.files[f"/data/{name}"] = bad
    dest = tmp_path / "dest"
    archive = Archive(name, f"{base}/data/{name}")
    with pytest.raises(DataError) as info:
        _run(dest, [archive])
    msg = str(info.value)
    assert msg.startswith(f"{name}: no URL gave the archive"), msg
    assert "not a valid tar/gzip archive" in msg and _DAMAGE_KINDS[kind][2] in msg, msg
    # Nothing of it kept: no member unpacked, no archive, no partial download.
    assert not (dest / "Train400Depth").exists()
    assert not (dest / "archives" / name).exists()
    assert not (dest / ".partial" / name).exists()
    # The intact archive still unpacks, byte for byte.
    state.files[f"/data/{name}"] = good
    _run(dest, [archive])
    _assert_unpacked(dest)
    assert (dest / "archives" / name).read_bytes() == good


def test_damaged_stream_tries_next_url(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    name, good, bad = _damaged("gz-data")
    state.files[f"/flipped/{name}"] = bad
    state.files[f"/data/{name}"] = good
    urls = [f"{base}/flipped/{name}", f"{base}/data/{name}"]
    dest = tmp_path / "dest"
    entry = json.loads(_run(dest, [Archive(name, urls)]).read_text())["archives"][name]
    assert entry["url"] == urls[1]
    failed = entry["failed_urls"]
    assert [f["url"] for f in failed] == urls[:1]
    assert "not a valid tar/gzip archive (CRC check failed" in failed[0]["error"]
    assert entry["sha256"] == _sha(good)
    _assert_unpacked(dest)


@_KINDS
def test_damaged_archive_on_disk_refused(
    tmp_path: Path, server: tuple[str, ServerState], kind: str
) -> None:
    """An archive already in DEST/archives (copied there, or kept by an older version) with no
    hash to vouch for it goes straight to extraction, which must check the stream first."""
    base, state = server
    name, good, bad = _damaged(kind)
    dest = tmp_path / "dest"
    final = dest / "archives" / name
    final.parent.mkdir(parents=True)
    final.write_bytes(bad)
    archive = Archive(name, f"{base}/data/{name}")
    with pytest.raises(DataError) as info:
        _run(dest, [archive])
    msg = str(info.value)
    assert msg.startswith(f"{name}: {final} is not a valid tar/gzip archive ("), msg
    assert _DAMAGE_KINDS[kind][2] in msg and "it was removed" in msg, msg
    assert state.requests == []
    assert not final.exists()
    assert not (dest / "Train400Depth").exists()  # refused before anything was written
    assert not (dest / ".extracted" / f"{name}.json").exists()
    # Run again: downloaded afresh and unpacked, byte for byte.
    state.files[f"/data/{name}"] = good
    _run(dest, [archive])
    _assert_unpacked(dest)


def test_damaged_archive_not_extracted_is_refused(
    tmp_path: Path, server: tuple[str, ServerState]
) -> None:
    base, _ = server
    name, _, bad = _damaged("gz-crc")
    final = tmp_path / "dest" / "archives" / name
    final.parent.mkdir(parents=True)
    final.write_bytes(bad)
    with pytest.raises(DataError, match=rf"{re.escape(name)}: .* \(CRC check failed .*removed"):
        _run(tmp_path / "dest", [Archive(name, f"{base}/data/{name}", extract=False)])
    assert not final.exists()


def test_zip_archive_is_refused(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    """Only tar archives are read (:mod:`tarfile`), so a zip, whose members carry CRCs of
    their own, is never unpacked at all: refused as not a tar archive, nothing written."""
    base, state = server
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(_DAMAGED_MEMBER, _DAMAGED_DATA)
    state.files["/data/depth.zip"] = buf.getvalue()
    dest = tmp_path / "dest"
    with pytest.raises(DataError, match=r"depth\.zip: no URL.*not a valid tar/gzip archive"):
        _run(dest, [Archive("depth.zip", f"{base}/data/depth.zip")])
    assert not (dest / "Train400Depth").exists()
    assert not (dest / "archives/depth.zip").exists()


def _link(name: str, target: str, kind: bytes) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type = kind
    info.linkname = target
    return info


@pytest.mark.parametrize(
    "bad",
    [
        tarfile.TarInfo("../evil"),
        tarfile.TarInfo("Train400Img/../../evil"),
        tarfile.TarInfo("/tmp/make3d-fetch-test-evil"),
        _link("Train400Img/evil", "../../evil", tarfile.SYMTYPE),
        _link("Train400Img/evil", "/etc/passwd", tarfile.SYMTYPE),
        _link("Train400Img/evil", "../evil", tarfile.LNKTYPE),
    ],
    ids=["dotdot", "nested-dotdot", "absolute", "symlink-out", "symlink-abs", "hardlink-out"],
)
@pytest.mark.parametrize("with_filter", [True, False], ids=["data-filter", "manual-only"])
def test_path_traversal_refused(
    tmp_path: Path,
    server: tuple[str, ServerState],
    monkeypatch: pytest.MonkeyPatch,
    bad: tarfile.TarInfo,
    with_filter: bool,
) -> None:
    base, state = server
    if not with_filter:  # as on Python < 3.11.4, which has no extraction filters
        monkeypatch.setattr(fetch_mod, "_FILTER", {})
    good = tarfile.TarInfo("Train400Img/ok.jpg")
    state.files["/data/evil.tgz"] = make_tar_gz_raw([good, bad])
    dest = tmp_path / "dest"
    dest.mkdir()
    before = set(tmp_path.iterdir())
    with pytest.raises(DataError, match=r"evil\.tgz.*refusing member") as info:
        _run(dest, [Archive("evil.tgz", f"{base}/data/evil.tgz")])
    assert bad.name in str(info.value)
    assert set(tmp_path.iterdir()) == before
    assert not Path("/tmp/make3d-fetch-test-evil").exists()
    # Checked before writing anything: not even the good member was extracted.
    assert not (dest / "Train400Img").exists()


def test_safe_link_inside_allowed(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    infos = [tarfile.TarInfo("Top/a.txt"), _link("Top/b.txt", "a.txt", tarfile.SYMTYPE)]
    state.files["/data/links.tgz"] = make_tar_gz_raw(infos)
    dest = tmp_path / "dest"
    _run(dest, [Archive("links.tgz", f"{base}/data/links.tgz")])
    assert (dest / "Top/b.txt").read_bytes() == b"bad"


def test_second_run_is_a_no_op(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    dest = tmp_path / "dest"
    archives = [_img(base), Archive("Train400Depth.tgz", f"{base}/data/depth.tgz")]
    _run(dest, archives)
    n = len(state.requests)
    # A marker says "extracted": an edited file must survive the second run untouched.
    edited = dest / "Train400Img/img-b.jpg"
    edited.write_bytes(b"edited")
    first = json.loads((dest / "manifest.json").read_text())

    _run(dest, archives)
    assert len(state.requests) == n
    assert edited.read_bytes() == b"edited"
    second = json.loads((dest / "manifest.json").read_text())
    assert second["archives"] == first["archives"]


def test_tampered_archive_is_fetched_again(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    dest = tmp_path / "dest"
    _run(dest, [_img(base)])
    (dest / "archives/Train400Img.tar.gz").write_bytes(b"tampered")
    _run(dest, [_img(base)])
    assert len(state.ranges("/data/Train400Img.tar.gz")) == 2
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == IMG_TGZ


def test_no_extract(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, _ = server
    dest = tmp_path / "dest"
    manifest = json.loads(_run(dest, [_img(base, extract=False)]).read_text())
    assert not (dest / "Train400Img").exists()
    assert manifest["archives"]["Train400Img.tar.gz"]["members"] is None


def test_check_member_unit() -> None:
    root = os.path.realpath("/srv/dest")
    fetch_mod._check_member(tarfile.TarInfo("A/b.jpg"), root, "x")
    dev = tarfile.TarInfo("A/dev")
    dev.type = tarfile.CHRTYPE
    with pytest.raises(DataError, match="device"):
        fetch_mod._check_member(dev, root, "x")
    with pytest.raises(DataError, match="absolute"):
        fetch_mod._check_member(tarfile.TarInfo("C:/win"), root, "x")


# --------------------------------------------------------------------------- command line


def _archives_yaml(tmp_path: Path, base: str) -> Path:
    path = tmp_path / "archives.yaml"
    path.write_text(
        "archives:\n"
        f"  - name: Train400Img.tar.gz\n    url: {base}/data/Train400Img.tar.gz\n"
        f"    sha256: {_sha(IMG_TGZ)}\n"
        "  - name: Train400Depth.tgz\n    url: http://unreachable.invalid/x/depth.tgz\n"
    )
    return path


def test_cli_fetch(
    tmp_path: Path, server: tuple[str, ServerState], capsys: pytest.CaptureFixture[str]
) -> None:
    base, _ = server
    dest = tmp_path / "dest"
    yaml_path = _archives_yaml(tmp_path, base)
    argv = ["data", "fetch", "--dest", str(dest), "--archives", str(yaml_path)]
    # --base-url points the second entry at the test server too.
    assert main([*argv, "--base-url", f"{base}/data"]) == 0
    out = capsys.readouterr().out
    assert "manifest:" in out and _sha(IMG_TGZ) in out
    assert (dest / "Train400Depth/depth_sph_corr-a.mat").exists()


def test_cli_fetch_server_error(
    tmp_path: Path, server: tuple[str, ServerState], capsys: pytest.CaptureFixture[str]
) -> None:
    base, state = server
    state.status["/data/Train400Img.tar.gz"] = 503
    yaml_path = _archives_yaml(tmp_path, base)
    argv = ["data", "fetch", "--dest", str(tmp_path / "d"), "--archives", str(yaml_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert "HTTP 503" in err[0] and f"{base}/data/Train400Img.tar.gz" in err[0]


# --------------------------------------------------------------------------- URL lists


def test_next_url_after_404_and_refused(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    import socket

    base, state = server
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        refused = f"http://127.0.0.1:{s.getsockname()[1]}/x/Train400Img.tar.gz"
    urls = [f"{base}/dead/Train400Img.tar.gz", refused, f"{base}/data/Train400Img.tar.gz"]
    dest = tmp_path / "dest"
    manifest = json.loads(_run(dest, [Archive("Train400Img.tar.gz", urls)], retries=1).read_text())
    entry = manifest["archives"]["Train400Img.tar.gz"]
    assert entry["url"] == urls[2]
    assert [f["url"] for f in entry["failed_urls"]] == urls[:2]
    assert entry["failed_urls"][0]["error"] == "answered HTTP 404 Not Found"
    assert "cannot connect" in entry["failed_urls"][1]["error"]
    assert [p for p, _ in state.requests] == [
        "/dead/Train400Img.tar.gz",
        "/data/Train400Img.tar.gz",
    ]
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == IMG_TGZ


def test_every_url_failing_names_each(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    state.status["/gone/a.tgz"] = 410
    state.status["/busy/a.tgz"] = 503
    urls = [f"{base}/dead/a.tgz", f"{base}/gone/a.tgz", f"{base}/busy/a.tgz"]
    with pytest.raises(DataError) as info:
        _run(tmp_path / "dest", [Archive("a.tgz", urls)], retries=1)
    msg = str(info.value)
    assert msg.startswith("a.tgz: no URL gave the archive (3 tried): ")
    assert f"{urls[0]} answered HTTP 404" in msg
    assert f"{urls[1]} answered HTTP 410" in msg
    assert f"{urls[2]} failed after 1 retries (HTTP 503" in msg
    assert "\n" not in msg  # one line for the command line's "error:" output
    # 404 and 410 are final at once; the 503 is retried.
    assert [p for p, _ in state.requests] == ["/dead/a.tgz", "/gone/a.tgz", *["/busy/a.tgz"] * 2]


def test_wrong_bytes_on_first_url_tries_next(
    tmp_path: Path, server: tuple[str, ServerState]
) -> None:
    base, state = server
    state.files["/stale/Train400Img.tar.gz"] = DEPTH_TGZ
    urls = [f"{base}/stale/Train400Img.tar.gz", f"{base}/data/Train400Img.tar.gz"]
    dest = tmp_path / "dest"
    archive = Archive("Train400Img.tar.gz", urls, sha256=_sha(IMG_TGZ))
    entry = json.loads(_run(dest, [archive]).read_text())["archives"]["Train400Img.tar.gz"]
    assert entry["url"] == urls[1]
    assert _sha(DEPTH_TGZ) in entry["failed_urls"][0]["error"]
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == IMG_TGZ


def test_html_page_instead_of_archive_tries_next(
    tmp_path: Path, server: tuple[str, ServerState]
) -> None:
    base, state = server
    state.files["/moved/Train400Img.tar.gz"] = b"<!DOCTYPE html><title>Page moved</title>"
    urls = [f"{base}/moved/Train400Img.tar.gz", f"{base}/data/Train400Img.tar.gz"]
    dest = tmp_path / "dest"
    entry = json.loads(_run(dest, [Archive("Train400Img.tar.gz", urls)]).read_text())["archives"]
    failed = entry["Train400Img.tar.gz"]["failed_urls"]
    assert failed[0]["url"] == urls[0] and "not a valid tar/gzip archive" in failed[0]["error"]
    assert "<!DOCTYPE" in failed[0]["error"]
    assert (dest / "Train400Img/img-b.jpg").exists()


def test_partial_from_another_url_restarts(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    dest = tmp_path / "dest"
    (dest / ".partial").mkdir(parents=True)
    (dest / ".partial/Train400Img.tar.gz").write_bytes(b"bytes from elsewhere")
    meta = {"url": "http://elsewhere.invalid/Train400Img.tar.gz", "validator": None}
    (dest / ".partial/Train400Img.tar.gz.meta.json").write_text(json.dumps(meta))
    _run(dest, [_img(base)])
    assert state.ranges("/data/Train400Img.tar.gz") == [None]  # no Range: not spliced
    assert (dest / "archives/Train400Img.tar.gz").read_bytes() == IMG_TGZ


# --------------------------------------------------------------------------- Make3D shapes


def _make3d_list(tmp_path: Path, base: str, prefixes: tuple[str, ...] = ("dead", "live")) -> Path:
    """The default archive list with each archive's URLs under ``base``/<prefix>/, in order."""
    entries = []
    for a in load_archives():
        entry: dict[str, object] = {
            "name": a.name,
            "urls": [f"{base}/{p}/{a.name}" for p in prefixes],
        }
        if a.extract_to:
            entry["extract_to"] = a.extract_to
        entries.append(entry)
    path = tmp_path / "make3d-test-archives.yaml"
    path.write_text(json.dumps({"archives": entries}, indent=1))  # JSON is YAML
    return path


def _serve(state: ServerState, blobs: dict[str, bytes], prefix: str = "live") -> None:
    state.files.update({f"/{prefix}/{name}": data for name, data in blobs.items()})


def test_make3d_archives_real_shapes(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    blobs = build_make3d_archives(tmp_path / "src")
    _serve(state, blobs)  # nothing under /dead/: it answers 404 for everything
    dest = tmp_path / "make3d"
    manifest_path = _run(dest, load_archives(_make3d_list(tmp_path, base)))
    manifest = json.loads(manifest_path.read_text())

    # Fallback: each archive was asked of the dead host first, then fetched from the live one.
    paths = [p for p, _ in state.requests]
    for name, data in blobs.items():
        assert paths.index(f"/dead/{name}") < paths.index(f"/live/{name}")
        entry = manifest["archives"][name]
        assert entry["url"] == f"{base}/live/{name}"
        assert entry["failed_urls"] == [
            {"url": f"{base}/dead/{name}", "error": "answered HTTP 404 Not Found"}
        ]
        assert (entry["size"], entry["sha256"]) == (len(data), _sha(data))
    assert manifest["fetched"] == list(blobs)

    # The real shapes on disk: the flat archive in its own folder, the others as they are.
    assert sorted(p.name for p in (dest / TRAIN400.image_dir).glob("img-*.jpg")) == sorted(
        f"img-{s}.jpg" for s in TRAIN_STEMS
    )
    assert not list(dest.glob("img-*"))
    assert len(list((dest / TRAIN400.depth_dir).glob("depth_sph_corr-*.mat"))) == len(TRAIN_STEMS)
    assert len(list((dest / TEST134.image_dir).glob("img-*.jpg"))) == len(TEST_STEMS)
    assert len(list((dest / TEST134.depth_dir).glob("depth_sph_corr-*.mat"))) == len(TEST_STEMS)
    assert manifest["archives"][TRAIN_IMG]["into"] == TRAIN400.image_dir
    assert manifest["archives"][TEST_DEPTH]["into"] == "."

    dataset = open_dataset(dest)
    assert dataset.stems("train400") == sorted(TRAIN_STEMS)
    assert dataset.stems("test134") == sorted(TEST_STEMS)

    # Pair counts per set, against the real sizes (these tiny sets are short of them).
    train, test = manifest["sets"]["train400"], manifest["sets"]["test134"]
    assert (train["expected"], train["found"], train["images"], train["depths"]) == (400, 4, 4, 4)
    assert (test["expected"], test["found"], test["images"], test["depths"]) == (134, 3, 3, 3)
    assert train["image_archives"] == [TRAIN_IMG] and train["depth_archives"] == [TRAIN_DEPTH]
    assert test["image_archives"] == [TEST_IMG] and test["depth_archives"] == [TEST_DEPTH]
    assert not train["complete"] and not test["complete"]
    assert manifest["archives"][TEST_DEPTH]["files"] == {"test134": {"images": 0, "depths": 3}}

    # A second run asks nothing and finds the same.
    n = len(state.requests)
    again = json.loads(_run(dest, load_archives(_make3d_list(tmp_path, base))).read_text())
    assert len(state.requests) == n
    assert again["archives"] == manifest["archives"] and again["sets"] == manifest["sets"]


def test_pair_counts_reported(
    tmp_path: Path, server: tuple[str, ServerState], monkeypatch: pytest.MonkeyPatch
) -> None:
    base, state = server
    # Pretend Train400 has as many pairs as written, so its count matches; Test134 lacks one.
    monkeypatch.setattr(TRAIN400, "size", len(TRAIN_STEMS))
    dropped = TEST_STEMS[1]
    _serve(state, build_make3d_archives(tmp_path / "src", drop_test_depth={dropped}))
    manifest_path = _run(tmp_path / "make3d", load_archives(_make3d_list(tmp_path, base)))
    manifest = json.loads(manifest_path.read_text())
    train, test = manifest["sets"]["train400"], manifest["sets"]["test134"]
    assert train["complete"] and train["found"] == train["expected"] == len(TRAIN_STEMS)
    assert (test["expected"], test["found"], test["images"], test["depths"]) == (134, 2, 3, 2)
    assert test["images_without_depth"] == [dropped] and test["depths_without_image"] == []

    lines = fetch_report(manifest)
    assert "train400: 4 images, 4 depth files, 4 pairs (as expected)" in lines
    assert "test134: 3 images, 2 depth files, 2 pairs: expected 134, found 2 (-132)" in lines
    assert f"  1 image(s) without depth: {dropped}" in lines
    img = manifest["archives"][TRAIN_IMG]
    assert (
        f"{TRAIN_IMG}: {img['size']} bytes, sha256 {img['sha256']}, "
        f"from {base}/live/{TRAIN_IMG}, {len(TRAIN_STEMS)} members"
    ) in lines
    assert f"  tried first: {base}/dead/{TRAIN_IMG} answered HTTP 404 Not Found" in lines


def test_truncated_test134_jpeg(tmp_path: Path, server: tuple[str, ServerState]) -> None:
    base, state = server
    bad = "op1-p-282t000"  # the Test134 image public evaluation code drops as corrupt
    _serve(state, build_make3d_archives(tmp_path / "src", truncate_test={bad}))
    dest = tmp_path / "make3d"
    manifest = json.loads(_run(dest, load_archives(_make3d_list(tmp_path, base))).read_text())
    # The archive is fine; the file inside is not: fetching succeeds and counts the file.
    assert manifest["sets"]["test134"]["found"] == len(TEST_STEMS)
    bad_file = dest / TEST134.image_dir / f"img-{bad}.jpg"
    with pytest.raises(DataError, match="truncated JPEG") as info:
        open_dataset(dest)
    assert str(bad_file) in str(info.value)
    dataset = open_dataset(dest, on_bad="skip")
    assert dataset.stems("test134") == sorted(s for s in TEST_STEMS if s != bad)
    assert dataset.stems("train400") == sorted(TRAIN_STEMS)
    assert "truncated JPEG" in dataset.missing("test134")[bad]


def test_flat_archive_already_in_its_folder(
    tmp_path: Path, server: tuple[str, ServerState]
) -> None:
    base, state = server
    blobs = build_make3d_archives(tmp_path / "src", nested_train_images=True)
    _serve(state, {TRAIN_IMG: blobs[TRAIN_IMG]})
    dest = tmp_path / "make3d"
    archive = Archive(TRAIN_IMG, f"{base}/live/{TRAIN_IMG}", extract_to=TRAIN400.image_dir)
    manifest = json.loads(_run(dest, [archive]).read_text())
    assert len(list((dest / TRAIN400.image_dir).glob("img-*.jpg"))) == len(TRAIN_STEMS)
    assert not (dest / TRAIN400.image_dir / TRAIN400.image_dir).exists()
    assert manifest["archives"][TRAIN_IMG]["into"] == "."
    assert manifest["sets"]["train400"]["images"] == len(TRAIN_STEMS)


def test_pin_round_trip(
    tmp_path: Path, server: tuple[str, ServerState], capsys: pytest.CaptureFixture[str]
) -> None:
    base, state = server
    blobs = build_make3d_archives(tmp_path / "src")
    _serve(state, blobs)
    list_path = _make3d_list(tmp_path, base)
    pin = tmp_path / "pinned.yaml"
    assert cli_fetch(tmp_path / "first", archives_file=list_path, pin=pin) == 0
    out = capsys.readouterr().out
    assert f"pinned: {pin}" in out and "manifest:" in out
    assert "test134: 3 images, 3 depth files, 3 pairs: expected 134, found 3 (-131)" in out

    pinned = load_archives(pin)
    assert [a.name for a in pinned] == list(blobs)
    for a in pinned:
        assert a.urls == (f"{base}/live/{a.name}", f"{base}/dead/{a.name}")  # used URL first
        assert (a.size, a.sha256) == (len(blobs[a.name]), _sha(blobs[a.name]))
    assert [a.extract_to for a in pinned] == [TRAIN400.image_dir, None, None, None]
    assert pin_archives(tmp_path / "first/manifest.json", tmp_path / "again.yaml", pinned)

    # The pinned list fetches the same bytes, straight from the URL that worked.
    n = len(state.requests)
    json.loads(_run(tmp_path / "second", pinned).read_text())
    assert {p for p, _ in state.requests[n:]} == {f"/live/{name}" for name in blobs}
    assert open_dataset(tmp_path / "second").subsets() == {"train400": 4, "test134": 3}

    # Other bytes behind the same URL are refused: of another size, or of the same size.
    _serve(state, {TEST_DEPTH: blobs[TRAIN_DEPTH]})
    with pytest.raises(DataError, match=rf"{TEST_DEPTH}: no URL gave the archive.*expects"):
        _run(tmp_path / "third", pinned)
    tampered = bytearray(blobs[TEST_DEPTH])
    tampered[len(tampered) // 2] ^= 0xFF
    _serve(state, {TEST_DEPTH: bytes(tampered)})
    with pytest.raises(DataError) as info:
        _run(tmp_path / "third", pinned)
    msg = str(info.value)
    assert msg.startswith(f"{TEST_DEPTH}: no URL gave the archive (2 tried)")
    assert f"SHA-256 {_sha(bytes(tampered))}" in msg and _sha(blobs[TEST_DEPTH]) in msg
    assert f"{base}/dead/{TEST_DEPTH} answered HTTP 404" in msg
    assert not (tmp_path / "third/archives" / TEST_DEPTH).exists()


def test_pin_needs_a_manifest(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not a fetch manifest"):
        pin_archives(tmp_path / "manifest.json", tmp_path / "pin.yaml", load_archives())
    (tmp_path / "manifest.json").write_text(json.dumps({"archives": {}}))
    with pytest.raises(DataError, match=f"cannot pin {TRAIN_IMG}"):
        pin_archives(tmp_path / "manifest.json", tmp_path / "pin.yaml", load_archives())


# --------------------------------------------------------------------------- end to end


@pytest.mark.slow
def test_fetched_archives_run_both_protocols(
    tmp_path: Path, server: tuple[str, ServerState]
) -> None:
    """The four archives in their real shapes, served on loopback, fetched, then both protocols
    run on them: a corrupt Test134 JPEG is left out and named, a duplicate copy is one pair."""
    import shutil

    from replication.config import compose_plain
    from replication.experiment import run_experiment

    base, state = server
    bad = "op1-p-282t000"
    train = [f"op9-p-{i:03d}t000" for i in range(12)]
    blobs = build_make3d_archives(
        tmp_path / "src",
        train_stems=train,
        truncate_test={bad},
        image_shape=(90, 60),
        grid_shape=(6, 8),
    )
    _serve(state, blobs)
    dest = tmp_path / "make3d"
    _run(dest, load_archives(_make3d_list(tmp_path, base)))
    # the same Train400 image copied beside the folders (identical bytes): one pair, noted
    shutil.copy2(dest / TRAIN400.image_dir / f"img-{train[0]}.jpg", dest / f"img-{train[0]}.jpg")

    def run(overrides: list[str], out: str) -> dict:
        cfg = compose_plain(
            ["dataset=make3d", f"dataset.root={dest}", "dataset.on_bad=skip", "cue=haze",
             f"cache_dir={tmp_path / 'cache'}", "progress=false", "workers=1", *overrides]
        )  # fmt: skip
        m = run_experiment(cfg, tmp_path / out)
        assert json.loads((tmp_path / out / "metrics.json").read_text())["split"] == m["split"]
        return m

    papers = run(["split.n_train=8", "split.n_test=4", "split.seed=1"], "papers")
    assert papers["protocol"] == "random" and papers["n_train"] + papers["n_test"] == 12
    assert {r["set"] for r in papers["per_image"]} == {"train400"}
    dup = [w for w in papers["warnings"] if w["stem"] == train[0]]
    assert len(dup) == 1 and "used once" in dup[0]["reason"], papers["warnings"]

    bench = run(["split=train400_test134"], "test134")
    assert bench["protocol"] == "train400_test134"
    assert (bench["n_train"], bench["n_test"]) == (12, len(TEST_STEMS) - 1)
    assert {r["set"] for r in bench["per_image"]} == {"test134"}
    assert bench["split"]["test_expected"] == 134
    # every Test134 name not used is named with its reason: the corrupt one, and (these archives
    # are tiny) the 131 the download lacks
    left_out = {x["stem"]: x["reason"] for x in bench["split"]["left_out"]}
    assert len(left_out) == 134 - bench["n_test"] and "truncated JPEG" in left_out[bad]
    assert sum("truncated" in r for r in left_out.values()) == 1
    assert bad not in {r["stem"] for r in bench["per_image"]}
    assert np.isfinite(bench["metrics"]["all"]["c1_rel"])


@pytest.mark.parametrize("tail", [b"\0" * 512, b"\nSIGNATURE v1\n"])
def test_bytes_after_the_gzip_stream_are_ignored_as_gzip_does(
    tmp_path: Path, server: tuple[str, ServerState], tail: bytes, caplog: pytest.LogCaptureFixture
) -> None:
    """Zero padding or a few other bytes after a .tgz's last gzip member (``gzip -t`` warns
    "trailing garbage ignored"): every member before them passed its checks, so the archive
    unpacks; other bytes are named in a warning."""
    base, state = server
    name, good, _ = _damaged("gz-data")
    state.files[f"/data/{name}"] = good + tail
    dest = tmp_path / "dest"
    with caplog.at_level("WARNING"):
        _run(dest, [Archive(name, f"{base}/data/{name}")])
    _assert_unpacked(dest)
    warned = [r for r in caplog.records if "after the end of its gzip stream" in r.getMessage()]
    assert bool(warned) == (tail.strip(b"\0") != b"")
