"""The report's tables: published vs replicated, claims, units, Test134, timing, coverage.

Each ``*_table`` function returns a :class:`pandas.DataFrame` whose cells are already formatted
strings; :func:`markdown` renders one with tabulate (GitHub style). Every number in a cell comes
from the runs, the benchmarks or ``published.yaml``.

Paper tables compare one feature set at a time and show the feature sets side by side: the
runs of each are selected with :meth:`RunSet.select` (``protocol="random"``, the papers' own
protocol), so a seed's value never mixes feature sets.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tabulate import tabulate

from replication.report.published import CRITERIA, Claim, Published
from replication.report.runs import (
    DEFAULT_FEATURES,
    RANDOM,
    TEST134,
    Benchmark,
    Run,
    RunSet,
    TimingSpan,
    env_mask,
    spans_of,
    timing_for,
)
from replication.report.stats import (
    ALPHA,
    DISAGREE,
    INCONCLUSIVE,
    MIN_IMAGES,
    NO_DIFFERENCE,
    NOT_SUPPORTED,
    SUPPORTED,
    TIMING_CLOCK,
    TIMING_ROUNDS,
    MeanSD,
    PairedResult,
    combine_verdicts,
    compare_timing_rounds,
    mean_sd,
    outside_tolerance,
    paired_compare_pooled_rms,
    relative_difference,
)

MISSING = "missing"
#: Bootstrap resamples and seed of the paired comparisons.
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
#: The claims' detail column with each comparison's direction at the claim's Bonferroni level.
CORRECTED_COLUMN = f"At {ALPHA:g}/k"
#: Error readings (lower is better) and threshold accuracies (higher is better).
ERROR_METRICS = ("rms_ln", "rms_log10", "log10", "rel", "rms_m")
ACCURACY_METRICS = ("delta1", "delta2", "delta3")
#: Metrics of the unit side table, in display order (errors, then accuracies).
UNIT_METRICS = ERROR_METRICS + ACCURACY_METRICS
#: The one environment definition used by Table 1 and by the claims (see runs.env_mask).
ENVIRONMENT_RULE = (
    "an environment is the set of test images whose label (`categories.csv`, per-image "
    "`category`) is that environment's name; Table 1 reads `metrics[environment]`, pooled by the "
    "run over exactly those images, and the claim checks pair exactly those images. No "
    "environment is built from others: `forest_campus` is its own label, never the union of "
    "`forest` and `campus`"
)


def markdown(df: pd.DataFrame) -> str:
    """Render a table of strings as a GitHub-flavoured markdown table (empty cells stay empty)."""
    if df.empty:
        return "_(no rows)_"
    return tabulate(
        df.fillna("").astype(str).values.tolist(),
        headers=list(df.columns),
        tablefmt="github",
        disable_numparse=True,
    )


def _fmt(x: float | None, digits: int) -> str:
    if x is None or not np.isfinite(x):
        return MISSING
    return f"{x:.{digits}f}"


def _diff_cell(rep: MeanSD, published: float, digits: int) -> str:
    if rep.n == 0:
        return MISSING
    rel = relative_difference(rep.mean, published)
    return f"{rep.mean - published:+.{digits}f} ({100 * rel:+.1f}%)"


def _flag(rep: MeanSD, published: float, tolerance: float, images: int | None) -> str:
    out = outside_tolerance(rep.mean if rep.n else float("nan"), published, tolerance)
    if out is None:
        return MISSING
    if images is None:
        return "image count missing"
    if images < MIN_IMAGES:  # a cell resting on a few images bears no verdict either way
        return f"too few images (n={images} < {MIN_IMAGES})"
    return f"OUTSIDE ±{100 * tolerance:g}%" if out else "ok"


def fewest_images(runs: RunSet, cue: str, envs: Sequence[str]) -> int | None:
    """The fewest test images any seed's run of ``cue`` has in any of ``envs``
    (``metrics[env]["n_images"]``): what a cell's flag rests on; None when a run does not
    record one, or there is no run."""
    counts = [r.metric(env, "n_images") for r in runs.of(cue) for env in envs]
    if not counts or not all(np.isfinite(c) for c in counts):
        return None
    return int(min(counts))


def _notes(pub: Published, entry_id: str) -> str:
    """Contradiction ids naming the entry, with the text's own value where it gives one."""
    e = pub.entries.set_index("id").loc[entry_id]
    out = []
    for c in pub.contradictions_for(entry_id):
        alt = None
        if "text_reading" in c.extra:
            alt = c.extra["text_reading"].get(e["cue"], {}).get(e["quantity"])
        elif "text_value" in c.extra:
            alt = c.extra["text_value"]
        out.append(c.id if alt is None else f"{c.id} (text: {alt:g})")
    return ", ".join(out)


def _entry(
    pub: Published, paper: str, table: int, quantity: str, cue: str, env: str | None = None
) -> pd.Series | None:
    df = pub.entries
    sel = (
        (df["paper"] == paper)
        & (df["table"] == table)
        & (df["quantity"] == quantity)
        & (df["cue"] == cue)
    )
    if env is not None:
        sel &= df["environment"] == env
    hit = df[sel]
    return None if hit.empty else hit.iloc[0]


# ---------------------------------------------------------------------------- run selection


def feature_sets(runs: RunSet, protocol: str = RANDOM) -> list[str]:
    """Feature sets with runs of ``protocol`` (``default`` first); ``["default"]`` if none."""
    return runs.select(protocol=protocol).feature_sets or [DEFAULT_FEATURES]


def paper_runs(runs: RunSet, features: str) -> RunSet:
    """The runs the paper tables read for one feature set: the papers' ``random`` protocol."""
    return runs.select(features=features, protocol=RANDOM)


def primary_features(runs: RunSet) -> str:
    """The feature set figures and side tables use: ``default`` if present, else the first."""
    return feature_sets(runs)[0]


def ordered_cues(pub: Published, runs: RunSet) -> list[str]:
    """Variants present in the runs, in ``published.yaml`` order, unknown ones last."""
    present = set(runs.cues)
    return [c for c in pub.variants if c in present] + sorted(present - set(pub.variants))


# ---------------------------------------------------------------------------- Table 1 and 2


def _speed(published_s: float, replicated_s: float) -> str:
    if not replicated_s > 0:
        return MISSING
    ratio = published_s / replicated_s
    return f"{ratio:.3g}x faster" if ratio >= 1 else f"{1 / ratio:.3g}x slower"


