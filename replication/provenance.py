"""What a run was made from: git commit, package versions, machine, timings."""

from __future__ import annotations

import functools
import os
import platform
import subprocess
import time
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path

PACKAGES = (
    "make3d-replication",
    "numpy",
    "scipy",
    "opencv-python-headless",
    "pandas",
    "hydra-core",
    "omegaconf",
    "pytest-benchmark",
)


#: What "dirty" ignores: generated output and prose, which cannot change a number.
_NOT_CODE = (":!reports", ":!docs", ":!*.md")


def git_commit(repo: Path | None = None) -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the checkout holding ``repo``.

    ``dirty`` is True when a tracked file that can change a number (anything but ``reports/``,
    ``docs/`` and Markdown) differs from the commit, or a file under ``replication/`` is not
    tracked (a new config or module the commit does not have); None outside a git checkout.
    """
    repo = Path(repo or Path(__file__).resolve().parent)
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True
        ).stdout.strip()
        top = subprocess.run(
            ["git", "rev-parse", "--show-toplevel"],
            cwd=repo,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *_NOT_CODE],
            cwd=top,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        # the package's own untracked files (git's ignore rules still apply: __pycache__)
        new = subprocess.run(
            ["git", "ls-files", "--others", "--exclude-standard", "--", "replication"],
            cwd=top,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        return {"commit": sha, "dirty": bool(status.strip() or new.strip())}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}


def versions() -> dict[str, str | None]:
    """Installed versions of the packages that shape the numbers, and ``lock_sha256``: the sha256
    of the checkout's uv.lock (None when installed without a checkout)."""
    from replication.environment import lock_hash

    return {**_installed(), "lock_sha256": lock_hash()}


@functools.cache
def _installed() -> dict[str, str | None]:
    # once per process: reading the package metadata costs ~0.1 s, and a sweep worker runs
    # many jobs; what is installed does not change under a running process
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def machine() -> dict:
    """Processor, core count and OS of this machine."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def threads() -> dict:
    """The threads this process's numerical libraries use now: every loaded BLAS / OpenMP
    library (threadpoolctl: its API, library, version, file and thread count; sorted) and
    OpenCV's."""
    from threadpoolctl import threadpool_info

    keys = ("user_api", "internal_api", "version", "filepath", "num_threads")
    # sorted: threadpoolctl lists them in load order, which differs between identical runs
    blas = sorted(({k: q.get(k) for k in keys} for q in threadpool_info()),
                  key=lambda q: tuple(str(q[k]) for k in keys))  # fmt: skip
    out: dict = {"blas": blas}
    try:
        import cv2

        out["opencv"] = int(cv2.getNumThreads())
    except ImportError:  # pragma: no cover - a dependency
        out["opencv"] = None
    return out


class StageTimer:
    """Wall and CPU seconds of named stages: ``with timer("fit"): ...``."""

    def __init__(self) -> None:
        self.stages: dict[str, dict[str, float]] = {}

    @contextmanager
    def __call__(self, name: str):
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - w0, time.process_time() - c0)

    def add(self, name: str, wall_s: float, cpu_s: float) -> None:
        """Count ``wall_s`` and ``cpu_s`` seconds to stage ``name`` (for a stage named only once
        it is over)."""
        s = self.stages.setdefault(name, {"wall_s": 0.0, "cpu_s": 0.0})
        s["wall_s"] += wall_s
        s["cpu_s"] += cpu_s
