"""Tests of replication.data.make3d: reading files, discovery, open_dataset, fingerprint."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import scipy.io

from replication.data.fingerprint import dataset_fingerprint
from replication.data.make3d import BadFile, Pair, load_depth, load_image, open_dataset
from replication.errors import ConfigError, DataError
from tests.make3d_fixtures import (
    STEMS,
    ramp_depth,
    truncate,
    write_categories,
    write_dataset,
    write_depth,
    write_image,
    write_pair,
)

# --- load_image ---------------------------------------------------------------------------


def test_load_image_shape_dtype_and_colour_order(tmp_path):
    bgr = np.zeros((8, 6, 3), np.uint8)
    bgr[..., 0] = 255  # pure blue in OpenCV's BGR order
    path = tmp_path / "img-x.png"
    cv2.imwrite(str(path), bgr)
    rgb = load_image(path)
    assert rgb.shape == (8, 6, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0].tolist() == [0, 0, 255]  # blue lands in the last (B) channel of RGB


def test_load_image_jpeg_smoke(tmp_path):
    path = write_image(tmp_path / "img-a.jpg", (46, 30))
    assert load_image(path).shape == (46, 30, 3)


def test_load_image_accepts_trailing_padding(tmp_path):
    path = write_image(tmp_path / "img-a.jpg")
    path.write_bytes(path.read_bytes() + b"\x00" * 100 + b" \n")
    assert load_image(path).shape == (46, 30, 3)


@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_load_image_truncated_raises_naming_file(tmp_path, suffix):
    path = truncate(write_image(tmp_path / f"img-a{suffix}"), 0.6)
    with pytest.raises(DataError, match=r"img-a\..*truncated"):
        load_image(path)


def test_load_image_garbage_and_missing(tmp_path):
    path = tmp_path / "img-a.jpg"
    path.write_bytes(b"hello, not an image")
    with pytest.raises(DataError, match="not a JPEG or PNG"):
        load_image(path)
    with pytest.raises(DataError, match="cannot read"):
        load_image(tmp_path / "img-missing.jpg")


def test_load_image_undecodable_despite_markers(tmp_path):
    path = tmp_path / "img-a.jpg"
    path.write_bytes(b"\xff\xd8" + b"\x00" * 50 + b"\xff\xd9")
    with pytest.raises(DataError, match="corrupt JPEG header"):
        load_image(path)


# --- load_depth ---------------------------------------------------------------------------


def test_load_depth_values_and_mask(tmp_path):
    depth = np.array([[np.nan, -1.0, 0.0], [5.0, 81.9, 82.0]])
    path = write_depth(tmp_path / "d.mat", depth)
    d, valid = load_depth(path)
    assert d.dtype == np.float32 and valid.dtype == bool and d.shape == valid.shape == (2, 3)
    # 81.9 itself is valid: the mask is taken before the float32 cast.
    assert valid.tolist() == [[False, False, False], [True, True, False]]
    assert d[1, 0] == np.float32(5.0)


def test_load_depth_takes_channel_four(tmp_path):
    grid = np.zeros((2, 2, 4))
    grid[..., 2] = 9.0  # projective depth Z: must not be used
    grid[..., 3] = [[1.0, 2.0], [3.0, 4.0]]
    scipy.io.savemat(str(tmp_path / "d.mat"), {"Position3DGrid": grid})
    d, valid = load_depth(tmp_path / "d.mat", max_depth=3.5)
    assert d.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert valid.tolist() == [[True, True], [True, False]]


@pytest.mark.parametrize(
    ("contents", "message"),
    [
        ({"Other": np.zeros((2, 2, 4))}, r"no Position3DGrid variable \(found: Other\)"),
        ({"Position3DGrid": np.zeros((2, 8))}, "expected 3-D"),
        (
            {"Position3DGrid": np.zeros((2, 2, 3))},
            "3 channels in its last axis; expected exactly 4",
        ),
        (
            {"Position3DGrid": np.zeros((2, 2, 5))},
            "5 channels in its last axis; expected exactly 4",
        ),
    ],
)
def test_load_depth_bad_contents(tmp_path, contents, message):
    path = tmp_path / "depth_sph_corr-a.mat"
    scipy.io.savemat(str(path), contents)
    with pytest.raises(DataError, match=message):
        load_depth(path)


def test_load_depth_not_a_mat_file(tmp_path):
    path = tmp_path / "depth_sph_corr-a.mat"
    path.write_bytes(b"definitely not MATLAB" * 10)
    with pytest.raises(DataError, match=r"depth_sph_corr-a\.mat: not a readable MATLAB"):
        load_depth(path)


def test_load_depth_bad_max_depth(tmp_path):
    with pytest.raises(ConfigError, match="max_depth"):
        load_depth(write_depth(tmp_path / "d.mat"), max_depth=-1)


# --- open_dataset: good data --------------------------------------------------------------


def test_open_dataset_flat(tmp_path):
    write_dataset(tmp_path)
    ds = open_dataset(tmp_path)
    assert ds.stems() == sorted(STEMS)
    assert len(ds) == 3 and ds.skipped == []
    assert ds.grid_shape == (5, 6) and ds.image_shape == (46, 30)
    assert set(ds.categories.values()) == {"all"}
    assert isinstance(ds.pairs[0], Pair) and ds.pairs[0].category == "all"
    assert ds.load_image(STEMS[1]).shape == (46, 30, 3)
    depth, valid = ds.load_depth(STEMS[1])
    np.testing.assert_allclose(depth, ramp_depth((5, 6)), rtol=1e-6)
    assert valid.all()
    with pytest.raises(DataError, match="not a valid pair"):
        ds.load_image("nope")


def test_open_dataset_archive_layout(tmp_path):
    write_pair(tmp_path, "a-p-1t000", image_dir="Train400Img", depth_dir="Train400Depth")
    write_pair(tmp_path, "b-p-2t000", image_dir="Test134", depth_dir="Gridlaserdata")
    write_pair(tmp_path, "c-p-3t000", image_dir="x/y/deep", depth_dir="", image_suffix=".jpeg")
    write_pair(tmp_path, "op36-p-251t000", image_dir="mine", depth_dir="mine")  # a Test134 name
    write_pair(tmp_path / ".hidden", "d-p-4t000")  # hidden folders are not searched
    ds = open_dataset(tmp_path)
    assert ds.stems() == ["a-p-1t000", "b-p-2t000", "c-p-3t000", "op36-p-251t000"]
    assert ds.pair("b-p-2t000").image.parent.name == "Test134"
    assert ds.stems("train400") == ["a-p-1t000", "c-p-3t000"]
    assert ds.stems("test134") == ["b-p-2t000", "op36-p-251t000"]
    assert ds.subsets() == {"train400": 2, "test134": 2}
    with pytest.raises(ConfigError, match="unknown Make3D set"):
        ds.stems("test200")


def test_files_of_one_stem_in_both_sets_folders_are_refused(tmp_path):
    write_dataset(tmp_path)
    write_pair(tmp_path, "a-p-1t000", image_dir="Train400Img", depth_dir="Gridlaserdata")
    with pytest.raises(DataError, match="folders of both Make3D sets"):
        open_dataset(tmp_path)


def test_test134_names_not_in_the_folder_are_reported_missing(tmp_path):
    write_pair(tmp_path, "op36-p-251t000", image_dir="Test134", depth_dir="Gridlaserdata")
    write_pair(tmp_path, "a-p-1t000", image_dir="Train400Img", depth_dir="Train400Depth")
    missing = open_dataset(tmp_path).missing("test134")
    assert len(missing) == 133 and "op36-p-251t000" not in missing
    assert set(missing.values()) == {"not in the data set folder"}


def test_open_dataset_categories_file(tmp_path):
    write_dataset(tmp_path)
    write_categories(tmp_path, {STEMS[0]: "forest", STEMS[1]: "campus", STEMS[2]: "forest"})
    ds = open_dataset(tmp_path)
    assert ds.categories[STEMS[0]] == "forest" and ds.categories[STEMS[1]] == "campus"
    assert ds.environments() == {"forest": 2, "campus": 1}


def test_open_dataset_categories_mapping_and_path(tmp_path):
    write_dataset(tmp_path)
    mapping = dict.fromkeys(STEMS, "indoor")
    assert set(open_dataset(tmp_path, categories=mapping).categories.values()) == {"indoor"}
    path = write_categories(tmp_path / "labels", mapping, name="envs.csv")
    assert set(open_dataset(tmp_path, categories=path).categories.values()) == {"indoor"}
    with pytest.raises(DataError, match="categories file does not exist"):
        open_dataset(tmp_path, categories=tmp_path / "missing.csv")


# --- open_dataset: one test per kind of bad input -----------------------------------------


def _only_bad(tmp_path, match):
    """open_dataset raises naming ``match``; in skip mode the two good stems survive."""
    with pytest.raises(DataError, match=match):
        open_dataset(tmp_path)
    ds = open_dataset(tmp_path, on_bad="skip")
    assert ds.stems() == sorted(STEMS[:2])
    return ds


def test_bad_truncated_jpeg(tmp_path):
    write_dataset(tmp_path)
    truncate(tmp_path / f"img-{STEMS[2]}.jpg", 0.7)
    ds = _only_bad(tmp_path, r"img-060705.*\.jpg: truncated JPEG")
    assert ds.skipped == [
        BadFile(
            tmp_path / f"img-{STEMS[2]}.jpg",
            "truncated JPEG: no end-of-image marker (FF D9)",
            stem=STEMS[2],
            subset="train400",
        )
    ]
    assert ds.missing("train400") == {STEMS[2]: "truncated JPEG: no end-of-image marker (FF D9)"}


def test_bad_undecodable_image(tmp_path):
    write_dataset(tmp_path)
    (tmp_path / f"img-{STEMS[2]}.jpg").write_bytes(b"GIF89a not a jpeg")
    _only_bad(tmp_path, "not a JPEG or PNG file")


def test_bad_jpeg_without_frame_header(tmp_path):
    write_dataset(tmp_path)
    (tmp_path / f"img-{STEMS[2]}.jpg").write_bytes(b"\xff\xd8\xff\xda\x00\x02\xff\xd9")
    _only_bad(tmp_path, r"no frame header \(SOF\)")


def _corrupt_middle(path, n=200, seed=0):
    """Overwrite ``n`` bytes in the middle of the entropy-coded data (same size)."""
    raw = bytearray(path.read_bytes())
    sos = raw.index(b"\xff\xda")
    mid = (sos + len(raw)) // 2 - n // 2
    raw[mid : mid + n] = np.random.default_rng(seed).integers(0, 256, n, np.uint8).tobytes()
    path.write_bytes(bytes(raw))
    return path


def test_bad_corrupt_jpeg_data_that_opencv_decodes(tmp_path):
    """The defect: corrupt entropy-coded data decoded by OpenCV with a libjpeg warning on
    stderr only; a run took the file. Now the strict decode refuses it, naming the file."""
    write_dataset(tmp_path, image_shape=(120, 90))
    path = _corrupt_middle(tmp_path / f"img-{STEMS[2]}.jpg")
    raw = path.read_bytes()
    assert cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_COLOR) is not None
    ds = _only_bad(tmp_path, rf"img-{STEMS[2]}\.jpg: corrupt JPEG data: the decoder reports")
    (bad,) = ds.skipped
    assert (bad.path, bad.stem, bad.level) == (path, STEMS[2], "error")
    assert ds.missing("train400")[STEMS[2]].startswith("corrupt JPEG data")


def test_bad_missing_position_grid(tmp_path):
    write_dataset(tmp_path)
    write_depth(tmp_path / f"depth_sph_corr-{STEMS[2]}.mat", variable="Grid")
    _only_bad(tmp_path, "no Position3DGrid variable")


def test_bad_not_a_mat_file(tmp_path):
    write_dataset(tmp_path)
    (tmp_path / f"depth_sph_corr-{STEMS[2]}.mat").write_text("nonsense" * 20)
    _only_bad(tmp_path, "not a readable MATLAB .mat file")


def test_bad_wrong_rank(tmp_path):
    write_dataset(tmp_path)
    scipy.io.savemat(
        str(tmp_path / f"depth_sph_corr-{STEMS[2]}.mat"), {"Position3DGrid": np.ones((5, 6))}
    )
    _only_bad(tmp_path, r"shape \(5, 6\); expected 3-D")


def test_bad_channel_count(tmp_path):
    write_dataset(tmp_path)
    scipy.io.savemat(
        str(tmp_path / f"depth_sph_corr-{STEMS[2]}.mat"), {"Position3DGrid": np.ones((5, 6, 2))}
    )
    _only_bad(tmp_path, "2 channels in its last axis; expected exactly 4")


def test_bad_grid_shape_minority(tmp_path):
    write_dataset(tmp_path)
    write_depth(tmp_path / f"depth_sph_corr-{STEMS[2]}.mat", grid_shape=(5, 7))
    ds = _only_bad(tmp_path, r"depth grid \(R, C\) \(5, 7\) differs from the data set's \(5, 6\)")
    assert ds.grid_shape == (5, 6)


def _position_grid(rows=5, cols=6):
    """A (rows, cols, 4) Position3DGrid whose channel 4 is :func:`ramp_depth`."""
    d = ramp_depth((rows, cols))
    return np.stack([np.zeros_like(d), np.zeros_like(d), d, d], axis=2)


@pytest.mark.parametrize(
    ("layout", "shape"),
    [
        ("transposed", (6, 5, 4)),  # Make3D's 55 x 305 x 4 stored as 305 x 55 x 4
        ("axis-reversed", (4, 6, 5)),  # the order h5py reads a MATLAB v7.3 file in
    ],
)
def test_bad_grid_layout_is_refused_naming_file_and_shape(tmp_path, layout, shape):
    """The defect: a transposed or axis-reversed Position3DGrid of every file was accepted (the
    majority check saw one shape) and channel 3 then held the wrong values."""
    write_dataset(tmp_path)
    grid = _position_grid()
    grid = grid.transpose(1, 0, 2) if layout == "transposed" else grid.transpose(2, 1, 0)
    assert grid.shape == shape
    path = tmp_path / f"depth_sph_corr-{STEMS[2]}.mat"
    scipy.io.savemat(str(path), {"Position3DGrid": grid})
    shown = rf"depth_sph_corr-{STEMS[2]}\.mat: Position3DGrid has shape \({shape[0]}, {shape[1]}, "
    ds = _only_bad(tmp_path, shown)
    (bad,) = ds.skipped
    assert (bad.path, bad.stem, bad.level) == (path, STEMS[2], "error")
    assert str(shape) in bad.reason
    with pytest.raises(DataError, match=shown):
        load_depth(path)


def test_every_file_transposed_is_refused(tmp_path):
    """All files alike: the majority check cannot catch it, the layout check does."""
    for i, stem in enumerate(STEMS):
        write_image(tmp_path / f"img-{stem}.jpg", seed=i)
        scipy.io.savemat(
            str(tmp_path / f"depth_sph_corr-{stem}.mat"),
            {"Position3DGrid": _position_grid(5, 8).transpose(1, 0, 2)},
        )
    with pytest.raises(
        DataError, match=r"(?s)no valid image/depth pair; 3 problem.*more rows than columns"
    ):
        open_dataset(tmp_path)


def test_make3d_sized_grids_pass_the_layout_check(tmp_path):
    write_dataset(tmp_path, grid_shape=(55, 305))
    ds = open_dataset(tmp_path)
    assert ds.grid_shape == (55, 305) and ds.skipped == []
    assert ds.load_depth(STEMS[0])[0].shape == (55, 305)


def test_a_synthetic_set_may_have_a_tall_grid(tmp_path):
    """The generator writes (R, C, 4) by construction in any shape (tests use 11 x 9): the
    rows-vs-columns heuristic is for Make3D's own files only."""
    from replication.data.make3d import SYNTHETIC_MARKER

    write_dataset(tmp_path, grid_shape=(7, 6))
    with pytest.raises(DataError, match="more rows than columns"):
        open_dataset(tmp_path)
    (tmp_path / SYNTHETIC_MARKER).write_text("{}")
    ds = open_dataset(tmp_path)
    assert ds.kind == "synthetic" and ds.grid_shape == (7, 6)
    assert ds.load_depth(STEMS[0])[0].shape == (7, 6)


