"""The sweeper's check before a batch runs: every override composed once, failures before any job."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from replication.sweep_check import covering_jobs

ROOT = Path(__file__).resolve().parents[1]
CUES = ["baseline", "canny", "haze", "saxena_nb", "texture_energy", "texture_gradient"]


def _product(*axes: dict[str, list]) -> list[list[str]]:
    keys = [k for axis in axes for k in axis]
    values = [v for axis in axes for v in axis.values()]
    return [
        [f"{k}={v}" for k, v in zip(keys, combo, strict=True)]
        for combo in itertools.product(*values)
    ]


def test_the_papers_sweep_is_checked_with_one_compose_per_cue():
    batch = _product({"cue": CUES}, {"split.seed": [0, 1, 2, 3, 4]})
    chosen = covering_jobs(batch)
    # 6 cues need 6 jobs; the 5 seeds ride along: (cue i, seed i) for i < 5, then cue 6
    assert len(chosen) == 6
    covered = set().union(*(batch[i] for i in chosen))
    assert covered == set().union(*batch)


def test_small_batches_by_hand():
    assert covering_jobs([]) == []
    assert covering_jobs([[]]) == [0]  # a job without overrides is still composed once
    assert covering_jobs([["a=1"], ["a=1"]]) == [0]
    # job 1 holds both of job 0's overrides and one more: it alone covers the batch
    assert covering_jobs([["a=1", "b=1"], ["a=1", "b=1", "c=1"], ["c=1"]]) == [1]
    # ties go to the earliest job
    assert covering_jobs([["a=1"], ["a=2"], ["a=1"], ["a=2"]]) == [0, 1]


@given(
    st.lists(
        st.lists(st.sampled_from([f"k{k}={v}" for k in range(4) for v in range(4)]), max_size=5),
        max_size=25,
    )
)
def test_every_override_of_a_batch_is_in_a_chosen_job(batch):
    chosen = covering_jobs(batch)
    assert chosen == sorted(set(chosen)) and all(0 <= i < len(batch) for i in chosen)
    assert set().union(*(batch[i] for i in chosen)) == set().union(*batch)
    assert bool(chosen) == bool(batch)
    assert covering_jobs(batch) == chosen  # depends on the batch alone


class _Loader:
    """A config loader that records what it composes and fails on ``cue=nope``."""

    def __init__(self):
        self.composed: list[list[str]] = []

    def load_sweep_config(self, master_config, sweep_overrides):
        self.composed.append(list(sweep_overrides))
        if "cue=nope" in sweep_overrides:
            raise ValueError("Could not find 'cue/nope'")
        return master_config


def _sweeper(loader: _Loader):
    from hydra_plugins.replication_sweeper import CoveringSweeper

    sweeper = CoveringSweeper(max_batch_size=None, params=None)
    sweeper.config = SimpleNamespace()
    sweeper.hydra_context = SimpleNamespace(config_loader=loader)
    return sweeper


def test_the_sweeper_composes_the_covering_jobs_and_raises_the_first_failure():
    batch = _product({"cue": CUES}, {"split.seed": [0, 1, 2, 3, 4]})
    loader = _Loader()
    _sweeper(loader).validate_batch_is_legal(batch)
    assert loader.composed == [batch[i] for i in covering_jobs(batch)]

    bad = _product({"cue": [*CUES, "nope"]}, {"split.seed": [0, 1, 2, 3, 4]})
    loader = _Loader()
    with pytest.raises(ValueError, match="cue/nope"):
        _sweeper(loader).validate_batch_is_legal(bad)
    assert "cue=nope" in loader.composed[-1]


def test_the_sweep_config_uses_the_covering_sweeper():
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="replication.conf", version_base="1.3"):
        cfg = compose(config_name="config", return_hydra_config=True)
    assert cfg.hydra.sweeper._target_ == "hydra_plugins.replication_sweeper.CoveringSweeper"


# a multirun in its own process, from a folder outside the checkout (the plugin scan must find
# the sweeper there too): a bad value of a sweep the check before Hydra cannot see (hydra.*)
@pytest.mark.slow
def test_a_bad_sweep_value_fails_before_any_job_runs(tmp_path):
    sweep = tmp_path / "sweep"
    res = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "benchmarks" / "noop_app.py"), "-m",
         "+hydra.sweeper.params.cue='haze,nope'", "hydra/launcher=basic",
         f"hydra.sweep.dir={sweep}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert res.returncode != 0
    assert "nope" in res.stderr, res.stderr
    assert [p.name for p in sweep.iterdir() if p.is_dir()] == []  # no job started

    ok = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "benchmarks" / "noop_app.py"), "-m",
         "+hydra.sweeper.params.cue='haze,baseline'", "split.seed=0,1", "hydra/launcher=basic",
         f"hydra.sweep.dir={sweep}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert len([p for p in sweep.iterdir() if p.is_dir()]) == 4