def replicated_rms(runs: RunSet, cue: str, env: str, metric: str = "rms_ln") -> MeanSD:
    """Mean +/- sd over split seeds of ``metrics[env][metric]`` of one variant.

    ``runs`` must hold one feature set and protocol (see :func:`paper_runs`).
    """
    return mean_sd(runs.metric_by_seed(cue, env, metric).values())


def replicated_average(
    runs: RunSet, cue: str, envs: Sequence[str], metric: str = "rms_ln"
) -> MeanSD:
    """Per seed, the mean over ``envs`` of ``metrics[env][metric]``; then mean +/- sd over seeds.

    A seed lacking any of the environments contributes nothing (so a missing environment makes
    the average missing rather than silently averaging fewer environments).
    """
    per_seed = []
    for r in runs.of(cue):
        vals = [r.metric(e, metric) for e in envs]
        if all(np.isfinite(v) for v in vals):
            per_seed.append(float(np.mean(vals)))
    return mean_sd(per_seed)


def _side_by_side(
    rep: dict[str, MeanSD],
    published: float,
    digits: int,
    tolerance: float,
    images: dict[str, int | None],
) -> dict[str, str]:
    row = {}
    for fs, v in rep.items():
        row[f"Replicated ({fs})"] = v.format(digits)
        row[f"Difference ({fs})"] = _diff_cell(v, published, digits)
        row[f"Flag ({fs})"] = _flag(v, published, tolerance, images[fs])
    return row


