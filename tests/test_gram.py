"""The shared normal equations: one pass for every training set of a sweep, read by the jobs."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from replication.config import compose_plain, sweep_jobs
from replication.experiment import run_experiment
from replication.gram import prepare
from tests.make3d_fixtures import write_categories, write_pair

TRAIN = [f"t{i:02d}-p-1t0" for i in range(14)]
TEST = [f"q{i:02d}-p-1t0" for i in range(5)]


@pytest.fixture(scope="module")
def two_sets(tmp_path_factory):
    """A tiny Make3D download: 14 Train400 pairs and 5 Test134 pairs in the archives' folders."""
    root = tmp_path_factory.mktemp("make3d")
    rng = np.random.default_rng(0)
    for i, s in enumerate(TRAIN):
        depth = rng.uniform(2, 60, (6, 8))
        write_pair(root, s, (60, 40), depth=depth, image_dir="Train400Img",
                   depth_dir="Train400Depth", seed=i)  # fmt: skip
    for i, s in enumerate(TEST):
        depth = rng.uniform(2, 60, (6, 8))
        write_pair(root, s, (60, 40), depth=depth, image_dir="Test134",
                   depth_dir="Gridlaserdata", seed=100 + i)  # fmt: skip
    write_categories(root, {s: ("forest", "campus")[i % 2] for i, s in enumerate(TRAIN + TEST)})
    return root


def _cfgs(root, cache, overrides):
    base = [
        "dataset=make3d",
        f"dataset.root={root}",
        f"cache_dir={cache}",
        "progress=false",
        "workers=1",
    ]
    return [compose_plain(base + job) for job in sweep_jobs(overrides)]


SWEEP = ["cue=haze,saxena_nb,baseline", "split.seed=0,1", "split.n_train=9", "split.n_test=4"]


def test_sweep_jobs_expand_like_hydra():
    jobs = sweep_jobs(["+experiment=paper_cues", "split.seed=0,1"])
    assert len(jobs) == 6
    assert sorted(j for job in jobs for j in job if j.startswith("cue=")) == sorted(
        2 * ["cue=haze", "cue=texture_energy", "cue=texture_gradient"]
    )
    assert len(sweep_jobs(["+experiment=all_variants"])) == 6 * 5


def test_one_pass_serves_every_job_and_equals_cold_runs(two_sets, tmp_path):
    cfgs = _cfgs(two_sets, tmp_path / "warm", SWEEP)
    cfgs += _cfgs(two_sets, tmp_path / "warm", ["cue=haze", "split=train400_test134"])
    summary = prepare(cfgs, progress=False)
    # seeds 0 and 1 and Train400 whole: three training sets from one pass over 14 images, and
    # the bias-only model's target statistics of seeds 0 and 1 (own keys, no energies); the
    # second pass reads some of the same 14 images, which count once
    assert (summary.built, summary.not_shared, summary.images) == (5, 0, 14)
    assert prepare(cfgs, progress=False).built == 0  # all cached now
    for i, cfg in enumerate(cfgs):
        warm = run_experiment(cfg, tmp_path / f"warm{i}")
        assert "gram" not in warm["timing"] and "gram_cache_read" in warm["timing"]
        cold_cfg = {**cfg, "cache_dir": str(tmp_path / f"cold{i}")}
        cold = run_experiment(cold_cfg, tmp_path / f"cold{i}")
        assert "gram" in cold["timing"]
        # the same float32 products; only the order of their float64 sums differs (~1e-16),
        # which this tiny ill-conditioned set amplifies to ~1e-9 (measured)
        for env, m in cold["metrics"].items():
            for k, v in m.items():
                assert warm["metrics"][env][k] == pytest.approx(v, rel=1e-7, abs=1e-12), (env, k)


def test_test134_protocol_trains_on_train400_and_tests_on_test134(two_sets, tmp_path):
    (cfg,) = _cfgs(two_sets, tmp_path, ["cue=haze", "split=train400_test134"])
    m = run_experiment(cfg, tmp_path / "run")
    assert (m["protocol"], m["split_seed"], m["n_train"], m["n_test"]) == (
        "train400_test134",
        None,
        14,
        5,
    )
    assert {r["set"] for r in m["per_image"]} == {"test134"}
    split = json.loads((tmp_path / "run" / "split.json").read_text())
    assert sorted(split["train"]) == TRAIN and sorted(split["test"]) == TEST
    assert m["split"]["left_out"] == [] and m["dataset"] == "make3d"


def test_predict_with_a_model_trained_on_make3d_does_not_warn(two_sets, tmp_path, capsys):
    from replication.cli import main

    (cfg,) = _cfgs(two_sets, tmp_path, ["cue=haze", "split=train400_test134"])
    run_experiment(cfg, tmp_path / "run")
    img = next((two_sets / "Test134").iterdir())
    out = tmp_path / "d.npy"
    assert (
        main(
            ["predict", str(img), "--model", str(tmp_path / "run" / "model.npz"), "--out", str(out)]
        )
        == 0
    )
    assert "warning" not in capsys.readouterr().err


