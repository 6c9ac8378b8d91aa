"""The published Test134 scripts' rules (replication/evaluation/): MATLAB imresize conventions,
each protocol's arithmetic on tiny hand-computed arrays, and a run's ``laina_c1`` block
recomputed from its predictions.npz independently of the evaluator."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from replication.errors import ConfigError
from replication.evaluation import load_protocols, score_protocols
from replication.evaluation.protocols import (
    PROTOCOLS_YAML,
    quantize_uint16_minmax,
    score_protocol,
)
from replication.evaluation.resize import axis_weights, imresize, source_coordinates
from replication.report.published import load_published

PROTOCOLS = {p.name: p for p in load_protocols()}

# MATLAB's imresize(uint8(IN), 1.5, 'bilinear'), as recorded in the Octave image package's
# inst/imresize.m test block "The following are the matlab results" (tojtoj/octave-image @
# a8dc36b57a00); Octave itself does not reproduce it (it samples corner-aligned).
IN = np.array([[116, 227, 153, 69, 146, 194, 59, 130, 139, 106],
               [2, 47, 137, 249, 90, 75, 16, 24, 158, 44],
               [155, 68, 46, 84, 166, 156, 69, 204, 32, 152],
               [71, 221, 137, 230, 210, 153, 192, 115, 30, 118],
               [107, 143, 108, 52, 51, 73, 101, 21, 175, 90],
               [54, 158, 143, 77, 26, 168, 113, 229, 165, 225],
               [9, 47, 133, 135, 130, 207, 236, 43, 19, 73]], float)  # fmt: skip
MATLAB_BILINEAR_15 = np.array([
    [116, 172, 215, 165, 111, 82, 133, 170, 171, 81, 95, 132, 138, 123, 106],
    [59, 98, 138, 144, 152, 152, 125, 127, 119, 54, 58, 89, 137, 112, 75],
    [27, 39, 62, 110, 172, 202, 123, 96, 78, 36, 40, 68, 123, 100, 62],
    [129, 97, 64, 62, 87, 119, 146, 148, 128, 74, 117, 154, 73, 94, 134],
    [113, 129, 136, 101, 125, 162, 183, 172, 151, 135, 146, 139, 53, 83, 135],
    [77, 143, 195, 145, 166, 197, 186, 162, 146, 171, 138, 92, 62, 84, 113],
    [101, 129, 149, 120, 98, 81, 78, 82, 91, 111, 77, 56, 132, 123, 95],
    [81, 116, 147, 130, 96, 61, 43, 80, 119, 109, 116, 132, 162, 164, 158],
    [46, 93, 139, 141, 114, 80, 50, 109, 168, 141, 166, 189, 151, 171, 200],
    [16, 41, 77, 123, 130, 123, 115, 157, 204, 214, 145, 69, 48, 71, 98],
    [9, 28, 61, 119, 134, 134, 131, 169, 212, 231, 140, 39, 23, 46, 73]])  # fmt: skip


# ---------------------------------------------------------------------------- resize conventions


def test_3x2_to_7x3_follows_matlabs_documented_mapping() -> None:
    """u = i / s + 0.5 (1 - 1/s): rows s = 7/3, columns s = 3/2, by hand."""
    a = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    u_r = source_coordinates(3, 7)
    assert u_r == pytest.approx([(i * 3 / 7) + 0.5 * (1 - 3 / 7) for i in range(1, 8)])
    assert u_r == pytest.approx([5 / 7, 8 / 7, 11 / 7, 2, 17 / 7, 20 / 7, 23 / 7])
    u_c = source_coordinates(2, 3)
    assert u_c == pytest.approx([5 / 6, 3 / 2, 13 / 6])
    # nearest: floor(u + 0.5); column u = 1.5 is a tie and goes to pixel 2 (box kernel [-0.5, 0.5))
    near = imresize(a, (7, 3), "nearest")
    rows = [1, 1, 2, 2, 2, 3, 3]  # floor(u_r + 0.5)
    cols = [1, 2, 2]
    assert near == pytest.approx(a[np.ix_([r - 1 for r in rows], [c - 1 for c in cols])])

    # bilinear, by hand: value(u, v) with clamping outside [1, n]
    def lin(v: float, vals: list[float]) -> float:
        v = min(max(v, 1.0), len(vals))
        lo = int(np.floor(v))
        hi = min(lo + 1, len(vals))
        return vals[lo - 1] * (1 - (v - lo)) + vals[hi - 1] * (v - lo)

    want = np.array([[lin(uc, [lin(ur, list(a[:, j])) for j in range(2)]) for uc in u_c]
                     for ur in u_r])  # fmt: skip
    assert imresize(a, (7, 3), "bilinear") == pytest.approx(want)
    # a few cells worked out: (row u 8/7, col u 5/6 -> clamped to 1) = 1 + 2 * (1/7)
    assert imresize(a, (7, 3), "bilinear")[1, 0] == pytest.approx(1 + 2 / 7)
    assert imresize(a, (7, 3), "bilinear")[3, 1] == pytest.approx(3.5)


def test_bilinear_reproduces_matlabs_recorded_output() -> None:
    """MATLAB resizes rows first and rounds a uint8 image to uint8 after each pass (halves up).
    With that, ours equals MATLAB's recorded output in every cell whose exact value is not a
    .5 tie (the weights are multiples of 1/6, so many are); at a tie MATLAB's own float
    weights decide, and both results are one of the two neighbours."""
    from fractions import Fraction

    rows, cols = axis_weights(7, 11, "bilinear", 1.5), axis_weights(10, 15, "bilinear", 1.5)
    r = lambda x: np.floor(x + 0.5)  # noqa: E731
    first = r(rows @ IN)
    ours = r(first @ cols.T)
    fc = np.array([[Fraction(x).limit_denominator(60) for x in row] for row in cols], object)
    exact = first.astype(int).astype(object).dot(fc.T)
    tie = np.vectorize(lambda x: x.denominator == 2)(exact)
    assert (~tie).sum() >= 100
    assert np.array_equal(ours[~tie], MATLAB_BILINEAR_15[~tie])
    assert np.all(np.abs(ours - MATLAB_BILINEAR_15)[tie] <= 1)


def test_which_opencv_flag_is_matlabs_nearest() -> None:
    """INTER_NEAREST_EXACT is MATLAB's 'nearest' on the 55 x 305 -> 460 x 345 resize;
    INTER_NEAREST is not; INTER_LINEAR (float) is MATLAB's 'bilinear' when enlarging."""
    a = np.random.default_rng(0).uniform(1, 80, (55, 305)).astype(np.float32)
    ours = imresize(a, (460, 345), "nearest")
    exact = cv2.resize(a, (345, 460), interpolation=cv2.INTER_NEAREST_EXACT)
    plain = cv2.resize(a, (345, 460), interpolation=cv2.INTER_NEAREST)
    assert np.array_equal(ours, exact.astype(np.float64))
    assert not np.array_equal(ours, plain.astype(np.float64))
    lin = cv2.resize(a, (345, 460), interpolation=cv2.INTER_LINEAR)
    assert imresize(a, (460, 345), "bilinear") == pytest.approx(lin, rel=1e-5)


