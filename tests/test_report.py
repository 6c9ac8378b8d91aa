"""The report, built from fake run directories with deliberate numbers (no golden files)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from replication.cli import main
from replication.errors import ConfigError, DataError
from replication.report import tables
from replication.report.build import build_report
from replication.report.published import load_published
from replication.report.runs import (
    env_mask,
    load_benchmarks,
    load_runs,
    per_image_frame,
    per_row_curve,
    timing_for,
)

PUB = load_published()
ENVS = ("forest", "campus", "forest_campus", "indoor")
CUES = ("saxena_nb", "canny", "haze", "texture_energy", "texture_gradient")  # no baseline
FEATURES = {
    "saxena_nb": 646,
    "canny": 456,
    "haze": 76,
    "texture_energy": 342,
    "texture_gradient": 228,
}
# replicated = published x factor; haze/forest 20 % off (flagged), haze/campus 5 % off (not)
FACTOR = {("haze", "forest"): 1.20, ("haze", "campus"): 1.05}
# per-image offsets: haze clearly lowest; canny clearly WORSE than Nevatia-Babu
OFFSET = {
    "haze": -0.3,
    "texture_energy": 0.0,
    "texture_gradient": 0.1,
    "saxena_nb": 0.0,
    "canny": 0.2,
}
R, C, PER_ENV = 5, 6, 2


def _published_rms(cue: str, env: str) -> float:
    for paper in ("000", "001"):
        v = PUB.value(paper, 1, "rms", cue, env)
        if v is not None:
            return v
    return 0.8  # e.g. indoor for paper 001's cues: not printed


def write_run(
    root: Path, cue: str, seed: int, envs: tuple[str, ...] = ENVS, image: Path | None = None,
    dataset: str = "synthetic", with_config: bool = True,
) -> Path:  # fmt: skip
    """Write one fake run directory (metrics.json, predictions.npz, config, provenance)."""
    d = root / f"{cue}" / f"seed{seed}"
    (d / ".hydra").mkdir(parents=True, exist_ok=True)
    jitter = 0.002 * (seed - 1)
    metrics = {}
    for env in envs:
        v = _published_rms(cue, env) * FACTOR.get((cue, env), 1.0) + jitter
        metrics[env] = {"rms_ln": v, "n_images": PER_ENV, "n_patches": PER_ENV * R * C}
    metrics["all"] = {
        "rms_ln": 0.85 + jitter, "rms_log10": 0.85 / np.log(10), "log10": 0.3, "rel": 0.6,
        "rms_m": 9.0, "c1_rms_ln": 0.8, "c1_rms_log10": 0.8 / np.log(10), "c1_log10": 0.28,
        "c1_rel": 0.55, "c1_rms_m": 8.0, "n_images": PER_ENV * len(envs), "n_patches": 1,
    }  # fmt: skip
    per_image, stems = [], []
    rng = np.random.default_rng(seed)
    cats = envs if envs else ("all",)
    for env in cats:
        for k in range(PER_ENV):
            stem = f"img-{env}-{k}-s{seed}"
            stems.append(stem)
            base = 0.8 + 0.05 * k
            row = {"stem": stem, "category": env, "n_patches": R * C,
                   "rms_ln": base + OFFSET[cue] + 0.01 * rng.standard_normal()}  # fmt: skip
            if image is not None:
                row["image"] = str(image)
            per_image.append(row)
    m = {
        "cue": cue, "n_features": FEATURES[cue], "n_train": 12, "n_test": len(stems),
        "split_seed": seed, "dataset": dataset, "dataset_root": str(root / "data"),
        "fingerprint": "fp-1234", "target": "log", "metrics": metrics, "per_image": per_image,
        "per_row": {"rms_ln": [0.5 + 0.1 * r + OFFSET[cue] for r in range(R - 1)] + [float("nan")]},
        "timing": {"features": {"wall_s": 1.5, "cpu_s": 1.4}, "fit": {"wall_s": 0.2, "cpu_s": 0.2}},
    }  # fmt: skip
    (d / "metrics.json").write_text(json.dumps(m))
    n = len(stems)
    depth = np.tile(np.linspace(2.0, 60.0, R)[:, None], (n, 1, C)).astype(np.float32)
    valid = np.ones((n, R, C), bool)
    valid[:, 0, 0] = False
    pred = (depth * (1.1 + OFFSET[cue])).astype(np.float32)
    np.savez_compressed(
        d / "predictions.npz", stems=np.array(stems), pred=pred, depth=depth, valid=valid
    )
    if with_config:
        cfg = {"features": {"colour": "bt601_studio", "padding": "replicate",
                            "canny": {"low": 50, "high": 150}},
               "model": {"solver": "lstsq", "ridge": 0.0}, "target": "log"}  # fmt: skip
        (d / ".hydra" / "config.yaml").write_text(yaml.safe_dump(cfg))
    (d / "provenance.json").write_text(json.dumps({"git_commit": "abc123", "python": "3.11"}))
    return d


def write_bench(
    path: Path, medians: dict[str, float], stamp: str = "2024-05-01T10:00:00+00:00"
) -> Path:
    """Write a pytest-benchmark JSON file (the real top-level structure)."""
    benches = []
    for cue, med in medians.items():
        benches.append({
            "group": "depth_map", "name": f"test_depth_map[{cue}]",
            "fullname": f"tests/bench.py::test_depth_map[{cue}]", "params": {"cue": cue},
            "param": cue, "extra_info": {"cue": cue, "measure": "depth_map"},
            "options": {"disable_gc": False, "timer": "perf_counter", "min_rounds": 5},
            "stats": {"min": med * 0.95, "max": med * 1.05, "mean": med, "stddev": med * 0.01,
                      "rounds": 5, "median": med, "iqr": med * 0.02, "q1": med * 0.99,
                      "q3": med * 1.01, "iqr_outliers": 0, "stddev_outliers": 1, "outliers": "1;0",
                      "ld15iqr": med * 0.95, "hd15iqr": med * 1.05, "ops": 1 / med,
                      "total": 5 * med, "iterations": 1},
        })  # fmt: skip
    benches.append({"group": "io", "name": "test_jpeg_decode", "extra_info": {"measure": "jpeg_decode"},
                    "stats": {"median": 0.01, "mean": 0.01}})  # fmt: skip
    doc = {
        "machine_info": {"node": "box", "processor": "x86_64", "machine": "x86_64",
                         "python_version": "3.11.9", "release": "6.1", "system": "Linux",
                         "cpu": {"brand_raw": "Fake CPU @ 2GHz", "count": 2}},
        "commit_info": {"id": "0123456789abcdef", "time": None, "dirty": True,
                        "project": "make3d-replication", "branch": "main"},
        "benchmarks": benches, "datetime": stamp, "version": "5.3.1",
    }  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A full fake set: 5 variants (no baseline), seeds 0-2, texture_gradient seed 2 missing."""
    import cv2

    root = tmp_path_factory.mktemp("fake")
    runs = root / "runs"
    photo = root / "photo.png"
    cv2.imwrite(str(photo), np.full((40, 30, 3), 120, np.uint8))
    for cue in CUES:
        for seed in (0, 1, 2):
            if (cue, seed) != ("texture_gradient", 2):
                write_run(runs, cue, seed, image=photo)
    reports = root / "reports"
    # haze fastest; canny SLOWER than Nevatia-Babu
    write_bench(
        reports / "benchmarks" / "0001_old.json",
        {c: 99.0 for c in CUES},
        "2024-01-01T00:00:00+00:00",
    )
    write_bench(reports / "benchmarks" / "0002_new.json",
                {"haze": 0.5, "texture_energy": 1.5, "texture_gradient": 1.0, "saxena_nb": 1.0,
                 "canny": 2.0})  # fmt: skip
    t0 = time.perf_counter()
    out = build_report(runs, reports / "REPORT.md")
    elapsed = time.perf_counter() - t0
    return {"root": root, "runs": runs, "out": out, "text": out.read_text(), "elapsed": elapsed}


