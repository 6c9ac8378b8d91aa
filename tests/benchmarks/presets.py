"""Shared pieces of the benchmarks: a feature preset's settings, one thread, a model of any cue."""

from __future__ import annotations

from importlib import resources

import cv2
import numpy as np
import yaml
from threadpoolctl import threadpool_limits

from replication.features.cues import FeatureSettings
from replication.features.layout import Layout
from replication.model import RowModels

GRID = (55, 305)
FULL = (2272, 1704)
FEATURE_SETS = ("default", "make3d_code")


def preset(name: str) -> FeatureSettings:
    """The settings of ``conf/features/<name>.yaml``."""
    text = resources.files("replication.conf").joinpath(f"features/{name}.yaml").read_text()
    return FeatureSettings.from_mapping(yaml.safe_load(text))


class OneThread:
    """Context: OpenCV and the BLAS on one thread (restored on exit)."""

    def __enter__(self) -> OneThread:
        self._prev = cv2.getNumThreads()
        cv2.setNumThreads(1)
        self._limits = threadpool_limits(1)
        self._limits.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._limits.__exit__(*exc)
        cv2.setNumThreads(self._prev)


def random_model(banks, settings: FeatureSettings) -> RowModels:
    """A model of ``banks`` with ``settings`` on the full-size grid (its values do not change
    the cost of a prediction); ``predict_depth`` reads the settings from its ``meta``."""
    names = list(Layout.of(banks, settings).feature_names)
    f = len(names)
    rng = np.random.default_rng(1)
    return RowModels(
        mean=rng.random((GRID[0], f)),
        scale=rng.random((GRID[0], f)) + 0.5,
        theta=np.zeros((GRID[0], f)),
        bias=np.full(GRID[0], 2.5),
        rank=np.full(GRID[0], f),
        cond=np.ones(GRID[0]),
        n_train=np.full(GRID[0], 1000),
        meta={
            "cue": "x",
            "banks": list(banks),
            "feature_names": names,
            "features": settings.to_dict(),
            "target": "log",
            "grid_shape": list(GRID),
            "image_shape": list(FULL),
            "depth_range": [0.9, 81.9],
        },
    )
