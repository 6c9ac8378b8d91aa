"""Fast per-patch energies against the slow reference, and their invariants."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from replication.errors import ConfigError, DataError
from replication.features.color import YCBCR_MATRIX
from replication.features.cues import CUES, UNION, FeatureSettings
from replication.features.energies import band_edges, base_energies, grid_edges, scaled_shape
from replication.features.layout import Layout
from tests import reference_features as ref


def base_index(banks):
    return Layout.of(banks).base_index(Layout.union())


SAMPLE = Path(__file__).resolve().parents[2] / "shared/data/make3d-sample/img-op36-p-251t000.jpg"


def textured(h, w, seed=0, blur=1.0):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    if blur:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    # add a few hard edges so that Canny fires
    img[h // 3 : h // 2, :, 0] = 250
    img[:, w // 4 : w // 4 + 3, 1] = 10
    return img


def jpeg_roundtrip(img, quality=85):
    ok, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy()


MAKE3D_CODE = {"round_ycbcr": True, "padding": "valid_copy", "mask_scaling": "make3d_code"}


def assert_matches(fast, slow):
    """float32 fast path against the float64 reference: rtol 1e-5, plus an absolute floor of
    1e-5 of each base energy's largest value (zero-sum masks on flat areas give float32 residues;
    the mask scalings make the columns' magnitudes differ by orders of magnitude)."""
    assert fast.dtype == np.float32
    assert fast.shape == slow.shape
    if slow.size == 0:
        return
    floor = 1e-5 * np.abs(slow).reshape(-1, slow.shape[-1]).max(axis=0)
    err = np.abs(fast - slow) - (1e-5 * np.abs(slow) + np.maximum(floor, 1e-30))
    if (err > 0).any():
        i = np.unravel_index(np.argmax(err), err.shape)
        raise AssertionError(f"fast {fast[i]} != reference {slow[i]} at {i}")


def test_grid_helpers():
    np.testing.assert_array_equal(grid_edges(10, 3), [0, 3, 7, 10])
    assert scaled_shape((2272, 1704), 3) == (757, 568)
    assert scaled_shape((2272, 1704), 9) == (252, 189)
    assert scaled_shape((4, 4), 9) == (1, 1)
    np.testing.assert_array_equal(band_edges(np.array([0, 5, 10]), 10, 3), [0, 2, 3])


@pytest.mark.parametrize("cue", [*CUES, "union"])
def test_matches_reference_every_variant(cue):
    banks = UNION if cue == "union" else CUES[cue].banks
    img = textured(61, 83, seed=3)
    s = FeatureSettings()
    fast = base_energies(img, (7, 9), banks, s)
    assert fast.shape == (3, 7, 9, Layout.of(banks, s).n_base)
    assert_matches(fast, ref.energies(img, (7, 9), banks, s))


@pytest.mark.parametrize(
    "opts",
    [
        {"padding": "reflect"},
        {"canny_output": "magnitude"},
        {"canny_output": "magnitude", "canny_l2": False, "canny_blur_sigma": 0},
        {"canny_low": 10, "canny_high": 30, "canny_blur_sigma": 2.0},
        {"scales": [1, 3], "powers": [1, 2, 3]},
        {"powers": [1, 2, 3]},
        {"scales": [1, 3]},
        {"scales": [1]},
        {"padding": "valid_copy"},
        {"round_ycbcr": True},
        {"mask_scaling": "make3d_code"},
        MAKE3D_CODE,
        {**MAKE3D_CODE, "powers": [2, 4]},
        {**MAKE3D_CODE, "powers": [1, 2, 3], "scales": [1, 3]},
        {**MAKE3D_CODE, "scales": [1], "canny_output": "magnitude"},
    ],
)
def test_matches_reference_settings(opts):
    img = jpeg_roundtrip(textured(50, 67, seed=4))
    s = FeatureSettings.from_mapping(opts)
    assert_matches(base_energies(img, (6, 8), UNION, s), ref.energies(img, (6, 8), UNION, s))


def test_matches_reference_real_jpeg():
    if not SAMPLE.exists():
        pytest.skip("real Make3D sample image not available")
    img = cv2.imread(str(SAMPLE), cv2.IMREAD_COLOR)[..., ::-1]
    img = np.ascontiguousarray(cv2.resize(img, (85, 114), interpolation=cv2.INTER_AREA))
    for s in (FeatureSettings(), FeatureSettings.from_mapping(MAKE3D_CODE)):
        assert_matches(
            base_energies(img, (11, 13), UNION, s), ref.energies(img, (11, 13), UNION, s)
        )


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    h=st.integers(9, 48),
    w=st.integers(9, 48),
    fr=st.floats(0.05, 1.0),
    fc=st.floats(0.05, 1.0),
    seed=st.integers(0, 1000),
    padding=st.sampled_from(["replicate", "reflect", "valid_copy"]),
    code=st.booleans(),
)
def test_property_random_grids(h, w, fr, fc, seed, padding, code):
    n_r, n_c = max(1, int(h * fr)), max(1, int(w * fc))
    img = textured(h, w, seed=seed, blur=0.7)
    s = FeatureSettings(
        padding=padding, round_ycbcr=code, mask_scaling="make3d_code" if code else "plain"
    )
    assert_matches(
        base_energies(img, (n_r, n_c), UNION, s), ref.energies(img, (n_r, n_c), UNION, s)
    )


