"""Tests of replication.data.fetch against a real HTTP server on 127.0.0.1."""

from __future__ import annotations

import hashlib
import io
import json
import os
import random
import re
import tarfile
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from replication.cli import main
from replication.data import fetch as fetch_mod
from replication.data.fetch import Archive, fetch, load_archives
from replication.errors import ConfigError, DataError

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
    assert [a.name for a in archives] == [
        "Train400Img.tar.gz",
        "Train400Depth.tgz",
        "Test134.tar.gz",
        "Test134Depth.tar.gz",
    ]
    for a in archives:
        parts = urlsplit(a.url)
        assert parts.netloc == "make3d.cs.cornell.edu"
        assert parts.path == f"/data/{a.name}"
        assert a.size is None and a.sha256 is None and a.extract


def test_base_url_replaces_prefix() -> None:
    archives = load_archives(base_url="http://127.0.0.1:9/mirror/make3d/")
    assert archives[1].url == "http://127.0.0.1:9/mirror/make3d/Train400Depth.tgz"
    with pytest.raises(ConfigError, match="base-url"):
        load_archives(base_url="ftp://example/")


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
    assert "trunc.tgz" not in json.loads((dest / "manifest.json").read_text())["archives"]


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
