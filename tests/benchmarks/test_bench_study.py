"""The whole study against one run: the 30-run sweep of the papers' variants, Grams cold.

Run with ``make bench-study`` (after ``make replicate`` or ``make prepare`` has cached the
features of the default data set). Both sides run as a user runs them, as commands from the
checkout, with the features cache warm and an empty Gram cache:

- one run: ``python -m replication.run cue=saxena_nb split.seed=0`` (646 features, 300 training
  images; its Gram is built by the run itself);
- the sweep: ``python -m replication prepare +experiment=all_variants`` (every seed's normal
  equations from one pass over the images) and ``python -m replication.run -m
  +experiment=all_variants`` (6 variants x 5 seeds, the jobs only solve, predict and score).

Target (issue 12): sweep <= 2 x one run. Skipped unless ``STUDY=1`` (it needs the 400-image
full-size set and takes minutes); ``make bench-study`` sets it.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FEATURES = ROOT / ".cache" / "features"
TARGET_RATIO = 2.0
#: the data set's overrides (``make bench-study`` passes those of ``DATA=`` / ``SIZE=``)
DATA_OVERRIDES = shlex.split(os.environ.get("BENCH_OVERRIDES", ""))

pytestmark = pytest.mark.skipif(
    os.environ.get("STUDY") != "1", reason="the study benchmark runs with `make bench-study`"
)


def _cold_cache(tmp: Path) -> Path:
    """A cache folder whose features are the warm shared ones and whose Grams are empty."""
    if not FEATURES.is_dir() or not any(FEATURES.iterdir()):
        pytest.fail(f"{FEATURES}: no cached features; run `make prepare` first")
    cache = tmp / "cache"
    cache.mkdir()
    (cache / "features").symlink_to(FEATURES, target_is_directory=True)
    return cache


def _timed(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *argv], cwd=ROOT, check=True, capture_output=True)
    return time.perf_counter() - t0


def test_sweep_against_one_run(benchmark, tmp_path: Path) -> None:
    common = [*DATA_OVERRIDES, "progress=false"]
    entries_before = sum(1 for _ in FEATURES.glob("*.npy"))
    (tmp_path / "single").mkdir()
    single_cache = _cold_cache(tmp_path / "single")
    single = _timed(
        [
            "-m",
            "replication.run",
            "cue=saxena_nb",
            "split.seed=0",
            f"cache_dir={single_cache}",
            f"hydra.run.dir={tmp_path / 'single' / 'run'}",
            *common,
        ]
    )

    def sweep() -> dict[str, float]:
        work = tmp_path / f"sweep{len(list(tmp_path.glob('sweep*')))}"
        work.mkdir()
        cache = _cold_cache(work)
        prep = _timed(
            [
                "-m",
                "replication",
                "prepare",
                "+experiment=all_variants",
                *DATA_OVERRIDES,
                f"cache_dir={cache}",
            ]
        )
        runs = _timed(
            [
                "-m",
                "replication.run",
                "-m",
                "+experiment=all_variants",
                f"cache_dir={cache}",
                f"hydra.sweep.dir={work / 'runs'}",
                *common,
            ]
        )
        n_runs = len(list((work / "runs").glob("*/metrics.json")))
        assert n_runs == 30, f"the sweep wrote {n_runs} runs, not 30"
        return {"prepare_s": prep, "jobs_s": runs}

    parts = benchmark.pedantic(sweep, rounds=1, iterations=1)
    computed = sum(1 for _ in FEATURES.glob("*.npy")) - entries_before
    if computed:  # the one run (first) or the sweep would have timed feature extraction
        pytest.fail(f"{computed} feature entries were computed: the features were not all "
                    "cached; run `make prepare` first")  # fmt: skip
    total = parts["prepare_s"] + parts["jobs_s"]
    ratio = total / single
    benchmark.extra_info.update(
        {
            "measure": "study",
            "single_run_s": single,
            **parts,
            "sweep_s": total,
            "ratio": ratio,
            "target_ratio": TARGET_RATIO,
            "n_runs": 30,
            "dataset_overrides": DATA_OVERRIDES,
        }
    )
    assert ratio <= TARGET_RATIO, (
        f"the 30-run sweep took {total:.1f} s = {ratio:.2f} x one run ({single:.1f} s)"
    )