def test_a_greyscale_image_is_a_warning(tmp_path):
    """The defect: a one-component JPEG (R = G = B, so constant Cb/Cr: no haze signal) was
    detected but reported nowhere; now it is a warning naming the file, and no pair is lost."""
    write_dataset(tmp_path)
    path = tmp_path / f"img-{STEMS[0]}.jpg"
    cv2.imwrite(str(path), cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2GRAY))
    ds = open_dataset(tmp_path)
    assert len(ds) == 3 and ds.missing() == {}
    (warn,) = ds.warnings
    assert (warn.path, warn.stem, warn.level) == (path, STEMS[0], "warning")
    assert "greyscale" in warn.reason and "Cb and Cr are constant" in warn.reason
    assert ds.skipped == [warn]


def test_a_test134_stem_in_the_train400_folders_is_a_warning_and_held_out(tmp_path):
    """The defect: a stem of the shipped Test134 list whose files lie in Train400 folders
    became train400 without a word (and was trained on)."""
    from replication.data.make3d import test134_stems

    leak = "op2-p-015t000"
    assert leak in test134_stems()
    write_pair(tmp_path, "a-p-1t000", image_dir="Train400Img", depth_dir="Train400Depth")
    image, _ = write_pair(
        tmp_path, leak, image_dir="Train400Img", depth_dir="Train400Depth", seed=1
    )
    write_pair(tmp_path, "op36-p-251t000", image_dir="Test134", depth_dir="Gridlaserdata", seed=2)
    ds = open_dataset(tmp_path)
    assert ds.pair(leak).subset == "train400"
    (warn,) = ds.warnings
    assert (warn.path, warn.stem, warn.level) == (image, leak, "warning")
    assert "on Make3D's Test134 list" in warn.reason and "never trained on" in warn.reason
    assert ds.held_out() == {leak: warn.reason}
    assert ds.missing("test134")[leak] == warn.reason and leak not in ds.missing("train400")


