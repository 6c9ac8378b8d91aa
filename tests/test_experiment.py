"""End-to-end runs on a small synthetic set: the plain function, the Hydra app, predict."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from replication.config import compose_plain
from replication.errors import ConfigError, DataError
from replication.experiment import run_experiment

REPO = Path(__file__).resolve().parents[1]
CUES = ("baseline", "canny", "haze", "saxena_nb", "texture_energy", "texture_gradient")
METRIC_KEYS = ("rms_ln", "rms_log10", "log10", "rel", "rms_m")


def make_cfg(root: Path, cache: Path, cue: str, **split) -> dict:
    plain = compose_plain([f"cue={cue}", "dataset=make3d"])
    plain["dataset"]["root"] = str(root)
    plain["split"].update({"n_train": 32, "n_test": 8, "seed": 0, **split})
    plain.update(cache_dir=str(cache), progress=False, workers=2)
    return plain


@pytest.fixture(scope="module")
def all_runs(small_synthetic, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    cache = out / "cache"
    return {
        cue: run_experiment(make_cfg(small_synthetic, cache, cue), out / cue) for cue in CUES
    } | {"_dir": out}


def test_run_writes_every_output_and_the_metrics_contract(all_runs):
    run_dir = all_runs["_dir"] / "haze"
    for name in ("metrics.json", "model.npz", "split.json", "predictions.npz", "provenance.json"):
        assert (run_dir / name).is_file(), name
    m = json.loads((run_dir / "metrics.json").read_text())
    for key in ("cue", "n_features", "n_train", "n_test", "split_seed", "dataset", "metrics"):
        assert key in m
    assert (m["cue"], m["n_features"], m["n_train"], m["n_test"]) == ("haze", 76, 32, 8)
    assert set(m["metrics"]) == {"all", "forest", "campus", "forest_campus", "indoor"}
    for env in m["metrics"].values():
        assert all(np.isfinite(env[k]) and np.isfinite(env[f"c1_{k}"]) for k in METRIC_KEYS)
    assert len(m["per_image"]) == 8 and len(m["per_row"]["rms_ln"]) == 12
    pred = np.load(run_dir / "predictions.npz")
    assert pred["pred"].shape == (8, 12, 40) and pred["valid"].dtype == bool
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["fingerprint"] == m["fingerprint"] and "numpy" in prov["versions"]
    assert set(prov["timing"]) >= {"data", "solve", "predict"}
    split = json.loads((run_dir / "split.json").read_text())
    assert not set(split["train"]) & set(split["test"])


def test_a_run_records_the_threads_it_had(all_runs, small_synthetic):
    # the BLAS thread count is not part of a run's identity (it moves numbers by rounding
    # only), so the run records it
    from threadpoolctl import threadpool_info, threadpool_limits

    out = all_runs["_dir"] / "threads"
    with threadpool_limits(limits=1):
        run_experiment(make_cfg(small_synthetic, all_runs["_dir"] / "cache", "haze"), out)
    prov = json.loads((out / "provenance.json").read_text())
    blas = prov["threads"]["blas"]
    assert blas and {q["internal_api"] for q in blas} == {
        q["internal_api"] for q in threadpool_info()
    }
    assert all(q["num_threads"] == 1 for q in blas)
    assert isinstance(prov["threads"]["opencv"], int)
    default = json.loads((all_runs["_dir"] / "haze" / "provenance.json").read_text())["threads"]
    assert sorted(q["num_threads"] for q in default["blas"]) == sorted(
        q["num_threads"] for q in threadpool_info()
    )


@pytest.mark.parametrize("cue", [c for c in CUES if c != "baseline"])
def test_every_cue_beats_the_bias_only_baseline(all_runs, cue):
    # the synthetic scenes put objects at different depths across columns: a bias per row
    # cannot follow them, image features can
    assert (
        all_runs[cue]["metrics"]["all"]["rms_ln"] < all_runs["baseline"]["metrics"]["all"]["rms_ln"]
    )


def test_haze_beats_baseline_widely_on_hazy_outdoor_scenes(all_runs):
    # two test images per environment: one environment alone is noise, the three outdoor ones
    # together are not (measured on seeds 0-2: haze / baseline 0.76, 0.54, 0.73)
    outdoor = ("forest", "campus", "forest_campus")

    def mean_rms(cue):
        return np.mean([all_runs[cue]["metrics"][e]["rms_ln"] for e in outdoor])

    assert mean_rms("haze") < 0.8 * mean_rms("baseline")


def test_rank_deficient_canny_design_is_solved_and_recorded(all_runs):
    ranks = all_runs["canny"]["model"]["rank"]
    assert max(ranks) < 456  # binary edge map: k=1 and k=2 columns are equal


def test_runs_are_deterministic(small_synthetic, all_runs, tmp_path):
    again = run_experiment(make_cfg(small_synthetic, tmp_path / "cache", "canny"), tmp_path / "r")
    assert again["metrics"] == all_runs["canny"]["metrics"]


def test_other_seed_gives_another_split(small_synthetic, all_runs, tmp_path):
    other = run_experiment(
        make_cfg(small_synthetic, all_runs["_dir"] / "cache", "haze", seed=1), tmp_path
    )
    first = json.loads((all_runs["_dir"] / "haze" / "split.json").read_text())
    second = json.loads((tmp_path / "split.json").read_text())
    assert first["test"] != second["test"] and other["split_seed"] == 1


def test_shared_gram_equals_a_variant_only_fit(small_synthetic, all_runs, tmp_path):
    # Exact in float64 (tests/test_model.py); here float32 GEMM rounding (~1e-7 relative) is
    # amplified by this tiny set's conditioning (condition numbers ~1e9): measured 2e-4.
    cfg = make_cfg(small_synthetic, tmp_path / "cache", "texture_gradient")
    cfg["model"]["share_gram"] = False
    alone = run_experiment(cfg, tmp_path / "alone")
    shared = all_runs["texture_gradient"]["metrics"]["all"]
    for k in METRIC_KEYS:
        assert alone["metrics"]["all"][k] == pytest.approx(shared[k], rel=1e-3)


def test_bad_data_is_a_clear_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no Make3D"):
        run_experiment(make_cfg(tmp_path / "empty", tmp_path / "c", "haze"), tmp_path / "o")
    with pytest.raises(ConfigError, match="n_train"):
        cfg = make_cfg(tmp_path / "empty", tmp_path / "c", "haze")
        cfg["split"]["n_train"] = 0
        run_experiment(cfg, tmp_path / "o")


def test_too_large_split_is_a_config_error(small_synthetic, tmp_path):
    with pytest.raises(ConfigError):
        run_experiment(make_cfg(small_synthetic, tmp_path / "c", "haze", n_train=40), tmp_path)


def _app(*args, cwd=REPO):
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    return subprocess.run(
        [sys.executable, "-m", "replication.run", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


# the Hydra app in its own process (a Python start and a compose each): `make test-slow`
@pytest.mark.slow
def test_hydra_app_end_to_end(small_synthetic, tmp_path):
    out = tmp_path / "run"
    res = _app(
        "dataset=make3d",
        f"dataset.root={small_synthetic}",
        "cue=texture_energy",
        "split.n_train=32",
        "split.n_test=8",
        f"cache_dir={tmp_path / 'cache'}",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["cue"] == "texture_energy" and m["n_features"] == 342
    assert (out / ".hydra" / "config.yaml").is_file()


@pytest.mark.slow
def test_hydra_sweep_with_joblib(small_synthetic, tmp_path):
    res = _app(
        "-m",
        "dataset=make3d",
        f"dataset.root={small_synthetic}",
        "cue=baseline,haze",
        "split.seed=0,1",
        "split.n_train=32",
        "split.n_test=8",
        f"cache_dir={tmp_path / 'cache'}",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    )
    assert res.returncode == 0, res.stderr
    names = [p.parent.name for p in (tmp_path / "sweep").glob("*/metrics.json")]
    # <cue>_<features>_<split>_<run id>: the readable part, then the hash of the settings
    done = sorted(n.rsplit("_", 1)[0] for n in names)
    assert done == [f"{c}_default_seed{s}" for c in ("baseline", "haze") for s in (0, 1)]
    assert all(len(n.rsplit("_", 1)[1]) == 8 for n in names)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["cue=nope"], "cue"),
        (["split.sed=3"], "split.sed"),
        (["dataset=make3d"], "dataset.root"),
        (["dataset=make3d", "dataset.root=/no/such/folder"], "no such folder"),
    ],
)
def test_hydra_app_bad_override_is_one_line_exit_2(args, needle):
    res = _app(*args)
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0], res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.slow
def test_hydra_app_bad_data_is_one_line_exit_2(tmp_path):
    (tmp_path / "img-a.jpg").write_bytes(b"\xff\xd8 truncated")
    res = _app("dataset=make3d", f"dataset.root={tmp_path}", f"hydra.run.dir={tmp_path / 'o'}")
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and "error:" in res.stderr


@pytest.mark.parametrize(("suffix", "size"), [(".png", (97, 61)), (".jpg", (333, 517))])
def test_predict_on_an_image_of_odd_size(all_runs, tmp_path, suffix, size, monkeypatch, capsys):
    import replication.predict
    from replication.cli import main

    titles = []
    real = replication.predict.write_png
    monkeypatch.setattr(
        replication.predict, "write_png", lambda d, p, t=None: titles.append(t) or real(d, p, t)
    )
    rng = np.random.default_rng(0)
    img = tmp_path / f"photo{suffix}"
    cv2.imwrite(str(img), rng.integers(0, 255, (*size, 3), dtype=np.uint8))
    model = all_runs["_dir"] / "canny" / "model.npz"
    out = tmp_path / "depth.npy"
    assert main(["predict", str(img), "--model", str(model), "--out", str(out), "--png"]) == 0
    depth = np.load(out)
    assert depth.shape == (12, 40) and np.all(depth > 0)
    assert out.with_suffix(".png").stat().st_size > 0
    # the model was trained on the synthetic scenes: one warning line, and the picture says so;
    # neither size has the training images' aspect ratio (340 x 256): a second one says that
    err = capsys.readouterr().err
    assert err.count("warning:") == 2 and "synthetic scenes, not on Make3D" in err
    assert "stretched to 256 x 340" in err
    assert "SYNTHETIC" in titles[0] and "stretched from" in titles[0]


def test_model_records_what_it_was_trained_on(all_runs):
    from replication.model import RowModels

    meta = RowModels.load(all_runs["_dir"] / "haze" / "model.npz").meta
    trained = meta["trained_on"]
    assert trained["dataset"] == "synthetic" and trained["protocol"] == "random"
    assert trained["fingerprint"] == all_runs["haze"]["fingerprint"]
    assert trained["n_train"] == len(trained["train"]) == 32 and trained["split_seed"] == 0


def test_predict_errors(all_runs, tmp_path, capsys):
    from replication.cli import main

    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 not really")
    model = all_runs["_dir"] / "haze" / "model.npz"
    assert main(["predict", str(bad), "--model", str(model), "--out", str(tmp_path / "o.npy")]) == 2
    assert "bad.jpg" in capsys.readouterr().err
    assert main(["predict", str(bad), "--model", str(tmp_path / "none.npz"), "--out", "x.npy"]) == 2
    assert "none.npz" in capsys.readouterr().err


def test_predict_matches_the_run_prediction(all_runs, small_synthetic):
    """predict on a test image reproduces the run's own prediction for it."""
    from replication.data.make3d import load_image
    from replication.model import RowModels
    from replication.predict import predict_depth

    run_dir = all_runs["_dir"] / "saxena_nb"
    preds = np.load(run_dir / "predictions.npz")
    stem = str(preds["stems"][0])
    depth = predict_depth(
        load_image(small_synthetic / "Train400Img" / f"img-{stem}.jpg"),
        RowModels.load(run_dir / "model.npz"),
    )
    np.testing.assert_allclose(depth, preds["pred"][0], rtol=1e-4)
