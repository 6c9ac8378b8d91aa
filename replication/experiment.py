"""One run as a plain function of its configuration: a short sequence of named stages.

``run_experiment(cfg, out_dir)``::

    run = start(cfg, out_dir)                # check the config; the cue, features and layout
    data = open_data(run)                    # data set and split (split.json, skipped.json)
    model = fit(run, data)                   # normal equations -> per-row solve (model.npz)
    pred = predict_test(run, data, model)    # test energies -> depth grids (predictions.npz)
    return score(run, data, model, pred)     # metrics.json, provenance.json

The Hydra app (:mod:`replication.run`) is a thin wrapper; tests call these functions directly.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from replication import provenance
from replication.atomic import save_npz, write_json
from replication.config import plain
from replication.evaluation import score_protocols
from replication.inputs import prepare_dataset
from replication.metrics import evaluate
from replication.model import RowModels, solve_rows

log = logging.getLogger(__name__)

__all__ = [
    "Data",
    "Run",
    "fit",
    "open_data",
    "predict_test",
    "run_experiment",
    "score",
    "start",
]


@dataclass
class Run:
    """A run being made: its resolved config, output folder, variant, features and timer."""

    cfg: dict
    out: Path
    cue: Any  # replication.features.cues.Cue
    settings: Any  # FeatureSettings
    layout: Any  # Layout of the cue
    union: Any  # Layout of every bank (the feature cache's and the shared Gram's)
    timer: provenance.StageTimer

    @property
    def cache_dir(self) -> Path:
        return Path(self.cfg.get("cache_dir", ".cache"))

    @property
    def target(self) -> str:
        return self.cfg["model"].get("target", "log")

    @property
    def progress(self) -> bool:
        return bool(self.cfg.get("progress", True))

    def energies(self, dataset, stems):
        """Union base energies of ``stems`` in the feature cache (computing what is missing),
        read when used: a :class:`~replication.features.cache.CachedEnergies` of
        (N, S, R, C, B_union)."""
        from replication.features.cache import open_energies

        return open_energies(
            dataset,
            list(stems),
            self.settings,
            self.cache_dir / "features",
            self.cfg.get("workers"),
            self.progress,
        )


@dataclass
class Data:
    """The run's data set and split."""

    dataset: Any  # Make3DDataset
    split: Any  # Split


def start(cfg: Mapping | Any, out_dir: Path) -> Run:
    """Check the configuration and resolve what the run is: variant, features, layout."""
    from replication.config import validate_config
    from replication.features.cues import FeatureSettings, get_cue
    from replication.features.layout import Layout

    cfg = plain(cfg)
    validate_config(cfg)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cue = get_cue(cfg["cue"]["name"])
    settings = FeatureSettings.from_mapping(cfg.get("features") or {})
    return Run(
        cfg,
        out,
        cue,
        settings,
        Layout.of(cue.banks, settings),
        Layout.union(settings),
        provenance.StageTimer(),
    )


def open_data(run: Run) -> Data:
    """Open (or generate) the data set and draw the split; write ``split.json`` and
    ``skipped.json`` (every file left out or noted, and why)."""
    from replication.data.splits import protocol_split

    with run.timer("data"):
        dataset = prepare_dataset(run.cfg["dataset"], run.progress, run.cache_dir)
        split = protocol_split(dataset, run.cfg["split"])
    split.to_json(run.out / "split.json")
    if dataset.skipped:
        write_json(run.out / "skipped.json", [_bad_record(b) for b in dataset.skipped])
    log.info(
        "%s: %d pairs (%s), split %s %d/%d, cue %s, features %s",
        dataset.root,
        len(dataset),
        ", ".join(f"{k} {v}" for k, v in dataset.subsets().items()),
        split.source,
        len(split.train),
        len(split.test),
        run.cue.name,
        run.cfg["features"].get("name", "default"),
    )
    return Data(dataset, split)


