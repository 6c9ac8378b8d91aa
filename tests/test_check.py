"""The accuracy regression gate: it passes on an unchanged pipeline and bites on a changed one."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from replication import check

BASELINE = Path(__file__).parent / "baselines" / "check.json"
CUES = ("haze", "texture_energy")


def test_compare_reports_moved_missing_and_tolerates_nan():
    base = {"a": 1.0, "b": 2.0, "c": math.nan, "d": 4.0}
    now = {"a": 1.0 + 1e-9, "b": 2.1, "c": math.nan, "e": 5.0}
    moved = {row[0]: row[3] for row in check.compare(now, base, rtol=1e-6)}
    assert set(moved) == {"b", "d", "e"}
    assert moved["d"] == moved["e"] == "missing"
    assert float(moved["b"]) == pytest.approx(0.05)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return check.measure(tmp_path_factory.mktemp("clean"), cues=CUES)


# the gate end to end (the two-variant study it measures takes seconds): `make test-slow`, and
# CI's `make check` runs the gate itself
@pytest.mark.slow
def test_unchanged_pipeline_matches_the_committed_baseline(clean):
    baseline = json.loads(BASELINE.read_text())["values"]
    sub = {k: v for k, v in baseline.items() if k.split("/")[0] in CUES}
    assert sub, "the baseline has no values for these variants"
    assert check.compare(clean, sub) == []


@pytest.mark.slow
def test_a_perturbed_feature_fails_the_gate(clean, tmp_path, monkeypatch, capsys):
    """Drop the 4 column blocks (zero them) in the context assembly: the gate must see it."""
    import replication.features.context as context

    real = context.column_means
    monkeypatch.setattr(context, "column_means", lambda e, idx=None: np.zeros_like(real(e, idx)))
    perturbed = check.measure(tmp_path, cues=CUES)
    moved = check.compare(perturbed, clean)
    assert len(moved) > len(clean) // 2
    assert any(row[0] == "haze/all/rms_ln" for row in moved)


@pytest.mark.slow
def test_main_prints_what_moved_and_exits_1(clean, tmp_path, monkeypatch, capsys):
    doc = {"values": dict(clean)}
    doc["values"]["haze/all/rms_ln"] *= 1.01
    path = tmp_path / "baseline.json"
    path.write_text(json.dumps(doc))
    monkeypatch.setattr(check, "measure", lambda work, cues=(), threads=None: dict(clean))
    assert check.main(["--baseline", str(path), "--report", ""]) == 1
    out = capsys.readouterr().out
    assert "haze/all/rms_ln" in out and "1 of" in out
    path.write_text(json.dumps({"values": dict(clean)}))
    assert check.main(["--baseline", str(path), "--report", ""]) == 0
    assert check.main(["--baseline", str(tmp_path / "none.json")]) == 2


@pytest.mark.slow
def test_one_and_two_threads_give_the_same_numbers(clean, tmp_path):
    one = check.measure(tmp_path / "t1", cues=CUES, threads=1)
    two = check.measure(tmp_path / "t2", cues=CUES, threads=2)
    assert check.compare(one, two, rtol=0.0) == []
    assert check.compare(one, clean, rtol=0.0) == []


def test_a_report_from_other_code_fails_the_gate(tmp_path, monkeypatch):
    import subprocess

    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    head = head.strip()
    report = tmp_path / "REPORT.md"
    report.write_text(f"<!-- replication: commit={head} dirty=false -->\n")
    ok, msg = check.report_is_current(report)
    assert ok, msg
    first = subprocess.run(
        ["git", "rev-list", "--max-parents=0", "HEAD"], capture_output=True, text=True
    ).stdout.split()[0]
    report.write_text(f"<!-- replication: commit={first} dirty=false -->\n")
    ok, msg = check.report_is_current(report)
    assert not ok and "changed since" in msg
    report.write_text(f"<!-- replication: commit={head} dirty=true -->\n")
    assert not check.report_is_current(report)[0]
    assert not check.report_is_current(tmp_path / "none.md")[0]