def test_bad_image_size_minority(tmp_path):
    write_dataset(tmp_path)
    write_image(tmp_path / f"img-{STEMS[2]}.jpg", (30, 46))
    _only_bad(tmp_path, r"image size \(H, W\) \(30, 46\) differs from the data set's \(46, 30\)")


def test_bad_all_invalid_depth(tmp_path):
    write_dataset(tmp_path)
    depth = np.full((5, 6), np.nan)
    depth[0, :3] = [0.0, -2.0, 100.0]
    write_depth(tmp_path / f"depth_sph_corr-{STEMS[2]}.mat", depth)
    _only_bad(tmp_path, "no valid depth")


def test_bad_image_without_depth(tmp_path):
    write_dataset(tmp_path)
    (tmp_path / f"depth_sph_corr-{STEMS[2]}.mat").unlink()
    _only_bad(tmp_path, f"img-{STEMS[2]}.jpg: no depth file depth_sph_corr-{STEMS[2]}.mat")


def test_bad_depth_without_image(tmp_path):
    write_dataset(tmp_path)
    (tmp_path / f"img-{STEMS[2]}.jpg").unlink()
    _only_bad(tmp_path, f"depth_sph_corr-{STEMS[2]}.mat: no image img-{STEMS[2]}.jpg")


def test_bad_duplicate_stem_with_other_contents(tmp_path):
    write_dataset(tmp_path)
    write_image(tmp_path / "copies" / f"img-{STEMS[2]}.jpg", seed=99)
    ds = _only_bad(tmp_path, f"stem {STEMS[2]} appears twice with different contents")
    assert str(tmp_path / f"img-{STEMS[2]}.jpg") in ds.skipped[0].reason