def _lines(text: str, *cells: str, section: str = "") -> list[str]:
    """Table lines having every one of ``cells`` as a cell, after the heading ``section``."""
    if section:
        text = text.split(section, 1)[1].split("\n#", 1)[0]
    out = []
    for ln in text.splitlines():
        got = [c.strip() for c in ln.strip().strip("|").split("|")]
        if ln.startswith("|") and all(c in got for c in cells):
            out.append(ln)
    return out


def test_report_written_fast(built: dict) -> None:
    assert built["out"].is_file()
    assert built["elapsed"] < 10
    text = built["text"]
    assert "## Paper 000: Improved Filter Approach" in text
    assert "## Paper 001: Optimizing Monocular Cues" in text
    assert "Warning: these runs use the synthetic data set" in text
    assert "fp-1234" in text and "n_train = 12" in text and "split seeds 0, 1, 2" in text


def test_flags_20_percent_flagged_5_percent_not(built: dict) -> None:
    text = built["text"]
    t1 = "### Paper 001, Table 1"
    (forest,) = _lines(text, "Forest", "Haze", section=t1)
    (campus,) = _lines(text, "Campus", "Haze", section=t1)
    assert "OUTSIDE ±10%" in forest and "+20.0%" in forest
    assert "| ok " in campus and "+5.0%" in campus and "OUTSIDE" not in campus
    (nb,) = _lines(text, "Forest", "Nevatia-Babu (Saxena [1])", section="### Paper 000, Table 1")
    assert "| 1.1035 " in nb and "1.1035 ± 0.0020 (n=3)" in nb and "| ok " in nb


