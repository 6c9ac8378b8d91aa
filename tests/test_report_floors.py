"""The report's whole-study floors: each stage timed on its own beside its measured floor."""

from __future__ import annotations

import json
from pathlib import Path

from replication.report.build import _floors_table
from replication.report.runs import load_benchmarks


def _bench(name: str, extra: dict, seconds: float) -> dict:
    return {"name": name, "group": None, "extra_info": extra,
            "stats": {"median": seconds, "mean": seconds, "rounds": 1}}  # fmt: skip


def _write(path: Path, *benches: dict, commit: str = "abcdef0123456789") -> Path:
    doc = {"machine_info": {"cpu": {"count": 2}}, "commit_info": {"id": commit, "dirty": False},
           "benchmarks": list(benches), "datetime": "2026-12-17T10:00:00+00:00"}  # fmt: skip
    path.write_text(json.dumps(doc))
    return path


PREPARE = {"measure": "prepare", "prepare_s": 189.0, "gemm_floor_s": 72.0, "ratio": 2.625,
           "target_ratio": 1.3, "peak_rss_gb": 2.5, "target_peak_rss_gb": 3.0,
           "gemm_image_s": 0.18, "passes": [400, 400], "cores": 2, "experiments": "a,b",
           "width": 686, "dataset_root": "data/x"}  # fmt: skip
STUDY = {"measure": "study", "single_run_s": 65.0, "prepare_s": 97.0, "jobs_s": 59.0,
         "sweep_s": 156.0, "ratio": 2.4, "target_ratio": 2.0, "n_runs": 30}  # fmt: skip
JOBS = {"measure": "hydra_job", "launcher": "local_parallel", "parallel": 2, "n_jobs": 30, "sweep_s": 12.6,
        "one_job_s": 3.0, "per_job_s": 0.331, "target_per_job_s": 0.3}  # fmt: skip


def test_each_stage_beside_its_floor_and_target(tmp_path: Path) -> None:
    _write(tmp_path / "prepare.json", _bench("test_prepare", PREPARE, 189.0))
    _write(tmp_path / "study.json", _bench("test_sweep", STUDY, 156.0), commit="1234567890ab")
    _write(tmp_path / "jobs.json", _bench("test_hydra[local_parallel]", JOBS, 15.6))
    table = _floors_table(load_benchmarks(tmp_path))
    lines = [ln for ln in table.splitlines() if ln.startswith("| ") and "---" not in ln][1:]
    assert len(lines) == 3
    prep = next(ln for ln in lines if "prepare of `a,b`" in ln)
    # 0.18 s x 800 passes / 2 cores = 72 s; 189 / 72 = 2.62
    assert "72.0: the GEMM of one image's per-row products (686 columns" in prep
    assert "0.180 s x 800 image passes / 2 cores" in prep and "on `data/x`" in prep
    assert "| 2.62 " in prep and "<= 1.3 x" in prep and "peak RSS 2.50 GB" in prep
    assert "`make bench-prepare`" in prep and "abcdef012345" in prep
    sweep = next(ln for ln in lines if "the papers' sweep" in ln)
    assert "65.0: one 646-feature run" in sweep and "| 2.40 " in sweep and "1234567890ab" in sweep
    jobs = next(ln for ln in lines if "Hydra job" in ln)
    assert (
        "| 0.331 " in jobs
        and "<= 0.3 s" in jobs
        and "(12.60 s for 30 jobs - 3.00 s for 1) / 29" in jobs
    )


def test_no_floor_benchmark_no_table(tmp_path: Path) -> None:
    _write(tmp_path / "b.json", _bench("test_jpeg_decode", {"measure": "jpeg_decode"}, 0.01))
    assert _floors_table(load_benchmarks(tmp_path)) is None


def test_the_template_shows_the_floors() -> None:
    from importlib import resources

    text = resources.files("replication.report").joinpath("templates/report.md.j2").read_text()
    assert "{{ study.floors }}" in text


def test_prepare_memory_with_its_workers_is_named_so(tmp_path: Path) -> None:
    x = {**PREPARE, "peak_rss_gb": 2.9, "main_peak_rss_gb": 1.4}
    _write(tmp_path / "prepare.json", _bench("test_prepare", x, 189.0))
    table = _floors_table(load_benchmarks(tmp_path))
    assert "peak memory with its worker processes 2.90 GB, main process RSS 1.40 GB" in table
    assert "peak RSS" not in table and "over its target" not in table
    x["peak_rss_gb"] = 3.04
    _write(tmp_path / "prepare.json", _bench("test_prepare", x, 189.0))
    assert "3.04 GB, main process RSS 1.40 GB (**over its target**)" in _floors_table(
        load_benchmarks(tmp_path)
    )