@pytest.mark.parametrize("opts", [{}, MAKE3D_CODE])
def test_subset_banks_equal_union_columns(opts):
    img = textured(40, 52, seed=5)
    s = FeatureSettings.from_mapping(opts)
    union = base_energies(img, (5, 6), UNION, s)
    for cue in CUES.values():
        sub = base_energies(img, (5, 6), cue.banks, s)
        np.testing.assert_array_equal(sub, union[..., base_index(cue.banks)])
    # bank order given by the caller does not matter
    np.testing.assert_array_equal(
        base_energies(img, (5, 6), ["nb_y", "laws_y"], s),
        union[..., base_index(("laws_y", "nb_y"))],
    )


def test_constant_image_zero_texture():
    img = np.full((30, 40, 3), (120, 80, 200), np.uint8)
    e = base_energies(img, (4, 5), UNION)
    laws = base_index(("laws_y",))[2:]  # all but L3L3
    # integer masks (Laws) and Canny give exact zeros
    np.testing.assert_array_equal(e[..., laws], 0)
    np.testing.assert_array_equal(e[..., base_index(("canny_y",))], 0)
    # NB masks /2000 are not exact in float32: zero to rounding (Y ~ 100 gives |r| ~ 1e-5,
    # against ~1e2 per pixel on a textured image)
    nb = base_index(("nb_y",))
    textured_nb = base_energies(textured(30, 40), (4, 5), ("nb_y",))
    assert np.abs(e[..., nb]).max() < 1e-7 * textured_nb.max()
    assert (e[..., base_index(("haze_cbcr",))] > 0).all()
    assert (e[..., :2] > 0).all()


def test_pure_chroma_change_moves_only_haze():
    # (dR, dG, dB) = (15, -9, 7) leaves Y exactly unchanged: 65481*15 - 128553*9 + 24966*7 == 0
    delta = np.array([15, -9, 7])
    assert int(np.dot(YCBCR_MATRIX[0] * 1000, delta).round()) == 0
    rng = np.random.default_rng(6)
    img_a = cv2.GaussianBlur(rng.integers(20, 236, (36, 48, 3), dtype=np.uint8), (0, 0), 1)
    img_b = (img_a.astype(int) + delta).astype(np.uint8)
    np.testing.assert_allclose(ref.ycbcr(img_b)[..., 0], ref.ycbcr(img_a)[..., 0], atol=1e-9)
    ea = base_energies(img_a, (4, 6), UNION)
    eb = base_energies(img_b, (4, 6), UNION)
    haze = base_index(("haze_cbcr",))
    y_only = base_index(("laws_y", "nb_y"))
    # at scale 1 (at coarser scales cv2.resize rounds each RGB channel, so Y moves by < 1 level)
    np.testing.assert_allclose(eb[0][..., y_only], ea[0][..., y_only], rtol=1e-4, atol=1e-3)
    assert (np.abs(eb[..., haze] - ea[..., haze]) > 1e-2 * ea[..., haze]).all()


def test_chroma_change_keeps_y_filters_exactly(monkeypatch):
    """Exact version: only Cb/Cr planes change -> only haze energies change."""
    import replication.features.energies as en

    img = textured(30, 44, seed=7)
    base = base_energies(img, (4, 5), UNION)
    real_planes = en.ycbcr_planes

    def shifted(image, channels, rounded=False):
        planes = real_planes(image, channels, rounded)
        return [
            p + np.float32(7.0) if c != "Y" else p for c, p in zip(channels, planes, strict=True)
        ]

    monkeypatch.setattr(en, "ycbcr_planes", shifted)
    moved = base_energies(img, (4, 5), UNION)
    haze = base_index(("haze_cbcr",))
    other = np.setdiff1d(np.arange(36), haze)
    np.testing.assert_array_equal(moved[..., other], base[..., other])
    assert (moved[..., haze] > base[..., haze]).all()


def test_canny_binary_k1_equals_k2():
    img = textured(64, 80, seed=8)
    e = base_energies(img, (8, 8), ("canny_y",))
    assert e[..., 0].sum() > 0
    np.testing.assert_array_equal(e[..., 0], e[..., 1])
    m = base_energies(img, (8, 8), ("canny_y",), FeatureSettings(canny_output="magnitude"))
    assert (m[..., 1] >= m[..., 0]).all() and (m[..., 1] > m[..., 0]).any()


