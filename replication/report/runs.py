"""Read the report's inputs: run directories (``metrics.json`` & co.) and pytest-benchmark JSON.

The formats are the contracts of ``docs/design.md`` ("run outputs", "benchmarks"). Everything
read here is returned as plain values; no table or figure is made.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from replication.errors import ConfigError, DataError

REQUIRED_KEYS = ("cue", "n_features", "split_seed", "metrics")
#: The papers' environments, in the order their tables print them, then the pooled set.
ENV_ORDER = ("forest", "campus", "forest_campus", "indoor", "all")
#: ``forest_campus`` is read as the union of these when no image carries that category itself.
COMBINED = {"forest_campus": ("forest", "campus")}


@dataclass
class Run:
    """One run directory.

    Attributes
    ----------
    path : Path
        The run directory (holds ``metrics.json``).
    cue : str
    seed : int
        ``split_seed``.
    n_features, n_train, n_test : int or None
    dataset, dataset_root, fingerprint, target : str or None
    metrics : dict
        Environment -> metric name -> value.
    per_image : list of dict
        One dict per test image (``stem``, ``category``, ``rms_ln``...).
    per_row : dict
        Metric -> list of R floats (NaN where a row has no valid test patch).
    timing : dict
        Stage -> {"wall_s", "cpu_s"}.
    config : dict or None
        ``.hydra/config.yaml`` if present.
    provenance : dict or None
        ``provenance.json`` if present and readable.
    mtime : float
        Modification time of ``metrics.json``.
    """

    path: Path
    cue: str
    seed: int
    n_features: int | None
    n_train: int | None
    n_test: int | None
    dataset: str | None
    dataset_root: str | None
    fingerprint: str | None
    target: str | None
    metrics: dict[str, dict[str, float]]
    per_image: list[dict[str, Any]]
    per_row: dict[str, list[float]]
    timing: dict[str, dict[str, float]]
    config: dict[str, Any] | None
    provenance: dict[str, Any] | None
    mtime: float

    @property
    def predictions(self) -> Path:
        """Path of ``predictions.npz`` (may not exist)."""
        return self.path / "predictions.npz"

    def metric(self, env: str, name: str = "rms_ln") -> float:
        """Return ``metrics[env][name]`` as float, NaN if absent."""
        v = self.metrics.get(env, {}).get(name)
        try:
            return float(v) if v is not None else float("nan")
        except (TypeError, ValueError):
            return float("nan")


@dataclass
class RunSet:
    """All runs found under one folder, at most one per (cue, seed).

    Attributes
    ----------
    root : Path
    runs : list of Run
        Sorted by (cue, seed).
    ignored : list of (Path, str)
        Run directories not used, with the reason (an older duplicate of a (cue, seed)).
    """

    root: Path
    runs: list[Run]
    ignored: list[tuple[Path, str]] = field(default_factory=list)

    @property
    def cues(self) -> list[str]:
        """Variant names present, sorted."""
        return sorted({r.cue for r in self.runs})

    @property
    def seeds(self) -> list[int]:
        """Split seeds present in any run, sorted."""
        return sorted({r.seed for r in self.runs})

    def get(self, cue: str, seed: int) -> Run | None:
        """Return the run of ``cue`` with split seed ``seed``, or None."""
        for r in self.runs:
            if r.cue == cue and r.seed == seed:
                return r
        return None

    def of(self, cue: str) -> list[Run]:
        """Return the runs of one variant, by seed."""
        return [r for r in self.runs if r.cue == cue]

    def metric_by_seed(self, cue: str, env: str, name: str = "rms_ln") -> dict[int, float]:
        """Return seed -> ``metrics[env][name]`` for the runs of ``cue`` (NaN where absent)."""
        return {r.seed: r.metric(env, name) for r in self.of(cue)}

    def environments(self) -> list[str]:
        """Environments with metrics in any run, in :data:`ENV_ORDER` then alphabetical."""
        envs = {e for r in self.runs for e in r.metrics}
        known = [e for e in ENV_ORDER if e in envs]
        return known + sorted(envs - set(ENV_ORDER))


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: malformed JSON ({exc})") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read ({exc})") from exc


def _opt_int(v: Any) -> int | None:
    return None if v is None else int(v)


def read_run(metrics_json: Path) -> Run:
    """Read one run directory from its ``metrics.json``.

    Raises
    ------
    DataError
        If ``metrics.json`` is malformed or lacks a required key, or the config is unreadable.
    """
    m = _read_json(metrics_json)
    if not isinstance(m, dict):
        raise DataError(f"{metrics_json}: expected a JSON object")
    missing = [k for k in REQUIRED_KEYS if k not in m]
    if missing:
        raise DataError(f"{metrics_json}: missing key(s) {', '.join(missing)}")
    if not isinstance(m["metrics"], dict):
        raise DataError(f"{metrics_json}: 'metrics' must map environment -> metrics")
    run_dir = metrics_json.parent
    cfg_path = run_dir / ".hydra" / "config.yaml"
    config = None
    if cfg_path.is_file():
        try:
            config = yaml.safe_load(cfg_path.read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError) as exc:
            raise DataError(f"{cfg_path}: unreadable config ({exc})") from exc
    prov_path = run_dir / "provenance.json"
    provenance = _read_json(prov_path) if prov_path.is_file() else None
    try:
        return Run(
            path=run_dir,
            cue=str(m["cue"]),
            seed=int(m["split_seed"]),
            n_features=_opt_int(m.get("n_features")),
            n_train=_opt_int(m.get("n_train")),
            n_test=_opt_int(m.get("n_test")),
            dataset=m.get("dataset"),
            dataset_root=m.get("dataset_root"),
            fingerprint=m.get("fingerprint"),
            target=m.get("target"),
            metrics={str(k): dict(v) for k, v in m["metrics"].items()},
            per_image=list(m.get("per_image") or []),
            per_row={str(k): list(v) for k, v in (m.get("per_row") or {}).items()},
            timing=dict(m.get("timing") or {}),
            config=config if isinstance(config, dict) else None,
            provenance=provenance if isinstance(provenance, dict) else None,
            mtime=metrics_json.stat().st_mtime,
        )
    except (TypeError, ValueError) as exc:
        raise DataError(f"{metrics_json}: bad value ({exc})") from exc


def load_runs(root: Path) -> RunSet:
    """Find every ``**/metrics.json`` under ``root`` and read its run.

    Of several runs with the same (cue, seed) the newest ``metrics.json`` is used; the others are
    listed in :attr:`RunSet.ignored`.

    Raises
    ------
    DataError
        If ``root`` does not exist or holds no ``metrics.json``.
    ConfigError
        If the runs come from more than one data set (different fingerprints).
    """
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: runs folder not found")
    files = sorted(root.glob("**/metrics.json"))
    if not files:
        raise DataError(f"{root}: no metrics.json found (expected run directories below it)")
    runs = [read_run(f) for f in files]
    fps = sorted({str(r.fingerprint) for r in runs})
    if len(fps) > 1:
        raise ConfigError(
            f"{root}: runs come from {len(fps)} data sets (fingerprints {', '.join(fps)}); "
            "point --runs at the runs of one data set"
        )
    best: dict[tuple[str, int], Run] = {}
    ignored: list[tuple[Path, str]] = []
    for r in sorted(runs, key=lambda r: (r.mtime, str(r.path))):
        key = (r.cue, r.seed)
        if key in best:
            ignored.append((best[key].path, f"older duplicate of {r.cue} seed {r.seed}"))
        best[key] = r
    ordered = sorted(best.values(), key=lambda r: (r.cue, r.seed))
    return RunSet(root=root, runs=ordered, ignored=ignored)


def per_image_frame(runs: RunSet) -> pd.DataFrame:
    """Return every run's per-image rows as one table.

    Returns
    -------
    pandas.DataFrame
        Columns ``cue``, ``seed``, ``stem``, ``category`` and every per-image metric present.
    """
    frames = []
    for r in runs.runs:
        if not r.per_image:
            continue
        df = pd.DataFrame(r.per_image)
        df["cue"] = r.cue
        df["seed"] = r.seed
        frames.append(df)
    if not frames:
        return pd.DataFrame(columns=["cue", "seed", "stem", "category", "rms_ln"])
    out = pd.concat(frames, ignore_index=True)
    if "category" not in out:
        out["category"] = "all"
    return out


def env_mask(categories: pd.Series, env: str) -> tuple[pd.Series, str]:
    """Select the images of an environment.

    Parameters
    ----------
    categories : pandas.Series
        Shape (n,): each image's category.
    env : str
        ``all`` selects everything; ``forest_campus`` falls back to the union of ``forest`` and
        ``campus`` when no image has the category ``forest_campus``.

    Returns
    -------
    (mask, how) : (pandas.Series of bool, str)
        ``how`` says which rule was used ("category", "union of forest, campus", "all").
    """
    if env == "all":
        return pd.Series(True, index=categories.index), "all"
    mask = categories == env
    if not mask.any() and env in COMBINED:
        parts = COMBINED[env]
        return categories.isin(parts), "union of " + ", ".join(parts)
    return mask, "category"


def per_row_curve(runs: list[Run], name: str = "rms_ln") -> np.ndarray | None:
    """Mean over runs (seeds) of ``per_row[name]``.

    Returns
    -------
    np.ndarray or None
        Shape (R,), NaN where no run has a value; None if no run carries the curve.
    """
    curves = [np.asarray(r.per_row[name], dtype=float) for r in runs if name in r.per_row]
    curves = [c for c in curves if c.ndim == 1 and c.size]
    if not curves:
        return None
    n = max(c.size for c in curves)
    stack = np.full((len(curves), n), np.nan)
    for i, c in enumerate(curves):
        stack[i, : c.size] = c
    with np.errstate(all="ignore"):
        counts = np.isfinite(stack).sum(axis=0)
        total = np.nansum(stack, axis=0)
    return np.where(counts > 0, total / np.maximum(counts, 1), np.nan)


# ------------------------------------------------------------------------ benchmarks


@dataclass
class Benchmark:
    """One pytest-benchmark entry.

    Attributes
    ----------
    name, group : str
    cue, measure : str or None
        From ``extra_info``.
    stats : dict
        ``median``, ``mean``, ``q1``, ``q3``... in seconds.
    file : Path
    datetime : str
        The JSON's ``datetime`` (or the file's modification time).
    machine_info, commit_info : dict
    """

    name: str
    group: str | None
    cue: str | None
    measure: str | None
    stats: dict[str, float]
    file: Path
    datetime: str
    machine_info: dict[str, Any]
    commit_info: dict[str, Any]


def _file_time(path: Path, data: dict[str, Any]) -> tuple[float, str]:
    stamp = data.get("datetime")
    if isinstance(stamp, str):
        try:
            return datetime.fromisoformat(stamp).timestamp(), stamp
        except ValueError:
            pass
    t = path.stat().st_mtime
    return t, datetime.fromtimestamp(t).isoformat(timespec="seconds")


def load_benchmarks(path: Path) -> list[Benchmark]:
    """Read pytest-benchmark JSON from a file or every ``*.json`` below a folder.

    Of several entries with the same benchmark name, the one of the newest file (JSON
    ``datetime``, else modification time) is kept.

    Raises
    ------
    DataError
        If ``path`` does not exist, or a file is malformed or lacks ``benchmarks``.
    """
    path = Path(path)
    if path.is_file():
        files = [path]
    elif path.is_dir():
        files = sorted(path.rglob("*.json"))
    else:
        raise DataError(f"{path}: benchmarks file or folder not found")
    newest: dict[str, tuple[float, Benchmark]] = {}
    for f in files:
        data = _read_json(f)
        if not isinstance(data, dict) or not isinstance(data.get("benchmarks"), list):
            raise DataError(f"{f}: not pytest-benchmark JSON (no 'benchmarks' list)")
        t, stamp = _file_time(f, data)
        for b in data["benchmarks"]:
            if not isinstance(b, dict) or "name" not in b or not isinstance(b.get("stats"), dict):
                raise DataError(f"{f}: benchmark entry without 'name' or 'stats'")
            extra = b.get("extra_info") or {}
            stats = {
                k: float(v)
                for k, v in b["stats"].items()
                if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            }
            bench = Benchmark(
                name=str(b["name"]),
                group=b.get("group"),
                cue=extra.get("cue"),
                measure=extra.get("measure"),
                stats=stats,
                file=f,
                datetime=stamp,
                machine_info=dict(data.get("machine_info") or {}),
                commit_info=dict(data.get("commit_info") or {}),
            )
            if bench.name not in newest or t >= newest[bench.name][0]:
                newest[bench.name] = (t, bench)
    return [b for _, b in sorted(newest.values(), key=lambda tb: tb[1].name)]


def timing_for(
    benchmarks: list[Benchmark], cue: str, measure: str | None = None
) -> Benchmark | None:
    """Return the benchmark timing one image of ``cue``.

    With ``measure`` None, prefer ``depth_map`` and fall back to ``features``.
    """
    for m in ("depth_map", "features") if measure is None else (measure,):
        hits = [b for b in benchmarks if b.cue == cue and b.measure == m]
        if hits:
            return hits[0]
    return None
