"""``make sweep-only``'s recipe, read from ``make -n``: which multiruns it starts, with what.

With two physical cores and several experiments the experiments run as two streams, each
multirun one job at a time with the BLAS threads a job of a 2-worker multirun gets; the user's
overrides come after the stream's, and overrides that choose the launcher or the threads keep
one multirun at a time. The recipe is printed, not run (``-n``; ``SETUP=``: no install).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = ("all_variants", "make3d_code", "test134", "test134_make3d_code")

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make")


def dry_run(cores: int, overrides: str = "", experiments=EXPERIMENTS) -> str:
    args = [
        "make", "-C", str(REPO), "--no-print-directory", "-n", "SETUP=", "sweep-only",
        f"PHYSICAL_CORES={cores}", f"EXPERIMENTS={' '.join(experiments)}", "RUNS_DIR=/runs",
        f"OVERRIDES={overrides}",
    ]  # fmt: skip
    return subprocess.run(args, capture_output=True, text=True, check=True, timeout=60).stdout


def multiruns(recipe: str) -> list[str]:
    """Each ``replication.run -m`` command line of the recipe, in order of appearance."""
    return re.findall(r"-m replication\.run -m (.*?hydra\.sweep\.dir=\S+)", recipe)


def test_two_cores_run_two_streams_of_one_job_at_a_time():
    recipe = dry_run(2)
    cmds = multiruns(recipe)
    threads = max(1, (os.cpu_count() or 1) // 2)
    assert sorted(re.search(r"\+experiment=(\S+)", c)[1] for c in cmds) == sorted(EXPERIMENTS)
    for c in cmds:
        assert f"hydra.launcher.n_jobs=1 blas_threads={threads} " in c
    # the 2nd, 4th, ... experiments' stream starts first (its output into a log), then the
    # 1st, 3rd, ... experiments' (to the terminal)
    second, rest = recipe.split("second=$!", 1)
    first = rest.split("first=$!", 1)[0]
    assert re.findall(r"\+experiment=(\S+)", second) == ["make3d_code", "test134_make3d_code"]
    assert re.findall(r"\+experiment=(\S+)", first) == ["all_variants", "test134"]
    assert "> $log" in second and "> $log" not in first
    for e in EXPERIMENTS:  # each replaces its own folder before it runs
        assert f"rm -rf /runs/{e} &&" in recipe


def test_the_users_overrides_win_and_launcher_or_threads_keep_one_multirun():
    cmd = multiruns(dry_run(2, "split.seed=0,1"))[0]
    assert cmd.index("blas_threads=") < cmd.index("split.seed=0,1")
    for overrides in ("blas_threads=2", "hydra/launcher=basic", "hydra.launcher.n_jobs=4"):
        cmds = multiruns(dry_run(2, overrides))
        assert len(cmds) == 4 and not any("hydra.launcher.n_jobs=1 " in c for c in cmds)
        assert " & " not in dry_run(2, overrides)


@pytest.mark.parametrize(("cores", "experiments"), [(1, EXPERIMENTS), (2, ("test134",))])
def test_one_core_or_one_experiment_run_one_multirun_at_a_time(cores, experiments):
    recipe = dry_run(cores, experiments=experiments)
    cmds = multiruns(recipe)
    assert len(cmds) == len(experiments) and " & " not in recipe
    assert not any("blas_threads=" in c for c in cmds)