def test_identical_copies_are_one_pair_and_noted(tmp_path):
    write_dataset(tmp_path)
    copy = tmp_path / "copies" / f"img-{STEMS[2]}.jpg"
    copy.parent.mkdir()
    copy.write_bytes((tmp_path / f"img-{STEMS[2]}.jpg").read_bytes())
    ds = open_dataset(tmp_path)
    assert ds.stems() == sorted(STEMS)
    assert [(w.path, w.level) for w in ds.warnings] == [(copy, "warning")]
    assert "identical copy" in ds.warnings[0].reason


def test_stem_without_label_is_unlabelled_and_listed(tmp_path):
    write_dataset(tmp_path)
    write_categories(tmp_path, {STEMS[0]: "forest", STEMS[1]: "campus"})
    ds = open_dataset(tmp_path)
    assert ds.categories[STEMS[2]] == "unlabelled"
    assert any(f"stem {STEMS[2]} has no row" in w.reason for w in ds.warnings)


def test_empty_label_is_unlabelled_and_listed(tmp_path):
    write_dataset(tmp_path)
    write_categories(tmp_path, {STEMS[0]: "forest", STEMS[1]: "campus", STEMS[2]: " "})
    ds = open_dataset(tmp_path)
    assert ds.categories[STEMS[2]] == "unlabelled"
    assert any(f"stem {STEMS[2]} has an empty category" in w.reason for w in ds.warnings)


