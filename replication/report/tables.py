"""The report's tables: published vs replicated, claims, units, timing sources, missing runs.

Each ``*_table`` function returns a :class:`pandas.DataFrame` whose cells are already formatted
strings; :func:`markdown` renders one with tabulate (GitHub style). Every number in a cell comes
from the runs, the benchmarks or ``published.yaml``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from tabulate import tabulate

from replication.report.published import Published
from replication.report.runs import Benchmark, RunSet, env_mask, timing_for
from replication.report.stats import (
    INCONCLUSIVE,
    NOT_SUPPORTED,
    SUPPORTED,
    MeanSD,
    PairedResult,
    combine_verdicts,
    compare_timings,
    mean_sd,
    outside_tolerance,
    paired_compare,
    relative_difference,
)

MISSING = "missing"
#: Bootstrap resamples and seed of the paired comparisons.
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
#: Metrics of the unit side table, in display order.
UNIT_METRICS = ("rms_ln", "rms_log10", "log10", "rel", "rms_m")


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


def _flag(rep: MeanSD, published: float, tolerance: float) -> str:
    out = outside_tolerance(rep.mean if rep.n else float("nan"), published, tolerance)
    if out is None:
        return MISSING
    return f"OUTSIDE ±{100 * tolerance:g}%" if out else "ok"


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


# ---------------------------------------------------------------------------- Table 1 and 2


def ordered_cues(pub: Published, runs: RunSet) -> list[str]:
    """Variants present in the runs, in ``published.yaml`` order, unknown ones last."""
    present = set(runs.cues)
    return [c for c in pub.variants if c in present] + sorted(present - set(pub.variants))


def _speed(published_s: float, replicated_s: float) -> str:
    if not replicated_s > 0:
        return MISSING
    ratio = published_s / replicated_s
    return f"{ratio:.3g}x faster" if ratio >= 1 else f"{1 / ratio:.3g}x slower"


def replicated_rms(runs: RunSet, cue: str, env: str, metric: str = "rms_ln") -> MeanSD:
    """Mean +/- sd over split seeds of ``metrics[env][metric]`` of one variant."""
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


def table1(pub: Published, runs: RunSet, paper: str, tolerance: float) -> pd.DataFrame:
    """Paper's Table 1: RMS per environment (rows) and variant, published vs replicated."""
    info = pub.papers[paper]
    rows = []
    for env in info["environments"]:
        for cue in info["cues"]:
            e = _entry(pub, paper, 1, "rms", cue, env)
            if e is None:
                continue
            digits = max(3, int(e["decimals"]))
            rep = replicated_rms(runs, cue, env)
            rows.append(
                {
                    "Environment": pub.env_label(env),
                    "Variant": pub.label(cue),
                    "Published": e["printed"],
                    "Replicated (mean ± sd over seeds)": rep.format(digits),
                    "Difference": _diff_cell(rep, float(e["value"]), digits),
                    "Flag": _flag(rep, float(e["value"]), tolerance),
                    "Notes": _notes(pub, e["id"]),
                }
            )
    return pd.DataFrame(rows)


def timing_measure(benchmarks: list[Benchmark], cues: Sequence[str]) -> str | None:
    """The benchmark measure shared by all ``cues``: ``depth_map`` if all have it, else ``features``."""
    for m in ("depth_map", "features"):
        if all(timing_for(benchmarks, c, m) is not None for c in cues):
            return m
    return None


