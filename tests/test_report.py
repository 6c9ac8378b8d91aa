"""The report, built from runs the real pipeline wrote (``run_experiment`` on a small set).

One session fixture runs the experiment on a 40-image synthetic set laid out like Make3D (30
Train400 pairs at the top level, 10 in ``Test134/`` + ``Gridlaserdata/``) with a categories file
that has an extra label, a stem without a label and a label for no stem: five variants x two
seeds for every feature set that composes, plus ``split=train400_test134`` runs. The tests read
those outputs back (raw JSON, not through the report's reader) and check the report against them.
Only the pytest-benchmark JSON is written by hand (the report reads timings, it does not make
them). Tests that copy real runs and edit one field say so.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import os
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_limits

from replication.cli import main
from replication.config import compose_plain, group_options
from replication.data.make3d import SYNTHETIC_MARKER
from replication.errors import ConfigError, DataError
from replication.report import tables
from replication.report.build import (
    build_report,
    gather_provenance,
    report_commit,
    settings_table,
)
from replication.report.published import load_published
from replication.report.runs import (
    env_mask,
    load_benchmarks,
    load_runs,
    per_image_frame,
    per_row_curve,
    timing_for,
)
from replication.report.stats import MIN_IMAGES, TIMING_CLOCK, TIMING_ROUNDS

PUB = load_published()
CUES = ("saxena_nb", "canny", "haze", "texture_energy", "texture_gradient")
T134_CUES = ("haze", "texture_gradient")
SEEDS = (0, 1)
N_TRAIN, N_TEST, N_T134 = 22, 8, 10
EXTRA_LABEL = "roadside"  # a label no paper table uses
RELABELLED = ("syn-train-0004-forest", "syn-train-0005-campus")  # get EXTRA_LABEL
UNLABELLED = "syn-train-0008-forest"  # no row in categories.csv
GHOST = "ghost-p-000t000"  # a categories.csv row for a stem not in the data
MAKE3D_CODE = "make3d_code"
#: Keys of the run-output contract the report needs (written by replication/experiment.py).
CONTRACT = ("features", "protocol", "split", "labels", "warnings")
NEW_METRICS = ("delta1", "delta2", "delta3", "c1_delta1", "grid_imgmean_c1_rel",
               "grid_imgmean_rel")  # fmt: skip


def feature_sets() -> list[str]:
    """``default``, plus ``make3d_code`` once its config group exists."""
    return ["default"] + ([MAKE3D_CODE] if MAKE3D_CODE in group_options("features") else [])


def require_contract(runs_dir: Path) -> None:
    """Fail (not skip) when the runs lack keys of the run-output contract the report reads."""
    lacking: dict[str, int] = {}
    for f in runs_dir.glob("**/metrics.json"):
        m = json.loads(f.read_text())
        keys = [k for k in CONTRACT if k not in m]
        keys += [k for k in NEW_METRICS if k not in m["metrics"]["all"]]
        keys += [f"per_image.{k}" for k in ("set", "delta1") if k not in m["per_image"][0]]
        for k in keys:
            lacking[k] = lacking.get(k, 0) + 1
    if lacking:
        pytest.fail(
            "metrics.json written by run_experiment lacks keys of the run-output contract "
            f"(key: runs) {lacking}; the producer side (replication/experiment.py, metrics.py) "
            "must write them before this check can pass",
            pytrace=False,
        )


def make3d_layout(src: Path, root: Path) -> Path:
    """The small set's train part as Train400 (flat) + Test134 folders, with awkward labels."""
    imgs = sorted(src.glob("Train400Img/img-*"))
    deps = sorted(src.glob("Train400Depth/depth_sph_corr-*"))
    assert len(imgs) == len(deps) == 40
    for d in ("Test134", "Gridlaserdata"):
        (root / d).mkdir(parents=True)
    for i, (img, dep) in enumerate(zip(imgs, deps, strict=True)):
        test = i >= 40 - N_T134
        for f, sub in ((img, "Test134"), (dep, "Gridlaserdata")):
            dst = (root / sub if test else root) / f.name
            try:
                os.link(f, dst)
            except OSError:
                shutil.copy2(f, dst)
    rows = ["stem,category"]
    for line in (src / "categories.csv").read_text().splitlines()[1:]:
        stem, cat = line.split(",")
        if stem == UNLABELLED:
            continue
        rows.append(f"{stem},{EXTRA_LABEL if stem in RELABELLED else cat}")
    rows.append(f"{GHOST},forest")
    (root / "categories.csv").write_text("\n".join(rows) + "\n")
    shutil.copy2(src / SYNTHETIC_MARKER, root / SYNTHETIC_MARKER)  # generated scenes, not Make3D
    return root


@functools.cache
def _composed(group: str, option: str) -> dict:
    """One config group's section, composed once (Hydra's compose costs ~0.5 s a call)."""
    return compose_plain([f"{group}={option}", "dataset=synthetic"])


def make_cfg(root: Path, cache: Path, cue: str, features: str, seed: int | None) -> dict:
    """``compose_plain(["cue=..", "dataset=synthetic", "features=..", "split=.."])``, built
    from each group's composed section (the groups do not interpolate one another)."""
    cfg = copy.deepcopy(_composed("cue", cue))
    cfg["features"] = copy.deepcopy(_composed("features", features)["features"])
    protocol = "random" if seed is not None else "train400_test134"
    cfg["split"] = copy.deepcopy(_composed("split", protocol)["split"])
    cfg["dataset"].update(root=str(root), generate_if_missing=False)
    if seed is not None:
        cfg["split"].update(n_train=N_TRAIN, n_test=N_TEST, seed=seed)
    cfg.update(cache_dir=str(cache), progress=False, workers=2)
    return cfg


