"""The papers' speed claims are decided on one interleaved timing of all their variants."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from replication.errors import DataError
from replication.report import tables
from replication.report.published import load_published
from replication.report.runs import load_benchmarks, timing_for
from replication.report.stats import (
    INCONCLUSIVE,
    NOT_SUPPORTED,
    SUPPORTED,
    TIMING_CLOCK,
    TIMING_ROUNDS,
)
from tests.test_report import write_bench

PUB = load_published()
CANNY = next(c for c in PUB.claims if c.id == "000-canny-faster")
HAZE = next(c for c in PUB.claims if c.id == "001-haze-fastest")


def _interleaved(
    path: Path,
    rounds: dict[str, list[float]],
    features: str = "default",
    clock: str | None = TIMING_CLOCK,
) -> Path:
    doc = json.loads(write_bench(path, {}, interleaved=False).read_text())
    doc["benchmarks"].append(
        {
            "name": f"test_timing_interleaved[{features}]",
            "group": None,
            "extra_info": {
                "measure": "depth_map",
                "features": features,
                "interleaved_rounds": rounds,
            }
            | ({"interleaved_clock": clock} if clock else {}),
            "stats": {"median": 1.0},
        }
    )
    path.write_text(json.dumps(doc))
    return path


def _drifting(factor: float, n: int = TIMING_ROUNDS) -> list[float]:
    """A variant ``factor`` times the reference, on a machine that slows by half in a run."""
    return list(factor * (1.0 + 0.5 * np.arange(n) / n))


def _verdict(benchmarks, claim, features: str = "default"):
    return tables._time_verdict(benchmarks, claim, PUB, features)


def test_a_two_percent_difference_under_drift_is_decided(tmp_path: Path) -> None:
    f = _interleaved(tmp_path / "b.json", {"canny": _drifting(0.98), "saxena_nb": _drifting(1.0)})
    v, evidence = _verdict(load_benchmarks(f), CANNY)
    assert v == SUPPORTED
    assert f"{TIMING_ROUNDS} interleaved rounds" in evidence and "time ratio 0.980" in evidence
    f = _interleaved(tmp_path / "c.json", {"canny": _drifting(1.05), "saxena_nb": _drifting(1.0)})
    assert _verdict(load_benchmarks(f), CANNY)[0] == NOT_SUPPORTED


def test_every_other_variant_must_be_slower(tmp_path: Path) -> None:
    rounds = {
        "haze": _drifting(0.5),
        "texture_energy": _drifting(1.5),
        "texture_gradient": _drifting(0.5),
    }
    v, evidence = _verdict(load_benchmarks(_interleaved(tmp_path / "b.json", rounds)), HAZE)
    assert v == INCONCLUSIVE and "undecided" in evidence


def test_without_an_interleaved_timing_a_speed_claim_is_inconclusive(tmp_path: Path) -> None:
    # per-variant benchmarks timed back to back, however far apart their medians
    f = write_bench(tmp_path / "b.json", {"canny": 0.1, "saxena_nb": 10.0}, interleaved=False)
    v, evidence = _verdict(load_benchmarks(f), CANNY)
    assert v == INCONCLUSIVE and "no interleaved timing" in evidence


def test_rounds_of_two_benchmark_runs_are_never_paired(tmp_path: Path) -> None:
    # the newer run timed only Canny: its rounds must not be paired with the older run's NB
    old = _interleaved(tmp_path / "old.json", {"canny": _drifting(0.5), "saxena_nb": _drifting(1)})
    doc = json.loads(old.read_text())
    doc["datetime"] = "2023-01-01T00:00:00+00:00"
    old.write_text(json.dumps(doc))
    _interleaved(tmp_path / "new.json", {"canny": _drifting(0.5)})
    benches = load_benchmarks(tmp_path)
    assert timing_for(benches, "canny").file.name == "new.json"
    assert timing_for(benches, "saxena_nb").file.name == "old.json"
    v, evidence = _verdict(benches, CANNY)
    assert v == INCONCLUSIVE and "in one benchmark run" in evidence


def test_the_feature_set_is_the_benchmarks_own(tmp_path: Path) -> None:
    f = _interleaved(tmp_path / "b.json", {"canny": _drifting(0.9), "saxena_nb": _drifting(1)})
    benches = load_benchmarks(f)
    assert _verdict(benches, CANNY, "make3d_code")[0] == INCONCLUSIVE
    assert _verdict(benches, CANNY, "default")[0] == SUPPORTED


def test_interleaved_stats_come_from_the_rounds(tmp_path: Path) -> None:
    rounds = {"haze": [1.0, 2.0, 3.0, 4.0, 5.0], "texture_energy": [5.0, 4.0, 3.0, 2.0, 1.0]}
    benches = load_benchmarks(_interleaved(tmp_path / "b.json", rounds))
    b = timing_for(benches, "haze")
    assert b.interleaved == "test_timing_interleaved[default]"
    assert b.rounds_s == (1.0, 2.0, 3.0, 4.0, 5.0)
    assert (b.stats["median"], b.stats["q1"], b.stats["q3"], b.stats["rounds"]) == (3, 2, 4, 5)


@pytest.mark.parametrize(
    ("rounds", "message"),
    [
        ([1.0, 2.0], "not a cue -> seconds mapping"),
        ({}, "not a cue -> seconds mapping"),
        ({"haze": [1.0, -1.0]}, "not a list of positive seconds"),
        ({"haze": [1.0, None]}, "not a list of positive seconds"),
        ({"haze": []}, "not a list of positive seconds"),
        ({"haze": [1.0, 2.0], "canny": [1.0]}, "different numbers of rounds"),
    ],
)
def test_malformed_rounds_name_the_file(tmp_path: Path, rounds, message: str) -> None:
    f = _interleaved(tmp_path / "bad.json", rounds)
    with pytest.raises(DataError, match=message) as e:
        load_benchmarks(f)
    assert "bad.json" in str(e.value)


@pytest.mark.parametrize(
    ("n", "clock", "why"),
    [
        (TIMING_ROUNDS // 2, TIMING_CLOCK, f"{TIMING_ROUNDS // 2} rounds of {TIMING_CLOCK}"),
        (TIMING_ROUNDS, "perf_counter", f"{TIMING_ROUNDS} rounds of perf_counter"),
        (TIMING_ROUNDS, None, "rounds of an unnamed clock"),
    ],
)
def test_rounds_the_rule_does_not_describe_decide_nothing(tmp_path: Path, n, clock, why) -> None:
    rounds = {"canny": _drifting(0.5, n), "saxena_nb": _drifting(1.0, n)}
    f = _interleaved(tmp_path / "b.json", rounds, clock=clock)
    v, evidence = _verdict(load_benchmarks(f), CANNY)
    assert v == INCONCLUSIVE and why in evidence and f"needs {TIMING_ROUNDS} rounds" in evidence


def test_table2_takes_every_time_from_one_run_or_names_each_source(tmp_path: Path) -> None:
    from replication.report.runs import RunSet

    timed = {"canny": _drifting(0.5), "saxena_nb": _drifting(1.0)}
    one = load_benchmarks(_interleaved(tmp_path / "one" / "b.json", timed))
    t2 = tables.table2(PUB, RunSet(tmp_path, []), one, "000", 0.1, features=["default"])
    cells = t2.loc[t2["Parameter"] == "Computation time (s)", "Replicated (default)"].tolist()
    assert cells and all(c.endswith("(median, depth_map)") for c in cells)
    # the newer interleaved run lacks Nevatia-Babu: its cell comes from an older benchmark
    older = write_bench(tmp_path / "two" / "a.json", {"saxena_nb": 3.0}, interleaved=False)
    doc = json.loads(older.read_text())
    doc["datetime"] = "2023-01-01T00:00:00+00:00"
    older.write_text(json.dumps(doc))
    _interleaved(tmp_path / "two" / "b.json", {"canny": _drifting(0.5)})
    mixed = load_benchmarks(tmp_path / "two")
    t2 = tables.table2(PUB, RunSet(tmp_path, []), mixed, "000", 0.1, features=["default"])
    cells = t2.loc[t2["Parameter"] == "Computation time (s)", "Replicated (default)"].tolist()
    assert all("not timed with the others" in c for c in cells), cells
    assert any("test_depth_map[saxena_nb-default]" in c for c in cells)


def _stamped(path: Path, rounds: dict[str, list[float]], stamp: str) -> Path:
    f = _interleaved(path, rounds)
    doc = json.loads(f.read_text())
    doc["datetime"] = stamp
    f.write_text(json.dumps(doc))
    return f


def test_the_newest_run_is_the_latest_instant_whatever_its_time_zone(tmp_path: Path) -> None:
    # B's stamp reads later but is 30 minutes earlier; the two runs have different names
    a = _stamped(tmp_path / "A.json", {"canny": _drifting(0.9), "saxena_nb": _drifting(1.0)},
                 "2026-12-17T16:30:00+00:00")  # fmt: skip
    doc = json.loads(a.read_text())
    doc["benchmarks"][-1]["name"] = "test_timing_interleaved_other[default]"
    a.write_text(json.dumps(doc))
    _stamped(tmp_path / "B.json", {"canny": _drifting(1.5), "saxena_nb": _drifting(1.0)},
             "2026-12-17T17:00:00+01:00")  # fmt: skip
    run = tables.one_timing_run(load_benchmarks(tmp_path), ["canny", "saxena_nb"])
    assert {b.file.name for b in run.values()} == {"A.json"}
    assert _verdict(load_benchmarks(tmp_path), CANNY)[0] == SUPPORTED


def test_the_sources_table_names_the_run_table2_and_the_claims_use(tmp_path: Path) -> None:
    older = {"canny": _drifting(0.9), "saxena_nb": _drifting(1.0)}
    a = _stamped(tmp_path / "A.json", older, "2026-12-17T16:00:00+00:00")
    doc = json.loads(a.read_text())
    doc["benchmarks"][-1]["name"] = "test_a_first_name[default]"  # sorts before the newer run
    a.write_text(json.dumps(doc))
    _stamped(tmp_path / "B.json", {"canny": _drifting(0.5), "saxena_nb": _drifting(1.0)},
             "2026-12-17T17:00:00+00:00")  # fmt: skip
    benches = load_benchmarks(tmp_path)
    src = tables.timing_sources_table(benches, ["canny", "saxena_nb"], PUB)
    assert set(src["File"]) == {"B.json"}


def test_table2_says_when_its_times_are_not_the_rules_rounds(tmp_path: Path) -> None:
    from replication.report.runs import RunSet

    n = TIMING_ROUNDS // 2
    f = _interleaved(tmp_path / "b.json", {"canny": _drifting(0.5, n), "saxena_nb": _drifting(1, n)},
                     clock="perf_counter")  # fmt: skip
    t2 = tables.table2(PUB, RunSet(tmp_path, []), load_benchmarks(f), "000", 0.1, ["default"])
    cells = t2.loc[t2["Parameter"] == "Computation time (s)", "Replicated (default)"].tolist()
    assert cells and all(f"{n} rounds of perf_counter" in c for c in cells), cells
