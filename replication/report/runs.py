"""Read the report's inputs: run directories (``metrics.json`` & co.) and pytest-benchmark JSON.

The formats are the contracts of ``docs/design.md`` ("run outputs", "benchmarks"). Everything
read here is returned as plain values; no table or figure is made.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from replication.errors import ConfigError, DataError
from replication.identity_of_run import settings_differences, settings_id

REQUIRED_KEYS = ("cue", "n_features", "split_seed", "metrics")
#: The papers' environments, in the order their tables print them, then the pooled set.
ENV_ORDER = ("forest", "campus", "forest_campus", "indoor", "all")
#: Feature set and split protocol of a run whose ``metrics.json`` predates those keys.
DEFAULT_FEATURES = "default"
RANDOM = "random"
TEST134 = "train400_test134"
PROTOCOL_ORDER = (RANDOM, TEST134)
#: Keys of the run-output contract that older producers did not write; a run without them is
#: read with the defaults above and the report says "missing" where it needs them.
CONTRACT_KEYS = ("features", "protocol", "split", "labels", "warnings")

#: A run's identity: (cue, feature set, split protocol, split seed or None, settings id or None):
#: the settings id hashes every other result-shaping leaf of its resolved config
#: (:func:`replication.identity_of_run.settings_id`; None for a run without a saved config).
RunKey = tuple[str, str, str, int | None, str | None]
#: How many run folders an error message names per value before it says "and N more".
NAMED_FOLDERS = 3


@dataclass
class Run:
    """One run directory.

    Attributes
    ----------
    path : Path
        The run directory (holds ``metrics.json``).
    cue : str
    seed : int or None
        ``split_seed``; None for ``train400_test134`` (nothing is drawn).
    features : str
        The feature set (``metrics.json`` ``features``; else the config's ``features.name``;
        else ``"default"``).
    protocol : str
        ``"random"`` or ``"train400_test134"`` (``metrics.json`` ``protocol``; else the
        config's ``split.protocol``; else ``"random"``).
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
        ``.hydra/config.yaml`` if present, else the ``config`` of ``provenance.json``, with its
        interpolations resolved.
    provenance : dict or None
        ``provenance.json`` if present and readable.
    mtime : float
        Modification time of ``metrics.json``.
    split : dict or None
        ``metrics.json`` ``split`` (protocol, source, n_train, n_test, test_expected, left_out).
    labels : dict or None
        ``metrics.json`` ``labels`` (labelled, environments, unlabelled).
    warnings : list of dict or None
        ``metrics.json`` ``warnings`` (path, reason).
    absent : tuple of str
        The keys of :data:`CONTRACT_KEYS` that ``metrics.json`` lacks.
    settings : str or None
        :func:`replication.identity_of_run.settings_id` of ``config`` (None without a config).
    """

    path: Path
    cue: str
    seed: int | None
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
    features: str = DEFAULT_FEATURES
    protocol: str = RANDOM
    split: dict[str, Any] | None = None
    labels: dict[str, Any] | None = None
    warnings: list[dict[str, Any]] | None = None
    absent: tuple[str, ...] = ()
    settings: str | None = None
    split_stems: tuple[tuple[str, ...], tuple[str, ...]] | None = None

    @property
    def key(self) -> RunKey:
        """(cue, features, protocol, seed, settings): what identifies a run."""
        return (self.cue, self.features, self.protocol, self.seed, self.settings)

    @property
    def name(self) -> str:
        """Short human label, e.g. ``haze / default / random / seed 0``."""
        seed = "no seed" if self.seed is None else f"seed {self.seed}"
        return f"{self.cue} / {self.features} / {self.protocol} / {seed}"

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


def _seed_order(seed: int | None) -> tuple[int, int]:
    return (1, 0) if seed is None else (0, seed)


def _ordered(values: set[str], first: tuple[str, ...]) -> list[str]:
    return [v for v in first if v in values] + sorted(values - set(first))


def _sort_key(r: Run) -> tuple:
    return (r.cue, r.features != DEFAULT_FEATURES, r.features, r.protocol != RANDOM, r.protocol,
            _seed_order(r.seed))  # fmt: skip


@dataclass
class RunSet:
    """All runs found under one folder, at most one per key (cue, features, protocol, seed, settings).

    Attributes
    ----------
    root : Path
    runs : list of Run
        Sorted by (cue, features, protocol, seed), ``default`` features and ``random`` first.
    ignored : list of (Path, str)
        Run directories not used, with the reason (an older duplicate of a run key).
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
        """Split seeds present in any run (None, the fixed split, left out), sorted."""
        return sorted({r.seed for r in self.runs if r.seed is not None})

    @property
    def feature_sets(self) -> list[str]:
        """Feature sets present, ``default`` first, then alphabetical."""
        return _ordered({r.features for r in self.runs}, (DEFAULT_FEATURES,))

    @property
    def protocols(self) -> list[str]:
        """Split protocols present, ``random`` first."""
        return _ordered({r.protocol for r in self.runs}, PROTOCOL_ORDER)

    def select(
        self, features: str | None = None, protocol: str | None = None, cue: str | None = None
    ) -> RunSet:
        """The runs of one feature set and/or protocol and/or variant (None: any)."""
        keep = [
            r
            for r in self.runs
            if (features is None or r.features == features)
            and (protocol is None or r.protocol == protocol)
            and (cue is None or r.cue == cue)
        ]
        return RunSet(root=self.root, runs=keep, ignored=list(self.ignored))

    def get(self, cue: str, seed: int | None) -> Run | None:
        """Return the first run (in sort order) of ``cue`` with split seed ``seed``, or None.

        Call it on a :meth:`select` ion of one feature set and protocol to make it unique.
        """
        for r in self.runs:
            if r.cue == cue and r.seed == seed:
                return r
        return None

    def of(self, cue: str) -> list[Run]:
        """Return the runs of one variant, in sort order."""
        return [r for r in self.runs if r.cue == cue]

    def metric_by_seed(self, cue: str, env: str, name: str = "rms_ln") -> dict[int | None, float]:
        """Return seed -> ``metrics[env][name]`` of ``cue`` (NaN where absent).

        Raises
        ------
        ValueError
            If the runs of ``cue`` mix feature sets or protocols (select one first).
        """
        runs = self.of(cue)
        if len({(r.features, r.protocol) for r in runs}) > 1:
            raise ValueError(
                f"runs of {cue} mix feature sets or protocols: select one before averaging"
            )
        return {r.seed: r.metric(env, name) for r in runs}

    def environments(self) -> list[str]:
        """Environments with metrics in any run, in :data:`ENV_ORDER` then alphabetical."""
        envs = {e for r in self.runs for e in r.metrics}
        known = [e for e in ENV_ORDER if e in envs]
        return known + sorted(envs - set(ENV_ORDER))

    def labels(self) -> dict[str, Any] | None:
        """The data set's labels record (``metrics.json`` ``labels``), None if no run has one.

        Every run of one data set carries the same record; the first is returned.
        """
        return next((r.labels for r in self.runs if isinstance(r.labels, dict)), None)

    def warnings(self) -> list[dict[str, Any]]:
        """The data-set warnings of every run (``metrics.json`` ``warnings``), duplicates once."""
        seen: dict[tuple[str, str], dict[str, Any]] = {}
        for r in self.runs:
            for w in r.warnings or []:
                if isinstance(w, dict):
                    seen.setdefault((str(w.get("path")), str(w.get("reason"))), w)
        return list(seen.values())

    def absent(self) -> dict[str, int]:
        """Contract key -> number of runs whose ``metrics.json`` lacks it."""
        out: dict[str, int] = {}
        for r in self.runs:
            for k in r.absent:
                out[k] = out.get(k, 0) + 1
        return out


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: malformed JSON ({exc})") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read ({exc})") from exc