def test_labels_match_case_insensitively(tmp_path):
    write_dataset(tmp_path)
    write_categories(
        tmp_path, {STEMS[0].upper(): "Forest", STEMS[1]: "FOREST", STEMS[2]: "Forest & Campus"}
    )
    ds = open_dataset(tmp_path)
    assert ds.environments() == {"forest": 2, "forest_campus": 1}
    assert ds.warnings == []


def test_category_row_for_unknown_stem_is_a_warning(tmp_path):
    write_dataset(tmp_path)
    path = write_categories(tmp_path, {**dict.fromkeys(STEMS, "forest"), "ghost-p-1t0": "campus"})
    ds = open_dataset(tmp_path)  # a warning does not raise
    assert ds.stems() == sorted(STEMS)
    expected = BadFile(path, "names stem ghost-p-1t0, which is not in the data", "warning")
    assert ds.skipped == ds.warnings == [expected]


def test_bad_categories_file_header(tmp_path):
    write_dataset(tmp_path)
    (tmp_path / "categories.csv").write_text("name,env\na,b\n")
    with pytest.raises(DataError, match=r"categories\.csv: the first row must name"):
        open_dataset(tmp_path)


def test_raise_lists_every_bad_file(tmp_path):
    write_dataset(tmp_path)
    truncate(tmp_path / f"img-{STEMS[1]}.jpg")
    (tmp_path / f"depth_sph_corr-{STEMS[2]}.mat").unlink()
    with pytest.raises(DataError) as info:
        open_dataset(tmp_path)
    message = str(info.value)
    assert "2 problem(s)" in message
    assert f"img-{STEMS[1]}.jpg: truncated JPEG" in message
    assert f"img-{STEMS[2]}.jpg: no depth file" in message
    ds = open_dataset(tmp_path, on_bad="skip")
    assert ds.stems() == [STEMS[0]] and len(ds.skipped) == 2