def test_papers_split_never_draws_test134(two_sets, tmp_path):
    for cfg in _cfgs(
        two_sets,
        tmp_path,
        ["cue=baseline", "split.seed=0,1,2,3", "split.n_train=10", "split.n_test=4"],
    ):
        m = run_experiment(cfg, tmp_path / f"s{cfg['split']['seed']}")
        split = json.loads((tmp_path / f"s{cfg['split']['seed']}" / "split.json").read_text())
        assert not set(split["train"] + split["test"]) & set(TEST)
        assert {r["set"] for r in m["per_image"]} == {"train400"}


def test_the_statistics_read_last_are_reused_while_their_file_is_the_one_read(
    tmp_path, monkeypatch
):
    import os

    import replication.gram as gram
    from replication.normal_equations import RowStatistics

    def stats(v: float) -> RowStatistics:
        return RowStatistics(np.array([3]), np.full((1, 2), v), np.ones((1, 2)),
                             np.full((1, 2, 2), v), np.zeros((1, 2)), np.zeros(1), np.zeros(1),
                             np.zeros(1), np.ones(1))  # fmt: skip

    def value(path):
        got, reused = gram._read(path)
        return None if got is None else float(got.gram[0, 0, 0]), reused

    monkeypatch.setattr(gram, "_last_read", [None])
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    stats(1.0).save(a)
    stats(2.0).save(b)
    first, reused = gram._read(a)
    assert not reused and gram._read(a) == (first, True)  # read once
    with pytest.raises(ValueError, match="read-only"):
        first.gram[0, 0, 0] = 5.0  # shared: nobody may change it
    assert value(b) == (2.0, False) and value(a) == (1.0, False)  # one held at a time
    # rewritten as a new file under the same name, with the old file's times: read again
    old = os.stat(a)
    stats(7.0).save(a)
    os.utime(a, ns=(old.st_atime_ns, old.st_mtime_ns))
    assert value(a) == (7.0, False)
    # rewritten in place, same size, its modification time put back (cp -p): read again
    old = os.stat(a)
    stats(8.0).save(tmp_path / "c.npz")
    a.write_bytes((tmp_path / "c.npz").read_bytes())
    os.utime(a, ns=(old.st_atime_ns, old.st_mtime_ns))
    assert os.stat(a).st_ino == old.st_ino and os.stat(a).st_size == old.st_size
    assert value(a) == (8.0, False) and value(a) == (8.0, True)
    a.unlink()
    assert value(a) == (None, False) and gram._last_read == [None]  # gone: let go
    assert value(b) == (2.0, False) and value(tmp_path) == (None, False)  # a folder
    assert gram._last_read == [None]
    assert value(b) == (2.0, False)
    os.mkfifo(tmp_path / "pipe.npz")  # no writer: a blocking open would never return
    assert value(tmp_path / "pipe.npz") == (None, False) and gram._last_read == [None]
    # damaged: cut short (no zip directory), or one stored byte changed (its CRC-32 fails)
    raw = b.read_bytes()
    (tmp_path / "short.npz").write_bytes(raw[: len(raw) // 2])
    flipped = bytearray(raw)
    two = np.float64(2.0).tobytes()  # b's Gram values, stored after the member's name
    flipped[raw.index(two, raw.index(b"gram.npy")) + 7] ^= 1
    (tmp_path / "flipped.npz").write_bytes(bytes(flipped))
    assert value(tmp_path / "short.npz") == (None, False)
    assert value(tmp_path / "flipped.npz") == (None, False)


def test_a_run_times_reused_statistics_apart_from_read_ones(tmp_path, monkeypatch):
    import replication.gram as gram
    from replication.normal_equations import RowStatistics
    from replication.provenance import StageTimer

    monkeypatch.setattr(gram, "_last_read", [None])
    path = tmp_path / "g.npz"
    RowStatistics(np.array([3]), np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 2, 2)),
                  np.zeros((1, 2)), np.zeros(1), np.zeros(1), np.zeros(1),
                  np.ones(1)).save(path)  # fmt: skip
    monkeypatch.setattr(gram, "statistics_path", lambda *a, **k: path)
    first, second = StageTimer(), StageTimer()
    gram.training_statistics({"cache_dir": str(tmp_path)}, SimpleNamespace(fingerprint="x"), (),
                             None, first)  # fmt: skip
    gram.training_statistics({"cache_dir": str(tmp_path)}, SimpleNamespace(fingerprint="x"), (),
                             None, second)  # fmt: skip
    assert set(first.stages) == {"gram_cache_read"} and set(second.stages) == {"gram_reused"}