def _opt_int(v: Any) -> int | None:
    return None if v is None else int(v)


def _config_value(config: dict[str, Any] | None, section: str, key: str) -> Any:
    if not isinstance(config, dict) or not isinstance(config.get(section), dict):
        return None
    return config[section].get(key)


#: PyYAML's safe loader on libyaml when the wheel has it: the same safe constructors and
#: resolvers, the parsing in C (reading every run's saved config was a third of the report's time)
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _resolved(config: dict[str, Any] | None, where: Path) -> dict[str, Any] | None:
    """A saved config with its interpolations resolved (Hydra saves ``seed${.seed}``)."""
    if config is None:
        return None
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        out = OmegaConf.to_container(OmegaConf.create(config), resolve=True)
    except (OmegaConfBaseException, ValueError) as exc:
        raise DataError(f"{where}: config does not resolve ({exc})") from exc
    return out if isinstance(out, dict) else None


def read_run(metrics_json: Path) -> Run:
    """Read one run directory from its ``metrics.json``.

    Keys of :data:`CONTRACT_KEYS` that an older producer did not write are filled from the
    run's config when it has them (``features.name``, ``split.protocol``), else with the
    defaults (``default``, ``random``), and listed in :attr:`Run.absent`.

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
            text = cfg_path.read_text(encoding="utf-8")
            try:
                config = yaml.load(text, Loader=_YAML_LOADER)
            except yaml.YAMLError:  # libyaml refuses some escapes PyYAML reads (lone surrogates)
                config = yaml.safe_load(text)
        except (OSError, yaml.YAMLError) as exc:
            raise DataError(f"{cfg_path}: unreadable config ({exc})") from exc
    prov_path = run_dir / "provenance.json"
    provenance = _read_json(prov_path) if prov_path.is_file() else None
    provenance = provenance if isinstance(provenance, dict) else None
    if not isinstance(config, dict):
        cfg_path = prov_path
        config = provenance.get("config") if provenance else None
        config = config if isinstance(config, dict) else None
    config = _resolved(config, cfg_path)
    absent = tuple(k for k in CONTRACT_KEYS if k not in m)
    features = m.get("features") or _config_value(config, "features", "name") or DEFAULT_FEATURES
    protocol = m.get("protocol") or _config_value(config, "split", "protocol") or RANDOM
    split = m.get("split") if isinstance(m.get("split"), dict) else None
    labels = m.get("labels") if isinstance(m.get("labels"), dict) else None
    warnings = m.get("warnings") if isinstance(m.get("warnings"), list) else None
    split_stems = _split_stems(run_dir / "split.json")
    try:
        return Run(
            path=run_dir,
            cue=str(m["cue"]),
            seed=_opt_int(m["split_seed"]),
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
            config=config,
            provenance=provenance,
            mtime=metrics_json.stat().st_mtime,
            features=str(features),
            protocol=str(protocol),
            split=split,
            labels=labels,
            warnings=warnings,
            absent=absent,
            settings=None if config is None else settings_id(config),
            split_stems=split_stems,
        )
    except (TypeError, ValueError) as exc:
        raise DataError(f"{metrics_json}: bad value ({exc})") from exc


def _split_stems(path: Path) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
    """(train, test) stems of a run's ``split.json`` (sorted), None when it has none."""
    if not path.is_file():
        return None
    data = _read_json(path)
    if not isinstance(data, dict) or not all(
        isinstance(data.get(k), list) for k in ("train", "test")
    ):
        raise DataError(f"{path}: expected an object with 'train' and 'test' lists")
    return tuple(sorted(map(str, data["train"]))), tuple(sorted(map(str, data["test"])))