def test_table_cells_direct(built: dict) -> None:
    rs = load_runs(built["runs"])
    t1 = tables.table1(PUB, rs, "001", 0.10)
    assert list(t1.columns[:4]) == [
        "Environment",
        "Variant",
        "Published",
        "Replicated (mean ± sd over seeds)",
    ]
    assert len(t1) == 9
    row = t1[(t1["Environment"] == "Forest") & (t1["Variant"] == "Haze")].iloc[0]
    assert row["Published"] == "0.774" and row["Flag"] == "OUTSIDE ±10%"
    tg = t1[t1["Variant"] == "Texture gradient"].iloc[0]
    assert tg["Replicated (mean ± sd over seeds)"].endswith("(n=2)")  # seed 2 missing
    fc = t1[(t1["Environment"] == "Forest & Campus") & (t1["Variant"] == "Haze")].iloc[0]
    assert "001-haze-combined-above-parts" in fc["Notes"]
    benches = load_benchmarks(built["root"] / "reports" / "benchmarks")
    t2 = tables.table2(PUB, rs, benches, "001", 0.10)
    feats = t2[t2["Parameter"] == "Set of features"].set_index("Variant")
    # printed 228 for texture energy; ours is 342: shown as a mismatch, with the text's reading
    assert feats.loc["Texture energy", "Flag"] == "MISMATCH"
    assert "text: 342" in feats.loc["Texture energy", "Notes"]
    assert feats.loc["Haze", "Flag"] == "ok"
    avg = t2[t2["Parameter"] == "Average RMS error"].set_index("Variant")
    # haze average = mean of (0.774*1.2, 0.824*1.05, 0.853) = 0.88573...
    expect = np.mean([0.774 * 1.2, 0.824 * 1.05, 0.853])
    assert avg.loc["Haze", "Replicated"].startswith(f"{expect:.3f} ±")
    tm = t2[t2["Parameter"] == "Computation time (s)"].set_index("Variant")
    assert tm.loc["Haze", "Replicated"].startswith("0.500 s")  # newest file wins, not 99 s
    assert tm.loc["Haze", "Difference"] == "19.8x faster"  # 9.89 / 0.5
    assert "9.8" in tm.loc["Haze", "Notes"]


