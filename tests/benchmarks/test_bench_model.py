"""Benchmarks of learning and of one whole depth map (features + per-row prediction).

Run with ``make bench`` (JSON in reports/benchmarks/). Targets (issue 4): fitting every row of
the 646-feature variant on 300 full-size images <= 30 s, peak memory of that fit <= 6 GB.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from replication.features.cues import CUES, FeatureSettings
from replication.features.layout import Layout
from replication.model import solve_rows
from replication.normal_equations import energy_row_statistics
from tests.benchmarks.presets import GRID, OneThread, random_model

# the fit, as a script: run in a subprocess so its peak memory is its own
FIT_SCRIPT = textwrap.dedent(
    """
    import json, resource, sys, time
    import numpy as np
    from replication.model import solve_rows
    from replication.normal_equations import energy_row_statistics
    n_img, b = int(sys.argv[1]), int(sys.argv[2])
    rng = np.random.default_rng(0)
    energies = rng.random((n_img, 3, 55, 305, b), dtype=np.float32)
    valid = rng.random((n_img, 55, 305)) > 0.1
    y = rng.normal(2.5, 0.8, (n_img, 55, 305))
    t = time.perf_counter()
    model = solve_rows(energy_row_statistics(energies, y, valid))
    wall = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9  # KiB -> GB
    print(json.dumps({"wall_s": wall, "peak_gb": peak, "n_features": model.n_features}))
    """
)


@pytest.fixture(scope="module")
def fit_inputs():
    """Random base energies of 300 full-size-grid images for the 646-feature variant."""
    rng = np.random.default_rng(0)
    b = Layout.of(CUES["saxena_nb"].banks).n_base
    energies = rng.random((300, 3, *GRID, b), dtype=np.float32)
    valid = rng.random((300, *GRID)) > 0.1
    y = rng.normal(2.5, 0.8, (300, *GRID))
    return energies, valid, y


def test_fit_646_features_300_images(benchmark, fit_inputs):
    energies, valid, y = fit_inputs

    def fit():
        return solve_rows(energy_row_statistics(energies, y, valid))

    benchmark.extra_info.update({"measure": "fit", "cue": "saxena_nb", "n_images": 300})
    model = benchmark.pedantic(fit, rounds=2, iterations=1)
    assert model.n_features == 646


def test_fit_peak_memory(benchmark):
    """Peak resident memory of the 646-feature fit on 300 images, in its own process."""
    b = Layout.of(CUES["saxena_nb"].banks).n_base

    def run():
        out = subprocess.run(
            [sys.executable, "-c", FIT_SCRIPT, "300", str(b)],
            capture_output=True,
            text=True,
            check=True,
        )
        return json.loads(out.stdout.strip().splitlines()[-1])

    res = benchmark.pedantic(run, rounds=1, iterations=1)
    benchmark.extra_info.update(
        {"measure": "fit_process", "cue": "saxena_nb", "peak_rss_gb": res["peak_gb"]}
    )
    print(f"fit: {res['wall_s']:.1f} s, peak {res['peak_gb']:.2f} GB")
    assert res["n_features"] == 646
    assert res["peak_gb"] <= 6.0


@pytest.mark.parametrize("cue", sorted(CUES))
def test_depth_map(benchmark, cue, full_size_image):
    """One depth map: the variant's features at 3 scales + 55 per-row predictions, 1 thread."""
    from replication.predict import predict_depth

    settings = FeatureSettings()
    model = random_model(CUES[cue].banks, settings)
    benchmark.extra_info.update({"measure": "depth_map", "cue": cue})
    with OneThread():
        depth = benchmark(predict_depth, full_size_image, model)
    assert depth.shape == GRID and np.all(np.isfinite(depth))
