"""A run's identity: every leaf of its resolved config that can change one of its numbers.

Defined once here and used twice: for the run folder's name (the resolver ``${run_id:}`` in
``replication/conf/config.yaml``: ``<cue>_<features.name>_<split.name>_<run_id>``) and for the
report's run key (:func:`replication.report.runs.read_run` recomputes it from the run's saved
config). Two runs with the same folder name therefore have the same result-shaping settings, and
the report never pools or deduplicates runs whose settings differ.

The report compares :func:`settings` (and keys runs by :func:`settings_id`): the result-shaping
leaves without the sweep's own axes (:data:`AXES`: the variant and split seed, which the report
shows as such) and without :data:`DATA_SOURCE` (where the data come from: the report identifies
the data by their fingerprint and reads one data set at a time).

The result-shaping leaves are :func:`replication.cache_keys.leaves` over :data:`IDENTITY_GROUPS`
(the variant and every group a cache key reads) minus :data:`LABELS`. Top-level knobs
(``cache_dir``, ``workers``, ``progress``, ``blas_threads``) are outside those groups: where
files go, how many processes, what is shown. Of them only the number of BLAS threads moves a
number, and by rounding alone (a multi-threaded GEMM sums in another order: differences of
order 1e-11 relative, at most 1e-9 in ``make check``'s measurement, within its tolerance); a
run records the threads it had (``provenance.json`` ``threads``), and two runs that differ in
nothing else share a folder. A new setting in a group is part of the identity the day it is
added.

``features.name`` is a label (the same settings under two names give the same numbers), so it
is not in :func:`run_id`; but it names the feature set in the folder and in the report, which
shows each name as its own feature set. Two names with the same settings are two columns with
the same numbers; one name with two sets of settings is refused by the report
(:func:`settings_differences`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from replication.cache_keys import KEY_GROUPS, leaves

__all__ = [
    "AXES",
    "DATA_SOURCE",
    "IDENTITY_GROUPS",
    "INPUT_FILES",
    "LABELS",
    "RESOLVER",
    "RUN_ID_LENGTH",
    "RegisterRunId",
    "input_digests",
    "register_resolver",
    "result_leaves",
    "run_id",
    "settings",
    "settings_differences",
    "settings_id",
]

#: Config groups whose leaves make a run (``cue`` names the variant; the rest as the caches).
IDENTITY_GROUPS = ("cue", *KEY_GROUPS)
#: Leaves that are labels only: no code reads them to compute anything.
LABELS = frozenset({"dataset.name", "features.name", "split.name"})
#: Leaves a sweep varies on purpose and the report shows as its own axes (variant, split seed):
#: runs that differ only in these belong in one table.
AXES = ("cue.", "split.seed")
#: Leaves that say where the data come from, not what they are: the report identifies the data
#: by their fingerprint instead (one per report), so the same images read from another folder or
#: generated on first use are the same data there. They are in :func:`run_id` (folder names).
DATA_SOURCE = ("dataset.root", "dataset.generate")
#: Hex digits of :func:`run_id` in a folder name (32 bits: a collision in one sweep of a few
#: hundred runs has odds below 1e-5).
RUN_ID_LENGTH = 8
#: Name of the OmegaConf resolver that puts :func:`run_id` into ``hydra.run.dir`` and
#: ``hydra.sweep.subdir``.
RESOLVER = "run_id"


def result_leaves(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """Every result-shaping leaf of a resolved config, ``{"group.key": value}``.

    Parameters
    ----------
    cfg : mapping
        A resolved configuration (plain dicts; ``replication.config.compose_plain``).
    """
    return {k: v for k, v in leaves(cfg, IDENTITY_GROUPS).items() if k not in LABELS}


def settings(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`result_leaves` without the :data:`AXES` and the :data:`DATA_SOURCE`: what every
    run of one report table must share (beside the data set's fingerprint)."""
    return {k: v for k, v in result_leaves(cfg).items() if not k.startswith((*AXES, *DATA_SOURCE))}


#: Leaves that name an input file besides the images and depths (the data fingerprint covers
#: those): a run depends on the file's bytes, not on its name (labels drive the stratified split
#: and every per-environment number; a split file is the split), so :func:`run_id` hashes what
#: the files hold. ``dataset.categories: null`` means ``<root>/categories.csv`` when present.
INPUT_FILES = ("dataset.categories", "split.file")