def test_claim_verdicts(built: dict) -> None:
    rs = load_runs(built["runs"])
    benches = load_benchmarks(built["root"] / "reports" / "benchmarks")
    summary, detail = tables.claims_tables(PUB, rs, per_image_frame(rs), benches)
    v = dict(zip(summary["Claim"], summary["Verdict"], strict=True))
    assert v["Haze has the lowest RMS error in every environment"] == "supported"
    assert (
        v["Canny has a lower RMS error than Nevatia-Babu in every environment"] == "not supported"
    )
    assert v["Haze is the fastest cue"] == "supported"
    assert v["Canny is faster than Nevatia-Babu"] == "not supported"
    assert v["Haze uses the fewest features"] == "supported"
    assert v["Canny uses 456 features against Nevatia-Babu's 646"] == "supported"
    haze = detail[(detail["Paper"] == "001") & (detail["Environment"] == "Forest")]
    assert len(haze) == 2 and (haze["Pairs"] != "0").all()
    assert _lines(built["text"], "Haze has the lowest RMS error in every environment", "supported")


def test_missing_variant_and_seed_shown(built: dict) -> None:
    text = built["text"]
    (base,) = _lines(text, "baseline")
    assert "ALL (variant missing)" in base
    (tg,) = _lines(text, "texture_gradient", "001")
    assert "| 0, 1 " in tg and "| 2 " in tg
    assert "- Missing runs: texture_gradient (seed 2); baseline (every seed)." in text


def test_markdown_and_figures(built: dict) -> None:
    text, out = built["text"], built["out"]
    assert "|---" in text or "| ---" in text or "|:-" in text
    links = [ln for ln in text.splitlines() if ln.startswith("![")]
    assert len(links) == len(ENVS) + 1  # one example per environment + per-row plot
    for ln in links:
        rel = ln.split("(", 1)[1].rstrip(")")
        assert rel.startswith("figures/") and not os.path.isabs(rel)
        png = out.parent / rel
        assert png.is_file() and 1000 < png.stat().st_size < 300_000
    assert "photo, ground truth" in text
    # the settings the papers leave open come from .hydra/config.yaml
    assert "features.canny.low" in text and "model.solver" in text and "bt601_studio" in text


def test_markdown_renders_github() -> None:
    md = tables.markdown(pd.DataFrame({"a": ["1", None], "b": ["x", "0.840"]}))
    lines = md.splitlines()
    assert lines[0].startswith("| a") and set(lines[1]) <= set("|-: ")
    assert "0.840" in md  # no number parsing: trailing zeros kept
    assert tables.markdown(pd.DataFrame()) == "_(no rows)_"


def test_missing_environments_stay_missing(tmp_path: Path) -> None:
    """A data set labelled only 'all' (e.g. real Make3D): paper rows missing, claims inconclusive."""
    runs = tmp_path / "runs"
    for cue in CUES:
        write_run(runs, cue, 0, envs=(), dataset="make3d", with_config=False)
    out = build_report(runs, tmp_path / "rep" / "REPORT.md", benchmarks=None)
    text = out.read_text()
    (row,) = _lines(text, "Forest", "Haze", section="### Paper 001, Table 1")
    assert row.count("missing") >= 3
    assert "Warning: these runs use the synthetic" not in text
    assert "computation times are missing" in text
    rs = load_runs(runs)
    summary, _ = tables.claims_tables(PUB, rs, per_image_frame(rs), [])
    v = dict(zip(summary["Claim"], summary["Verdict"], strict=True))
    assert v["Haze has the lowest RMS error in every environment"] == "inconclusive"
    assert v["Haze is the fastest cue"] == "inconclusive"
    assert (tmp_path / "rep" / "figures" / "example_all.png").is_file()
    assert "no .hydra/config.yaml" in text