def test_shrinking_is_refused() -> None:
    with pytest.raises(ValueError, match="antialias"):
        imresize(np.ones((5, 5)), (4, 6), "bilinear")


# ---------------------------------------------------------------------------- protocol arithmetic


def _proto(name: str, size: tuple[int, int]):
    from dataclasses import replace

    return replace(PROTOCOLS[name], map_size=size)


def test_laina_c1_pools_masked_pixels_over_images() -> None:
    """Map size = grid size (both resizes are the identity): sums over pixels with 0 < gt < 70
    of all images, divided by their count."""
    gt = np.array([[[10.0, 80.0]], [[20.0, 40.0]]])  # 80 m is outside C1
    pred = np.array([[[20.0, 1.0]], [[10.0, 40.0]]])
    b = score_protocol(_proto("laina_c1", (1, 2)), pred, gt)
    rel = (10 / 10 + 10 / 20 + 0) / 3
    rms = np.sqrt((100 + 100 + 0) / 3)
    lg = (np.log10(2) + np.log10(2) + 0) / 3
    assert (b["rel"], b["rms_m"], b["log10"]) == pytest.approx((rel, rms, lg))
    assert b["n_pixels"] == 3 and b["n_images"] == 2 and b["images_as_expected"] is False


def test_karsch_averages_per_image_errors_over_every_pixel() -> None:
    """No mask (80 m counts), per-image means, then the mean over images; rmse per image."""
    gt = np.array([[[10.0, 80.0]], [[20.0, 40.0]]])
    pred = np.array([[[20.0, 80.0]], [[10.0, 40.0]]])
    p = _proto("karsch", (1, 2))
    from dataclasses import replace

    b = score_protocol(replace(p, gt_quantize="none"), pred, gt)
    rel = ((1.0 + 0) / 2 + (0.5 + 0) / 2) / 2
    rms = (np.sqrt(100 / 2) + np.sqrt(100 / 2)) / 2
    lg = ((np.log10(2) + 0) / 2 + (np.log10(2) + 0) / 2) / 2
    assert (b["rel"], b["rms_m"], b["log10"]) == pytest.approx((rel, rms, lg))
    assert b["n_pixels"] == 4