def table2(
    pub: Published, runs: RunSet, benchmarks: list[Benchmark], paper: str, tolerance: float
) -> pd.DataFrame:
    """Paper's Table 2: average RMS, feature count and computation time per variant."""
    info = pub.papers[paper]
    envs = info["environments"]
    measure = timing_measure(benchmarks, info["cues"])
    rows = []
    for cue in info["cues"]:
        label = pub.label(cue)
        e = _entry(pub, paper, 2, "average_rms", cue)
        if e is not None:
            digits = max(3, int(e["decimals"]))
            rep = replicated_average(runs, cue, envs)
            rows.append(
                {
                    "Parameter": "Average RMS error",
                    "Variant": label,
                    "Published": e["printed"],
                    "Replicated": rep.format(digits),
                    "Difference": _diff_cell(rep, float(e["value"]), digits),
                    "Flag": _flag(rep, float(e["value"]), tolerance),
                    "Notes": _notes(pub, e["id"]),
                }
            )
        e = _entry(pub, paper, 2, "n_features", cue)
        if e is not None:
            counts = sorted({r.n_features for r in runs.of(cue) if r.n_features is not None})
            if not counts:
                rep_s, diff, flag = MISSING, MISSING, MISSING
            else:
                rep_s = ", ".join(str(c) for c in counts)
                diff = ", ".join(f"{c - int(e['value']):+d}" for c in counts)
                flag = "ok" if counts == [int(e["value"])] else "MISMATCH"
            rows.append(
                {
                    "Parameter": "Set of features",
                    "Variant": label,
                    "Published": e["printed"],
                    "Replicated": rep_s,
                    "Difference": diff,
                    "Flag": flag,
                    "Notes": _notes(pub, e["id"]),
                }
            )
        e = _entry(pub, paper, 2, "time_s", cue)
        if e is not None:
            b = timing_for(benchmarks, cue, measure) if measure else timing_for(benchmarks, cue)
            med = b.stats.get("median") if b else None
            if med is None:
                rep_s, diff = MISSING, MISSING
            else:
                rep_s = f"{med:#.3g} s (median, {b.measure})"
                diff = _speed(float(e["value"]), med)
            rows.append(
                {
                    "Parameter": "Computation time (s)",
                    "Variant": label,
                    "Published": e["printed"],
                    "Replicated": rep_s,
                    "Difference": diff,
                    "Flag": "n/a (other machine)" if med is not None else MISSING,
                    "Notes": _notes(pub, e["id"]),
                }
            )
    return pd.DataFrame(rows)


def timing_sources_table(benchmarks: list[Benchmark], cues: Sequence[str]) -> pd.DataFrame:
    """Which benchmark, file, machine and commit each variant's time comes from."""
    rows = []
    for cue in cues:
        b = timing_for(benchmarks, cue)
        if b is None:
            rows.append({"Variant": cue, "Benchmark": MISSING})
            continue
        mi, ci = b.machine_info, b.commit_info
        cpu = mi.get("cpu") if isinstance(mi.get("cpu"), dict) else {}
        rows.append(
            {
                "Variant": cue,
                "Benchmark": b.name,
                "Measure": b.measure or "",
                "Median (s)": _fmt(b.stats.get("median"), 4),
                "IQR (s)": f"{_fmt(b.stats.get('q1'), 4)} to {_fmt(b.stats.get('q3'), 4)}",
                "Rounds": _fmt(b.stats.get("rounds"), 0),
                "CPU": str(cpu.get("brand_raw") or mi.get("processor") or mi.get("machine") or "?"),
                "Cores": str(cpu.get("count", "?")),
                "Python": str(mi.get("python_version", "?")),
                "System": f"{mi.get('system', '?')} {mi.get('release', '')}".strip(),
                "Commit": f"{str(ci.get('id', '?'))[:10]}{' (dirty)' if ci.get('dirty') else ''}",
                "When": b.datetime,
                "File": b.file.name,
            }
        )
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------- units


