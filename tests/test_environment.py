"""uv.lock against pyproject.toml and the environment (uv's own checks), and what uv does not give:
the lock's hash for provenance and uv's bootstrap requirement."""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from replication import environment as env

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "uv.lock"
PYPROJECT = REPO / "pyproject.toml"


@pytest.fixture
def project(tmp_path) -> Path:
    """A temp copy of the project's metadata: pyproject.toml, uv.lock and the README it names."""
    for name in ("pyproject.toml", "uv.lock", "README.md"):
        shutil.copy(REPO / name, tmp_path / name)
    return tmp_path


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.count(old) == 1, f"{old!r} not once in {path.name}"
    path.write_text(text.replace(old, new), encoding="utf-8")


def _locked() -> dict[str, dict]:
    return {p["name"]: p for p in tomllib.loads(LOCK.read_text())["package"]}


def test_the_lock_is_uvs_and_the_old_one_is_gone():
    assert env.LOCK_FILE == LOCK
    assert not (REPO / "requirements.lock").exists()
    locked = _locked()
    # the dependencies, the dev extra and the tools group (build backend, pip, uv) are locked
    for name in ("numpy", "hydra-core", "pytest", "pytest-xdist", "setuptools", "pip", "uv"):
        assert name in locked, name
    assert locked["hydra-core"]["version"].startswith("1.3.")
    # every file of every pin carries its sha256 (what uv sync --locked checks)
    for p in locked.values():
        for f in [*p.get("wheels", []), *([p["sdist"]] if "sdist" in p else [])]:
            assert re.fullmatch(r"sha256:[0-9a-f]{64}", f["hash"]), p["name"]


def test_lock_hash_is_the_sha256_of_uv_lock(project):
    assert env.lock_hash() == hashlib.sha256(LOCK.read_bytes()).hexdigest()
    lock = project / "uv.lock"
    before = env.lock_hash(lock)
    lock.write_text(lock.read_text() + "\n")
    assert env.lock_hash(lock) != before
    assert env.lock_hash(project / "none.lock") is None


def test_provenance_records_the_lock_hash():
    from replication import provenance

    assert provenance.versions()["lock_sha256"] == env.lock_hash(LOCK)


def test_uv_requirement_is_uvs_pin_with_every_file_hash():
    text = env.uv_requirement()
    pin = _locked()["uv"]
    assert text.startswith(f"uv=={pin['version']} \\\n")
    hashes = set(re.findall(r"--hash=(sha256:[0-9a-f]{64})", text))
    assert hashes == {w["hash"] for w in pin["wheels"]} | {pin["sdist"]["hash"]}
    # the uv that make setup bootstrapped is that pin
    uv = Path(sys.executable).with_name("uv")
    if uv.is_file():
        out = subprocess.run([str(uv), "--version"], capture_output=True, text=True).stdout
        assert out.split()[1] == pin["version"]


def test_uv_requirement_needs_a_lock_pinning_uv(project, capsys):
    lock = project / "uv.lock"
    _edit(lock, 'name = "uv"\n', 'name = "uv-renamed"\n')
    with pytest.raises(ValueError, match=r"uv\.lock: pins uv 0 times.*make lock"):
        env.uv_requirement(lock)
    with pytest.raises(ValueError, match="no lock file"):
        env.uv_requirement(project / "none.lock")
    lock.write_text("not [toml")
    with pytest.raises(ValueError, match="not a uv lock file"):
        env.uv_requirement(lock)


def test_the_checkout_passes_both_uv_checks(capsys):
    """What makes `make test` (and `make check`) catch a stale lock or a drifted .venv."""
    assert env.check() == []
    assert env.main(["--check"]) == 0
    assert "matches uv.lock" in capsys.readouterr().out


def test_pyproject_edit_without_make_lock_is_caught(project, tmp_path_factory):
    """A range the lock's pin falls outside: uv lock --check fails, naming the fix."""
    _edit(project / "pyproject.toml", '"numpy>=1.26"', '"numpy>=99"')
    problems = env.check(project, venv=Path(sys.prefix))
    assert problems and problems[0].startswith("uv.lock is out of date with pyproject.toml")
    assert problems[0].endswith(env.FIX_LOCK)


def test_environment_that_differs_from_the_lock_is_caught(project):
    """An empty environment against the real lock: only the environment check fails."""
    uv = env._uv()
    if uv is None:
        pytest.skip("no uv")
    venv = project / "venv"
    subprocess.run([uv, "venv", "-q", "--python", sys.executable, str(venv)], check=True)
    problems = env.check(project, venv=venv)
    assert len(problems) == 1 and problems[0].startswith(f"{venv} does not match uv.lock")
    assert problems[0].endswith(env.FIX_ENV)


def test_without_a_checkout_the_lock_is_unavailable(monkeypatch, capsys):
    monkeypatch.setattr(env, "LOCK_FILE", None)
    monkeypatch.setattr(env, "_checkout_root", lambda: None)
    assert env.lock_hash() is None and env.check() == []
    assert env.main(["--check"]) == 0
    assert "unavailable" in capsys.readouterr().out


def test_uv_requirement_runs_on_the_standard_library_alone(tmp_path):
    """make setup runs it before anything is installed: python -I -S, no site-packages."""
    res = subprocess.run(
        [sys.executable, "-I", "-S", "-c",
         "import sys; sys.path.insert(0, sys.argv[1]); from replication.environment import main; "
         "raise SystemExit(main(['--uv-requirement']))", str(REPO)],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert res.stdout == env.uv_requirement()


def test_git_commit_counts_the_packages_untracked_files_as_dirty(tmp_path: Path) -> None:
    """A new config under replication/ that the commit lacks makes a run's code unknown; an
    untracked note beside the package, or an ignored cache, does not."""
    import subprocess

    from replication.provenance import git_commit

    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    (tmp_path / "replication" / "conf").mkdir(parents=True)
    (tmp_path / "replication" / "run.py").write_text("x = 1\n")
    (tmp_path / ".gitignore").write_text("__pycache__/\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    assert git_commit(tmp_path / "replication")["dirty"] is False
    (tmp_path / "notes.txt").write_text("a note\n")
    (tmp_path / "replication" / "__pycache__").mkdir()
    (tmp_path / "replication" / "__pycache__" / "run.pyc").write_bytes(b"\0")
    assert git_commit(tmp_path / "replication")["dirty"] is False
    (tmp_path / "replication" / "conf" / "new_cue.yaml").write_text("name: new\n")
    assert git_commit(tmp_path / "replication")["dirty"] is True