def test_uint16_minmax_storage_by_hand() -> None:
    d = np.array([1.0, 2.0, 1.0 + 80.0 / 3, 81.0])
    q = quantize_uint16_minmax(d)
    # (1 + 80/3 - 1) / 80 * 65535 = 21845 exactly: kept; min and max are exact
    assert q[[0, 2, 3]] == pytest.approx(d[[0, 2, 3]], abs=1e-12)
    stored = np.floor(65535 * (2.0 - 1.0) / 80.0 + 0.5)  # 819.1875 -> 819
    assert q[1] == pytest.approx(stored / 65535 * 80 + 1)
    assert abs(q[1] - 2.0) <= 0.5 * 80 / 65535
    assert quantize_uint16_minmax(np.full(3, 7.0)) == pytest.approx([7.0] * 3)


def test_laina_c1_resizes_gt_nearest_and_pred_bilinear() -> None:
    """On a 1 x 2 grid to 1 x 4: gt nearest [a a b b], pred bilinear at u = 0.75, 1.25, 1.75,
    2.25 (clamped): [p1, 0.75 p1 + 0.25 p2, 0.25 p1 + 0.75 p2, p2]."""
    gt = np.array([[[10.0, 30.0]]])
    pred = np.array([[[10.0, 30.0]]])
    b = score_protocol(_proto("laina_c1", (1, 4)), pred, gt)
    pm = np.array([10.0, 15.0, 25.0, 30.0])
    gm = np.array([10.0, 10.0, 30.0, 30.0])
    assert b["rel"] == pytest.approx(np.mean(np.abs(gm - pm) / gm))
    assert b["rms_m"] == pytest.approx(np.sqrt(np.mean((gm - pm) ** 2)))


@settings(max_examples=10, deadline=None)
@given(depths=st.lists(st.floats(0.5, 90.0), min_size=1, max_size=3))
def test_prediction_equal_to_ground_truth_scores_zero(depths: list[float]) -> None:
    """Under every protocol a prediction equal to a ground truth that both resize rules keep
    (a flat map per image) scores zero; on a non-flat grid the protocols resize the two by
    different rules, and that floor is what each block's ``oracle`` records."""
    gt = np.stack([np.full((5, 7), d) for d in depths])
    for name, b in score_protocols(gt, gt).items():
        if b["n_pixels"]:
            assert (b["rel"], b["log10"], b["rms_m"]) == pytest.approx((0, 0, 0), abs=1e-12), name
            assert b["oracle"] == {k: b[k] for k in ("rel", "log10", "rms_m")}
        else:  # every depth outside C1: nothing to count, so no value (NaN), not zero
            assert np.isnan(b["rel"]) and name == "laina_c1" and min(depths) >= 70


def test_oracle_is_positive_on_a_textured_grid() -> None:
    gt = np.random.default_rng(1).uniform(2, 60, (2, 5, 7))
    blocks = score_protocols(gt, gt)
    assert blocks["laina_c1"]["oracle"]["rms_m"] > 0.1  # nearest gt against bilinear pred