def units_table(pub: Published, runs: RunSet) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every error reading on all test images, and how near each comes to the published values.

    Returns
    -------
    (values, nearness) : tuple of pandas.DataFrame
        ``values``: one row per variant, columns the metrics of :data:`UNIT_METRICS` and their
        ``c1_`` versions (mean ± sd over seeds, environment ``all``). ``nearness``: per metric,
        the mean relative distance between a variant's value and its published average RMS
        (Table 2), over the variants that have one, sorted nearest first.
    """
    names = [m for m in UNIT_METRICS] + [f"c1_{m}" for m in UNIT_METRICS]
    rows = []
    dist: dict[str, list[float]] = {m: [] for m in names}
    for cue in ordered_cues(pub, runs):
        row = {"Variant": pub.label(cue)}
        for m in names:
            v = replicated_rms(runs, cue, "all", m)
            row[m] = v.format(3)
            for paper in pub.papers:
                pv = pub.value(paper, 2, "average_rms", cue)
                if pv is not None and v.n:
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


@dataclass(frozen=True)
class Claim:
    """A claim of a paper turned into a check.

    Attributes
    ----------
    paper : str
    kind : str
        ``rms_lower`` (a has lower RMS than each of ``others`` in every environment),
        ``faster`` (a is faster than each of ``others``), ``fewer_features`` (a has fewer
        features than each of ``others``), ``feature_counts`` (a and ``others`` have exactly the
        published feature counts).
    a : str
    others : tuple of str
    text : str
    """

    paper: str
    kind: str
    a: str
    others: tuple[str, ...]
    text: str


def paper_claims(pub: Published) -> list[Claim]:
    """The six claims the report checks, worded with the published numbers."""
    n_c = pub.value("000", 2, "n_features", "canny")
    n_nb = pub.value("000", 2, "n_features", "saxena_nb")
    return [
        Claim("000", "rms_lower", "canny", ("saxena_nb",),
              "Canny has a lower RMS error than Nevatia-Babu in every environment"),
        Claim("000", "feature_counts", "canny", ("saxena_nb",),
              f"Canny uses {n_c:.0f} features against Nevatia-Babu's {n_nb:.0f}"),
        Claim("000", "faster", "canny", ("saxena_nb",), "Canny is faster than Nevatia-Babu"),
        Claim("001", "rms_lower", "haze", ("texture_energy", "texture_gradient"),
              "Haze has the lowest RMS error in every environment"),
        Claim("001", "faster", "haze", ("texture_energy", "texture_gradient"),
              "Haze is the fastest cue"),
        Claim("001", "fewer_features", "haze", ("texture_energy", "texture_gradient"),
              "Haze uses the fewest features"),
    ]  # fmt: skip


def paired_env(
    per_image: pd.DataFrame,
    a: str,
    b: str,
    env: str,
    metric: str = "rms_ln",
    seed: int = BOOTSTRAP_SEED,
) -> tuple[PairedResult | None, str]:
    """Paired comparison of ``a`` vs ``b`` on the images of ``env``, pairing on (seed, stem).

    Returns
    -------
    (result, how) : (PairedResult or None, str)
        None when no pair exists; ``how`` is the environment selection rule used.
    """
    if per_image.empty or metric not in per_image:
        return None, "no per-image values"
    mask, how = env_mask(per_image["category"], env)
    sub = per_image.loc[mask, ["cue", "seed", "stem", metric]]
    left = sub[sub["cue"] == a].drop(columns="cue")
    right = sub[sub["cue"] == b].drop(columns="cue")
    pairs = left.merge(right, on=["seed", "stem"], suffixes=("_a", "_b"))
    if pairs.empty:
        return None, how
    res = paired_compare(
        pairs[f"{metric}_a"].to_numpy(),
        pairs[f"{metric}_b"].to_numpy(),
        n_resamples=BOOTSTRAP_RESAMPLES,
        seed=seed,
    )
    return res, how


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


def _time_verdict(benchmarks: list[Benchmark], claim: Claim, pub: Published) -> tuple[str, str]:
    cues = (claim.a, *claim.others)
    measure = timing_measure(benchmarks, cues)
    if measure is None:
        have = [c for c in cues if timing_for(benchmarks, c) is not None]
        return INCONCLUSIVE, f"no common benchmark measure (timed: {', '.join(have) or 'none'})"
    stats = {c: timing_for(benchmarks, c, measure).stats for c in cues}
    verdicts = [compare_timings(stats[claim.a], stats[o]) for o in claim.others]
    if NOT_SUPPORTED in verdicts:
        v = NOT_SUPPORTED
    elif all(x == SUPPORTED for x in verdicts):
        v = SUPPORTED
    else:
        v = INCONCLUSIVE
    shown = ", ".join(f"{pub.label(c)} {stats[c]['median']:#.3g} s" for c in cues)
    return v, f"median per image ({measure}): {shown}; IQRs must not overlap"


def claims_tables(
    pub: Published, runs: RunSet, per_image: pd.DataFrame, benchmarks: list[Benchmark]
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Verdict of every claim, and the per-environment evidence of the RMS claims.

    Returns
    -------
    (summary, detail) : tuple of pandas.DataFrame
        ``summary``: Paper, Claim, Verdict, Evidence. ``detail``: one row per RMS claim,
        environment and comparison: pairs, mean difference, 95% bootstrap CI, images where each
        side is lower, sign-test p. The pooled ``all`` row is evidence only, not part of the
        verdict.
    """
    summary, detail = [], []
    for claim in paper_claims(pub):
        if claim.kind == "rms_lower":
            envs = pub.papers[claim.paper]["environments"]
            results: list[PairedResult | None] = []
            for env in [*envs, "all"]:
                for other in claim.others:
                    res, how = paired_env(per_image, claim.a, other, env)
                    if env != "all":
                        results.append(res)
                    detail.append(_detail_row(pub, claim, other, env, res, how))
            verdict = combine_verdicts(results)
            n_ok = sum(r is not None and r.direction == "a<b" for r in results)
            n_bad = sum(r is not None and r.direction == "a>b" for r in results)
            n_none = sum(r is None for r in results)
            evidence = (
                f"{n_ok} of {len(results)} environment comparisons have a 95% CI below 0, "
                f"{n_bad} above 0, {n_none} without data"
            )
        elif claim.kind in ("fewer_features", "feature_counts"):
            verdict, evidence = _count_verdict(runs, claim, pub)
        else:
            verdict, evidence = _time_verdict(benchmarks, claim, pub)
        summary.append(
            {"Paper": claim.paper, "Claim": claim.text, "Verdict": verdict, "Evidence": evidence}
        )
    return pd.DataFrame(summary), pd.DataFrame(detail)