def load_runs(root: Path) -> RunSet:
    """Find every ``**/metrics.json`` under ``root`` and read its run.

    The report never pools runs whose settings differ: every run of one feature set and
    protocol (the runs one table compares, over variants and split seeds) must have the same
    :func:`replication.identity_of_run.settings`, else ConfigError (:func:`check_settings`).
    Of several runs with the same key (cue, features, protocol, seed, settings), identical
    runs, the newest ``metrics.json`` is used; the others are listed in :attr:`RunSet.ignored`.

    Raises
    ------
    DataError
        If ``root`` does not exist or holds no ``metrics.json``.
    ConfigError
        If the runs come from more than one data set (different fingerprints), or runs of one
        feature set and protocol differ in their settings.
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
    check_settings(root, runs)
    check_inputs(root, runs)
    best: dict[RunKey, Run] = {}
    ignored: list[tuple[Path, str]] = []
    for r in sorted(runs, key=lambda r: (r.mtime, str(r.path))):
        if r.key in best:
            ignored.append((best[r.key].path, f"older duplicate of {r.name} (same settings)"))
        best[r.key] = r
    ordered = sorted(best.values(), key=_sort_key)
    return RunSet(root=root, runs=ordered, ignored=ignored)


def _folders(names: list[str]) -> str:
    shown = ", ".join(names[:NAMED_FOLDERS])
    return shown + (f" and {len(names) - NAMED_FOLDERS} more" if len(names) > NAMED_FOLDERS else "")


def check_settings(root: Path, runs: list[Run]) -> None:
    """Refuse runs of one feature set and protocol whose settings differ.

    The settings are every result-shaping leaf of a run's resolved config but the variant, the
    split seed and where the data come from (:func:`replication.identity_of_run.settings`). A
    run without a saved config cannot be compared: mixed with runs that have one, it is refused
    too; runs that all lack one are read as before (the report lists them under provenance).

    Raises
    ------
    ConfigError
        Naming the feature set and protocol, each differing key with its values and the run
        folders (relative to ``root``) of each value.
    """
    groups: dict[tuple[str, str], list[Run]] = {}
    for r in runs:
        groups.setdefault((r.features, r.protocol), []).append(r)
    for (features, protocol), group in groups.items():
        configs = {Path(os.path.relpath(r.path, root)).as_posix(): r.config for r in group}
        diffs = settings_differences(configs)
        if not diffs:
            continue
        shown = "; ".join(
            f"{key} = " + ", ".join(f"{v} ({_folders(names)})" for v, names in seen.items())
            for key, seen in diffs.items()
        )
        raise ConfigError(
            f"{root}: runs of feature set {features!r}, protocol {protocol!r} differ in settings "
            f"the report would pool: {shown}. Point --runs at the runs of one setting, or run "
            "the other setting under its own features.name"
        )


def check_inputs(root: Path, runs: list[Run]) -> None:
    """Refuse runs that did not read the same inputs, whatever their configs say.

    A config names its labels file and split file by path; what a run used is recorded in the
    run itself: ``metrics.json`` ``labels.sha256`` (the stem -> environment mapping) and
    ``split.json`` (its training and test stems). Every run of one report must have read one
    labelling of the data set, and the runs of one feature set, protocol and split seed (the
    variants a table compares) one split.

    Raises
    ------
    ConfigError
        Naming the differing labellings or splits and the run folders (relative to ``root``)
        of each.
    """

    def rel(r: Run) -> str:
        return Path(os.path.relpath(r.path, root)).as_posix()

    labellings: dict[str, list[str]] = {}
    for r in runs:
        digest = (r.labels or {}).get("sha256")
        if digest is not None:
            labellings.setdefault(str(digest), []).append(rel(r))
    if len(labellings) > 1:
        shown = "; ".join(f"{d[:12]} ({_folders(names)})" for d, names in labellings.items())
        raise ConfigError(
            f"{root}: runs were made with {len(labellings)} different environment labellings "
            f"of the data set (metrics.json labels.sha256: {shown}); point --runs at the runs "
            "of one labelling"
        )
    splits: dict[tuple, dict[tuple, list[str]]] = {}
    for r in runs:
        if r.split_stems is not None:
            key = (r.features, r.protocol, r.seed)
            splits.setdefault(key, {}).setdefault(r.split_stems, []).append(rel(r))
    for (features, protocol, seed), seen in splits.items():
        if len(seen) > 1:
            shown = "; ".join(
                f"{len(tr)} train / {len(te)} test ({_folders(names)})"
                for (tr, te), names in seen.items()
            )
            raise ConfigError(
                f"{root}: runs of feature set {features!r}, protocol {protocol!r}, split seed "
                f"{seed} used {len(seen)} different splits (split.json: {shown}); the variants "
                "of one table must be compared on one split: point --runs at the runs of one "
                "split"
            )


def per_image_frame(runs: RunSet) -> pd.DataFrame:
    """Return every run's per-image rows as one table.

    Returns
    -------
    pandas.DataFrame
        Columns ``cue``, ``features``, ``protocol``, ``seed`` (nullable integer: missing for the
        fixed split), ``stem``, ``category`` and every per-image metric present.
    """
    frames = []
    for r in runs.runs:
        if not r.per_image:
            continue
        df = pd.DataFrame(r.per_image)
        df["cue"] = r.cue
        df["features"] = r.features
        df["protocol"] = r.protocol
        df["seed"] = r.seed
        frames.append(df)
    cols = ["cue", "features", "protocol", "seed", "stem", "category", "rms_ln"]
    if not frames:
        return pd.DataFrame(columns=cols)
    out = pd.concat(frames, ignore_index=True)
    out["seed"] = out["seed"].astype("Int64")
    if "category" not in out:
        out["category"] = "all"
    return out


def env_mask(categories: pd.Series, env: str) -> tuple[pd.Series, str]:
    """Select the images of an environment: the images labelled with that name.

    This is the one environment definition of the report: ``metrics.json`` pools
    ``metrics[env]`` over exactly these images (their per-image ``category``), and the claim
    checks pair exactly these images. No environment is built from others (``forest_campus``
    is its own label, never the union of ``forest`` and ``campus``).

    Parameters
    ----------
    categories : pandas.Series
        Shape (n,): each image's category.
    env : str
        ``all`` selects everything.

    Returns
    -------
    (mask, how) : (pandas.Series of bool, str)
        ``how`` is ``"label"`` or ``"all"``.
    """
    if env == "all":
        return pd.Series(True, index=categories.index), "all"
    return categories == env, "label"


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
    features : str
        ``extra_info["features"]``; ``"default"`` when the benchmark does not name a feature set.
    stats : dict
        ``median``, ``mean``, ``q1``, ``q3``... in seconds.
    file : Path
    datetime : str
        The JSON's ``datetime`` (or the file's modification time).
    machine_info, commit_info : dict
    extra : dict
        The whole ``extra_info`` (stage times, ratios, ...).
    interleaved : str or None
        For one variant of an interleaved timing (a benchmark whose ``extra_info`` holds
        ``interleaved_rounds``: every variant timed once per round): the benchmark that timed
        them all (``name`` is ``"<that name>::<cue>"``), else None.
    rounds_s : tuple of float
        That variant's seconds per round, in round order (empty if not interleaved); ``stats``
        are computed from them.
    timestamp : float
        ``datetime`` as seconds since the epoch (what "newest" compares).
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
    features: str = DEFAULT_FEATURES
    extra: dict[str, Any] = field(default_factory=dict)
    interleaved: str | None = None
    rounds_s: tuple[float, ...] = ()
    timestamp: float = 0.0

    def span(self) -> tuple[float, float] | None:
        """When its interleaved timing ran (``extra_info`` ``started_unix``, ``ended_unix``:
        Unix seconds), if it recorded it."""
        return _span(self.extra)


def _file_time(path: Path, data: dict[str, Any]) -> tuple[float, str]:
    stamp = data.get("datetime")
    if isinstance(stamp, str):
        try:
            return datetime.fromisoformat(stamp).timestamp(), stamp
        except ValueError:
            pass
    t = path.stat().st_mtime
    return t, datetime.fromtimestamp(t).isoformat(timespec="seconds")


def _interleaved(bench: Benchmark, rounds: Any, f: Path) -> list[Benchmark]:
    """One :class:`Benchmark` per variant of an interleaved timing, stats from its rounds."""
    if not isinstance(rounds, dict) or not rounds:
        raise DataError(f"{f}: {bench.name}: 'interleaved_rounds' is not a cue -> seconds mapping")
    out, lengths = [], set()
    for cue, times in rounds.items():
        ok = (
            isinstance(times, list)
            and times
            and all(
                isinstance(x, int | float)
                and not isinstance(x, bool)
                and math.isfinite(x)
                and x > 0
                for x in times
            )
        )
        if not ok:
            raise DataError(
                f"{f}: {bench.name}: the rounds of {cue!r} are not a list of positive seconds"
            )
        lengths.add(len(times))
        x = np.asarray(times, dtype=float)
        q1, med, q3 = (float(v) for v in np.quantile(x, [0.25, 0.5, 0.75]))
        stats = {"min": float(x.min()), "max": float(x.max()), "mean": float(x.mean()),
                 "median": med, "q1": q1, "q3": q3, "iqr": q3 - q1, "rounds": float(x.size)}  # fmt: skip
        rounds_s = tuple(float(v) for v in x)
        name = f"{bench.name}::{cue}"
        out.append(
            replace(
                bench,
                name=name,
                cue=str(cue),
                stats=stats,
                interleaved=bench.name,
                rounds_s=rounds_s,
            )
        )
    if len(lengths) != 1:
        raise DataError(
            f"{f}: {bench.name}: its variants have different numbers of rounds "
            f"({', '.join(map(str, sorted(lengths)))}); interleaved rounds pair one to one"
        )
    return out


@dataclass(frozen=True)
class TimingSpan:
    """When one interleaved timing ran (Unix seconds), on which machine, from which file."""

    name: str
    features: str
    start: float
    end: float
    node: str | None
    file: Path


def _span(extra: dict) -> tuple[float, float] | None:
    t0, t1 = extra.get("started_unix"), extra.get("ended_unix")
    ok = all(isinstance(t, int | float) and not isinstance(t, bool) for t in (t0, t1))
    return (float(t0), float(t1)) if ok and t0 <= t1 else None


def spans_of(benchmarks: Iterable[Benchmark]) -> list[TimingSpan]:
    """The :class:`TimingSpan` of every interleaved timing among ``benchmarks`` that recorded
    its times (one per timing: its variants share it)."""
    out: dict[tuple[str, float], TimingSpan] = {}
    for b in benchmarks:
        span = b.span() if b.interleaved is not None else None
        if span is not None:
            out.setdefault((b.interleaved, span[0]), TimingSpan(
                b.interleaved, b.features, span[0], span[1], b.machine_info.get("node"), b.file
            ))  # fmt: skip
    return list(out.values())


def timing_spans(path: Path) -> list[TimingSpan]:
    """Every interleaved timing with recorded times in the benchmark file or folder ``path``,
    also those :func:`load_benchmarks` leaves out for a newer one of the same name.

    Raises
    ------
    DataError
        As :func:`load_benchmarks`.
    """
    return spans_of(b for _, b in _read_benchmarks(path))


def load_benchmarks(path: Path) -> list[Benchmark]:
    """Read pytest-benchmark JSON from a file or every ``*.json`` below a folder.

    Of several entries with the same benchmark name, the one of the newest file (JSON
    ``datetime``, else modification time) is kept.

    Raises
    ------
    DataError
        If ``path`` does not exist, or a file is malformed or lacks ``benchmarks``.
    """
    newest: dict[str, tuple[float, Benchmark]] = {}
    for t, e in _read_benchmarks(path):
        if e.name not in newest or t >= newest[e.name][0]:
            newest[e.name] = (t, e)
    return [b for _, b in sorted(newest.values(), key=lambda tb: tb[1].name)]


def _read_benchmarks(path: Path) -> list[tuple[float, Benchmark]]:
    """Every entry of every file :func:`load_benchmarks` reads, with its file's time (an
    interleaved timing as one entry per variant), in file order."""
    path = Path(path)
    if path.is_file():
        files = [path]
    elif path.is_dir():
        files = sorted(path.rglob("*.json"))
    else:
        raise DataError(f"{path}: benchmarks file or folder not found")
    out: list[tuple[float, Benchmark]] = []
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
                features=str(extra.get("features") or DEFAULT_FEATURES),
                extra=dict(extra),
                timestamp=t,
            )
            entries = [bench]
            if "interleaved_rounds" in extra:
                entries = _interleaved(bench, extra["interleaved_rounds"], f)
            out.extend((t, e) for e in entries)
    return out


def timing_for(
    benchmarks: list[Benchmark],
    cue: str,
    measure: str | None = None,
    features: str = DEFAULT_FEATURES,
) -> Benchmark | None:
    """Return the benchmark timing one image of ``cue`` with feature set ``features``.

    With ``measure`` None, prefer ``depth_map`` and fall back to ``features``. Of several,
    an interleaved timing's entry (:attr:`Benchmark.interleaved`) comes first.
    """
    for m in ("depth_map", "features") if measure is None else (measure,):
        hits = [b for b in benchmarks if b.cue == cue and b.measure == m and b.features == features]
        hits.sort(key=lambda b: b.interleaved is None)
        if hits:
            return hits[0]
    return None