def test_an_oracle_is_scored_once_per_protocol_and_ground_truth(monkeypatch) -> None:
    """A second run on the same ground truth reuses the oracle, and gets the one a fresh
    process would score; another ground truth (one byte of it) or protocol scores its own."""
    import replication.evaluation.protocols as protocols

    rng = np.random.default_rng(2)
    gt = rng.uniform(2, 60, (3, 5, 7))
    pred_a, pred_b = rng.uniform(2, 60, (2, 3, 5, 7))
    monkeypatch.setattr(protocols, "_ORACLES", {})
    first = score_protocols(pred_a, gt)
    monkeypatch.setattr(protocols, "_ORACLES", {})
    fresh_b = score_protocols(pred_b, gt)
    calls = []
    real = protocols._score
    monkeypatch.setattr(
        protocols, "_score", lambda p, preds, d: calls.append(len(preds)) or real(p, preds, d)
    )
    again_b = score_protocols(pred_b, gt)
    assert again_b == fresh_b and calls == [1] * len(again_b)  # no oracle scored again
    assert {k: b["oracle"] for k, b in first.items()} == {
        k: b["oracle"] for k, b in again_b.items()
    }
    again_b["laina_c1"]["oracle"]["rel"] = -1.0  # a caller's edit does not reach the memo
    assert score_protocols(pred_b, gt) == fresh_b
    calls.clear()
    other = gt.copy()
    other[1, 2, 3] = np.nextafter(other[1, 2, 3], 100.0)
    score_protocols(pred_b, other)
    assert calls == [2] * len(again_b)
    calls.clear()
    score_protocols(pred_b, gt, (_proto("laina_c1", (9, 9)),))
    assert calls == [2]
    calls.clear()  # other BLAS threads round the resize's products otherwise: scored anew
    monkeypatch.setattr(protocols, "_blas_threads", lambda: "[('openblas', 7)]")
    score_protocols(pred_b, gt)
    assert calls == [2] * len(again_b)


def test_grid_larger_than_the_map_is_not_scored() -> None:
    b = score_protocol(_proto("laina_c1", (4, 4)), np.ones((1, 5, 3)), np.ones((1, 5, 3)))
    assert b["scored"] is False and b["rel"] is None and "antialias" in b["reason"]


def test_bad_protocol_file_raises(tmp_path: Path) -> None:
    bad = tmp_path / "p.yaml"
    bad.write_text(PROTOCOLS_YAML.read_text().replace("pooling: pixels", "pooling: vibes", 1))
    with pytest.raises(ConfigError, match="pooling"):
        load_protocols(bad)


def test_published_rows_name_a_protocol_of_their_criterion() -> None:
    for r in load_published().test134:
        p = PROTOCOLS[r.protocol]
        assert r.protocol_assumed == (r.criterion == "unstated")
        assert r.protocol_assumed or p.criterion == r.criterion
    assert {r.id: r.protocol for r in load_published().test134}["t134-karsch2014"] == "karsch"


# ---------------------------------------------------------------------------- a real run


def _laina_by_hand(pred: np.ndarray, depth: np.ndarray) -> tuple[float, float, float, int]:
    """FCRN's evaluateMake3D.m + error_metrics.m in a few lines of numpy (not the evaluator)."""
    n, rows, cols = pred.shape
    h, w = 460, 345

    def coords(n_in: int, n_out: int) -> np.ndarray:
        s = n_out / n_in
        return np.arange(1, n_out + 1) / s + 0.5 * (1 - 1 / s)

    ur, uc = coords(rows, h), coords(cols, w)
    nr, nc = np.floor(ur + 0.5).astype(int) - 1, np.floor(uc + 0.5).astype(int) - 1
    r0 = np.clip(np.floor(ur).astype(int), 1, rows) - 1
    r1 = np.clip(np.floor(ur).astype(int) + 1, 1, rows) - 1
    c0 = np.clip(np.floor(uc).astype(int), 1, cols) - 1
    c1 = np.clip(np.floor(uc).astype(int) + 1, 1, cols) - 1
    fr, fc = (ur - np.floor(ur))[:, None], (uc - np.floor(uc))[None, :]
    rel = sq = lg = cnt = 0.0
    for i in range(n):
        g = depth[i].astype(np.float64)[np.ix_(nr, nc)]
        p = pred[i].astype(np.float64)
        top = p[np.ix_(r0, c0)] * (1 - fc) + p[np.ix_(r0, c1)] * fc
        bot = p[np.ix_(r1, c0)] * (1 - fc) + p[np.ix_(r1, c1)] * fc
        pm = top * (1 - fr) + bot * fr
        m = (g > 0) & (g < 70)
        rel += np.sum(np.abs(g[m] - pm[m]) / g[m])
        sq += np.sum((g[m] - pm[m]) ** 2)
        lg += np.sum(np.abs(np.log10(g[m]) - np.log10(pm[m])))
        cnt += m.sum()
    return rel / cnt, lg / cnt, float(np.sqrt(sq / cnt)), int(cnt)