def test_user_errors(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not found"):
        build_report(tmp_path / "nope", tmp_path / "R.md")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match=r"no metrics\.json"):
        build_report(tmp_path / "empty", tmp_path / "R.md")
    bad = tmp_path / "bad" / "r1"
    bad.mkdir(parents=True)
    (bad / "metrics.json").write_text("{not json")
    with pytest.raises(DataError, match="malformed JSON"):
        build_report(tmp_path / "bad", tmp_path / "R.md")
    (bad / "metrics.json").write_text(json.dumps({"cue": "haze"}))
    with pytest.raises(DataError, match="missing key"):
        load_runs(tmp_path / "bad")
    good = tmp_path / "good"
    write_run(good, "haze", 0)
    with pytest.raises(DataError, match="benchmarks"):
        build_report(good, tmp_path / "R.md", benchmarks=tmp_path / "no-bench")
    (tmp_path / "b.json").write_text(json.dumps({"machine_info": {}}))
    with pytest.raises(DataError, match="pytest-benchmark"):
        load_benchmarks(tmp_path / "b.json")


def test_mixed_datasets_and_duplicates(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    old = write_run(runs / "a", "haze", 0)
    new = write_run(runs / "b", "haze", 0)
    os.utime(old / "metrics.json", (1, 1))
    rs = load_runs(runs)
    assert len(rs.runs) == 1 and rs.runs[0].path == new and rs.ignored[0][0] == old
    m = json.loads((new / "metrics.json").read_text())
    m["fingerprint"] = "other"
    (new / "metrics.json").write_text(json.dumps(m))
    with pytest.raises(ConfigError, match="data sets"):
        load_runs(runs)


def test_benchmark_measure_fallback(tmp_path: Path) -> None:
    f = write_bench(tmp_path / "b.json", {"haze": 0.5})
    doc = json.loads(f.read_text())
    doc["benchmarks"][0]["extra_info"]["measure"] = "features"
    f.write_text(json.dumps(doc))
    (b,) = [x for x in load_benchmarks(f) if x.cue == "haze"]
    assert timing_for([b], "haze").measure == "features"
    assert timing_for([b], "haze", "depth_map") is None


def test_env_mask_union_fallback() -> None:
    cats = pd.Series(["forest", "campus", "indoor", "forest"])
    mask, how = env_mask(cats, "forest_campus")
    assert mask.tolist() == [True, True, False, True] and how == "union of forest, campus"
    mask, how = env_mask(pd.Series(["forest_campus", "forest"]), "forest_campus")
    assert mask.tolist() == [True, False] and how == "category"
    assert env_mask(cats, "all")[0].all()
    assert not env_mask(cats, "indoor")[0].iloc[0]


def test_per_row_curve_means_over_seeds(tmp_path: Path) -> None:
    write_run(tmp_path, "haze", 0)
    d = write_run(tmp_path, "haze", 1)
    m = json.loads((d / "metrics.json").read_text())
    m["per_row"]["rms_ln"] = [1.0, float("nan"), 1.0, 1.0, 2.0]
    (d / "metrics.json").write_text(json.dumps(m))
    curve = per_row_curve(load_runs(tmp_path).of("haze"))
    # seed 0: 0.2, 0.3, 0.4, 0.5, nan (haze offset -0.3)
    assert curve[0] == pytest.approx(0.6) and curve[1] == pytest.approx(0.3)
    assert curve[4] == pytest.approx(2.0)


def test_cli_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", "--runs", str(tmp_path / "none"), "--out", str(tmp_path / "R.md")]) == 2
    assert "runs folder not found" in capsys.readouterr().err
    write_run(tmp_path / "runs", "haze", 0)
    out = tmp_path / "rep" / "REPORT.md"
    assert (
        main(["report", "--runs", str(tmp_path / "runs"), "--out", str(out), "--tolerance", "0.5"])
        == 0
    )
    text = out.read_text()
    (row,) = _lines(text, "Forest", "Haze", section="### Paper 001, Table 1")
    assert "+19.7%" in row and "| ok " in row  # ~20 % off is inside a 50 % tolerance