def test_all_bad_raises_even_when_skipping(tmp_path):
    write_pair(tmp_path, STEMS[0])
    truncate(tmp_path / f"img-{STEMS[0]}.jpg")
    with pytest.raises(DataError, match="no valid image/depth pair"):
        open_dataset(tmp_path, on_bad="skip")


def test_empty_folder(tmp_path):
    (tmp_path / "unrelated.txt").write_text("x")
    with pytest.raises(DataError, match=f"no Make3D image/depth pairs found in {tmp_path}"):
        open_dataset(tmp_path)


def test_missing_root(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        open_dataset(tmp_path / "nowhere")
    (tmp_path / "file").write_text("x")
    with pytest.raises(DataError, match="is not a folder"):
        open_dataset(tmp_path / "file")


def test_invalid_on_bad(tmp_path):
    write_dataset(tmp_path)
    with pytest.raises(ConfigError, match="on_bad must be 'raise' or 'skip', got 'ignore'"):
        open_dataset(tmp_path, on_bad="ignore")


def test_each_file_is_checked_once_per_version(tmp_path, monkeypatch):
    """The strict decode is cached with the scan (path, size, mtime, inode): a warm open
    decodes nothing; a changed file is decoded again."""
    import replication.data.make3d as make3d
    from replication.data import identity
    from tests.make3d_fixtures import backdate

    write_dataset(tmp_path / "data")
    backdate(tmp_path / "data")
    decoded = []
    real = make3d.decode_image
    monkeypatch.setattr(make3d, "decode_image", lambda p, raw: decoded.append(p) or real(p, raw))
    cache = tmp_path / "scan"
    first = open_dataset(tmp_path / "data", cache_dir=cache)
    assert len(decoded) == 3
    identity.forget()
    assert open_dataset(tmp_path / "data", cache_dir=cache) == first and len(decoded) == 3
    write_image(tmp_path / "data" / f"img-{STEMS[0]}.jpg", seed=7)
    assert open_dataset(tmp_path / "data", cache_dir=cache).fingerprint != first.fingerprint
    assert decoded[3:] == [tmp_path / "data" / f"img-{STEMS[0]}.jpg"]


# --- fingerprint --------------------------------------------------------------------------


def test_fingerprint_stable_and_sensitive(tmp_path):
    write_dataset(tmp_path)
    first = open_dataset(tmp_path).fingerprint
    assert len(first) == 64 and int(first, 16) >= 0
    assert open_dataset(tmp_path).fingerprint == first
    ds = open_dataset(tmp_path)
    assert dataset_fingerprint(ds.pairs) == first  # recomputed from disk: same
    # Same size, one depth value changed.
    write_depth(tmp_path / f"depth_sph_corr-{STEMS[0]}.mat", ramp_depth() + 0.5)
    second = open_dataset(tmp_path).fingerprint
    assert second != first
    # A re-encoded image (different pixels).
    write_image(tmp_path / f"img-{STEMS[1]}.jpg", seed=99)
    assert open_dataset(tmp_path).fingerprint not in (first, second)


def test_fingerprint_independent_of_folder_layout(tmp_path):
    write_dataset(tmp_path / "flat")
    write_dataset(tmp_path / "nested", image_dir="Train400Img", depth_dir="Train400Depth")
    assert (
        open_dataset(tmp_path / "flat").fingerprint == open_dataset(tmp_path / "nested").fingerprint
    )


def _big_jpeg_with_a_middle_segment(path) -> int:
    """Write a valid JPEG of > 200 KiB whose middle lies in APP segments; return a byte
    offset in the middle (outside the first and last 64 KiB) that changes no pixel."""
    rng = np.random.default_rng(0)
    _, enc = cv2.imencode(".jpg", rng.integers(0, 256, (46, 30, 3), dtype=np.uint8))
    raw = enc.tobytes()
    app = b"".join(
        b"\xff\xe2" + (60_002).to_bytes(2, "big") + bytes([i]) * 60_000 for i in range(4)
    )
    data = raw[:2] + app + raw[2:]
    path.write_bytes(data)
    return len(data) // 2


def test_fingerprint_sees_one_byte_in_the_middle_of_a_large_image(tmp_path):
    """The defect: the fingerprint (and the Gram key) hashed an image's size and first and
    last 64 KiB only; a same-size change in the middle left it unchanged and the warm run
    reused a Gram of the old image."""
    write_dataset(tmp_path)
    image = tmp_path / f"img-{STEMS[0]}.jpg"
    mid = _big_jpeg_with_a_middle_segment(image)
    ds = open_dataset(tmp_path)
    raw = bytearray(image.read_bytes())
    assert 64 * 1024 < mid < len(raw) - 64 * 1024
    raw[mid] ^= 0xFF
    image.write_bytes(bytes(raw))
    changed = open_dataset(tmp_path)
    assert changed.fingerprint != ds.fingerprint
    assert dataset_fingerprint(changed.pairs) == changed.fingerprint  # read afresh: the same