def _detail_row(
    pub: Published, claim: Claim, other: str, env: str, res: PairedResult | None, how: str
) -> dict[str, str]:
    row = {
        "Paper": claim.paper,
        "Environment": pub.env_label(env) + (" (evidence only)" if env == "all" else ""),
        "Comparison": f"{pub.label(claim.a)} − {pub.label(other)}",
        "Images": how,
    }
    if res is None:
        row.update({"Pairs": "0", "Mean diff": MISSING, "95% CI": MISSING, "Lower: a / b": MISSING,
                    "Sign p": MISSING})  # fmt: skip
        return row
    row.update(
        {
            "Pairs": str(res.n),
            "Mean diff": f"{res.mean_diff:+.4f}",
            "95% CI": f"[{res.ci_low:+.4f}, {res.ci_high:+.4f}]",
            "Lower: a / b": f"{res.n_a_lower} / {res.n_b_lower}",
            "Sign p": f"{res.p_sign:.2g}" if np.isfinite(res.p_sign) else MISSING,
        }
    )
    return row


# ---------------------------------------------------------------------------- coverage


def coverage_table(pub: Published, runs: RunSet) -> pd.DataFrame:
    """Per known variant: seeds present, seeds missing (against all seeds seen), feature count."""
    seeds = runs.seeds
    rows = []
    for cue in [*pub.variants, *[c for c in runs.cues if c not in pub.variants]]:
        have = sorted(r.seed for r in runs.of(cue))
        miss = [s for s in seeds if s not in have]
        counts = sorted({r.n_features for r in runs.of(cue) if r.n_features is not None})
        rows.append(
            {
                "Variant": cue,
                "Used by paper": ", ".join(pub.variants.get(cue, {}).get("papers", [])) or "-",
                "Seeds present": ", ".join(map(str, have)) or "none",
                "Seeds missing": ", ".join(map(str, miss)) if have else "ALL (variant missing)",
                "Features": ", ".join(map(str, counts)) or MISSING,
            }
        )
    return pd.DataFrame(rows)


def environments_table(pub: Published, runs: RunSet, per_image: pd.DataFrame) -> pd.DataFrame:
    """Per environment of either paper: present in the runs' metrics?, test images per seed."""
    envs = [*dict.fromkeys(e for p in pub.papers.values() for e in p["environments"]), "all"]
    present = set(runs.environments())
    rows = []
    for env in envs:
        n = [r.metrics.get(env, {}).get("n_images") for r in runs.runs if env in r.metrics]
        n = sorted({int(x) for x in n if x is not None})
        how = ""
        if not per_image.empty:
            _, how = env_mask(per_image["category"], env)
        rows.append(
            {
                "Environment": pub.env_label(env),
                "Name in runs": env,
                "In metrics.json": "yes" if env in present else MISSING,
                "Test images per run": ", ".join(map(str, n)) if n else MISSING,
                "Per-image selection": how if env in present else "",
            }
        )
    return pd.DataFrame(rows)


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


def contradictions_list(pub: Published) -> list[str]:
    """The recorded contradictions as markdown bullet items (too long for a table)."""
    return [
        f"- **{c.id}** (paper {c.paper}, {c.kind.replace('_', ' ')}): {c.text} "
        f"Cells: {', '.join(f'`{e}`' for e in c.entries)}."
        for c in pub.contradictions
    ]
