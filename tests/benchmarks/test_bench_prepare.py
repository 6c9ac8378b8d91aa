"""``prepare`` beside its GEMM floor, and its peak memory: features cached, Grams cold.

Run with ``STUDY=1 .venv/bin/python -m pytest tests/benchmarks/test_bench_prepare.py
--benchmark-only --benchmark-enable`` after ``make prepare`` has cached the features of the
default data set (both feature sets). In one run it measures

- the GEMM floor: one image's union products at the union width (the design, a ones column and
  the target) for every grid row, one thread, batched ``np.matmul`` of float32 designs (what
  :func:`replication.normal_equations.split_statistics` computes per image and row), times the
  images of every pass that reads energies, divided by the cores;
- ``prepare`` itself (``replication.gram.prepare`` of make replicate's experiments) in its own
  process, with an empty Gram cache: wall time and peak resident memory.

``extra_info``: ``{"measure": "prepare", "prepare_s", "gemm_floor_s", "ratio", "target_ratio",
"peak_rss_gb", "target_peak_rss_gb", "gemm_image_s", "passes", "cores", "width", "n_rows",
"experiments"}`` (``gemm_image_s``: one image, all rows, one core; ``passes``: images per pass).
Targets: ratio <= 1.3, peak <= 3 GB (10^9 bytes; ``ru_maxrss`` is in KiB). Skipped unless
``STUDY=1``.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
FEATURES = ROOT / ".cache" / "features"
EXPERIMENTS = os.environ.get("PREPARE_EXPERIMENTS", "all_variants,make3d_code,test134")
#: the data set's overrides (``make bench-prepare`` passes those of ``DATA=`` / ``SIZE=``)
DATA_OVERRIDES = shlex.split(os.environ.get("BENCH_OVERRIDES", ""))
TARGET_RATIO = 1.3
TARGET_PEAK_GB = 3.0

pytestmark = pytest.mark.skipif(
    os.environ.get("STUDY") != "1", reason="the prepare benchmark runs with STUDY=1"
)

# prepare as `python -m replication prepare` runs it, in its own process (its own peak memory)
PREPARE_SCRIPT = textwrap.dedent(
    """
    import json, resource, sys, time
    from replication.config import compose_plain, sweep_jobs, validate_config
    from replication.gram import prepare
    t = time.perf_counter()
    cfgs = [compose_plain(job) for job in sweep_jobs(json.loads(sys.argv[1]))]
    for cfg in cfgs:
        validate_config(cfg)
    s = prepare(cfgs, progress=False)
    print(json.dumps({
        "wall_s": time.perf_counter() - t,
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9,
        "built": s.built, "passes": s.passes,
    }))
    """
)


def gemm_image_seconds(width: int, n_cols: int, n_rows: int, rounds: int = 5) -> float:
    """One image's per-row products at ``width`` columns on one core: the floor's unit (s)."""
    from threadpoolctl import threadpool_limits

    k = 8  # images per batched call
    x = np.random.default_rng(0).random((k, n_cols, width), dtype=np.float32)
    out = np.empty((k, width, width), np.float32)
    best = np.inf
    with threadpool_limits(1):
        for _ in range(rounds):
            t0 = time.perf_counter()
            np.matmul(x.transpose(0, 2, 1), x, out=out)
            best = min(best, time.perf_counter() - t0)
    return best / k * n_rows


def test_prepare_against_its_gemm_floor(benchmark, tmp_path: Path) -> None:
    from replication.config import compose_plain
    from replication.data.make3d_spec import GRID_SHAPE
    from replication.features.cues import FeatureSettings
    from replication.features.layout import Layout

    if not FEATURES.is_dir() or not any(FEATURES.iterdir()):
        pytest.fail(f"{FEATURES}: no cached features; run `make prepare` first")
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "features").symlink_to(FEATURES, target_is_directory=True)
    overrides = [
        f"+experiment={EXPERIMENTS}",
        *DATA_OVERRIDES,
        f"cache_dir={cache}",
        "progress=false",
    ]

    def run() -> dict:
        out = subprocess.run(
            [sys.executable, "-c", PREPARE_SCRIPT, json.dumps(overrides)],
            cwd=ROOT, capture_output=True, text=True, check=True,
        )  # fmt: skip
        return json.loads(out.stdout.strip().splitlines()[-1])

    res = benchmark.pedantic(run, rounds=1, iterations=1)
    cfg = compose_plain(DATA_OVERRIDES)
    # a synthetic set's grid is its config's; a Make3D folder's is the format's
    n_rows, n_cols = (cfg["dataset"].get("generate") or {}).get("grid_shape") or GRID_SHAPE
    width = Layout.union(FeatureSettings.from_mapping(cfg["features"])).n_features + 2
    per_image = gemm_image_seconds(width, n_cols, n_rows)
    cores = os.cpu_count() or 1
    floor = per_image * sum(res["passes"]) / cores
    benchmark.extra_info.update(
        {
            "measure": "prepare",
            "prepare_s": res["wall_s"],
            "gemm_floor_s": floor,
            "ratio": res["wall_s"] / floor,
            "target_ratio": TARGET_RATIO,
            "peak_rss_gb": res["peak_rss_gb"],
            "target_peak_rss_gb": TARGET_PEAK_GB,
            "gemm_image_s": per_image,
            "passes": res["passes"],
            "cores": cores,
            "width": width,
            "n_rows": n_rows,
            "experiments": EXPERIMENTS,
            "dataset_root": cfg["dataset"]["root"],
        }
    )
    print(
        f"prepare: {res['wall_s']:.1f} s against a GEMM floor of {floor:.1f} s "
        f"({res['wall_s'] / floor:.2f} x); peak {res['peak_rss_gb']:.2f} GB"
    )
    assert res["built"] > 0 and res["passes"], "prepare built nothing: was the Gram cache cold?"
    assert res["peak_rss_gb"] <= TARGET_PEAK_GB