def fit(run: Run, data: Data) -> RowModels:
    """Per-row least squares on the training images; writes ``model.npz``.

    With ``model.share_gram`` (the default) the normal equations are the cached union Gram of
    the training set (built by ``python -m replication prepare`` for a whole sweep, or here),
    and the variant solves its sub-block; otherwise they are built from the variant's own
    energies.
    """
    from replication.gram import build_statistics, training_statistics

    train = tuple(data.split.train)
    m_cfg = run.cfg["model"]
    index = None
    if m_cfg.get("share_gram", True):
        # the union Gram (a variant solves its sub-block), or a bias-only model's own statistics
        stats = training_statistics(
            run.cfg, data.dataset, train, run.settings, run.timer,
            bias_only=not run.layout.n_features,
        )  # fmt: skip
        index = run.layout.feature_index(run.union)
    else:  # the variant's own normal equations (not cached)
        with run.timer("gram"):
            (stats,) = build_statistics(
                data.dataset,
                [train],
                run.settings,
                run.target,
                run.cache_dir,
                run.cfg.get("workers"),
                run.progress,
                base_index=run.layout.base_index(run.union),
            )
    with run.timer("solve"):
        model = solve_rows(
            stats, index, ridge=float(m_cfg.get("ridge", 1e-6)), meta=_model_meta(run, data, stats)
        )
    model.save(run.out / "model.npz")
    return model


def _model_meta(run: Run, data: Data, stats) -> dict:
    """What the model file records: layout, settings, target, and what it was trained on."""
    ds, split = data.dataset, data.split
    return {
        "cue": run.cue.name,
        "banks": list(run.cue.banks),
        "layout": run.layout.to_dict(),
        "feature_names": list(run.layout.feature_names),
        "features": dict(run.cfg["features"]),
        "target": run.target,
        "grid_shape": list(ds.grid_shape),
        "image_shape": list(ds.image_shape),
        "fingerprint": ds.fingerprint,
        "depth_range": _depth_range(run, stats)
        if run.cfg["model"].get("clip", True)
        else [None, None],
        "ridge": float(run.cfg["model"].get("ridge", 1e-6)),
        "trained_on": {
            "dataset": ds.kind,
            "root": str(ds.root),
            "fingerprint": ds.fingerprint,
            "protocol": run.cfg["split"].get("protocol", "random"),
            "split_seed": split.seed,
            "split_source": split.source,
            "n_train": len(split.train),
            "train": list(split.train),
        },
    }


def _depth_range(run: Run, stats) -> list[float]:
    """Smallest and largest valid training depth (m): predictions are clipped to it."""
    from replication.normal_equations import inverse_target

    lo, hi = np.nanmin(stats.ymin), np.nanmax(stats.ymax)
    return [float(inverse_target(lo, run.target)), float(inverse_target(hi, run.target))]


def predict_test(run: Run, data: Data, model: RowModels) -> dict[str, np.ndarray]:
    """Depth grids of the test images; writes ``predictions.npz``.

    Returns
    -------
    dict
        ``pred``, ``depth`` (N, R, C) float32 metres and ``valid`` (N, R, C) bool.
    """
    from replication.model import PREDICT_CHUNK

    test = list(data.split.test)
    if not run.layout.n_features:
        with run.timer("predict"):
            pred = model.predict_bias(len(test), data.dataset.grid_shape[1])
    else:
        with run.timer("features_test"):
            energies = run.energies(data.dataset, test)
        # a chunk of images at a time through one reused buffer: never every test image's
        # union energies in memory (0.7 GB for 100 images), nor their pages faulted in anew
        pred = np.empty((len(test), *data.dataset.grid_shape), np.float32)
        buf = np.empty((min(PREDICT_CHUNK, len(test)), *energies.grid), np.float32)
        base_index = run.layout.base_index(run.union)
        for i0 in range(0, len(test), PREDICT_CHUNK):
            i1 = min(i0 + PREDICT_CHUNK, len(test))
            with run.timer("features_test"):
                chunk = energies.images(i0, i1, buf)
            with run.timer("predict"):
                pred[i0:i1] = model.predict_energies(chunk, run.settings.scales, base_index)
    with run.timer("predict"):
        pairs = [data.dataset.load_depth(s) for s in test]
        depth = np.stack([p[0] for p in pairs])
        valid = np.stack([p[1] for p in pairs])
    save_npz(run.out / "predictions.npz", stems=np.array(test), pred=pred, depth=depth, valid=valid)
    return {"pred": pred, "depth": depth, "valid": valid}