def test_scales_window_geometry():
    # L3L3 (a x16 smoothing mask) k=1 at scale 3 sums ~ the same pixels' mean over 3x3 patches
    img = textured(180, 180, seed=9, blur=3.0)
    e = base_energies(img, (18, 18), ("laws_y",))
    win = sum(e[0, 8 + i, 8 + j, 0] for i in (-1, 0, 1) for j in (-1, 0, 1)) / 9
    assert e[1, 8, 8, 0] == pytest.approx(win, rel=0.02)
    win9 = e[0, 5:14, 5:14, 0].sum() / 81
    assert e[2, 9, 9, 0] == pytest.approx(win9, rel=0.05)


def test_baseline_and_errors():
    img = textured(20, 20)
    assert base_energies(img, (4, 4), ()).shape == (3, 4, 4, 0)
    with pytest.raises(ConfigError):
        base_energies(img, (4, 4), ("sobel",))
    with pytest.raises(ConfigError):
        base_energies(img, (30, 4), UNION)
    with pytest.raises(DataError):
        base_energies(img.astype(np.float32), (4, 4), UNION)


def _area_correlations(energies, shape, grid, scales, weight_by_area=False):
    """|corr(energy, window pixel count)| of every base energy at every scale: (S, B)."""
    from replication.features.energies import window_pixels

    h, w = shape
    er, ec = grid_edges(h, grid[0]), grid_edges(w, grid[1])
    out = np.zeros((energies.shape[0], energies.shape[-1]))
    for si, s in enumerate(scales):
        hs, ws = scaled_shape(shape, s)
        area = window_pixels(band_edges(er, h, hs), band_edges(ec, w, ws), (s - 1) // 2)
        area = area.astype(np.float64).ravel()
        for b in range(energies.shape[-1]):
            x = energies[si, ..., b].astype(np.float64).ravel()
            if weight_by_area:
                x = x * area
            out[si, b] = 0.0 if x.std() == 0 else abs(np.corrcoef(x, area)[0, 1])
    return out


@pytest.mark.parametrize("opts", [{}, MAKE3D_CODE, {**MAKE3D_CODE, "powers": [2, 4]}])
def test_energies_do_not_carry_the_patch_area(opts):
    """Issue 11: on stationary noise at the real size and grid, no energy, at any scale, and no
    column of the context design (neighbours, column blocks) correlates with the patch area."""
    from replication.features.context import column_means, rows_design
    from replication.features.energies import window_pixels

    shape, grid = (2272, 1704), (55, 305)  # Make3D: 1704 wide x 2272 tall, 55 x 305 depth grid
    img = np.random.default_rng(11).integers(0, 256, (*shape, 3), dtype=np.uint8)
    s = FeatureSettings.from_mapping(opts)
    e = base_energies(img, grid, UNION, s)
    corr = _area_correlations(e, shape, grid, s.scales)
    names = Layout.union(s).base_names
    worst = np.unravel_index(np.argmax(corr), corr.shape)
    assert corr.max() < 0.3, f"scale {s.scales[worst[0]]}, {names[worst[1]]}: r = {corr.max()}"
    # the test can see the effect: sums (mean x pixel count) do carry the area
    canny = [i for i, n in enumerate(names) if n.startswith("canny")]
    texture = np.setdiff1d(np.arange(len(names)), canny)
    sums = _area_correlations(e, shape, grid, s.scales, weight_by_area=True)
    assert np.median(sums[:, texture]) > 0.3

    area = window_pixels(grid_edges(shape[0], grid[0]), grid_edges(shape[1], grid[1]), 0)
    area = np.broadcast_to(area[None].astype(np.float64), (1, *grid)).reshape(-1)
    batch = e[None]
    cm = column_means(batch)
    x = np.concatenate([rows_design(batch, r, None, s.scales, cm) for r in range(grid[0])])
    x = x.astype(np.float64)
    sd = x.std(axis=0)
    r = np.abs(((x - x.mean(0)) * (area - area.mean())[:, None]).mean(0)) / (
        np.where(sd > 0, sd, np.inf) * area.std()
    )
    assert r.max() < 0.3, f"design column {np.argmax(r)}: r = {r.max()}"


def test_energies_do_not_depend_on_the_callers_blas_threads() -> None:
    """Cached energies are computed by worker processes on one BLAS thread or in the caller's
    process on all of them: both must give the same bytes. An SGEMM's rounding depends on its
    threads once the image is large enough to be split (here: Make3D's size)."""
    from threadpoolctl import threadpool_limits

    img = np.random.default_rng(0).integers(0, 256, (1704, 2272, 3), dtype=np.uint8)
    with threadpool_limits(2):  # whatever this test process was started with
        many = base_energies(img, (55, 305), UNION)
    with threadpool_limits(1):
        one = base_energies(img, (55, 305), UNION)
    assert many.tobytes() == one.tobytes()
