"""Tests of replication.data.validate: per-file checks and the verify command."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from replication.cli import main as cli_main
from replication.cli import verify as verify_main
from replication.data.validate import (
    FileProblem,
    check_image_file,
    decode_image,
    image_is_grayscale,
    image_marker_problem,
    majority,
    read_categories,
)
from replication.errors import DataError
from tests.make3d_fixtures import STEMS, truncate, write_categories, write_dataset, write_image

# --- markers and headers ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("head", "tail", "expected"),
    [
        (b"\xff\xd8\xff\xe0", b"..\xff\xd9", None),
        (b"\xff\xd8\xff\xe0", b"\xff\xd9\x00\x00 \n", None),  # padding after EOI
        (b"\xff\xd8\xff\xe0", b"\xff\xd9\x12", "truncated JPEG"),
        (b"\x89PNG\r\n\x1a\n", b"\x00\x00\x00\x00IEND\xaeB`\x82", None),
        (b"\x89PNG\r\n\x1a\n", b"IDAT....", "truncated PNG"),
        (b"GIF89a", b"", "not a JPEG or PNG"),
        (b"", b"", "empty file"),
    ],
)
def test_image_marker_problem(head, tail, expected):
    problem = image_marker_problem(head, tail)
    if expected is None:
        assert problem is None
    else:
        assert expected in problem


@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_check_image_file_reads_size_from_header(tmp_path, suffix):
    path = write_image(tmp_path / f"img-a{suffix}", (37, 23))
    assert check_image_file(path) == (37, 23)


def test_check_image_file_skips_app_segments(tmp_path):
    # Insert a 1000-byte APP1 segment (like EXIF) before the frame header.
    path = write_image(tmp_path / "img-a.jpg", (20, 11))
    raw = path.read_bytes()
    app1 = b"\xff\xe1" + (1002).to_bytes(2, "big") + b"E" * 1000
    path.write_bytes(raw[:2] + app1 + raw[2:])
    assert check_image_file(path) == (20, 11)


def test_check_image_file_truncated_is_a_file_problem(tmp_path):
    path = truncate(write_image(tmp_path / "img-a.jpg"), 0.5)
    with pytest.raises(FileProblem) as info:
        check_image_file(path)
    assert info.value.path == path
    assert info.value.reason.startswith("truncated JPEG")
    assert isinstance(info.value, DataError) and str(path) in str(info.value)


def test_check_image_file_zero_height(tmp_path):
    # SOF0 with height 0 (a DNL-style JPEG): rejected instead of guessing the size.
    sof = b"\xff\xc0\x00\x0b\x08\x00\x00\x00\x10\x01\x01\x11\x00"
    path = tmp_path / "img-a.jpg"
    path.write_bytes(b"\xff\xd8" + sof + b"\xff\xd9")
    with pytest.raises(FileProblem, match="size 16 x 0 px"):
        check_image_file(path)


def test_majority_prefers_first_on_tie():
    assert majority({"a": (1, 2), "b": (3, 4), "c": (3, 4)}) == (3, 4)
    assert majority({"a": (1, 2), "b": (3, 4)}) == (1, 2)
    assert majority({}) is None


# --- the strict decode -------------------------------------------------------------------

REAL_SAMPLE = (
    Path(__file__).resolve().parents[2] / "shared/data/make3d-sample/img-op36-p-251t000.jpg"
)
SYNTHETIC_S0 = Path(__file__).resolve().parents[1] / "data/synthetic-s0"


def _opencv_rgb(raw: bytes) -> np.ndarray | None:
    """What the package decoded with before: OpenCV, EXIF orientation ignored, BGR -> RGB."""
    bgr = cv2.imdecode(
        np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION
    )
    return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _jpeg(shape=(64, 48), seed=0, params=(), gray=False) -> bytes:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, (*shape, 3), dtype=np.uint8), (0, 0), 1.5)
    if gray:
        img = img[..., 0]
    ok, enc = cv2.imencode(".jpg", img, list(params))
    assert ok
    return enc.tobytes()


def _decodes_like_opencv(tmp_path, raw: bytes) -> np.ndarray:
    path = tmp_path / "img-x.jpg"
    path.write_bytes(raw)
    rgb = decode_image(path, raw)
    expected = _opencv_rgb(raw)
    assert expected is not None and rgb.dtype == np.uint8 and rgb.shape == expected.shape
    np.testing.assert_array_equal(rgb, expected)  # bit for bit
    return rgb


def _segment(marker: int, payload: bytes) -> bytes:
    return bytes([0xFF, marker]) + (len(payload) + 2).to_bytes(2, "big") + payload


def test_decode_equals_opencv_on_a_plain_jpeg(tmp_path):
    assert _decodes_like_opencv(tmp_path, _jpeg()).shape == (64, 48, 3)


def test_decode_accepts_restart_markers(tmp_path):
    raw = _jpeg((96, 64), params=(cv2.IMWRITE_JPEG_RST_INTERVAL, 1))
    assert raw.count(b"\xff\xdd") == 1 and b"\xff\xd0" in raw  # DRI and RST0 present
    _decodes_like_opencv(tmp_path, raw)


def test_decode_accepts_fill_bytes_before_markers(tmp_path):
    raw = _jpeg((96, 64), params=(cv2.IMWRITE_JPEG_RST_INTERVAL, 1))
    sos = raw.index(b"\xff\xda")
    rst = raw.index(b"\xff\xd0", sos)
    dqt = raw.index(b"\xff\xdb")
    fill = b"\xff" * 5
    # before a header segment, before a restart marker in the scan, before EOI
    raw = raw[:dqt] + fill + raw[dqt:rst] + fill + raw[rst:-2] + fill + raw[-2:]
    _decodes_like_opencv(tmp_path, raw)


def test_decode_accepts_comment_and_app_segments(tmp_path):
    raw = _jpeg()
    extra = _segment(0xFE, b"a comment" * 50)  # COM
    extra += b"".join(_segment(0xE0 + n, bytes([n]) * (100 * n + 1)) for n in (1, 2, 13, 14, 15))
    _decodes_like_opencv(tmp_path, raw[:2] + extra + raw[2:])
    assert check_image_file(tmp_path / "img-x.jpg") == (64, 48)


def test_decode_refuses_garbage_in_the_middle_that_opencv_decodes(tmp_path):
    """The defect: OpenCV returns pixels for corrupt entropy-coded data (libjpeg's warning goes
    to stderr only); the strict decode refuses the file, naming it."""
    raw = bytearray(_jpeg((1024, 768), params=(cv2.IMWRITE_JPEG_QUALITY, 95)))
    assert len(raw) > 100_000
    mid = len(raw) // 2 - 10_000
    raw[mid : mid + 20_000] = np.random.default_rng(1).integers(0, 256, 20_000, np.uint8).tobytes()
    raw = bytes(raw)
    assert _opencv_rgb(raw) is not None  # what the package used to accept
    path = tmp_path / "img-bad.jpg"
    path.write_bytes(raw)
    with pytest.raises(
        FileProblem, match=r"img-bad\.jpg: corrupt JPEG data: the decoder reports"
    ) as info:
        decode_image(path, raw)
    assert info.value.path == path


def test_decode_refuses_premature_end_of_data_segment(tmp_path):
    """The scan data cut short but the file still ends in EOI: libjpeg's warning, an error here."""
    raw = _jpeg((256, 192))
    sos = raw.index(b"\xff\xda")
    cut = raw[: sos + (len(raw) - sos) // 2] + b"\xff\xd9"
    assert _opencv_rgb(cut) is not None
    with pytest.raises(FileProblem, match="premature end of data segment"):
        decode_image(tmp_path / "img-cut.jpg", cut)


def test_decode_grayscale_jpeg_to_rgb_like_opencv(tmp_path):
    raw = _jpeg(gray=True)
    assert image_is_grayscale(raw) and not image_is_grayscale(_jpeg())
    rgb = _decodes_like_opencv(tmp_path, raw)
    assert (rgb[..., 0] == rgb[..., 1]).all() and (rgb[..., 1] == rgb[..., 2]).all()


def test_decode_png_stays_on_opencv(tmp_path):
    path = write_image(tmp_path / "img-a.png", (20, 11))
    raw = path.read_bytes()
    np.testing.assert_array_equal(decode_image(path, raw), _opencv_rgb(raw))
    assert not image_is_grayscale(raw)


@pytest.mark.skipif(not REAL_SAMPLE.is_file(), reason="the real Make3D sample image is absent")
def test_decode_equals_opencv_on_the_real_make3d_image(tmp_path):
    rgb = _decodes_like_opencv(tmp_path, REAL_SAMPLE.read_bytes())
    assert rgb.shape == (2272, 1704, 3)


@pytest.mark.skipif(not SYNTHETIC_S0.is_dir(), reason="data/synthetic-s0 is absent")
def test_decode_equals_opencv_on_synthetic_s0_images(tmp_path):
    files = sorted(SYNTHETIC_S0.glob("*/img-*.jpg"))[::97]  # a few of each part
    assert len(files) >= 5
    for f in files:
        _decodes_like_opencv(tmp_path, f.read_bytes())


# --- categories file ----------------------------------------------------------------------


def test_read_categories(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text(
        "\ufeffStem , Category,notes\na, forest ,x\n\nb,,y\na,forest,z\n", encoding="utf-8"
    )
    assert read_categories(path) == {"a": "forest", "b": ""}


def test_read_categories_conflict(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("stem,category\na,forest\na,campus\n")
    with pytest.raises(DataError, match=r"c\.csv: row 3 gives stem a category 'campus'"):
        read_categories(path)


# --- verify -------------------------------------------------------------------------------


#: Stems of Make3D's Train400 set (:data:`STEMS` holds two of the Test134 list, which in the
#: Train400 folders are a warning).
TRAIN_STEMS = ("060705-17.10.14-p-018t000", "10.21op1-p-046t000", "op8-p-139t000")


def test_verify_all_good(tmp_path, capsys):
    write_dataset(tmp_path, TRAIN_STEMS, image_dir="Train400Img", depth_dir="Train400Depth")
    labels = {TRAIN_STEMS[0]: "forest", TRAIN_STEMS[1]: "campus", TRAIN_STEMS[2]: "forest"}
    write_categories(tmp_path, labels)
    assert verify_main(tmp_path) == 0
    out = capsys.readouterr().out
    assert "bad:" not in out and "warning:" not in out  # nothing is wrong: no per-file lines
    assert "train400: 3 valid pairs: expected 400 (-397)" in out
    assert verify_main(tmp_path, show_all=True) == 0  # --all: the table of every pair too
    out = capsys.readouterr().out
    assert "stem" in out and "status" in out
    assert f"Train400Img/img-{TRAIN_STEMS[0]}.jpg" in out
    assert out.count(" ok") == 3
    assert out.strip().splitlines()[-1] == (
        "3 valid pairs (train400 3, test134 0) in 2 environments (forest 2, campus 1); 0 bad files"
    )


def test_verify_reports_bad_files(tmp_path, capsys):
    write_dataset(tmp_path)
    truncate(tmp_path / f"img-{STEMS[1]}.jpg")
    (tmp_path / f"depth_sph_corr-{STEMS[2]}.mat").unlink()
    assert verify_main(tmp_path) == 1
    out = capsys.readouterr().out
    assert "truncated JPEG" in out and "no depth file" in out
    assert (
        out.strip().splitlines()[-1]
        == "1 valid pair (train400 0, test134 1) in 1 environment (all 1); 2 bad files"
    )


def test_verify_full_decode_catches_what_markers_miss(tmp_path, capsys):
    write_dataset(tmp_path)
    path = tmp_path / f"img-{STEMS[0]}.jpg"
    raw = path.read_bytes()
    # Keep the header (SOI .. SOF) and the EOI but destroy the Huffman tables and scan.
    cut = raw.index(b"\xff\xc4")
    path.write_bytes(raw[:cut] + b"\xff\xd9")
    assert verify_main(tmp_path) == 1
    assert "corrupt JPEG data" in capsys.readouterr().out


def test_verify_warning_keeps_exit_zero(tmp_path, capsys):
    write_dataset(tmp_path)
    write_categories(tmp_path, {**dict.fromkeys(STEMS, "indoor"), "ghost": "forest"})
    assert verify_main(tmp_path) == 0
    out = capsys.readouterr().out
    assert "warning:" in out and "ghost" in out
    assert out.strip().endswith("0 bad files, 1 warning")


def test_verify_cli_missing_dir_is_exit_2(tmp_path, capsys):
    assert cli_main(["data", "verify", str(tmp_path / "nowhere")]) == 2
    assert "error:" in capsys.readouterr().err


def test_verify_cli_exit_codes(tmp_path, capsys):
    write_dataset(tmp_path)
    assert cli_main(["data", "verify", str(tmp_path)]) == 0
    truncate(tmp_path / f"img-{STEMS[0]}.jpg")
    assert cli_main(["data", "verify", str(tmp_path)]) == 1


# --- Position3DGrid layout ----------------------------------------------------------------


def _grid_file(tmp_path: Path, grid: np.ndarray) -> Path:
    import scipy.io

    path = tmp_path / "depth_sph_corr-a.mat"
    scipy.io.savemat(str(path), {"Position3DGrid": grid})
    return path


@pytest.mark.parametrize(
    ("shape", "message"),
    [
        (
            (305, 55, 4),
            r"shape \(305, 55, 4\): more rows than columns, so the grid looks transposed",
        ),
        ((4, 305, 55), r"shape \(4, 305, 55\): 55 channels in its last axis; .*axes look reversed"),
        ((4, 6, 4), r"shape \(4, 6, 4\): a first axis of 4 means the axes are reversed"),
        ((55, 305, 5), r"shape \(55, 305, 5\): 5 channels in its last axis; expected exactly 4"),
    ],
)
def test_read_position_grid_refuses_other_layouts(tmp_path, shape, message):
    """The defect: only fewer than 4 channels was refused; a transposed (305 x 55 x 4) or
    axis-reversed (4 x 305 x 55, as h5py reads MATLAB v7.3) grid was read, channel 3 wrong."""
    from replication.data.validate import read_position_grid

    path = _grid_file(tmp_path, np.ones(shape))
    with pytest.raises(FileProblem, match=message) as info:
        read_position_grid(path)
    assert info.value.path == path and str(path) in str(info.value)


@pytest.mark.parametrize("shape", [(55, 305, 4), (5, 6, 4), (2, 2, 4), (16, 24, 4)])
def test_read_position_grid_accepts_make3d_layouts(tmp_path, shape):
    from replication.data.validate import make3d_layout_problem, read_position_grid

    assert read_position_grid(_grid_file(tmp_path, np.ones(shape))).shape == shape
    assert make3d_layout_problem(shape) is None


def test_read_position_grid_without_the_make3d_heuristics_takes_a_tall_grid(tmp_path):
    """A synthetic set's generator writes (R, C, 4) in any shape (tests use 11 x 9)."""
    from replication.data.validate import read_position_grid

    path = _grid_file(tmp_path, np.ones((11, 9, 4)))
    with pytest.raises(FileProblem, match="more rows than columns"):
        read_position_grid(path)
    assert read_position_grid(path, make3d_layout=False).shape == (11, 9, 4)
    path = _grid_file(tmp_path, np.ones((4, 305, 55)))
    with pytest.raises(FileProblem, match="expected exactly 4"):  # the channels: always
        read_position_grid(path, make3d_layout=False)


@pytest.mark.skipif(not SYNTHETIC_S0.is_dir(), reason="data/synthetic-s0 is absent")
def test_synthetic_s0_grids_pass_the_layout_check():
    from replication.data.validate import read_position_grid

    files = sorted(SYNTHETIC_S0.glob("*/depth_sph_corr-*.mat"))[::97]
    assert len(files) >= 5
    for f in files:
        assert read_position_grid(f).shape == (55, 305, 4)  # read only
