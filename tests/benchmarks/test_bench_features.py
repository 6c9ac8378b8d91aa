"""Speed of the features on one full-size (2272 x 1704) image, one thread.

Run: ``.venv/bin/python -m pytest tests/benchmarks/test_bench_features.py --benchmark-only
--benchmark-enable``. Uses the real Make3D sample JPEG when present, else a generated
random-texture image. Targets: union of all banks at 3 scales <= 0.25 s, haze <= 0.06 s.

Each feature benchmark names its feature set in ``extra_info["features"]`` (``default`` or
``make3d_code``, the ``conf/features/`` preset it runs), besides ``cue`` and ``measure``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from replication.features.cues import CUES, UNION
from replication.features.energies import base_energies
from tests.benchmarks.presets import GRID, OneThread, preset

SAMPLE = Path(__file__).resolve().parents[3] / "shared/data/make3d-sample/img-op36-p-251t000.jpg"
ROUNDS = 5


@pytest.fixture(scope="module")
def one_thread():
    with OneThread():
        yield


@pytest.fixture(scope="module")
def jpeg_bytes() -> bytes:
    if SAMPLE.exists():
        return SAMPLE.read_bytes()
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (2272 // 8, 1704 // 8, 3), dtype=np.uint8)
    img = cv2.resize(noise, (1704, 2272), interpolation=cv2.INTER_CUBIC)
    img = cv2.addWeighted(img, 0.7, rng.integers(0, 256, img.shape, dtype=np.uint8), 0.3, 0)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


@pytest.fixture(scope="module")
def image(jpeg_bytes) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(jpeg_bytes, np.uint8), cv2.IMREAD_COLOR)
    return np.ascontiguousarray(bgr[..., ::-1])


def test_bench_jpeg_decode(benchmark, one_thread, jpeg_bytes):
    benchmark.extra_info["measure"] = "jpeg_decode"
    buf = np.frombuffer(jpeg_bytes, np.uint8)
    out = benchmark.pedantic(cv2.imdecode, args=(buf, cv2.IMREAD_COLOR), rounds=ROUNDS)
    assert out.shape == (2272, 1704, 3)


def _bench_features(benchmark, image, cue: str, banks, features: str):
    benchmark.extra_info["cue"] = cue
    benchmark.extra_info["measure"] = "features"
    benchmark.extra_info["features"] = features
    settings = preset(features)
    e = benchmark.pedantic(
        base_energies, args=(image, GRID, banks, settings), rounds=ROUNDS, warmup_rounds=1
    )
    assert e.shape[:3] == (len(settings.scales), *GRID)
    return e


VARIANTS = [c for c in CUES if c != "baseline"]


def test_bench_union(benchmark, one_thread, image):
    e = _bench_features(benchmark, image, "union", UNION, "default")
    assert e.shape == (3, *GRID, 36)


@pytest.mark.parametrize("name", VARIANTS)
def test_bench_cue(benchmark, one_thread, image, name):
    _bench_features(benchmark, image, name, CUES[name].banks, "default")


def test_bench_union_make3d_code(benchmark, one_thread, image):
    e = _bench_features(benchmark, image, "union", UNION, "make3d_code")
    assert e.shape == (3, *GRID, 36)


@pytest.mark.parametrize("name", VARIANTS)
def test_bench_cue_make3d_code(benchmark, one_thread, image, name):
    _bench_features(benchmark, image, name, CUES[name].banks, "make3d_code")
