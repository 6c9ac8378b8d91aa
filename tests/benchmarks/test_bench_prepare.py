"""``prepare`` beside its GEMM floor, and its peak memory: features cached, Grams cold.

Run with ``STUDY=1 .venv/bin/python -m pytest tests/benchmarks/test_bench_prepare.py
--benchmark-only --benchmark-enable`` after ``make prepare`` has cached the features of the
default data set (both feature sets). In one run it measures

- the GEMM floor: one image's union products at the union width (the design, a ones column and
  the target) for every grid row, one thread, batched ``np.matmul`` of float32 designs (what
  :func:`replication.normal_equations.split_statistics` computes per image and row), times the
  images of every pass that reads energies, divided by the cores;
- ``prepare`` itself (``replication.gram.prepare`` of make replicate's experiments) in its own
  process, with an empty Gram cache and every other cache of the repository's ``.cache`` (the
  features, the image scans) as ``make replicate`` finds them: wall time and peak memory.

The peak memory is that of the whole process tree (prepare and the worker processes it
starts), sampled every 0.1 s (:func:`tree_memory_bytes`: shared memory and libraries counted once);
``main_peak_rss_gb`` is the main process's own peak RSS.

``extra_info``: ``{"measure": "prepare", "prepare_s", "gemm_floor_s", "ratio", "target_ratio",
"peak_rss_gb", "main_peak_rss_gb", "target_peak_rss_gb", "gemm_image_s", "passes", "cores",
"width", "n_rows", "experiments", "dataset_root"}`` (``gemm_image_s``: one image, all rows, one core;
``passes``: images per pass). Targets: ratio <= 1.3, peak <= 3 GB (10^9 bytes; ``ru_maxrss`` is
in KiB). Skipped unless ``STUDY=1``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import shutil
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
SHM_NEEDED = 4e9  # a pass's statistics (6 sets x 55 rows x 686^2 float64 = 1.24 GB), with room

pytestmark = pytest.mark.skipif(
    os.environ.get("STUDY") != "1", reason="the prepare benchmark runs with STUDY=1"
)

# prepare as `python -m replication prepare` runs it, in its own process (its own peak memory)
PREPARE_SCRIPT = textwrap.dedent(
    """
    import json, resource, sys, time
    from replication.config import compose_jobs, sweep_jobs, validate_config
    from replication.gram import prepare
    t = time.perf_counter()
    cfgs = compose_jobs(sweep_jobs(json.loads(sys.argv[1])))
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


def _descendants(pid: int) -> list[int]:
    """``pid`` and every process below it (Linux ``/proc``)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for task in Path(f"/proc/{p}/task").glob("*"):
            with contextlib.suppress(OSError):
                todo += [int(c) for c in (task / "children").read_text().split()]
    return out


def _shmem_bytes() -> int:
    """Shared memory in use on the machine (``/proc/meminfo`` ``Shmem``), bytes."""
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("Shmem:"):
            return int(line.split()[1]) * 1024
    return 0


def tree_memory_bytes(pid: int, shmem_before: int) -> int:
    """Memory of ``pid`` and its descendants now, bytes: every process's private pages
    (``RssAnon``), the main process's file pages (``RssFile``: the workers map the same
    libraries), and the shared memory they added (``Shmem`` now minus ``shmem_before``: the
    statistics the workers write and the inputs joblib hands them, counted once however many
    processes map them)."""
    total = max(_shmem_bytes() - shmem_before, 0)
    for p in _descendants(pid):
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("RssAnon:") or (p == pid and line.startswith("RssFile:")):
                    total += int(line.split()[1]) * 1024
        except OSError:  # the process ended meanwhile
            pass
    return total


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
    # the workers' statistics must go to shared memory, where the memory measure sees them
    # (files in the temporary folder would count as page cache of no process)
    if not Path("/dev/shm").is_dir() or shutil.disk_usage("/dev/shm").free < SHM_NEEDED:
        pytest.skip(f"/dev/shm has less than {SHM_NEEDED / 1e9:.0f} GB free")
    cache = tmp_path / "cache"
    cache.mkdir()
    # every cache of make replicate's data stage (features, image scans) but the Grams
    for sub in FEATURES.parent.iterdir():
        if sub.is_dir() and sub.name != "gram":
            (cache / sub.name).symlink_to(sub, target_is_directory=True)
    overrides = [
        f"+experiment={EXPERIMENTS}",
        *DATA_OVERRIDES,
        f"cache_dir={cache}",
        "progress=false",
    ]

    def run() -> dict:
        # output into files, not pipes: nobody reads a pipe while the loop below samples, and
        # a full one would stall prepare
        out_path, err_path = tmp_path / "prepare.out", tmp_path / "prepare.err"
        with open(out_path, "w") as out, open(err_path, "w") as err:
            proc = subprocess.Popen(
                [sys.executable, "-c", PREPARE_SCRIPT, json.dumps(overrides)],
                cwd=ROOT, stdout=out, stderr=err, text=True,
            )  # fmt: skip
            peak, shmem = 0, _shmem_bytes()
            while proc.poll() is None:  # the whole process tree's memory, every 0.1 s
                peak = max(peak, tree_memory_bytes(proc.pid, shmem))
                time.sleep(0.1)
        stdout, stderr = out_path.read_text(), err_path.read_text()
        if proc.returncode:
            raise RuntimeError(f"prepare failed ({proc.returncode}):\n{stderr}")
        res = json.loads(stdout.strip().splitlines()[-1])
        res["tree_peak_gb"] = peak / 1e9
        return res

    entries_before = sum(1 for _ in FEATURES.glob("*.npy"))
    res = benchmark.pedantic(run, rounds=1, iterations=1)
    computed = sum(1 for _ in FEATURES.glob("*.npy")) - entries_before
    if computed:  # the time would include feature extraction: not the measure named here
        pytest.fail(f"prepare computed {computed} feature entries: the features of "
                    f"{EXPERIMENTS} were not all cached; run `make prepare` first")  # fmt: skip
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
            "peak_rss_gb": res["tree_peak_gb"],
            "main_peak_rss_gb": res["peak_rss_gb"],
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
        f"({res['wall_s'] / floor:.2f} x); peak {res['tree_peak_gb']:.2f} GB with its workers "
        f"({res['peak_rss_gb']:.2f} GB RSS of the main process)"
    )
    assert res["built"] > 0 and res["passes"], "prepare built nothing: was the Gram cache cold?"
    assert res["tree_peak_gb"] <= TARGET_PEAK_GB