@pytest.fixture(scope="module")
def t134_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small train400_test134 run (haze) on a tiny synthetic set."""
    from replication.config import compose_plain
    from replication.experiment import run_experiment
    from replication.synthetic import synthesize

    base = tmp_path_factory.mktemp("t134")
    data = synthesize(base / "data", n_train=12, n_test=4, seed=0, image_size=(64, 48),
                      grid_shape=(16, 24), progress=False, workers=1)  # fmt: skip
    cfg = compose_plain(["cue=haze", "split=train400_test134"])
    cfg["dataset"].update(root=str(data), generate_if_missing=False)
    cfg.update(cache_dir=str(base / "cache"), progress=False, workers=1)
    run_experiment(cfg, base / "run")
    return base / "run"


def test_run_records_protocol_blocks_and_laina_recomputed(t134_run: Path) -> None:
    m = json.loads((t134_run / "metrics.json").read_text())
    assert set(m["protocols"]) == {"laina_c1", "karsch"}
    npz = np.load(t134_run / "predictions.npz")
    rel, lg, rms, cnt = _laina_by_hand(npz["pred"], npz["depth"])
    b = m["protocols"]["laina_c1"]
    assert (b["rel"], b["log10"], b["rms_m"]) == pytest.approx((rel, lg, rms), abs=1e-6)
    assert b["n_pixels"] == cnt and b["n_images"] == len(npz["stems"])
    assert b["images_as_expected"] is False and b["n_images_expected"] == 134
    assert m["protocols"]["karsch"]["n_pixels"] == len(npz["stems"]) * 460 * 345
    assert "grid_imgmean_c1_rel" in m["metrics"]["all"]
    assert not any(k.startswith("imgmean_") for k in m["metrics"]["all"])


def test_make_replicate_runs_test134_for_both_feature_sets() -> None:
    """The Makefile's EXPERIMENTS compose to train400_test134 runs of every feature set, so the
    report's Test134 section has make3d_code runs too (not 'ALL (variant missing)')."""
    import re

    from replication.config import compose_plain, group_options

    make = (Path(__file__).parents[1] / "Makefile").read_text()
    (line,) = re.findall(r"^EXPERIMENTS \?= (.+)$", make, flags=re.M)
    got = set()
    for e in line.split():
        cfg = compose_plain([f"+experiment={e}"])
        got.add((cfg["features"].get("name", "default"), cfg["split"].get("protocol")))
    for fs in group_options("features"):
        assert (fs, "train400_test134") in got, fs


def _script_errors(p, pred: np.ndarray, depth: np.ndarray) -> tuple[float, float, float]:
    """A protocol's rel, log10, rms (m) as its script writes them: image by image, each map
    resized alone, the kept pixels gathered, the three errors taken term by term."""
    terms = []
    for i in range(pred.shape[0]):
        gt = quantize_uint16_minmax(depth[i]) if p.gt_quantize == "uint16_minmax" else depth[i]
        gm, pm = imresize(gt, p.map_size, p.gt_resize), imresize(pred[i], p.map_size, p.pred_resize)
        keep = np.ones(gm.shape, bool) if p.mask is None else (gm > p.mask[0]) & (gm < p.mask[1])
        g, q = gm[keep], pm[keep]
        terms.append((np.abs(g - q) / g, np.abs(np.log10(g) - np.log10(q)), (g - q) ** 2))
    if p.pooling == "pixels":
        rel, lg, sq = (np.concatenate([t[j] for t in terms]) for j in range(3))
        return rel.mean(), lg.mean(), np.sqrt(sq.mean())
    return tuple(np.mean([f(t) for t in terms]) for f in (
        lambda t: t[0].mean(), lambda t: t[1].mean(), lambda t: np.sqrt(t[2].mean())))  # fmt: skip


@settings(max_examples=25, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from(sorted(PROTOCOLS)),
    st.integers(1, 3),
    st.tuples(st.integers(4, 9), st.integers(4, 9)),
)
def test_every_protocol_scores_as_its_script_does(seed, name, n, grid):
    """The reused-buffer scorer equals the scripts' image-by-image arithmetic on random grids,
    with depths beyond the C1 cap so that masks drop pixels."""
    p = _proto(name, (grid[0] + 3, grid[1] + 5))
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.5, 90.0, (n, *grid))
    pred = rng.uniform(0.5, 90.0, (n, *grid))
    b = score_protocol(p, pred, depth)
    assert (b["rel"], b["log10"], b["rms_m"]) == pytest.approx(
        _script_errors(p, pred, depth), rel=1e-12, nan_ok=True
    )
