"""Hydra's fixed cost per job, timed with a job that does nothing (``noop_app.py``).

The sweep of ``make replicate`` runs each job of an experiment through Hydra: it composes the
job's config, hands it to the launcher (joblib processes, 2 at a time), makes the job's output
folder with its ``.hydra/`` files and sets up logging. ``noop_app.py`` is the same app on the
same config with a task that returns at once, so these multiruns time only that:

- the papers' sweep (``+experiment=all_variants``, 30 jobs) and a one-job multirun, with the
  sweep's launcher: the wall time per job is ``(t_30 - t_1) / 29`` (the process, the imports and
  the pool are paid once, in ``t_1``). That launcher runs ``parallel`` jobs at a time, so one
  job's own cost is about ``parallel`` times its share of the wall time;
- the same with Hydra's in-process ``basic`` launcher (one job at a time).

``extra_info``: ``{"measure": "hydra_job", "launcher", "parallel", "n_jobs", "sweep_s",
"one_job_s", "per_job_s", "target_per_job_s"}`` (``per_job_s``: wall seconds per job).
Run with ``make bench-jobs``; skipped unless ``STUDY=1``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from replication.config import compose_plain

ROOT = Path(__file__).resolve().parents[2]
APP = Path(__file__).with_name("noop_app.py")
TARGET_PER_JOB_S = 0.3
SWEEP = ["+experiment=all_variants"]
N_JOBS = 30  # all_variants: 6 variants x 5 seeds

pytestmark = pytest.mark.skipif(
    os.environ.get("STUDY") != "1", reason="the Hydra job benchmark runs with `make bench-jobs`"
)


def _multirun(overrides: list[str], out: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, str(APP), "-m", *overrides, f"hydra.sweep.dir={out}"],
        cwd=ROOT,
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - t0


@pytest.mark.parametrize("launcher", ["local_parallel", "basic"])
def test_hydra_cost_per_job(benchmark, tmp_path: Path, launcher: str) -> None:
    extra = [f"hydra/launcher={launcher}"]

    def measure() -> tuple[float, float]:
        one = _multirun(["cue=haze", "split.seed=0", *extra], tmp_path / "one")
        sweep = _multirun([*SWEEP, *extra], tmp_path / "sweep")
        return one, sweep

    one, sweep = benchmark.pedantic(measure, rounds=1, iterations=1)
    made = [p for p in (tmp_path / "sweep").iterdir() if (p / ".hydra").is_dir()]
    assert len(made) == N_JOBS, f"{len(made)} job folders, expected {N_JOBS}"
    per_job = (sweep - one) / (N_JOBS - 1)
    launch = compose_plain([f"hydra/launcher={launcher}"], hydra=True)["hydra"]["launcher"]
    parallel = int(launch.get("n_jobs") or 1)
    benchmark.extra_info.update(
        {
            "measure": "hydra_job",
            "launcher": launcher,
            "parallel": parallel,
            "n_jobs": N_JOBS,
            "sweep_s": sweep,
            "one_job_s": one,
            "per_job_s": per_job,
            "target_per_job_s": TARGET_PER_JOB_S,
        }
    )
    print(f"{launcher}: one job {one:.2f} s, {N_JOBS} jobs {sweep:.2f} s, {per_job:.3f} s/job")
