"""The timings the papers' speed claims are decided on: every variant's depth map, interleaved.

One benchmark per feature set times, in CPU seconds of the process, a full-size depth map (features at 3 scales + 55 per-row
predictions, one thread) of every variant once per round, in a seeded random order per round
(:func:`tests.benchmarks.interleave.interleaved_rounds`), for
:data:`~replication.report.stats.TIMING_ROUNDS` rounds. The per-round seconds go to
``extra_info["interleaved_rounds"]``; the report reads each variant's median from them and
decides "a is faster than b" on the paired per-round differences
(:func:`replication.report.stats.compare_timing_rounds`). ``make bench-report`` runs it.
"""

from __future__ import annotations

import time
from functools import partial

import pytest

from replication.features.cues import CUES
from replication.predict import predict_depth
from replication.report.stats import TIMING_CLOCK, TIMING_ROUNDS
from tests.benchmarks.interleave import interleaved_rounds
from tests.benchmarks.presets import FEATURE_SETS, OneThread, preset, random_model

#: every variant with features (the bias-only baseline computes none)
TIMED = tuple(c for c in CUES if CUES[c].banks)
SEED = 0


@pytest.mark.parametrize("features", FEATURE_SETS)
def test_timing_interleaved(benchmark, full_size_image, features):
    settings = preset(features)
    calls = {
        cue: partial(predict_depth, full_size_image, random_model(CUES[cue].banks, settings))
        for cue in TIMED
    }
    started, cpu = time.time(), time.process_time()
    with OneThread():
        rounds = benchmark.pedantic(
            interleaved_rounds,
            args=(calls, TIMING_ROUNDS, SEED),
            kwargs={"clock": getattr(time, TIMING_CLOCK)},
            rounds=1,
            iterations=1,
        )
    benchmark.extra_info.update(
        {
            "measure": "depth_map",
            "features": features,
            "interleaved_rounds": rounds,
            "interleaved_clock": TIMING_CLOCK,
            "interleave_seed": SEED,
            # when it ran (Unix seconds) and its CPU seconds: the report says from these
            # whether another timing ran at the same time (`make bench-report` on two physical
            # cores or more), and whether this one had a core to itself
            "started_unix": started,
            "ended_unix": time.time(),
            "cpu_s": time.process_time() - cpu,
        }
    )
    assert set(rounds) == set(TIMED)
    assert all(len(t) == TIMING_ROUNDS and min(t) > 0 for t in rounds.values())
