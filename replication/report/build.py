"""Assemble ``REPORT.md``: read the runs, benchmarks and published numbers, write tables+figures.

Entry point: :func:`build_report` (``python -m replication report``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from replication.report import figures, tables
from replication.report.published import Published, load_published
from replication.report.runs import Benchmark, RunSet, load_benchmarks, load_runs, per_image_frame

#: Sections of ``.hydra/config.yaml`` shown in the header (the settings the papers leave open).
CONFIG_SECTIONS = ("features", "model")


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and v:
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


def _distinct(values: Iterable[Any]) -> str:
    seen = list(dict.fromkeys("missing" if v is None else str(v) for v in values))
    return seen[0] if len(seen) == 1 else "varies: " + "; ".join(seen)


def settings_table(runs: RunSet) -> pd.DataFrame:
    """The ``features`` and ``model`` settings of the runs' ``.hydra/config.yaml``.

    One row per key; a key whose value differs between runs lists every value seen.
    """
    flat = []
    for r in runs.runs:
        if r.config is None:
            continue
        f: dict[str, Any] = {}
        for section in CONFIG_SECTIONS:
            if section in r.config:
                f.update(_flatten(r.config[section], section))
        flat.append(f)
    keys = list(dict.fromkeys(k for f in flat for k in f))
    rows = [{"Setting": k, "Value": _distinct(f.get(k) for f in flat)} for k in keys]
    return pd.DataFrame(rows)


def stage_timing_table(pub: Published, runs: RunSet) -> pd.DataFrame:
    """Mean wall time (s) per stage and variant from ``metrics.json`` ``timing``."""
    stages = list(dict.fromkeys(s for r in runs.runs for s in r.timing))
    rows = []
    for cue in tables.ordered_cues(pub, runs):
        row = {"Variant": pub.label(cue)}
        for s in stages:
            vals = [r.timing.get(s, {}).get("wall_s") for r in runs.of(cue)]
            vals = [float(v) for v in vals if v is not None]
            row[f"{s} wall (s)"] = f"{np.mean(vals):.3g}" if vals else "missing"
        rows.append(row)
    return pd.DataFrame(rows)


def _rel(path: Path, start: Path) -> str:
    return Path(os.path.relpath(path, start)).as_posix()


def _header(runs: RunSet, pub: Published, lines: list[str]) -> None:
    datasets = sorted({str(r.dataset) for r in runs.runs})
    fps = sorted({str(r.fingerprint) for r in runs.runs})
    roots = sorted({str(r.dataset_root) for r in runs.runs})
    lines += [
        "## Data and settings",
        "",
        f"- Data set: **{', '.join(datasets)}** (root `{'`, `'.join(roots)}`), fingerprint "
        f"`{', '.join(fps)}`.",
    ]
    if "synthetic" in datasets:
        lines += [
            "",
            "> **Warning: these runs use the synthetic data set.** Its images and depths are "
            "generated, not Make3D's photographs and laser scans, so none of the replicated "
            "numbers below is comparable to the papers' Make3D numbers. The comparison only "
            "exercises the pipeline.",
            "",
        ]
    lines += [
        f"- Split: n_train = {_distinct(r.n_train for r in runs.runs)}, n_test = "
        f"{_distinct(r.n_test for r in runs.runs)}; split seeds {', '.join(map(str, runs.seeds))}.",
        f"- Regression target: {_distinct(r.target for r in runs.runs)}.",
        f"- Runs read: {len(runs.runs)} from `{runs.root}`.",
    ]
    gaps = []
    for cue in pub.variants:
        have = {r.seed for r in runs.of(cue)}
        if not have:
            gaps.append(f"{cue} (every seed)")
        elif missing := [s for s in runs.seeds if s not in have]:
            gaps.append(f"{cue} (seed {', '.join(map(str, missing))})")
    lines.append(f"- Missing runs: {'; '.join(gaps) if gaps else 'none'}.")
    for path, why in runs.ignored:
        lines.append(f"- Ignored `{path}`: {why}.")
    lines += ["", "Settings the papers leave open, from the runs' `.hydra/config.yaml`:", ""]
    st = settings_table(runs)
    lines += [
        tables.markdown(st) if not st.empty else "_(no .hydra/config.yaml found in any run)_",
        "",
    ]
    prov = next((r.provenance for r in runs.runs if r.provenance), None)
    if prov:
        scalars = {k: v for k, v in prov.items() if isinstance(v, str | int | float | bool)}
        if scalars:
            lines += ["Provenance of the first run (`provenance.json`):", ""]
            lines += [f"- {k}: `{v}`" for k, v in list(scalars.items())[:12]]
            lines.append("")


def build_report(
    runs: Path, out: Path, benchmarks: Path | None = None, tolerance: float = 0.10
) -> Path:
    """Write the replication report and its figures.

    Parameters
    ----------
    runs : Path
        Folder searched for ``**/metrics.json``.
    out : Path
        Markdown file to write; figures go to ``<out's folder>/figures/``.
    benchmarks : Path, optional
        pytest-benchmark JSON file or folder; default ``<out's folder>/benchmarks`` if present.
    tolerance : float
        Relative tolerance beyond which a replicated value is flagged.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    DataError
        Missing runs folder, no ``metrics.json``, malformed JSON, missing benchmarks path.
    """
    t0 = time.perf_counter()
    out = Path(out)
    run_set = load_runs(Path(runs))
    pub = load_published()
    bench_note = ""
    if benchmarks is None:
        default = out.parent / "benchmarks"
        benches: list[Benchmark] = load_benchmarks(default) if default.is_dir() else []
        if not default.is_dir():
            bench_note = f"No benchmarks folder `{default}`: computation times are missing."
    else:
        benches = load_benchmarks(Path(benchmarks))
    per_image = per_image_frame(run_set)
    fig_dir = out.parent / "figures"
    labels = {c: pub.label(c) for c in [*pub.variants, *run_set.cues]}

    lines = [
        "# Replication report: Make3D single-image depth, two 2013 papers",
        "",
        f"Generated {datetime.now().isoformat(timespec='seconds')} by `python -m replication "
        f"report`. Every replicated number is read from the run outputs under `{run_set.root}` "
        "or from pytest-benchmark JSON; every published number from "
        "`replication/report/published.yaml`.",
        "",
    ]
    _header(run_set, pub, lines)

    lines += ["## Runs present and missing", ""]
    lines += [tables.markdown(tables.coverage_table(pub, run_set)), ""]
    lines += ["Environments (a paper row whose environment is missing stays in the tables as "
              "`missing`):", ""]  # fmt: skip
    lines += [tables.markdown(tables.environments_table(pub, run_set, per_image)), ""]

    tol = f"{100 * tolerance:g}%"
    lines += [
        "## How to read the comparison tables",
        "",
        "- *Replicated* is the mean ± sample sd over split seeds (n = number of seeds) of "
        '`metrics[environment]["rms_ln"]`: RMS error of natural-log depth over the test '
        "patches of that environment. The papers do not name their unit; see *Which error "
        "reading?* below.",
        "- *Replicated average RMS* is, per seed, the mean of the replicated Table 1 values "
        "over the paper's environments, then mean ± sd over seeds.",
        f"- *Flag*: `OUTSIDE ±{tol}` when the replicated mean differs from the published value "
        f"by more than {tol} of it (`--tolerance`); feature counts must match exactly "
        "(`MISMATCH`); `missing` when no run gives the value.",
        "- Computation time: median of the pytest-benchmark rounds for one image, beside the "
        "published seconds; the ratio says how much faster this machine is. Times measured on "
        "different machines are not flagged.",
        "- *Notes* name the paper's own contradictions (listed at the end) that touch the cell.",
        "",
    ]
    if bench_note:
        lines += [bench_note, ""]

    for paper, info in pub.papers.items():
        lines += [
            f"## Paper {paper}: {info['title']}",
            "",
            f"Authors: {info.get('authors', '?')}.",
            "",
        ]
        lines += [f"### Paper {paper}, Table 1: RMS error per environment", ""]
        lines += [tables.markdown(tables.table1(pub, run_set, paper, tolerance)), ""]
        lines += [f"### Paper {paper}, Table 2: average RMS, features, computation time", ""]
        lines += [tables.markdown(tables.table2(pub, run_set, benches, paper, tolerance)), ""]

    lines += ["## Timing: where each time was measured", ""]
    cues_timed = list(dict.fromkeys(c for p in pub.papers.values() for c in p["cues"]))
    if benches:
        lines += [tables.markdown(tables.timing_sources_table(benches, cues_timed)), ""]
        other = sorted({b.measure or "?" for b in benches if b.cue is None})
        if other:
            lines += [f"Other benchmarks present (measure): {', '.join(other)}.", ""]
    else:
        lines += ["_No pytest-benchmark JSON found: every computation time is missing._", ""]
    stt = stage_timing_table(pub, run_set)
    if len(stt.columns) > 1:
        lines += ["Wall time per stage of the runs themselves (`metrics.json` `timing`, mean over "
                  "seeds; a whole run, not one depth map):", "", tables.markdown(stt), ""]  # fmt: skip

    summary, detail = tables.claims_tables(pub, run_set, per_image, benches)
    lines += [
        "## The papers' claims, checked",
        "",
        "RMS claims are decided on paired per-image differences of `rms_ln` (claimed-better "
        "minus other), paired on (split seed, image stem), over every test image and seed of the "
        "environment: a percentile bootstrap 95% CI of the mean difference "
        f"({tables.BOOTSTRAP_RESAMPLES} resamples, seed {tables.BOOTSTRAP_SEED}) and a two-sided sign test. A claim is *supported* only if the CI lies below 0 in "
        "every environment of the paper and every comparison; *not supported* if some CI lies "
        "above 0; *inconclusive* otherwise (a CI spans 0, or an environment or variant is "
        "missing). Images of different seeds overlap, so the CI is somewhat optimistic. Time "
        "claims need non-overlapping benchmark IQRs; feature claims use `n_features` of the runs.",
        "",
        tables.markdown(summary),
        "",
        "Evidence per environment (a = the claimed-better variant):",
        "",
        tables.markdown(detail),
        "",
    ]

    values, nearness = tables.units_table(pub, run_set)
    lines += [
        "## Which error reading? (environment `all`)",
        "",
        'The papers print "RMS error" without a unit. The main tables use `rms_ln`. Here every '
        "reading the runs computed, over all test images (`c1_`: ground truth below 70 m only), "
        "mean ± sd over seeds:",
        "",
        tables.markdown(values),
        "",
        "Distance of each reading from the published average RMS errors (nearest first):",
        "",
        tables.markdown(nearness),
        "",
    ]

    lines += ["## Contradictions inside the papers", "",
              "Published cells are shown as printed; these are recorded beside them:", "",
              *tables.contradictions_list(pub), ""]  # fmt: skip

    lines += ["## Figures", ""]
    seed0 = 0 if 0 in run_set.seeds else (run_set.seeds[0] if run_set.seeds else 0)
    if seed0 != 0:
        lines += [f"No seed-0 runs: examples use split seed {seed0}.", ""]
    examples, notes = figures.example_figures(
        run_set, per_image, labels, fig_dir, variants=tables.ordered_cues(pub, run_set), seed=seed0
    )
    for ex in examples:
        lines += [
            f"![{ex.environment}: {ex.stem}]({_rel(ex.path, out.parent)})",
            "",
            f"*{pub.env_label(ex.environment)}*, test image `{ex.stem}`: "
            + ("photo, " if ex.photo else "no readable photo; ")
            + "ground truth (grey: invalid) and "
            + ", ".join(labels.get(v, v) for v in ex.variants)
            + ", on one ln-depth colour scale.",
            "",
        ]
    row_fig, row_notes = figures.per_row_figures(
        run_set, labels, fig_dir, variants=tables.ordered_cues(pub, run_set)
    )
    if row_fig is not None:
        lines += [f"![per-row error]({_rel(row_fig, out.parent)})", "",
                  "Per-row RMS error of ln depth (mean over seeds) against the patch row.", ""]  # fmt: skip
    for n in [*notes, *row_notes]:
        lines.append(f"- {n}")
    lines += ["", f"_Report built in {time.perf_counter() - t0:.1f} s._", ""]

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines), encoding="utf-8")
    return out
