"""The report refuses runs that read other inputs than their configs' paths show.

A labels file and a split file are named by path in a run's config; rewritten between two runs,
the paths (and so the configs' settings) stay the same while the runs' test images and
environments differ. The runs record what they read (``metrics.json`` ``labels.sha256``,
``split.json``) and the report compares that; the run folder's ``run_id`` hashes the files'
contents.
"""

from __future__ import annotations

import json
import os
import shutil

import pytest

from replication.config import compose_plain
from replication.errors import ConfigError
from replication.experiment import run_experiment
from replication.identity_of_run import run_id
from replication.report.runs import load_runs

SIZES = ["dataset.generate.n_train=24", "dataset.generate.n_test=8",
         "dataset.generate.image_size=[64,48]", "dataset.generate.grid_shape=[6,10]"]  # fmt: skip


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from replication.synthetic import synthesize

    root = tmp_path_factory.mktemp("inputs") / "syn"
    synthesize(root, n_train=24, n_test=8, image_size=(64, 48), grid_shape=(6, 10), workers=1,
               progress=False)  # fmt: skip
    return root


def _base(root, cache):
    return ["dataset=synthetic", f"dataset.root={root}", f"cache_dir={cache}", "workers=1",
            "progress=false", "split.seed=0", *SIZES]  # fmt: skip


def _age(path, seconds=10):
    # the file identity memo trusts only files older than a moment: make the rewrite "old"
    t = path.stat().st_mtime - seconds
    os.utime(path, (t, t))


def test_runs_with_other_labels_are_refused(tiny, tmp_path):
    root = tmp_path / "syn"
    shutil.copytree(tiny, root)
    csv = root / "categories.csv"
    lines = csv.read_text().splitlines()
    base = _base(root, tmp_path / "cache")
    run_experiment(compose_plain([*base, "cue=haze"]), tmp_path / "runs" / "haze")
    before = run_id(compose_plain([*base, "cue=baseline"]))
    swap = {"forest": "campus", "campus": "forest"}
    rows = [f"{s},{swap.get(c, c)}" for s, c in (row.split(",") for row in lines[1:])]
    csv.write_text("\n".join([lines[0], *rows]) + "\n")
    _age(csv)
    cfg = compose_plain([*base, "cue=baseline"])
    assert run_id(cfg) != before  # the folder name sees the labels file's new contents
    run_experiment(cfg, tmp_path / "runs" / "baseline")
    with pytest.raises(ConfigError, match="2 different environment labellings"):
        load_runs(tmp_path / "runs")


def test_runs_with_other_splits_at_one_seed_are_refused(tiny, tmp_path):
    stems = sorted(p.name[4:-4] for p in (tiny / "Train400Img").glob("img-*.jpg"))
    split = tmp_path / "split.json"
    base = [*_base(tiny, tmp_path / "cache"), f"split.file={split}"]
    ids = []
    for cue, test in (("haze", stems[:6]), ("baseline", stems[6:12])):
        train = [s for s in stems if s not in test]
        split.write_text(json.dumps({"train": train, "test": test, "seed": 0}))
        _age(split)
        cfg = compose_plain([*base, f"cue={cue}"])
        ids.append(run_id({**cfg, "cue": {"name": "haze", "banks": ["haze_cbcr"]}}))
        run_experiment(cfg, tmp_path / "runs" / cue)
    assert ids[0] != ids[1]  # same path, other contents: another run
    with pytest.raises(ConfigError, match="used 2 different splits"):
        load_runs(tmp_path / "runs")


def test_runs_of_one_labelling_and_split_are_read(tiny, tmp_path):
    base = _base(tiny, tmp_path / "cache")
    for cue in ("haze", "baseline"):
        run_experiment(compose_plain([*base, f"cue={cue}"]), tmp_path / "runs" / cue)
    runs = load_runs(tmp_path / "runs")
    assert sorted(r.cue for r in runs.runs) == ["baseline", "haze"]
    assert len({r.labels["sha256"] for r in runs.runs}) == 1


def test_a_saved_config_libyaml_refuses_is_read_as_pyyaml_reads_it(tiny, tmp_path):
    # OmegaConf writes a path's undecodable byte as an escaped lone surrogate; libyaml's
    # loader refuses that escape, PyYAML's reads it
    from omegaconf import OmegaConf

    run_experiment(compose_plain([*_base(tiny, tmp_path / "cache"), "cue=baseline"]),
                   tmp_path / "runs" / "baseline")  # fmt: skip
    run_dir = tmp_path / "runs" / "baseline"
    cfg = json.loads((run_dir / "provenance.json").read_text())["config"]
    cfg["note"] = "/data/make3d-\udcff"
    (run_dir / ".hydra").mkdir()
    (run_dir / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg), encoding="utf-8")
    (run,) = load_runs(tmp_path / "runs").runs
    assert run.config["note"] == "/data/make3d-\udcff"