def write_bench(
    path: Path,
    medians: dict[str, float],
    stamp: str = "2024-05-01T10:00:00+00:00",
    features: str | None = None,
    interleaved: bool = True,
) -> Path:
    """Write a pytest-benchmark JSON file (the real top-level structure): one depth-map
    benchmark per cue and, with ``interleaved``, the interleaved timing of them all."""
    benches = []
    for cue, med in medians.items():
        extra = {"cue": cue, "measure": "depth_map"} | ({"features": features} if features else {})
        benches.append({
            "group": "depth_map", "name": f"test_depth_map[{cue}-{features or 'default'}]",
            "fullname": f"tests/bench.py::test_depth_map[{cue}]", "params": {"cue": cue},
            "param": cue, "extra_info": extra,
            "options": {"disable_gc": False, "timer": "perf_counter", "min_rounds": 5},
            "stats": {"min": med * 0.95, "max": med * 1.05, "mean": med, "stddev": med * 0.01,
                      "rounds": 5, "median": med, "iqr": med * 0.02, "q1": med * 0.99,
                      "q3": med * 1.01, "iqr_outliers": 0, "stddev_outliers": 1, "outliers": "1;0",
                      "ld15iqr": med * 0.95, "hd15iqr": med * 1.05, "ops": 1 / med,
                      "total": 5 * med, "iterations": 1},
        })  # fmt: skip
    if interleaved:
        # the same medians, timed together: each round slows every variant alike
        slow = [1.0 + 0.3 * ((7 * r) % 5) / 4 for r in range(TIMING_ROUNDS)]
        rounds = {cue: [med * f for f in slow] for cue, med in medians.items()}
        fs = features or "default"
        benches.append({"group": None, "name": f"test_timing_interleaved[{fs}]",
                        "extra_info": {"measure": "depth_map", "features": fs,
                                       "interleaved_rounds": rounds,
                                       "interleaved_clock": TIMING_CLOCK},
                        "stats": {"median": 1.0, "mean": 1.0, "rounds": 1}})  # fmt: skip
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


# haze fastest; canny SLOWER than Nevatia-Babu
MEDIANS = {"haze": 0.5, "texture_energy": 1.5, "texture_gradient": 1.0, "saxena_nb": 1.0,
           "canny": 2.0}  # fmt: skip