def input_digests(cfg: Mapping[str, Any]) -> dict[str, str | None]:
    """sha256 of each :data:`INPUT_FILES` file's bytes as it is now (None: no such file).

    The report cannot recompute these later (a file may have changed since): it compares what
    each run recorded instead (``labels.sha256``, ``split.json``;
    :func:`replication.report.runs.check_inputs`).
    """
    from replication.data.identity import file_sha256
    from replication.data.make3d import CATEGORIES_FILE

    ds = cfg.get("dataset") or {}
    paths = {
        "dataset.categories": ds.get("categories"),
        "split.file": (cfg.get("split") or {}).get("file"),
    }
    root = ds.get("root")
    if paths["dataset.categories"] is None and root not in (None, "", "???"):
        paths["dataset.categories"] = str(Path(str(root)) / CATEGORIES_FILE)
    return {
        k: file_sha256(v) if isinstance(v, str) and v and Path(v).is_file() else None
        for k, v in paths.items()
    }


def _digest(payload: Mapping[str, Any]) -> str:
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def run_id(cfg: Mapping[str, Any], length: int = RUN_ID_LENGTH) -> str:
    """Short hash of :func:`result_leaves` and of what the :data:`INPUT_FILES` hold: equal for
    two configs iff they make the same run (on the same images and depths)."""
    return _digest({**result_leaves(cfg), "input_files": input_digests(cfg)})[:length]


def settings_id(cfg: Mapping[str, Any], length: int = RUN_ID_LENGTH) -> str:
    """Short hash of :func:`settings`: the report's run key (with cue, feature set name,
    protocol, split seed, and the one fingerprint of the report's data)."""
    return _digest(settings(cfg))[:length]


def settings_differences(configs: Mapping[str, Mapping[str, Any] | None]) -> dict[str, dict]:
    """The :func:`settings` keys whose value is not the same in every config.

    Parameters
    ----------
    configs : mapping
        Run folder (any label) -> its resolved config, or None when the run has none.

    Returns
    -------
    dict
        Key -> {value (as JSON text, ``"missing"`` when a config lacks the key) -> [folders]};
        a run without a config is reported under the key ``"(resolved config)"``.
    """
    flat = {name: None if c is None else settings(c) for name, c in configs.items()}
    out: dict[str, dict[str, list[str]]] = {}
    known = [f for f in flat.values() if f is not None]
    if known and len(known) < len(flat):
        out["(resolved config)"] = {
            ("present" if f is not None else "missing"): [] for f in flat.values()
        }
        for name, f in flat.items():
            out["(resolved config)"]["present" if f is not None else "missing"].append(name)
    keys = sorted({k for f in known for k in f})
    for k in keys:
        seen: dict[str, list[str]] = {}
        for name, f in flat.items():
            if f is None:
                continue
            v = json.dumps(f[k], sort_keys=True, default=str) if k in f else "missing"
            seen.setdefault(v, []).append(name)
        if len(seen) > 1:
            out[k] = seen
    return out


def _resolve(*, _root_: Any) -> str:
    """The resolver: :func:`run_id` of the config being composed (``_root_``, a DictConfig)."""
    from omegaconf import OmegaConf

    cfg = {
        g: OmegaConf.to_container(_root_[g], resolve=True) if g in _root_ else {}
        for g in IDENTITY_GROUPS
    }
    return run_id(cfg)


def register_resolver() -> None:
    """Register ``${run_id:}`` with OmegaConf (idempotent)."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver(RESOLVER):
        OmegaConf.register_new_resolver(RESOLVER, _resolve)


class RegisterRunId:
    """A Hydra callback (``hydra.callbacks`` in ``config.yaml``) whose only job is to be loaded.

    Hydra instantiates the callbacks of ``config.yaml`` before it names the run folder, in the
    process that composes the config, and the launchers pickle them into every sweep worker
    (joblib, submitit), where unpickling imports this module. Importing it registers the
    resolver, so ``${run_id:}`` resolves however ``replication.run`` is started (``make``,
    ``python -m replication.run``, a single run or a sweep) with no import in ``run.py``.
    The hooks are Hydra's callback interface (``hydra.experimental.callback.Callback``),
    written out so that this module does not import Hydra.
    """

    def __init__(self) -> None:
        register_resolver()

    def on_run_start(self, config: Any, **kwargs: Any) -> None:
        """No-op."""

    def on_run_end(self, config: Any, **kwargs: Any) -> None:
        """No-op."""

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        """No-op."""

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        """No-op."""

    def on_job_start(self, config: Any, **kwargs: Any) -> None:
        """No-op."""

    def on_job_end(self, config: Any, job_return: Any, **kwargs: Any) -> None:
        """No-op."""


register_resolver()
