"""Every config group option and experiment composes; bad overrides are caught early."""

import pytest
from omegaconf import OmegaConf

from replication.config import compose_plain, group_options
from replication.errors import ConfigError
from replication.run import check_overrides

CUES = group_options("cue")
EXPERIMENTS = group_options("experiment")
EXPECTED_FEATURES = {
    "saxena_nb": 646,
    "canny": 456,
    "haze": 76,
    "texture_energy": 342,
    "texture_gradient": 228,
    "baseline": 0,
}


def _compose(overrides):
    return OmegaConf.create(compose_plain(overrides, hydra=True))


def test_every_variant_has_a_config():
    assert set(CUES) == set(EXPECTED_FEATURES)
    assert {"paper_canny", "paper_cues", "all_variants"} <= set(EXPERIMENTS)


@pytest.mark.parametrize("cue", CUES)
def test_cue_configs_compose_and_match_the_feature_layout(cue):
    from replication.features.cues import FeatureSettings, get_cue
    from replication.features.layout import Layout

    cfg = _compose([f"cue={cue}"])
    assert cfg.cue.name == cue
    assert list(cfg.cue.banks) == list(get_cue(cue).banks)
    settings = FeatureSettings.from_mapping(OmegaConf.to_container(cfg.features, resolve=True))
    assert Layout.of(get_cue(cue).banks, settings).n_features == EXPECTED_FEATURES[cue]


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_overlays_compose(experiment):
    cfg = _compose([f"+experiment={experiment}"])
    params = OmegaConf.to_container(cfg.hydra.sweeper.params)
    assert "cue" in params
    # a seeded protocol sweeps its seeds; train400_test134 has none
    assert ("split.seed" in params) == (cfg.split.protocol == "random")
    cues = params["cue"]
    if cues != "glob(*)":
        assert set(cues.split(",")) <= set(CUES)


def test_paper_overlays_name_the_papers_variants():
    c0 = _compose(["+experiment=paper_canny"]).hydra.sweeper.params.cue
    c1 = _compose(["+experiment=paper_cues"]).hydra.sweeper.params.cue
    assert set(c0.split(",")) == {"saxena_nb", "canny"}
    assert set(c1.split(",")) == {"haze", "texture_energy", "texture_gradient"}


def test_defaults_are_the_paper_settings():
    cfg = _compose([])
    # auto: the papers' 300/100 on all of Train400 (replication.data.splits.auto_sizes)
    assert cfg.split.n_train == "auto" and cfg.split.n_test == "auto"
    assert cfg.model.target == "log"
    assert list(cfg.features.scales) == [1, 3, 9]
    assert cfg.hydra.launcher.n_jobs == 2


def test_launchers_compose():
    for launcher in ("local_parallel", "joblib", "submitit_local", "submitit_slurm_cluster"):
        cfg = _compose([f"hydra/launcher={launcher}"])
        assert "_target_" in cfg.hydra.launcher


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["cue=nope"], "cue"),
        (["split.sed=1"], "split.sed"),
        (["split.n_train=-3"], "split.n_train"),
        (["split.seed=abc"], "split.seed"),
        (["dataset=make3d"], "dataset.root"),
        (["dataset=make3d", "dataset.root=/no/such/dir"], "no such folder"),
        (["dataset.on_bad=ignore"], "on_bad"),
        (["model.target=sqrt"], "model.target"),
        (["-m", "cue=haze,nope"], "nope"),
        (["features.canny_lo=3"], "canny_lo"),
        (["cue=="], "override"),
    ],
)
def test_bad_overrides_raise_config_error(overrides, match):
    with pytest.raises(ConfigError, match=match):
        check_overrides(overrides)


def test_good_overrides_pass(tmp_path):
    check_overrides(["cue=haze", "split.seed=3", f"hydra.run.dir={tmp_path}"])
    check_overrides(["-m", "cue=glob(*)", "split.seed=0,1,2"])
    check_overrides(["dataset=make3d", f"dataset.root={tmp_path}", "dataset.on_bad=skip"])


def test_composing_many_jobs_in_workers_gives_each_its_own_composition():
    from replication.config import compose_jobs

    jobs = [
        [f"cue={c}", f"split.seed={s}"] for c in ("haze", "canny", "saxena_nb") for s in range(6)
    ]
    assert compose_jobs(jobs, processes=2) == [compose_plain(j) for j in jobs]


def test_composing_many_jobs_names_the_first_that_fails():
    from replication.config import compose_jobs

    jobs = [["cue=haze", f"split.seed={s}"] for s in range(18)]
    jobs[4], jobs[11] = ["cue=nonexistent_a"], ["cue=nonexistent_b"]
    with pytest.raises(ConfigError, match="nonexistent_a"):
        compose_jobs(jobs, processes=2)