def table1(
    pub: Published,
    runs: RunSet,
    paper: str,
    tolerance: float,
    features: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Paper's Table 1: RMS per environment (rows) and variant, published vs replicated.

    One ``Replicated`` / ``Difference`` / ``Flag`` column triple per feature set of
    ``features`` (default: every feature set with ``random`` runs).
    """
    info = pub.papers[paper]
    fsets = list(features or feature_sets(runs))
    sel = {fs: paper_runs(runs, fs) for fs in fsets}
    rows = []
    for env in info["environments"]:
        for cue in info["cues"]:
            e = _entry(pub, paper, 1, "rms", cue, env)
            if e is None:
                continue
            digits = max(3, int(e["decimals"]))
            rep = {fs: replicated_rms(sel[fs], cue, env) for fs in fsets}
            images = {fs: fewest_images(sel[fs], cue, [env]) for fs in fsets}
            rows.append(
                {
                    "Environment": pub.env_label(env),
                    "Variant": pub.label(cue),
                    "Published": e["printed"],
                    **_side_by_side(rep, float(e["value"]), digits, tolerance, images),
                    "Notes": _notes(pub, e["id"]),
                }
            )
    return pd.DataFrame(rows)


def timing_measure(
    benchmarks: list[Benchmark], cues: Sequence[str], features: str = DEFAULT_FEATURES
) -> str | None:
    """The benchmark measure shared by all ``cues``: ``depth_map`` if all have it, else ``features``."""
    for m in ("depth_map", "features"):
        if all(timing_for(benchmarks, c, m, features) is not None for c in cues):
            return m
    return None


def _count_cells(runs: RunSet, cue: str, published: int) -> tuple[str, str, str]:
    counts = sorted({r.n_features for r in runs.of(cue) if r.n_features is not None})
    if not counts:
        return MISSING, MISSING, MISSING
    rep_s = ", ".join(str(c) for c in counts)
    diff = ", ".join(f"{c - published:+d}" for c in counts)
    return rep_s, diff, "ok" if counts == [published] else "MISMATCH"


def one_timing_run(
    benchmarks: list[Benchmark], cues: Sequence[str], features: str = DEFAULT_FEATURES
) -> dict[str, Benchmark] | None:
    """Every one of ``cues`` from one interleaved timing run (one benchmark, file and time).

    Rounds pair, and medians compare, only within one run of the interleaved benchmark; the
    newest such run that holds all ``cues`` with feature set ``features``, else None.
    """
    groups: dict[tuple[str, str, float], dict[str, Benchmark]] = {}
    for b in benchmarks:
        if b.interleaved is not None and b.features == features and b.cue in cues:
            groups.setdefault((b.interleaved, str(b.file), b.timestamp), {})[b.cue] = b
    full = [(key, g) for key, g in groups.items() if set(g) == set(cues)]
    if not full:
        return None
    return max(full, key=lambda kg: kg[0][2])[1]


def off_timing_rule(b: Benchmark) -> str | None:
    """How an interleaved timing departs from the rule (``"20 rounds of perf_counter"``): rounds
    other than :data:`TIMING_ROUNDS` or a clock other than :data:`TIMING_CLOCK`; else None."""
    clock = b.extra.get("interleaved_clock")
    if len(b.rounds_s) == TIMING_ROUNDS and clock == TIMING_CLOCK:
        return None
    return f"{len(b.rounds_s)} rounds of {clock or 'an unnamed clock'}"


def timed_cues(pub: Published, paper: str) -> list[str]:
    """The variants whose computation time ``paper``'s Table 2 prints."""
    return [c for c in pub.papers[paper]["cues"] if _entry(pub, paper, 2, "time_s", c) is not None]


def paper_timings(
    pub: Published, benchmarks: list[Benchmark], paper: str, features: str
) -> dict[str, Benchmark] | None:
    """The one interleaved timing run that Table 2 of ``paper`` and its speed claims both use:
    :func:`one_timing_run` of the variants the table times."""
    return one_timing_run(benchmarks, timed_cues(pub, paper), features)


def _time_cells(
    benchmarks: list[Benchmark],
    cue: str,
    published: float,
    measure: str | None,
    features: str,
    together: dict[str, Benchmark] | None,
) -> tuple[str, str, str]:
    if together is not None:
        b = together[cue]
        off = off_timing_rule(b)
        how = f"median, {b.measure}" + (f", {off}" if off else "")
    else:
        # no one run timed every variant of the paper: each cell names its own benchmark
        b = timing_for(benchmarks, cue, measure, features)
        how = f"median, {b.measure}, {b.name}, not timed with the others" if b else ""
    med = b.stats.get("median") if b else None
    if med is None:
        return MISSING, MISSING, MISSING
    return f"{med:#.3g} s ({how})", _speed(published, med), "n/a (other machine)"


def table2(
    pub: Published,
    runs: RunSet,
    benchmarks: list[Benchmark],
    paper: str,
    tolerance: float,
    features: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Paper's Table 2: average RMS, feature count and computation time per variant.

    One ``Replicated`` / ``Difference`` / ``Flag`` column triple per feature set; a feature
    set's time comes from the benchmarks of that feature set (``extra_info["features"]``,
    ``default`` when a benchmark names none).
    """
    info = pub.papers[paper]
    envs = info["environments"]
    fsets = list(features or feature_sets(runs))
    sel = {fs: paper_runs(runs, fs) for fs in fsets}
    measures = {fs: timing_measure(benchmarks, info["cues"], fs) for fs in fsets}
    together = {fs: paper_timings(pub, benchmarks, paper, fs) for fs in fsets}
    rows = []
    for cue in info["cues"]:
        label = pub.label(cue)
        e = _entry(pub, paper, 2, "average_rms", cue)
        if e is not None:
            digits = max(3, int(e["decimals"]))
            rep = {fs: replicated_average(sel[fs], cue, envs) for fs in fsets}
            images = {fs: fewest_images(sel[fs], cue, envs) for fs in fsets}
            rows.append(
                {
                    "Parameter": "Average RMS error",
                    "Variant": label,
                    "Published": e["printed"],
                    **_side_by_side(rep, float(e["value"]), digits, tolerance, images),
                    "Notes": _notes(pub, e["id"]),
                }
            )
        e = _entry(pub, paper, 2, "n_features", cue)
        if e is not None:
            row = {"Parameter": "Set of features", "Variant": label, "Published": e["printed"]}
            for fs in fsets:
                cells = _count_cells(sel[fs], cue, int(e["value"]))
                row.update(dict(zip(_cols(fs), cells, strict=True)))
            rows.append({**row, "Notes": _notes(pub, e["id"])})
        e = _entry(pub, paper, 2, "time_s", cue)
        if e is not None:
            row = {"Parameter": "Computation time (s)", "Variant": label, "Published": e["printed"]}
            for fs in fsets:
                cells = _time_cells(
                    benchmarks, cue, float(e["value"]), measures[fs], fs, together[fs]
                )
                row.update(dict(zip(_cols(fs), cells, strict=True)))
            rows.append({**row, "Notes": _notes(pub, e["id"])})
    return pd.DataFrame(rows)


def _cols(fs: str) -> tuple[str, str, str]:
    return f"Replicated ({fs})", f"Difference ({fs})", f"Flag ({fs})"


def _rms_cells(
    pub: Published, runs: RunSet
) -> list[tuple[str, str, str, pd.Series, MeanSD, int | None]]:
    """(paper, table, cell, published entry, replicated, fewest images) of every RMS cell of
    Tables 1 and 2, in the order :func:`table1` and :func:`table2` show them; ``runs`` is one
    feature set's ``random`` runs."""
    cells = []
    for paper, info in pub.papers.items():
        for env in info["environments"]:
            for cue in info["cues"]:
                e = _entry(pub, paper, 1, "rms", cue, env)
                if e is not None:
                    cell = f"{pub.env_label(env)}, {pub.label(cue)}"
                    cells.append((paper, "Table 1", cell, e, replicated_rms(runs, cue, env),
                                  fewest_images(runs, cue, [env])))  # fmt: skip
        for cue in info["cues"]:
            e = _entry(pub, paper, 2, "average_rms", cue)
            if e is not None:
                envs = info["environments"]
                rep = replicated_average(runs, cue, envs)
                cells.append((paper, "Table 2", f"Average RMS error, {pub.label(cue)}", e, rep,
                              fewest_images(runs, cue, envs)))  # fmt: skip
    return cells


def largest_divergences(pub: Published, runs: RunSet, features: str, n: int = 5) -> pd.DataFrame:
    """The ``n`` published RMS cells of Tables 1 and 2 (both papers) farthest from the replication.

    Parameters
    ----------
    pub : Published
    runs : RunSet
        Every run; the ``random`` runs of ``features`` are read (:func:`paper_runs`).
    features : str
        The feature set compared (the report uses :func:`primary_features`).
    n : int
        How many cells to keep.

    Returns
    -------
    pandas.DataFrame
        Paper, Table, Cell, Published (as printed), Replicated (mean ± sd over seeds, as the
        paper tables show it), Relative difference ((replicated mean − published) / published,
        signed); ranked by the size of the relative difference, the tables' order breaking
        ties. Cells without a replicated value, or resting on fewer than
        :data:`~replication.report.stats.MIN_IMAGES` test images in some seed (or on runs that
        do not record the count), are left out; feature counts (checked exactly)
        and computation times (another machine) are not ranked.
    """
    rows = []
    for paper, table, cell, e, rep, images in _rms_cells(pub, paper_runs(runs, features)):
        rel = relative_difference(rep.mean, float(e["value"])) if rep.n else float("nan")
        if not np.isfinite(rel) or images is None or images < MIN_IMAGES:  # no count, too few
            continue
        rows.append(
            {
                "Paper": paper,
                "Table": table,
                "Cell": cell,
                "Published": e["printed"],
                "Replicated": rep.format(max(3, int(e["decimals"]))),
                "Relative difference": f"{100 * rel:+.1f}%",
                "_key": abs(rel),
            }
        )
    if not rows:
        return pd.DataFrame()
    df = pd.DataFrame(rows).sort_values("_key", ascending=False, kind="stable")
    return df.head(n).drop(columns="_key").reset_index(drop=True)


#: Overlaps shorter than this are not counted (clock steps, back-to-back sessions).
MIN_OVERLAP_S = 1.0


def timed_alongside(b: Benchmark, spans: Sequence[TimingSpan]) -> str:
    """What else was being timed while interleaved timing ``b`` ran.

    Read from the start and end times the timings record, against every interleaved timing
    found (``spans``, :func:`replication.report.runs.timing_spans`: also those a newer run of
    the same benchmark replaced) on the same machine: each other one that overlapped it by
    :data:`MIN_OVERLAP_S` or more, with its file; "no other timing recorded"; "not recorded"
    when ``b`` has no times; "" when ``b`` is not an interleaved timing.
    """
    if b.interleaved is None:
        return ""
    mine = b.span()
    if mine is None:
        return "not recorded"
    node = b.machine_info.get("node")
    hits = []
    for o in spans:
        if (o.name, o.start) == (b.interleaved, mine[0]) or o.node != node:
            continue
        overlap = min(mine[1], o.end) - max(mine[0], o.start)
        if overlap >= MIN_OVERLAP_S:
            hits.append(f"the `{o.features}` timing ({o.file.name}) for {overlap:.1f} of its "
                        f"{mine[1] - mine[0]:.1f} s")  # fmt: skip
    return "; ".join(sorted(set(hits))) or "no other timing recorded"


def cpu_share(b: Benchmark) -> str:
    """CPU seconds over wall seconds of interleaved timing ``b`` (about 1: it had a CPU to
    itself the whole time; well below 1: it waited for one); "not recorded" for an interleaved
    timing without them; "" when ``b`` is not an interleaved timing."""
    if b.interleaved is None:
        return ""
    cpu, span = b.extra.get("cpu_s"), b.span()
    ok = isinstance(cpu, int | float) and not isinstance(cpu, bool) and span is not None
    return f"{cpu / (span[1] - span[0]):.2f}" if ok and span[1] > span[0] else "not recorded"


def timing_sources_table(
    benchmarks: list[Benchmark],
    cues: Sequence[str],
    pub: Published | None = None,
    spans: Sequence[TimingSpan] | None = None,
) -> pd.DataFrame:
    """Which benchmark, file, machine and commit each variant's time comes from (all feature sets).

    With ``pub``, a variant of a paper's Table 2 is shown from that paper's one interleaved run
    (:func:`paper_timings`) when there is one: the measurement its table and claims use.
    ``spans``: every interleaved timing found where the benchmarks were read
    (:func:`replication.report.runs.timing_spans`); default: those of ``benchmarks``.
    """
    spans = spans_of(benchmarks) if spans is None else spans
    rows = []
    fsets = sorted({b.features for b in benchmarks}, key=lambda f: (f != DEFAULT_FEATURES, f))
    for fs in fsets or [DEFAULT_FEATURES]:
        used: dict[str, Benchmark] = {}
        for paper in pub.papers if pub is not None else ():
            used.update(paper_timings(pub, benchmarks, paper, fs) or {})
        for cue in cues:
            b = used.get(cue) or timing_for(benchmarks, cue, None, fs)
            if b is None:
                rows.append({"Variant": cue, "Features": fs, "Benchmark": MISSING})
                continue
            mi, ci = b.machine_info, b.commit_info
            cpu = mi.get("cpu") if isinstance(mi.get("cpu"), dict) else {}
            rows.append(
                {
                    "Variant": cue,
                    "Features": fs,
                    "Benchmark": b.name,
                    "Measure": b.measure or "",
                    "Median (s)": _fmt(b.stats.get("median"), 4),
                    "IQR (s)": f"{_fmt(b.stats.get('q1'), 4)} to {_fmt(b.stats.get('q3'), 4)}",
                    "Rounds": _fmt(b.stats.get("rounds"), 0),
                    "CPU": str(
                        cpu.get("brand_raw") or mi.get("processor") or mi.get("machine") or "?"
                    ),
                    "Cores": str(cpu.get("count", "?")),
                    "Python": str(mi.get("python_version", "?")),
                    "System": f"{mi.get('system', '?')} {mi.get('release', '')}".strip(),
                    "Commit": f"{str(ci.get('id', '?'))[:10]}"
                    f"{' (dirty)' if ci.get('dirty') else ''}",
                    "When": b.datetime,
                    "CPU share": cpu_share(b),
                    "Timed alongside": timed_alongside(b, spans),
                    "File": b.file.name,
                }
            )
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------- units


def _kind(metric: str) -> str:
    base = metric.removeprefix("c1_")
    return "accuracy (higher is better)" if base in ACCURACY_METRICS else "error"


def units_table(pub: Published, runs: RunSet) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every reading of the same predictions on all test images, and nearness to the papers.

    Parameters
    ----------
    runs : RunSet
        One feature set and protocol (see :func:`paper_runs`).

    Returns
    -------
    (values, nearness) : tuple of pandas.DataFrame
        ``values``: one row per reading (:data:`UNIT_METRICS`, then their ``c1_`` versions),
        one column per variant (mean ± sd over seeds of ``metrics["all"][reading]``).
        ``nearness``: per error reading, the mean relative distance between a variant's value
        and its published average RMS (Table 2), over the variants that have one, nearest
        first. Accuracies are not errors and are left out of ``nearness``.
    """
    names = [*UNIT_METRICS, *[f"c1_{m}" for m in UNIT_METRICS]]
    cues = ordered_cues(pub, runs)
    rows = []
    dist: dict[str, list[float]] = {m: [] for m in names if _kind(m) == "error"}
    for m in names:
        row = {"Reading": m, "Kind": _kind(m)}
        for cue in cues:
            v = replicated_rms(runs, cue, "all", m)
            row[pub.label(cue)] = v.format(3)
            if m not in dist or not v.n:
                continue
            for paper in pub.papers:
                pv = pub.value(paper, 2, "average_rms", cue)
                if pv is not None:
                    dist[m].append(abs(relative_difference(v.mean, pv)))
        rows.append(row)
    near = [
        {
            "Reading": m,
            "Mean |relative distance| to published average RMS": (
                f"{100 * float(np.mean(d)):.1f}%" if d else MISSING
            ),
            "Variants compared": str(len(d)),
            "_key": float(np.mean(d)) if d else np.inf,
        }
        for m, d in dist.items()
    ]
    nearness = pd.DataFrame(near).sort_values("_key", kind="stable").drop(columns="_key")
    return pd.DataFrame(rows), nearness.reset_index(drop=True)


# ---------------------------------------------------------------------------- claims


def paper_claims(pub: Published) -> list[Claim]:
    """The claims the report checks, from ``published.yaml`` (``claims:``)."""
    return list(pub.claims)


def patch_count_column(metric: str) -> str:
    """The per-image patch count an RMS metric is pooled with (``c1_*``: the C1 patches).

    Raises
    ------
    ValueError
        If ``metric`` is not an RMS error (only those pool as a root of summed squares).
    """
    if not metric.removeprefix("c1_").startswith("rms_"):
        raise ValueError(f"{metric!r} is not an RMS error: claims compare pooled RMS errors")
    return "c1_n_patches" if metric.startswith("c1_") else "n_patches"


def paired_env(
    per_image: pd.DataFrame,
    a: str,
    b: str,
    env: str,
    metric: str = "rms_ln",
    seed: int = BOOTSTRAP_SEED,
    features: str | None = None,
    protocol: str = RANDOM,
    alpha: float = ALPHA,
) -> tuple[PairedResult | None, str]:
    """Paired comparison of ``a``'s and ``b``'s pooled RMS error on the images of ``env``, the
    image as the unit.

    Rows of ``per_image`` are first restricted to one feature set (None: the frame must hold
    one) and ``protocol``; a's and b's errors are paired on (split seed, stem); the difference
    is that of the RMS pooled over the test patches of the distinct images, each image's
    squared errors and patches averaged over the seeds that tested it (Table 1 averages each
    seed's pooled RMS instead); the bootstrap CI and
    the sign test run over the distinct images at level ``alpha``
    (:func:`replication.report.stats.paired_compare_pooled_rms`).

    Returns
    -------
    (result, how) : (PairedResult or None, str)
        None when no pair exists, or the runs have no per-image patch counts; ``how`` is the
        environment selection rule used.
    """
    weight = patch_count_column(metric)
    if per_image.empty or metric not in per_image:
        return None, "no per-image values"
    if weight not in per_image:
        return None, f"no per-image patch counts (`{weight}`)"
    df = per_image
    if "protocol" in df:
        df = df[df["protocol"] == protocol]
    if features is not None and "features" in df:
        df = df[df["features"] == features]
    mask, how = env_mask(df["category"], env)
    sub = df.loc[mask, ["cue", "seed", "stem", metric, weight]].copy()
    sub["seed"] = sub["seed"].astype("Int64").fillna(-1).astype(int)
    left = sub[sub["cue"] == a].drop(columns="cue")
    right = sub[sub["cue"] == b].drop(columns="cue")
    pairs = left.merge(right, on=["seed", "stem"], suffixes=("_a", "_b"))
    if pairs.empty:
        return None, how
    if not np.array_equal(pairs[f"{weight}_a"].to_numpy(), pairs[f"{weight}_b"].to_numpy()):
        raise ValueError(
            f"{a} and {b} count different patches on the same (seed, image): their runs did "
            "not score the same ground truth"
        )
    res = paired_compare_pooled_rms(
        pairs["stem"].astype(str).tolist(),
        pairs[f"{metric}_a"].to_numpy(dtype=float),
        pairs[f"{metric}_b"].to_numpy(dtype=float),
        pairs[f"{weight}_a"].to_numpy(dtype=float),
        n_resamples=BOOTSTRAP_RESAMPLES,
        confidence=1.0 - alpha,
        seed=seed,
    )
    return res, how


@dataclass(frozen=True)
class Comparison:
    """One environment comparison of an RMS claim: at :data:`ALPHA` and at the claim's
    Bonferroni level (``ALPHA / k``, k = the claim's comparisons; :func:`combine_verdicts`)."""

    env: str
    other: str
    result: PairedResult | None
    corrected: PairedResult | None
    how: str


def rms_claim_comparisons(
    pub: Published, claim: Claim, per_image: pd.DataFrame, features: str
) -> tuple[str, list[Comparison]]:
    """Verdict of an RMS claim and its comparisons: every paper environment against every
    other variant (the verdict's k), then the pooled set ``all`` (evidence only)."""
    envs = pub.papers[claim.paper]["environments"]
    k = len(envs) * len(claim.others)
    out = []
    for env in [*envs, "all"]:
        for other in claim.others:
            res, how = paired_env(per_image, claim.a, other, env, features=features)
            strict = None
            if res is not None and env != "all":
                strict = res if k == 1 else paired_env(
                    per_image, claim.a, other, env, features=features, alpha=ALPHA / k
                )[0]  # fmt: skip
            out.append(Comparison(env, other, res, strict, how))
    decided = [c for c in out if c.env != "all"]
    verdict = combine_verdicts([c.result for c in decided], [c.corrected for c in decided])
    return verdict, out


def _count_verdict(runs: RunSet, claim: Claim, pub: Published) -> tuple[str, str]:
    counts = {}
    for cue in (claim.a, *claim.others):
        c = sorted({r.n_features for r in runs.of(cue) if r.n_features is not None})
        counts[cue] = c[0] if len(c) == 1 else None
    shown = ", ".join(
        f"{pub.label(c)}: {n if n is not None else MISSING}" for c, n in counts.items()
    )
    if any(n is None for n in counts.values()):
        return INCONCLUSIVE, f"feature counts from the runs: {shown}"
    if claim.kind == "fewer_features":
        ok = all(counts[claim.a] < counts[o] for o in claim.others)
    else:
        ok = all(counts[c] == pub.value(claim.paper, 2, "n_features", c) for c in counts)
    return (SUPPORTED if ok else NOT_SUPPORTED), f"feature counts from the runs: {shown}"


def _time_verdict(
    benchmarks: list[Benchmark], claim: Claim, pub: Published, features: str
) -> tuple[str, str]:
    cues = (claim.a, *claim.others)
    found = paper_timings(pub, benchmarks, claim.paper, features)
    if found is None or not set(cues) <= set(found):
        have = {c: timing_for(benchmarks, c, None, features) for c in cues}
        shown = ", ".join(
            f"{pub.label(c)}: {'interleaved' if b and b.interleaved else b.name if b else 'none'}"
            for c, b in have.items()
        )
        return INCONCLUSIVE, (
            f"no interleaved timing of all of them with feature set {features} in one "
            f"benchmark run (found {shown}); `make bench-report` times them together"
        )
    a = found[claim.a]
    off = off_timing_rule(a)
    if off:
        return INCONCLUSIVE, (
            f"the interleaved timing ({a.file.name}) has {off}; the rule needs "
            f"{TIMING_ROUNDS} rounds of `time.{TIMING_CLOCK}` (rerun `make bench-report`)"
        )
    comps = {
        o: compare_timing_rounds(a.rounds_s, found[o].rounds_s, seed=BOOTSTRAP_SEED)
        for o in claim.others
    }
    k = len(comps)
    directions = [c.direction for c in comps.values()]
    # contradicted only at the Bonferroni level ALPHA / k (as the RMS claims: combine_verdicts)
    strict = comps if k == 1 else {
        o: compare_timing_rounds(a.rounds_s, found[o].rounds_s, seed=BOOTSTRAP_SEED,
                                 alpha=ALPHA / k)
        for o in claim.others
    }  # fmt: skip
    if any(c.direction == "a>b" for c in strict.values()):
        v = NOT_SUPPORTED
    elif all(d == "a<b" for d in directions):
        v = SUPPORTED
    else:
        v = INCONCLUSIVE
    shown = ", ".join(f"{pub.label(c)} {found[c].stats['median']:#.3g} s" for c in cues)
    per = "; ".join(
        f"against {pub.label(o)}: time ratio {c.ratio:.3f}, {c.reason}"
        + (f" ({strict[o].direction} at {ALPHA:g}/{k})" if k > 1 else "")
        for o, c in comps.items()
    )
    return v, (
        f"median per image ({a.measure}, {len(a.rounds_s)} interleaved rounds): {shown}; {per}"
    )


def _rms_verdict(
    pub: Published, claim: Claim, per_image: pd.DataFrame, features: str
) -> tuple[str, str, list[dict[str, str]]]:
    verdict, comps = rms_claim_comparisons(pub, claim, per_image, features)
    detail = [_detail_row(pub, claim, c, features) for c in comps]
    decided = [c for c in comps if c.env != "all"]
    k = len(decided)
    have = [c.result for c in decided if c.result is not None]
    n_bad = sum(r.direction == "a>b" for r in have)
    n_bad_strict = sum(c.corrected is not None and c.corrected.direction == "a>b" for c in decided)
    few = sorted(r.n for r in have if r.n < MIN_IMAGES)
    parts = [
        f"{sum(r.direction == 'a<b' for r in have)} of {k} environment comparisons show a<b "
        f"(CI below 0 and sign p < {ALPHA:g}, n >= {MIN_IMAGES})",
        f"{n_bad} show a>b" + (f" ({n_bad_strict} of them at {ALPHA:g}/{k})" if k > 1 else ""),
    ]
    if few:
        parts.append(f"{len(few)} too few images: n={', '.join(map(str, few))} < {MIN_IMAGES}")
    if split := sum(r.outcome == DISAGREE for r in have):
        parts.append(f"{split} CI and sign test disagree")
    if none := sum(r.outcome == NO_DIFFERENCE for r in have):
        parts.append(f"{none} show no difference")
    parts.append(f"{k - len(have)} without data")
    images = sorted({r.n for r in have})
    evidence = ", ".join(parts) + (
        f"; {', '.join(map(str, images))} distinct images per comparison" if images else ""
    )
    return verdict, evidence, detail


def claims_tables(
    pub: Published,
    runs: RunSet,
    per_image: pd.DataFrame,
    benchmarks: list[Benchmark],
    features: Sequence[str] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Verdict of every claim per feature set, the evidence, and the per-environment detail.

    Returns
    -------
    (summary, evidence, detail) : tuple of pandas.DataFrame
        ``summary``: Paper, Claim, one ``Verdict (<features>)`` column per feature set, Where
        claimed; indexed by claim id (``claim``). ``evidence``: one row per claim and feature
        set (Paper, Claim, Features, Verdict, Evidence). ``detail``: one row per RMS claim,
        feature set, environment and comparison: distinct images, (seed, image) pairs, mean
        difference, 95% bootstrap CI, images where each side is lower, sign-test p, and the
        comparison's decision (a<b, a>b, or why undecided:
        :data:`replication.report.stats.DECISION_RULE`). The pooled ``all`` row is evidence
        only, not part of the verdict.
    """
    fsets = list(features or feature_sets(runs))
    summary, evidence, detail = [], [], []
    for claim in paper_claims(pub):
        row: dict[str, str] = {"Paper": claim.paper, "Claim": claim.text}
        for fs in fsets:
            sel = paper_runs(runs, fs)
            if claim.kind == "rms_lower":
                verdict, ev, det = _rms_verdict(pub, claim, per_image, fs)
                detail += det
            elif claim.kind in ("fewer_features", "feature_counts"):
                verdict, ev = _count_verdict(sel, claim, pub)
            else:
                verdict, ev = _time_verdict(benchmarks, claim, pub, fs)
            row[f"Verdict ({fs})"] = verdict
            evidence.append({"Paper": claim.paper, "Claim": claim.text, "Features": fs,
                             "Verdict": verdict, "Evidence": ev})  # fmt: skip
        row["Where the paper claims it"] = claim.where
        summary.append(row)
    ids = pd.Index([c.id for c in paper_claims(pub)], name="claim")
    return pd.DataFrame(summary, index=ids), pd.DataFrame(evidence), pd.DataFrame(detail)


def verdicts_table(
    summary: pd.DataFrame, per_claim: dict[str, str] | None, features: str | None = None
) -> pd.DataFrame:
    """The report's first table: Paper, Claim and the verdict per feature set of each claim.

    Parameters
    ----------
    summary : pandas.DataFrame
        The ``summary`` of :func:`claims_tables` (indexed by claim id).
    per_claim : dict or None
        Claim id -> what the sensitivity study says of its verdict; None (not run) leaves the
        column ``Under every variation`` out. A claim the study does not name is ``missing``.
    features : str, optional
        The feature set the study varies from (named in the column: it does not speak for the
        other feature sets' verdicts).
    """
    top = summary.drop(columns="Where the paper claims it", errors="ignore")
    if per_claim is not None:
        col = "Under every variation" + (f" (of `{features}`)" if features else "")
        top = top.assign(**{col: [per_claim.get(i, MISSING) for i in top.index]})
    return top


def _detail_row(pub: Published, claim: Claim, c: Comparison, features: str) -> dict[str, str]:
    res = c.result
    row = {
        "Paper": claim.paper,
        "Features": features,
        "Environment": pub.env_label(c.env) + (" (evidence only)" if c.env == "all" else ""),
        "Comparison": f"{pub.label(claim.a)} − {pub.label(c.other)}",
        "Selection": c.how,
    }
    if res is None:
        row.update({"Images": "0", "(seed, image) pairs": "0", "Pooled RMS diff": MISSING,
                    "95% CI": MISSING, "Lower: a / b (images)": MISSING, "Sign p": MISSING,
                    "Decision": "no data", CORRECTED_COLUMN: MISSING})  # fmt: skip
        return row
    row.update(
        {
            "Images": str(res.n),
            "(seed, image) pairs": str(res.n_pairs),
            "Pooled RMS diff": f"{res.mean_diff:+.4f}",
            "95% CI": f"[{res.ci_low:+.4f}, {res.ci_high:+.4f}]",
            "Lower: a / b (images)": f"{res.n_a_lower} / {res.n_b_lower}",
            "Sign p": f"{res.p_sign:.2g}" if np.isfinite(res.p_sign) else MISSING,
            "Decision": res.reason,
            CORRECTED_COLUMN: "—" if c.corrected is None else c.corrected.direction,
        }
    )
    return row


# ---------------------------------------------------------------------------- coverage


def coverage_table(pub: Published, runs: RunSet) -> pd.DataFrame:
    """Per variant, feature set and protocol: seeds present and missing, feature count.

    Seeds missing are judged against every seed of the ``random`` runs; a ``train400_test134``
    run has no seed (one fixed split).
    """
    seeds = runs.select(protocol=RANDOM).seeds
    cues = [*pub.variants, *[c for c in runs.cues if c not in pub.variants]]
    rows = []
    for fs in runs.feature_sets or [DEFAULT_FEATURES]:
        for protocol in runs.protocols or [RANDOM]:
            sel = runs.select(features=fs, protocol=protocol)
            for cue in cues:
                have = sel.of(cue)
                counts = sorted({r.n_features for r in have if r.n_features is not None})
                if protocol == RANDOM:
                    got = sorted(r.seed for r in have if r.seed is not None)
                    miss = [s for s in seeds if s not in got]
                    present = ", ".join(map(str, got)) or "none"
                    missing = ", ".join(map(str, miss)) if have else "ALL (variant missing)"
                else:
                    present = "fixed split" if have else "none"
                    missing = "" if have else "ALL (variant missing)"
                rows.append(
                    {
                        "Variant": cue,
                        "Used by paper": ", ".join(pub.variants.get(cue, {}).get("papers", []))
                        or "-",
                        "Features": fs,
                        "Protocol": protocol,
                        "Seeds present": present,
                        "Seeds missing": missing,
                        "Feature count": ", ".join(map(str, counts)) or MISSING,
                    }
                )
    return pd.DataFrame(rows)


def paper_environments(pub: Published) -> list[str]:
    """Environments some paper table uses, in table order."""
    return list(dict.fromkeys(e for p in pub.papers.values() for e in p["environments"]))


def unused_labels(pub: Published, runs: RunSet) -> dict[str, int] | None:
    """Labels of the data set that no table of either paper uses -> images with that label.

    From ``metrics.json`` ``labels.environments`` (None when no run carries ``labels``).
    """
    labels = runs.labels()
    if labels is None:
        return None
    used = set(paper_environments(pub)) | {"all"}
    envs = labels.get("environments") or {}
    return {str(k): int(v) for k, v in envs.items() if str(k) not in used}


def environments_table(pub: Published, runs: RunSet, per_image: pd.DataFrame) -> pd.DataFrame:
    """Per environment (papers', the pooled set, then the data set's other labels).

    Columns: Environment, Name in runs, Used by (paper tables), Images in the data set
    (``labels``), In metrics.json, Test images per run, Per-image selection.
    """
    labels = runs.labels()
    counts = (labels or {}).get("environments") or {}
    paper_envs = paper_environments(pub)
    extra = [e for e in [*counts, *runs.environments()] if e not in (*paper_envs, "all")]
    envs = [*paper_envs, "all", *dict.fromkeys(extra)]
    present = set(runs.environments())
    rows = []
    for env in envs:
        n = [r.metrics.get(env, {}).get("n_images") for r in runs.runs if env in r.metrics]
        n = sorted({int(x) for x in n if x is not None})
        users = [p for p, info in pub.papers.items() if env in info["environments"]]
        how = ""
        if not per_image.empty and env in present:
            _, how = env_mask(per_image["category"], env)
        if labels is None:
            in_data = MISSING
        elif env == "all":
            in_data = str(sum(int(v) for v in counts.values())) if counts else MISSING
        else:
            in_data = str(counts.get(env, 0))
        rows.append(
            {
                "Environment": pub.env_label(env),
                "Name in runs": env,
                "Used by": (
                    "paper " + ", ".join(users)
                    if users
                    else ("pooled" if env == "all" else "no paper table")
                ),
                "Images in the data set": in_data,
                "In metrics.json": "yes" if env in present else MISSING,
                "Test images per run": ", ".join(map(str, n)) if n else MISSING,
                "Per-image selection": how,
            }
        )
    return pd.DataFrame(rows)


def unused_environment_table(pub: Published, runs: RunSet) -> pd.DataFrame:
    """The replicated rms_ln of the labels no paper table uses, per variant (one feature set)."""
    envs = sorted(
        {e for r in runs.runs for e in r.metrics} - set(paper_environments(pub)) - {"all"}
    )
    rows = []
    for env in envs:
        row = {"Environment": env}
        for cue in ordered_cues(pub, runs):
            row[pub.label(cue)] = replicated_rms(runs, cue, env).format(3)
        rows.append(row)
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------- Test134


#: The laser-grid readings of the Test134 section: (label, metric prefix). None of them is the
#: computation of a published row (those are the protocol blocks, :func:`benchmark_tables`).
TEST134_READINGS = (
    ("C1, pooled over grid patches (c1_*)", "c1_"),
    ("C1, per-image mean over the grid (grid_imgmean_c1_*)", "grid_imgmean_c1_"),
    ("no cap, per-image mean over the grid (grid_imgmean_*)", "grid_imgmean_"),
)


def benchmark_published_table(pub: Published) -> pd.DataFrame:
    """The published Train400 -> Test134 rows with their criterion, protocol and source."""
    rows = []
    for r in pub.test134:
        src = r.source.format()
        if r.criterion_source is not None:
            src += f"; criterion: {r.criterion_source.format()}"
        rows.append(
            {
                "Method": r.method,
                "Criterion": CRITERIA[r.criterion],
                "Ours scored by": _protocol_label(r),
                "rel": r.printed["rel"],
                "log10": r.printed["log10"],
                "rms (m)": r.printed["rms_m"],
                "Source": src + ("" if r.confirmed else " (NOT CONFIRMED)"),
                "Note": r.note,
            }
        )
    return pd.DataFrame(rows)


def _protocol_label(r: Any) -> str:
    return f"`{r.protocol}`" + (" (ASSUMED: the quoting source's reading)"
                                if r.protocol_assumed else "")  # fmt: skip


def _one(runs: RunSet, cue: str) -> Run | None:
    got = runs.of(cue)
    return got[0] if got else None


def run_protocols(r: Run) -> dict[str, dict[str, Any]] | None:
    """The ``protocols`` blocks of a run's ``metrics.json`` (None if it has none)."""
    return _read_protocols(str(r.path / "metrics.json"), r.mtime)


@lru_cache(maxsize=256)
def _read_protocols(path: str, mtime: float) -> dict[str, dict[str, Any]] | None:
    try:
        got = json.loads(Path(path).read_text(encoding="utf-8")).get("protocols")
    except (OSError, ValueError, AttributeError):
        return None
    return got if isinstance(got, dict) else None


def _triple(block: dict[str, Any] | None, key: str | None = None) -> str:
    """``rel / log10 / rms`` of a protocol block (or of its ``key`` sub-block)."""
    if block is None:
        return MISSING
    if not block.get("scored", True):
        return f"not scored ({block.get('reason', '?')})"
    b = block.get(key) if key else block
    if not isinstance(b, dict):
        return MISSING
    return " / ".join(
        _fmt(None if b.get(m) is None else float(b[m]), d)
        for m, d in (("rel", 3), ("log10", 3), ("rms_m", 2))
    )


def benchmark_tables(pub: Published, runs: RunSet) -> dict[str, pd.DataFrame]:
    """Per feature set, one row per published Test134 method: its published rel / log10 / rms
    and beside them every variant's run scored by that row's protocol (``metrics.json``
    ``protocols``), so a comparison reads across a row.

    *Grid floor* is the protocol's score of the ground-truth grid itself used as prediction
    (the best any per-cell predictor can get under it). Cells are ``rel / log10 / rms (m)``;
    ``missing`` when a run carries no block for the protocol.
    """
    t = runs.select(protocol=TEST134)
    out = {}
    for fs in t.feature_sets:
        sel = t.select(features=fs)
        cues = [c for c in ordered_cues(pub, sel) if _one(sel, c) is not None]
        blocks = {c: run_protocols(_one(sel, c)) for c in cues}
        rows = []
        for r in pub.test134:
            row = {
                "Published method": r.method,
                "Protocol": _protocol_label(r),
                "Published": " / ".join(r.printed[m] for m in ("rel", "log10", "rms_m")),
            }
            floors = {_triple((blocks[c] or {}).get(r.protocol), "oracle") for c in cues}
            row["Grid floor"] = " or ".join(sorted(floors)) if floors else MISSING
            for c in cues:
                row[pub.label(c)] = _triple((blocks[c] or {}).get(r.protocol))
            rows.append(row)
        out[fs] = pd.DataFrame(rows)
    return out


def benchmark_protocol_counts(runs: RunSet) -> pd.DataFrame:
    """What each protocol block counted: images (and whether the script's asserted count
    holds), pixels, map and grid size; one row per distinct record."""
    recs: dict[tuple, list[str]] = {}
    for r in runs.select(protocol=TEST134).runs:
        for name, b in (run_protocols(r) or {}).items():
            key = (name, b.get("n_images"), b.get("n_images_expected"),
                   b.get("images_as_expected"), b.get("n_pixels"), str(b.get("map_size")),
                   str(b.get("grid_shape")))  # fmt: skip
            recs.setdefault(key, []).append(r.name)
    rows = []
    for (name, n, exp, ok, pix, size, grid), who in sorted(recs.items(), key=lambda kv: str(kv[0])):
        rows.append({
            "Protocol": f"`{name}`",
            "Images": str(n),
            "Script asserts": MISSING if exp is None else str(exp),
            "As asserted": {True: "yes", False: "NO"}.get(ok, MISSING),
            "Pixels counted": str(pix),
            "Map": size, "Grid": grid,
            "Runs": f"{len(who)}",
        })  # fmt: skip
    return pd.DataFrame(rows)


def benchmark_table(pub: Published, runs: RunSet) -> pd.DataFrame:
    """Every variant's rel / log10 / rms (m) on the Test134 protocol read on the laser grid, per
    feature set (see :data:`TEST134_READINGS`). A key the run lacks is shown as ``missing``."""
    t = runs.select(protocol=TEST134)
    rows = []
    for fs in t.feature_sets:
        sel = t.select(features=fs)
        for cue in ordered_cues(pub, sel):
            r = _one(sel, cue)
            if r is None:
                continue
            for label, prefix in TEST134_READINGS:
                rows.append(
                    {
                        "Variant": pub.label(cue),
                        "Features": fs,
                        "Reading": label,
                        "rel": _fmt(r.metric("all", f"{prefix}rel"), 3),
                        "log10": _fmt(r.metric("all", f"{prefix}log10"), 3),
                        "rms (m)": _fmt(r.metric("all", f"{prefix}rms_m"), 2),
                        "Test images": str(r.n_test) if r.n_test is not None else MISSING,
                    }
                )
    return pd.DataFrame(rows)


def benchmark_delta_table(pub: Published, runs: RunSet) -> pd.DataFrame:
    """Threshold accuracies (pooled over patches, all and C1) of every Test134 run."""
    t = runs.select(protocol=TEST134)
    names = [*ACCURACY_METRICS, *[f"c1_{m}" for m in ACCURACY_METRICS]]
    rows = []
    for fs in t.feature_sets:
        sel = t.select(features=fs)
        for cue in ordered_cues(pub, sel):
            r = _one(sel, cue)
            if r is not None:
                row = {"Variant": pub.label(cue), "Features": fs}
                row.update({m: _fmt(r.metric("all", m), 3) for m in names})
                rows.append(row)
    return pd.DataFrame(rows)


def benchmark_split(runs: RunSet) -> list[dict[str, Any]]:
    """What each Test134 run's split record says: images used, expected, left out.

    Returns
    -------
    list of dict
        One per distinct record: ``runs`` (names), ``n_test``, ``test_expected`` (None when
        not real Make3D or unknown), ``left_out`` (list of {stem, reason}), ``missing`` (True
        when the runs carry no ``split`` record).
    """
    out: dict[str, dict[str, Any]] = {}
    for r in runs.select(protocol=TEST134).runs:
        sp = r.split
        rec = {
            "n_test": (sp or {}).get("n_test", r.n_test),
            "test_expected": (sp or {}).get("test_expected"),
            "left_out": list((sp or {}).get("left_out") or []),
            "missing": sp is None,
        }
        key = repr(sorted((k, repr(v)) for k, v in rec.items()))
        out.setdefault(key, {**rec, "runs": []})["runs"].append(r.name)
    return list(out.values())


# ---------------------------------------------------------------------------- contradictions


def contradictions_table(pub: Published) -> pd.DataFrame:
    """The recorded contradictions of both papers (Id, Paper, Kind, What, Cells)."""
    return pd.DataFrame(
        [
            {
                "Id": c.id,
                "Paper": c.paper,
                "Kind": c.kind,
                "What": c.text,
                "Cells": ", ".join(c.entries),
            }
            for c in pub.contradictions
        ]
    )