def score(run: Run, data: Data, model: RowModels, pred: dict[str, np.ndarray]) -> dict:
    """Metrics per environment, per image and per row; writes ``metrics.json`` and
    ``provenance.json``. Returns the content of ``metrics.json``."""
    ds, split = data.dataset, data.split
    test = list(split.test)
    with run.timer("metrics"):
        cats = [ds.categories.get(s, "all") for s in test]
        ev = evaluate(pred["pred"], pred["depth"], pred["valid"], cats, stems=test)
    for rec in ev["per_image"]:
        p = ds.pair(rec["stem"])
        rec["image"], rec["set"] = str(p.image), p.subset
    protocol = run.cfg["split"].get("protocol", "random")
    published = None
    if protocol == "train400_test134":
        # the published Test134 scripts' own rules (replication/evaluation/protocols.yaml)
        with run.timer("metrics_protocols"):
            published = score_protocols(pred["pred"], pred["depth"])
    result = {
        "cue": run.cue.name,
        "features": run.cfg["features"].get("name", "default"),
        "protocol": protocol,
        "n_features": run.layout.n_features,
        "n_train": len(split.train),
        "n_test": len(split.test),
        "split_seed": split.seed,
        "split": {
            "protocol": protocol,
            "source": split.source,
            "n_train": len(split.train),
            "n_test": len(split.test),
            "test_expected": len(split.test) + len(split.left_out)
            if protocol == "train400_test134"
            else None,
            "left_out": [{"stem": s, "reason": r} for s, r in split.left_out],
        },
        "dataset": ds.kind,
        "dataset_root": str(ds.root),
        "fingerprint": ds.fingerprint,
        "target": run.target,
        "labels": {
            "labelled": ds.labelled,
            "environments": ds.environments(),
            "unlabelled": [s for s, c in ds.categories.items() if c == "unlabelled"],
            "sha256": ds.labels_sha256,
        },
        "metrics": ev["metrics"],
        "per_image": ev["per_image"],
        "per_row": ev["per_row"],
        "protocols": published,
        "model": {
            "rank": model.rank.tolist(),
            "cond": [float(c) for c in model.cond],
            "n_train_patches": model.n_train.tolist(),
        },
        "skipped": [str(b.path) for b in ds.skipped if b.level == "error"],
        "warnings": [_bad_record(b) for b in ds.warnings],
        "timing": run.timer.stages,
    }
    result = _finite(result)
    write_json(run.out / "metrics.json", result)
    write_json(
        run.out / "provenance.json",
        _finite(
            {
                "git": provenance.git_commit(),
                "versions": provenance.versions(),
                "machine": provenance.machine(),
                # the run's threads: the BLAS count can move a number by rounding
                "threads": provenance.threads(),
                "fingerprint": ds.fingerprint,
                "dataset_root": str(ds.root),
                "config": run.cfg,
                "timing": run.timer.stages,
            }
        ),
    )
    log.info(
        "%s %s %s: rms_ln %.4f over %d test patches -> %s",
        run.cue.name,
        result["features"],
        split.source if split.seed is None else f"seed {split.seed}",
        ev["metrics"]["all"]["rms_ln"],
        ev["metrics"]["all"]["n_patches"],
        run.out,
    )
    return result


def run_experiment(cfg: Mapping | Any, out_dir: Path) -> dict:
    """Run one configuration end to end and write its outputs.

    Parameters
    ----------
    cfg : mapping or DictConfig
        The composed configuration (see ``replication/conf/config.yaml``).
    out_dir : Path
        Where ``metrics.json``, ``model.npz``, ``split.json``, ``predictions.npz``,
        ``provenance.json`` (and ``skipped.json`` when files were skipped or noted) go.

    Returns
    -------
    dict
        The content of ``metrics.json``.
    """
    run = start(cfg, out_dir)
    data = open_data(run)
    model = fit(run, data)
    pred = predict_test(run, data, model)
    return score(run, data, model, pred)


def _bad_record(b) -> dict:
    return {
        "path": str(b.path),
        "reason": b.reason,
        "level": b.level,
        "stem": b.stem,
        "set": b.subset,
    }


def _finite(obj):
    """NaN/inf -> None so the JSON files are strict JSON."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj
