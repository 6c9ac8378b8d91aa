"""The package works when installed from a built wheel, without -e and without the checkout.

Builds a wheel (non-editable) from a copy of the checkout's sources, installs it with
``--no-deps`` into a fresh venv, and lends that venv the dependencies already installed in this
one through a ``.pth`` file holding this venv's site-packages *as a plain path line*: the
dependencies import, but this venv's editable-install finder for ``replication`` (a ``.pth`` file
that only runs in a site directory) is never activated. Then, from a folder outside the checkout,
a small experiment runs on a tiny Make3D-layout data set: Hydra has to find the configs inside
the installed package, and the reader its package data.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.make3d_fixtures import write_dataset

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "replication"


def _run(cmd: list[str], cwd: Path, **kw) -> subprocess.CompletedProcess:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "HYDRA_FULL_ERROR")
    }
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, timeout=300, **kw)
    assert res.returncode == 0, f"{' '.join(map(str, cmd))}\n{res.stdout}\n{res.stderr}"
    return res


DATA_SUFFIXES = (".yaml", ".yml", ".txt", ".json", ".csv", ".toml", ".j2")


def _data_files() -> set[str]:
    """The package's data files in the checkout (configs, lists, tables): what the wheel must
    hold besides the Python modules."""
    return {
        p.relative_to(REPO).as_posix()
        for p in PACKAGE.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix in DATA_SUFFIXES
    }


def _find(obj, key: str) -> list:
    """Every value stored under ``key`` anywhere in a JSON document."""
    if isinstance(obj, dict):
        return [v for k, v in obj.items() if k == key] + [
            x for v in obj.values() for x in _find(v, key)
        ]
    if isinstance(obj, list):
        return [x for v in obj for x in _find(v, key)]
    return []


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built (non-editable, no build isolation: the locked setuptools) from a copy of the
    sources, so the build leaves nothing (build/, *.egg-info) in the checkout."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(PACKAGE, src / "replication", ignore=shutil.ignore_patterns("__pycache__"))
    # the sweeper plugin, which Hydra finds only in its hydra_plugins namespace
    shutil.copytree(
        REPO / "hydra_plugins",
        src / "hydra_plugins",
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    dist = tmp / "dist"
    # the PEP 517 hook any front end calls (pip wheel adds ~5 s of its own start-up here)
    _run(
        [
            sys.executable,
            "-c",
            "import sys; from setuptools import build_meta; build_meta.build_wheel(sys.argv[1])",
            str(dist),
        ],
        cwd=src,
    )
    (whl,) = dist.glob("make3d_replication-*.whl")
    return whl


def test_wheel_holds_every_package_data_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for must in (
        "replication/conf/config.yaml",
        "replication/conf/cue/haze.yaml",
        "replication/conf/hydra/launcher/local_parallel.yaml",
        "replication/data/test134_stems.txt",
        "replication/report/published.yaml",
        "replication/conf/hydra/sweeper/covering.yaml",
        "hydra_plugins/replication_sweeper/__init__.py",
    ):
        assert must in names, must
    missing = sorted(_data_files() - names)
    assert not missing, f"not in the wheel (add them to pyproject's package-data): {missing}"


@pytest.mark.slow
def test_installed_wheel_runs_an_experiment_outside_the_checkout(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    # install before lending this venv's packages, so the installer sees an empty environment
    uv = Path(sys.executable).parent / "uv"  # locked; pip (slower) where it is missing
    if uv.is_file():
        cmd = [str(uv), "pip", "install", "-q", "--offline", "--no-cache", "--python", str(py)]
    else:
        cmd = [sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-index"]
    _run([*cmd, "--no-deps", str(wheel)], cwd=tmp_path)
    site = Path(
        _run(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            cwd=tmp_path,
        ).stdout.strip()
    )
    assert site.is_relative_to(venv)
    ours = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    (site / "_lent_dependencies.pth").write_text("".join(f"{p}\n" for p in ours))

    work = tmp_path / "work"  # not the checkout
    work.mkdir()
    probe = _run(
        [
            str(py),
            "-c",
            "import replication, replication.environment as e, omegaconf\n"
            "print(replication.__file__); print(e.LOCK_FILE); print(omegaconf.__file__)",
        ],
        cwd=work,
    ).stdout.splitlines()
    where = Path(probe[0]).resolve()
    assert where.is_relative_to(site.resolve()), where
    assert not where.is_relative_to(REPO), where
    assert probe[1] == "None"  # no checkout: the lock is reported unavailable
    assert not Path(probe[2]).resolve().is_relative_to(venv.resolve())  # lent dependency
    res = _run([str(py), "-m", "replication.environment", "--check"], cwd=work)
    assert "unavailable" in res.stdout

    data = tmp_path / "make3d"
    write_dataset(
        data,
        [f"syn{i:02d}-p-{i:03d}t000" for i in range(12)],
        image_shape=(60, 40),
        grid_shape=(6, 8),
    )
    out = tmp_path / "run"
    _run(
        [
            str(py),
            "-m",
            "replication.run",
            "dataset=make3d",
            f"dataset.root={data}",
            "cue=haze",
            "split.n_train=8",
            "split.n_test=4",
            f"cache_dir={tmp_path / 'cache'}",
            f"hydra.run.dir={out}",
            "workers=1",
            "progress=false",
        ],
        cwd=work,
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["cue"] == "haze"
    # no checkout, so no lock: provenance records its hash as None instead of failing
    prov = json.loads((out / "provenance.json").read_text())
    assert _find(prov, "lock_sha256") == [None], prov
    # a sweep: Hydra finds the package's sweeper plugin in the installed wheel
    sweep = tmp_path / "sweep"
    _run(
        [str(py), "-m", "replication.run", "-m", "hydra/launcher=basic", "dataset=make3d",
         f"dataset.root={data}", "cue=haze,baseline", "split.n_train=8", "split.n_test=4",
         f"cache_dir={tmp_path / 'cache'}", f"hydra.sweep.dir={sweep}", "workers=1",
         "progress=false"],
        cwd=work,
    )  # fmt: skip
    assert len(list(sweep.glob("*/metrics.json"))) == 2
    assert not (work / "outputs").exists() and not (work / ".cache").exists()