@pytest.fixture(scope="session")
def real(small_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Real runs (run_experiment) of every feature set, the benchmark JSON, and the report."""
    from replication.experiment import run_experiment

    base = tmp_path_factory.mktemp("report")
    data = make3d_layout(small_synthetic, base / "data")
    cache, runs = base / "cache", base / "runs"
    fsets = feature_sets()
    t0 = time.perf_counter()
    # one BLAS thread, as a sweep job gets: these small solves only spin more threads
    with threadpool_limits(limits=1):
        for fs in fsets:
            for seed in SEEDS:
                for cue in CUES:
                    cfg = make_cfg(data, cache, cue, fs, seed)
                    run_experiment(cfg, runs / fs / f"{cue}_seed{seed}")
            for cue in T134_CUES:
                run_experiment(make_cfg(data, cache, cue, fs, None), runs / fs / f"{cue}_t134")
    run_s = time.perf_counter() - t0
    reports = base / "reports"
    write_bench(reports / "benchmarks" / "0001_old.json", dict.fromkeys(CUES, 99.0),
                "2024-01-01T00:00:00+00:00")  # fmt: skip
    write_bench(reports / "benchmarks" / "0002_new.json", MEDIANS)
    t0 = time.perf_counter()
    out = build_report(runs, reports / "REPORT.md")
    elapsed = time.perf_counter() - t0
    return {"root": base, "data": data, "runs": runs, "out": out, "text": out.read_text(),
            "elapsed": elapsed, "run_s": run_s, "fsets": fsets}  # fmt: skip


def raw_runs(runs_dir: Path) -> list[dict]:
    """Every metrics.json under ``runs_dir`` as written (plus its folder)."""
    out = []
    for f in sorted(runs_dir.glob("**/metrics.json")):
        m = json.loads(f.read_text())
        m["_dir"] = f.parent
        out.append(m)
    return out


def random_runs(real: dict, features: str = "default") -> list[dict]:
    return [m for m in raw_runs(real["runs"] / features) if m["split_seed"] is not None]


def section(text: str, heading: str) -> str:
    """The text after ``heading`` up to the next heading of the same or a higher level."""
    level = heading.split(" ", 1)[0]
    body = text.split(heading, 1)[1]
    stop = re.search(rf"\n#{{1,{len(level)}}} ", body)
    return body[: stop.start()] if stop else body


def _lines(text: str, *cells: str, within: str = "") -> list[str]:
    """Table lines having every one of ``cells`` as a cell, after the heading ``within``."""
    if within:
        text = section(text, within)
    out = []
    for ln in text.splitlines():
        got = [c.strip() for c in ln.strip().strip("|").split("|")]
        if ln.startswith("|") and all(c in got for c in cells):
            out.append(ln)
    return out


def copy_runs(
    real: dict, dest: Path, features: str = "default", cues: tuple[str, ...] | None = None
) -> Path:
    """A copy of one feature set's real run folders (all, or those of ``cues``), to edit."""
    for d in sorted((real["runs"] / features).iterdir()):
        if cues is None or d.name.rsplit("_", 1)[0] in cues:
            shutil.copytree(d, dest / d.name)
    return dest


def edit_json(path: Path, **changes) -> None:
    d = json.loads(path.read_text())
    d.update(changes)
    path.write_text(json.dumps(d))


def _mean_sd(text: str) -> float:
    return float(text.split(" ", 1)[0])


# ---------------------------------------------------------------------------- the real runs


def test_report_written_fast(real: dict) -> None:
    assert real["out"].is_file()
    assert real["elapsed"] < 10, real["elapsed"]
    text = real["text"]
    # the answer first, where the numbers come from last
    order = ("## Summary", "## Paper 000: Improved Filter Approach",
             "## Paper 001: Optimizing Monocular", "## The papers' claims, checked",
             "## What each verdict depends on", "## Make3D Test134", "## Which error reading?",
             "## Labels and environments", "## Data and settings", "## Provenance")  # fmt: skip
    at = [text.find(f"\n{heading}") for heading in order]
    assert -1 not in at and at == sorted(at), dict(zip(order, at, strict=True))
    assert "Warning: these runs use the synthetic data set" in section(text, "## Summary")
    fp = raw_runs(real["runs"])[0]["fingerprint"]
    assert fp in text and f"n_train = {N_TRAIN}" in text and "split seeds 0, 1" in text


def test_runs_are_identified_by_cue_features_protocol_seed(real: dict) -> None:
    rs = load_runs(real["runs"])
    n_fs = len(real["fsets"])
    assert len(rs.runs) == n_fs * (len(CUES) * len(SEEDS) + len(T134_CUES)) and not rs.ignored
    assert len({r.key for r in rs.runs}) == len(rs.runs)
    assert rs.feature_sets == real["fsets"] and rs.seeds == list(SEEDS)
    t134 = rs.select(protocol="train400_test134")
    assert sorted(r.cue for r in t134.runs) == sorted(T134_CUES * n_fs)
    assert all(r.seed is None for r in t134.runs)
    rnd = rs.select(features="default", protocol="random")
    assert len(rnd.runs) == len(CUES) * len(SEEDS)
    assert rnd.get("haze", 1).path == real["runs"] / "default" / "haze_seed1"
    with pytest.raises(ValueError, match="mix"):
        rs.metric_by_seed("haze", "all")  # random and Test134 runs of haze together


def test_producer_writes_the_contract(real: dict) -> None:
    require_contract(real["runs"])
    for m in raw_runs(real["runs"]):
        t134 = m["split_seed"] is None
        assert m["protocol"] == ("train400_test134" if t134 else "random")
        assert m["split"]["n_test"] == (N_T134 if t134 else N_TEST)
        assert isinstance(m["split"]["left_out"], list)
        assert {r["set"] for r in m["per_image"]} == {"test134" if t134 else "train400"}
        assert m["labels"]["unlabelled"] == [UNLABELLED]
        assert m["labels"]["environments"][EXTRA_LABEL] == len(RELABELLED)
        assert any(GHOST in w["reason"] for w in m["warnings"])


def test_table1_reads_pooled_metrics(real: dict) -> None:
    """Replicated = mean over seeds of metrics[env]["rms_ln"], per feature set, from the files."""
    rs = load_runs(real["runs"])
    for fs in real["fsets"]:
        raw = random_runs(real, fs)
        for paper, info in PUB.papers.items():
            t1 = tables.table1(PUB, rs, paper, 0.10).set_index(["Environment", "Variant"])
            for env in info["environments"]:
                for cue in info["cues"]:
                    vals = [m["metrics"][env]["rms_ln"] for m in raw if m["cue"] == cue]
                    cell = t1.loc[(PUB.env_label(env), PUB.label(cue)), f"Replicated ({fs})"]
                    assert len(vals) == len(SEEDS) and cell.endswith(f"(n={len(SEEDS)})")
                    assert _mean_sd(cell) == pytest.approx(np.mean(vals), abs=6e-4)


def test_one_environment_definition(real: dict) -> None:
    """metrics[env] pools exactly the images labelled env, the images the claims pair."""
    for m in raw_runs(real["runs"]):
        cats = pd.Series([r["category"] for r in m["per_image"]])
        for env, vals in m["metrics"].items():
            mask, how = env_mask(cats, env)
            assert vals["n_images"] == int(mask.sum()), (m["_dir"], env)
            assert how == ("all" if env == "all" else "label")
    assert "never the union of `forest` and `campus`" in real["text"]
    assert env_mask(pd.Series(["forest", "campus"]), "forest_campus")[0].sum() == 0


def test_flags_follow_the_tolerance(real: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    rs = load_runs(real["runs"])
    raw = random_runs(real)
    envs = {v: k for k, v in PUB.environments.items()}
    cues = {PUB.label(c): c for c in PUB.variants}
    # the fixture's environments have a few test images each: no cell bears a flag
    for _, row in tables.table1(PUB, rs, "001", 0.10).iterrows():
        env, cue = envs[row["Environment"]], cues[row["Variant"]]
        n = min(m["metrics"][env]["n_images"] for m in raw if m["cue"] == cue)
        assert n < MIN_IMAGES and row["Flag (default)"] == f"too few images (n={n} < {MIN_IMAGES})"
    assert tables.largest_divergences(PUB, rs, "default").empty
    monkeypatch.setattr(tables, "MIN_IMAGES", 1)  # the tolerance rule itself, on these runs
    for tol in (0.10, 0.30):
        t1 = tables.table1(PUB, rs, "001", tol)
        for _, row in t1.iterrows():
            env, cue = envs[row["Environment"]], cues[row["Variant"]]
            rep = np.mean([m["metrics"][env]["rms_ln"] for m in raw if m["cue"] == cue])
            pub = float(row["Published"])
            outside = abs(rep - pub) / pub > tol + 1e-12
            assert row["Flag (default)"] == (f"OUTSIDE ±{100 * tol:g}%" if outside else "ok")
            assert (
                row["Difference (default)"] == f"{rep - pub:+.3f} ({100 * (rep - pub) / pub:+.1f}%)"
            )
    t1 = tables.table1(PUB, rs, "001", 100.0)
    assert (t1["Flag (default)"] == "ok").all()


def test_claims_resample_images_not_seed_image_pairs(real: dict) -> None:
    """Detail rows recomputed by hand from the runs' per-image records."""
    rs = load_runs(real["runs"])
    benches = load_benchmarks(real["root"] / "reports" / "benchmarks")
    _, _, detail = tables.claims_tables(PUB, rs, per_image_frame(rs), benches)
    for env in ("forest", "all"):
        raw = random_runs(real)
        err = {}
        for m in raw:
            for r in m["per_image"]:
                if env == "all" or r["category"] == env:
                    err[(m["cue"], m["split_seed"], r["stem"])] = r["rms_ln"]
                    err[(m["cue"], m["split_seed"], r["stem"])] = (r["rms_ln"], r["n_patches"])
        # per image, over its seeds: mean squared-error sums of a and b, and mean patches
        per_stem: dict[str, list[tuple[float, float, float]]] = {}
        for (cue, seed, stem), (v, n) in err.items():
            if cue == "haze" and ("texture_energy", seed, stem) in err:
                w, nb = err[("texture_energy", seed, stem)]
                assert nb == n
                per_stem.setdefault(stem, []).append((n * v * v, n * w * w, n))
        e = np.array([np.mean(d, axis=0) for d in per_stem.values()])  # (images, 3)
        pooled_diff = np.sqrt(e[:, 0].sum() / e[:, 2].sum()) - np.sqrt(
            e[:, 1].sum() / e[:, 2].sum()
        )
        label = PUB.env_label(env) + (" (evidence only)" if env == "all" else "")
        (row,) = detail[(detail["Environment"] == label) & (detail["Features"] == "default")
                        & (detail["Comparison"] == "Haze − Texture energy")].to_dict("records")  # fmt: skip
        assert int(row["Images"]) == len(per_stem)
        assert int(row["(seed, image) pairs"]) == sum(len(d) for d in per_stem.values())
        assert float(row["Pooled RMS diff"]) == pytest.approx(pooled_diff, abs=6e-5)
        contrib = e[:, 0] - e[:, 1]  # the sign test's unit: an image's contribution
        assert row["Lower: a / b (images)"] == f"{(contrib < 0).sum()} / {(contrib > 0).sum()}"
        lo, hi = (float(x) for x in row["95% CI"].strip("[]").split(","))
        assert lo - 1e-4 <= pooled_diff <= hi + 1e-4 or len(per_stem) < MIN_IMAGES
    # two seeds of 8 from 30 Train400 images: some image is tested twice, so pairs > images
    pooled = detail[detail["Environment"] == "All test images (evidence only)"]
    assert (pooled["(seed, image) pairs"].astype(int) >= pooled["Images"].astype(int)).all()
    assert (pooled["Images"].astype(int) <= N_TRAIN + N_TEST).all()
    assert "**The unit of resampling is the image**" in real["text"]


def test_claims_come_from_published_yaml(real: dict) -> None:
    rs = load_runs(real["runs"])
    benches = load_benchmarks(real["root"] / "reports" / "benchmarks")
    summary, evidence, _ = tables.claims_tables(PUB, rs, per_image_frame(rs), benches)
    assert summary["Claim"].tolist() == [c.text for c in PUB.claims]
    assert summary["Where the paper claims it"].tolist() == [c.where for c in PUB.claims]
    assert len(evidence) == len(PUB.claims) * len(real["fsets"])
    v = dict(zip(summary["Claim"], summary["Verdict (default)"], strict=True))
    assert v["Haze is the fastest cue"] == "supported"  # deliberate benchmark medians
    assert v["Canny is faster than Nevatia-Babu"] == "not supported"
    assert v["Haze uses the fewest features"] == "supported"
    assert v["Canny uses 456 features against Nevatia-Babu's 646"] == "supported"
    fewer = dataclasses.replace(PUB, claims=PUB.claims[:2])
    s2, _, _ = tables.claims_tables(fewer, rs, per_image_frame(rs), benches)
    assert len(s2) == 2


def test_feature_sets_side_by_side(real: dict, tmp_path: Path) -> None:
    """Columns per feature set. Uses the real make3d_code runs once that config group exists;
    until then a copy of the default runs relabelled as a second feature set."""
    if MAKE3D_CODE in real["fsets"]:
        rs, other = load_runs(real["runs"]), MAKE3D_CODE
    else:
        runs = copy_runs(real, tmp_path / "runs" / "default")
        shutil.copytree(real["runs"] / "default", tmp_path / "runs" / "alt")
        for f in (tmp_path / "runs" / "alt").glob("*/metrics.json"):
            m = json.loads(f.read_text())
            m["features"] = "alt"
            m["metrics"]["forest"]["rms_ln"] *= 2  # a visibly different result
            f.write_text(json.dumps(m))
        rs, other = load_runs(runs.parent), "alt"
    assert rs.feature_sets == ["default", other]
    benches = load_benchmarks(real["root"] / "reports" / "benchmarks")
    for t in (tables.table1(PUB, rs, "000", 0.1), tables.table2(PUB, rs, benches, "000", 0.1)):
        for fs in ("default", other):
            assert {f"Replicated ({fs})", f"Difference ({fs})", f"Flag ({fs})"} <= set(t.columns)
    t1 = tables.table1(PUB, rs, "001", 0.1).set_index(["Environment", "Variant"])
    cell = t1.loc[("Forest", "Haze")]
    for fs in ("default", other):
        vals = [r.metric("forest") for r in rs.select(features=fs, protocol="random").of("haze")]
        assert _mean_sd(cell[f"Replicated ({fs})"]) == pytest.approx(np.mean(vals), abs=6e-4)
    summary, evidence, detail = tables.claims_tables(PUB, rs, per_image_frame(rs), benches)
    assert {"Verdict (default)", f"Verdict ({other})"} <= set(summary.columns)
    assert set(evidence["Features"]) == set(detail["Features"]) == {"default", other}
    st = settings_table(rs)
    assert {"Setting", "default", other} <= set(st.columns)
    if other == MAKE3D_CODE:
        assert (st["Differs"] == "yes").any() and "Replicated (make3d_code)" in real["text"]
    else:
        pytest.skip("replication/conf/features/make3d_code.yaml does not exist yet: the real "
                    "make3d_code runs are not made; side-by-side checked on relabelled copies")  # fmt: skip


def test_test134_section(real: dict) -> None:
    require_contract(real["runs"])
    text = section(real["text"], "## Make3D Test134")
    for r in PUB.test134:
        (row,) = [ln for ln in _lines(text, r.method) if r.source.path in ln]
        assert r.source.repo in row and r.printed["rel"] in row
    assert "The synthetic default is not Make3D" in text
    (m,) = [
        m
        for m in raw_runs(real["runs"] / "default")
        if m["split_seed"] is None and m["cue"] == "haze"
    ]
    exp = m["split"]["test_expected"]
    assert (
        f"{N_T134} of the expected {exp} Test134 images used" in text and "left out: none" in text
    )
    (pooled,) = _lines(text, "Haze", "default", "C1, pooled over grid patches (c1_*)")
    (imgmean,) = _lines(text, "Haze", "default",
                        "C1, per-image mean over the grid (grid_imgmean_c1_*)")  # fmt: skip
    (nocap,) = _lines(text, "Haze", "default",
                      "no cap, per-image mean over the grid (grid_imgmean_*)")  # fmt: skip
    a = m["metrics"]["all"]
    assert f"| {a['c1_rel']:.3f} " in pooled and f"| {a['c1_rms_m']:.2f} " in pooled
    assert f"| {a['grid_imgmean_c1_rel']:.3f} " in imgmean
    assert f"| {a['grid_imgmean_rms_m']:.2f} " in nocap
    (deltas,) = _lines(text, "Haze", "default", f"{a['delta1']:.3f}")
    assert f"{a['c1_delta3']:.3f}" in deltas


def test_test134_rows_read_across_by_their_protocol(real: dict) -> None:
    """Each published row of the comparison table carries, for every variant and feature set,
    that variant's run scored by the row's protocol (``metrics.json`` ``protocols``); Liu and
    Li are marked as compared by an assumed protocol."""
    require_contract(real["runs"])
    text = section(real["text"], "## Make3D Test134")
    for fs in feature_sets():
        sub = text.split(f"Feature set `{fs}`:", 1)[1].split("\n\n", 2)[1]
        for r in PUB.test134:
            (row,) = _lines(sub, r.method)
            for m in raw_runs(real["runs"] / fs):
                if m["split_seed"] is not None or m["cue"] not in T134_CUES:
                    continue
                b = m["protocols"][r.protocol]
                cell = f"{b['rel']:.3f} / {b['log10']:.3f} / {b['rms_m']:.2f}"
                assert cell in row, (fs, r.id, m["cue"])
            assert ("ASSUMED" in row) == (r.criterion == "unstated")
            assert " / ".join(r.printed[k] for k in ("rel", "log10", "rms_m")) in row
    assert "`laina_c1`" in text and "`karsch`" in text


def test_test134_names_the_images_left_out(real: dict, tmp_path: Path) -> None:
    """A copy of a real Test134 run whose split record lists two images left out."""
    require_contract(real["runs"])
    runs = tmp_path / "runs"
    shutil.copytree(real["runs"] / "default" / "haze_t134", runs / "haze_t134")
    f = runs / "haze_t134" / "metrics.json"
    m = json.loads(f.read_text())
    m["split"].update(test_expected=134, n_test=132, left_out=[
        {"stem": "op1-p-282t000", "reason": "truncated JPEG"},
        {"stem": "op9-p-001t000", "reason": "not in the data set folder"}])  # fmt: skip
    f.write_text(json.dumps(m))
    text = build_report(runs, tmp_path / "R.md", figures=False).read_text()
    assert "132 of the expected 134 Test134 images used" in text
    assert "`op1-p-282t000` (truncated JPEG); `op9-p-001t000` (not in the data set folder)" in text


def test_provenance_header(real: dict) -> None:
    lines = real["text"].splitlines()
    prov = [json.loads((m["_dir"] / "provenance.json").read_text()) for m in raw_runs(real["runs"])]
    commits = {p["git"]["commit"] for p in prov}
    dirty = any(p["git"]["dirty"] for p in prov)
    line = lines[1]
    assert re.fullmatch(r"<!-- replication: commit=(\w+) dirty=(true|false|unknown) -->", line)
    commit, got_dirty = report_commit(real["out"])
    if len(commits) == 1 and None not in commits:
        (c,) = commits
        assert commit == c and f"- Commit of the runs: `{c}`" in real["text"]
        assert got_dirty == dirty
    else:  # no git checkout: the runs record no commit
        assert commit is None and "commit=unknown" in line
    versions = prov[0]["versions"]
    for pkg in ("numpy", "pandas"):
        assert _lines(real["text"], pkg, versions[pkg], within="## Provenance"), pkg
    assert f"{prov[0]['machine']['cpu_count']} CPUs" in real["text"]
    lock = versions.get("lock_sha256")
    assert (f"`{lock}`" if lock else "Lock file hash (`versions.lock_sha256`): missing") in real[
        "text"
    ]


def test_provenance_runs_that_disagree(real: dict, tmp_path: Path) -> None:
    """Copies of real runs, one with another commit in its provenance.json."""
    runs = tmp_path / "runs"
    for name in ("haze_seed0", "haze_seed1"):
        shutil.copytree(real["runs"] / "default" / name, runs / name)
    other = "f" * 40
    p = runs / "haze_seed1" / "provenance.json"
    d = json.loads(p.read_text())
    d["git"] = {"commit": other, "dirty": False}
    p.write_text(json.dumps(d))
    prov = gather_provenance(load_runs(runs))
    assert prov.commit is None and other in prov.commits
    out = build_report(runs, tmp_path / "R.md", figures=False)
    text = out.read_text()
    assert "commit=unknown" in text.splitlines()[1] and report_commit(out)[0] is None
    assert "not one commit" in text and f"`{other}`: 1 run(s)" in text


def test_report_commit_reads_the_line(tmp_path: Path) -> None:
    f = tmp_path / "R.md"
    sha = "0123456789abcdef0123456789abcdef01234567"
    f.write_text(f"# t\n<!-- replication: commit={sha} dirty=false -->\n")
    assert report_commit(f) == (sha, False)
    f.write_text(f"# t\n<!-- replication: commit={sha.upper()} dirty=true -->\n")
    assert report_commit(f) == (sha, True)
    f.write_text("# t\n<!-- replication: commit=unknown dirty=unknown -->\n")
    assert report_commit(f) == (None, None)
    f.write_text("# t\n<!-- replication: commit=abc123 dirty=true -->\n")
    assert report_commit(f) == (None, True)  # not a full commit
    f.write_text("# an old report without the line\n")
    assert report_commit(f) == (None, None)
    with pytest.raises(DataError, match="cannot read"):
        report_commit(tmp_path / "none.md")


def test_labels_are_listed(real: dict) -> None:
    require_contract(real["runs"])
    text = section(real["text"], "## Labels and environments")
    assert f"`{EXTRA_LABEL}` ({len(RELABELLED)} images)" in text
    assert f"Stems without a label (1, counted as `unlabelled`): `{UNLABELLED}`" in text
    assert GHOST in text  # the label row for no stem, from metrics.json warnings
    (row,) = _lines(text, EXTRA_LABEL, "no paper table")
    assert f"| {len(RELABELLED)} " in row
    # its rms_ln is shown, not dropped (when a test split drew one of its images)
    rs = load_runs(real["runs"]).select(features="default", protocol="random")
    if any(EXTRA_LABEL in r.metrics for r in rs.runs):
        assert _lines(text, EXTRA_LABEL, within="## Labels and environments")


def test_units_table_has_deltas(real: dict) -> None:
    require_contract(real["runs"])
    rs = load_runs(real["runs"]).select(features="default", protocol="random")
    values, nearness = tables.units_table(PUB, rs)
    values = values.set_index("Reading")
    raw = random_runs(real)
    for reading in ("rel", "rms_m", "delta1", "delta3", "c1_delta2", "c1_rel"):
        vals = [m["metrics"]["all"][reading] for m in raw if m["cue"] == "haze"]
        assert _mean_sd(values.loc[reading, "Haze"]) == pytest.approx(np.mean(vals), abs=6e-4)
    assert values.loc["delta1", "Kind"].startswith("accuracy")
    assert not nearness["Reading"].str.contains("delta").any()
    assert "c1_delta3" in section(real["text"], "## Which error reading?")


def test_markdown_and_figures(real: dict) -> None:
    text, out = real["text"], real["out"]
    assert "|---" in text or "| ---" in text or "|:-" in text
    links = [ln for ln in text.splitlines() if ln.startswith("![")]
    envs = {e for m in random_runs(real) if m["split_seed"] == 0 for e in m["metrics"]} - {"all"}
    assert len(links) == len(envs) + 1  # one example per environment + per-row plot
    for ln in links:
        rel = ln.split("(", 1)[1].rstrip(")")
        assert rel.startswith("figures/") and not os.path.isabs(rel)
        png = out.parent / rel
        assert png.is_file() and 1000 < png.stat().st_size < 300_000
    assert "photo, ground truth" in text and "Figures show feature set `default`" in text
    # the settings the papers leave open come from the resolved config
    assert "features.canny_low" in text and "model.ridge" in text and "bt601_studio" in text


def test_per_row_curve_means_over_seeds(real: dict) -> None:
    rs = load_runs(real["runs"]).select(features="default", protocol="random")
    curves = np.array([m["per_row"]["rms_ln"] for m in random_runs(real) if m["cue"] == "haze"],
                      dtype=float)  # fmt: skip
    with np.errstate(all="ignore"):
        expect = np.nanmean(curves, axis=0)
    assert per_row_curve(rs.of("haze")) == pytest.approx(expect, nan_ok=True)


# ---------------------------------------------------------------------------- older runs, errors


def test_runs_without_contract_keys(real: dict, tmp_path: Path) -> None:
    """Copies of real runs with the newer keys removed, as an older producer wrote them.

    The random runs also lose provenance.json (no config: read as features ``default``,
    protocol ``random``); the Test134 run keeps it, so its protocol comes from the config.
    """
    runs = copy_runs(real, tmp_path / "runs", cues=("haze", "canny"))
    for f in runs.glob("*/metrics.json"):
        m = json.loads(f.read_text())
        for k in CONTRACT:
            m.pop(k, None)
        for env in m["metrics"].values():
            for k in [k for k in env if "delta" in k or k.startswith("grid_imgmean_")]:
                env.pop(k)
        m.pop("protocols", None)
        f.write_text(json.dumps(m))
        if m["split_seed"] is not None:
            (f.parent / "provenance.json").unlink()
    rs = load_runs(runs)
    assert rs.feature_sets == ["default"] and rs.protocols == ["random", "train400_test134"]
    assert rs.select(protocol="train400_test134").cues == ["haze"]
    assert rs.absent() == dict.fromkeys(CONTRACT, len(rs.runs))
    assert rs.labels() is None and rs.warnings() == []
    text = build_report(runs, tmp_path / "R.md", figures=False).read_text()
    assert "commit=unknown" in text.splitlines()[1]
    assert "Runs without `provenance.json`: 4" in text
    assert "Figures not drawn" in text and not (tmp_path / "figures").exists()
    assert "lacks keys of the current run-output contract" in text
    assert "Labels record (`metrics.json` `labels`): missing" in text
    assert "Data-set warnings (`metrics.json` `warnings`): missing" in text
    (d1,) = _lines(text, "delta1", within="## Which error reading?")
    assert "missing" in d1
    t134 = section(text, "## Make3D Test134")
    assert "expected count and left-out images missing" in t134
    (row,) = _lines(t134, "Haze", "C1, per-image mean over the grid (grid_imgmean_c1_*)")
    assert row.count("missing") == 3
    # no protocol blocks in these older runs: every comparison cell of Haze says so
    for r in PUB.test134:
        (cmp_row,) = [ln for ln in _lines(t134, r.method) if "Published" not in ln
                      and r.source.path not in ln]  # fmt: skip
        assert cmp_row.count("missing") >= 2  # grid floor and Haze


def test_duplicates_on_the_full_key(real: dict, tmp_path: Path) -> None:
    """Copies of one real run: same key (ignored), another feature set (kept), another data set."""
    src = real["runs"] / "default" / "haze_seed0"
    old, new, alt = (tmp_path / "runs" / n for n in ("a", "b", "c"))
    for d in (old, new):
        shutil.copytree(src, d)
    os.utime(old / "metrics.json", (1, 1))
    rs = load_runs(tmp_path / "runs")
    assert len(rs.runs) == 1 and rs.runs[0].path == new and rs.ignored[0][0] == old
    assert "older duplicate of haze / default / random / seed 0" in rs.ignored[0][1]
    shutil.copytree(src, alt)
    edit_json(alt / "metrics.json", features="other")
    rs = load_runs(tmp_path / "runs")
    assert len(rs.runs) == 2 and rs.feature_sets == ["default", "other"]
    edit_json(alt / "metrics.json", fingerprint="another data set")
    with pytest.raises(ConfigError, match="data sets"):
        load_runs(tmp_path / "runs")


def test_user_errors(real: dict, tmp_path: Path) -> None:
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
    shutil.copytree(real["runs"] / "default" / "haze_seed0", good / "haze_seed0")
    with pytest.raises(DataError, match="benchmarks"):
        build_report(good, tmp_path / "R.md", benchmarks=tmp_path / "no-bench")
    (tmp_path / "b.json").write_text(json.dumps({"machine_info": {}}))
    with pytest.raises(DataError, match="pytest-benchmark"):
        load_benchmarks(tmp_path / "b.json")


def test_cli_report(
    real: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert main(["report", "--runs", str(tmp_path / "none"), "--out", str(tmp_path / "R.md")]) == 2
    assert "runs folder not found" in capsys.readouterr().err
    runs = copy_runs(real, tmp_path / "runs", cues=("haze",))
    out = tmp_path / "rep" / "REPORT.md"
    args = ["report", "--runs", str(runs), "--out", str(out), "--tolerance", "100"]
    assert main(args) == 0
    (row,) = _lines(out.read_text(), "Forest", "Haze", within="### Paper 001, Table 1")
    assert f"too few images (n=2 < {MIN_IMAGES})" in row and "OUTSIDE" not in row
    monkeypatch.setattr(tables, "MIN_IMAGES", 1)  # the tolerance passed on, on these runs
    assert main(args) == 0
    (row,) = _lines(out.read_text(), "Forest", "Haze", within="### Paper 001, Table 1")
    assert "| ok " in row and "OUTSIDE" not in row


# ---------------------------------------------------------------------------- small units


def test_paired_env_pairs_seed_and_stem_then_averages_per_image() -> None:
    """A per-image frame by hand: 3 images x 2 seeds (see tests/test_stats.py)."""
    rows = []
    for seed, stem, a, b in [(0, "A", 1.0, 1.2), (0, "B", 2.0, 2.1), (0, "C", 3.2, 3.0),
                             (1, "A", 1.0, 1.4), (1, "C", 3.4, 3.0)]:  # fmt: skip
        for cue, v in (("haze", a), ("texture_energy", b)):
            rows.append({"cue": cue, "features": "default", "protocol": "random", "seed": seed,
                         "stem": stem, "category": "forest", "rms_ln": v,
                         "n_patches": 1})  # fmt: skip
    rows.append({"cue": "haze", "features": "other", "protocol": "random", "seed": 0,
                 "stem": "A", "category": "forest", "rms_ln": 99.0, "n_patches": 1})  # fmt: skip
    df = pd.DataFrame(rows)
    res, how = tables.paired_env(df, "haze", "texture_energy", "forest", features="default")
    assert how == "label" and (res.n, res.n_pairs) == (3, 5)
    # per image over its seeds, squared errors: A (1 + 1) / 2 = 1 against (1.44 + 1.96) / 2 =
    # 1.7; B 4 against 4.41; C (10.24 + 11.56) / 2 = 10.9 against 9; one patch each
    assert res.mean_diff == pytest.approx(np.sqrt(15.9 / 3) - np.sqrt(15.11 / 3))
    assert (res.n_a_lower, res.n_b_lower) == (2, 1)
    assert tables.paired_env(df, "haze", "texture_energy", "campus", features="default")[0] is None
    no_counts = df.drop(columns="n_patches")
    assert tables.paired_env(no_counts, "haze", "texture_energy", "forest", features="default") == (
        None, "no per-image patch counts (`n_patches`)")  # fmt: skip
    with pytest.raises(ValueError, match="not an RMS error"):
        tables.paired_env(df, "haze", "texture_energy", "forest", metric="rel")


def test_markdown_renders_github() -> None:
    md = tables.markdown(pd.DataFrame({"a": ["1", None], "b": ["x", "0.840"]}))
    lines = md.splitlines()
    assert lines[0].startswith("| a") and set(lines[1]) <= set("|-: ")
    assert "0.840" in md  # no number parsing: trailing zeros kept
    assert tables.markdown(pd.DataFrame()) == "_(no rows)_"


def test_benchmark_measure_and_feature_set(tmp_path: Path) -> None:
    f = write_bench(tmp_path / "b.json", {"haze": 0.5}, interleaved=False)
    doc = json.loads(f.read_text())
    doc["benchmarks"][0]["extra_info"]["measure"] = "features"
    f.write_text(json.dumps(doc))
    (b,) = [x for x in load_benchmarks(f) if x.cue == "haze"]
    assert b.features == "default"
    assert timing_for([b], "haze").measure == "features"
    assert timing_for([b], "haze", "depth_map") is None
    assert timing_for([b], "haze", features=MAKE3D_CODE) is None
    g = write_bench(tmp_path / "c.json", {"haze": 0.7}, features=MAKE3D_CODE, interleaved=False)
    (c,) = [x for x in load_benchmarks(g) if x.cue == "haze"]
    assert timing_for([b, c], "haze", features=MAKE3D_CODE) is c


def test_test134_runs_have_their_own_stage_times(real: dict) -> None:
    """The fixed-split runs' stage times (with the published protocols' scoring) are a table of
    their own, read from their metrics.json, never mixed into the papers' protocol's."""
    text = real["text"]
    at = text.find("The same for the Train400 -> Test134 runs")
    assert at != -1
    table = text[at:].split("\n\n")[1]
    (m,) = [m for m in raw_runs(real["runs"] / "default")
            if m["split_seed"] is None and m["cue"] == "haze"]  # fmt: skip
    (row,) = _lines(table, "Haze")
    assert f"| {m['timing']['metrics_protocols']['wall_s']:.3g} " in row
    papers = text[text.find("Wall time per stage of the runs themselves") : at]
    assert "metrics_protocols" not in papers


def test_timed_alongside_reads_when_each_timing_ran(tmp_path: Path) -> None:
    """Interleaved timings that overlapped in time on one machine are named alongside each
    other (with the file and the seconds they shared), also when a newer run replaced one of
    them; one that ran after, or on another machine, or overlapped by less than a second, is
    not; one without its times is "not recorded". CPU share is CPU over wall seconds."""
    from replication.report.runs import timing_spans
    from replication.report.tables import cpu_share, timed_alongside

    def timing(name, features, span, node="box", cpu=None):
        f = write_bench(tmp_path / name / f"{name}.json", MEDIANS, features=features)
        doc = json.loads(f.read_text())
        doc["machine_info"]["node"] = node
        (b,) = [b for b in doc["benchmarks"] if "interleaved_rounds" in b["extra_info"]]
        if span is not None:
            b["extra_info"] |= {"started_unix": span[0], "ended_unix": span[1]}
        if cpu is not None:
            b["extra_info"]["cpu_s"] = cpu
        f.write_text(json.dumps(doc))
        return f

    def shown(folder: Path, features: str):
        (b,) = [b for b in load_benchmarks(folder) if b.interleaved and b.cue == "haze"
                and b.features == features]  # fmt: skip
        return b, timing_spans(folder)

    def together(*files: Path) -> Path:
        folder = tmp_path / "-".join(f.stem for f in files)
        folder.mkdir()
        for f in files:
            (folder / f.name).write_text(f.read_text())
        return folder

    a = timing("a", None, (100.0, 130.0), cpu=29.7)
    b = timing("b", MAKE3D_CODE, (102.0, 135.0))
    both = together(a, b)
    assert timed_alongside(*shown(both, "default")) == (
        f"the `{MAKE3D_CODE}` timing (b.json) for 28.0 of its 30.0 s")  # fmt: skip
    assert (
        timed_alongside(*shown(both, MAKE3D_CODE))
        == "the `default` timing (a.json) for 28.0 of its 33.0 s"
    )
    assert cpu_share(shown(both, "default")[0]) == "0.99"
    assert cpu_share(shown(both, MAKE3D_CODE)[0]) == "not recorded"
    # a caller that passes no spans gets those of the benchmarks it passes, not none
    from replication.report.tables import timing_sources_table

    kept = load_benchmarks(both)
    cell = timing_sources_table(kept, ["haze"])["Timed alongside"].tolist()
    assert cell == [f"the `{MAKE3D_CODE}` timing (b.json) for 28.0 of its 30.0 s",
                    "the `default` timing (a.json) for 28.0 of its 33.0 s"]  # fmt: skip
    # a newer default timing replaces a's in the table, but b still ran alongside a
    rerun = together(a, b, timing("c", None, (500.0, 530.0)))
    assert (
        timed_alongside(*shown(rerun, MAKE3D_CODE))
        == "the `default` timing (a.json) for 28.0 of its 33.0 s"
    )
    assert timed_alongside(*shown(rerun, "default")) == "no other timing recorded"
    for other in (timing("d", MAKE3D_CODE, (130.0, 160.0)), timing("e", MAKE3D_CODE, (129.5, 160.0)),
                  timing("f", MAKE3D_CODE, (102.0, 135.0), node="ci-runner")):  # fmt: skip
        assert timed_alongside(*shown(together(a, other), "default")) == "no other timing recorded"
    assert timed_alongside(*shown(together(a, timing("g", MAKE3D_CODE, None)), MAKE3D_CODE)) == (
        "not recorded")  # fmt: skip


def test_a_cell_without_an_image_count_bears_no_flag() -> None:
    from replication.report.stats import MeanSD

    rep = MeanSD(1.5, 0.1, 5)  # 50 % off the published 1.0
    assert tables._flag(rep, 1.0, 0.1, None) == "image count missing"
    assert tables._flag(rep, 1.0, 0.1, MIN_IMAGES - 1) == (
        f"too few images (n={MIN_IMAGES - 1} < {MIN_IMAGES})"
    )
    assert tables._flag(rep, 1.0, 0.1, MIN_IMAGES) == "OUTSIDE ±10%"
    assert tables._flag(MeanSD(1.05, 0.1, 5), 1.0, 0.1, MIN_IMAGES) == "ok"
