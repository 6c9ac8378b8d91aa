"""Assemble ``REPORT.md``: read the runs, benchmarks and published numbers, write tables+figures.

Entry point: :func:`build_report` (``python -m replication report``). The document itself
(headings, prose, section order) is one Jinja2 template, ``templates/report.md.j2``;
:func:`report_context` computes what it shows (tables as markdown via
:func:`replication.report.tables.markdown`, numbers, short phrases) and :func:`render_report`
fills it in. The report's second line is machine-readable, ``<!-- replication:
commit=<40 hex or unknown> dirty=<true|false|unknown> -->``; :func:`report_commit` reads it back.
"""

from __future__ import annotations

import functools
import os
import re
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jinja2
import numpy as np
import pandas as pd

from replication.errors import DataError
from replication.report import figures, stats, tables
from replication.report.published import Published, load_published
from replication.report.runs import (
    RANDOM,
    TEST134,
    Benchmark,
    RunSet,
    TimingSpan,
    load_benchmarks,
    load_runs,
    per_image_frame,
    timing_spans,
)

if TYPE_CHECKING:  # written beside this module; only its result is passed in
    from replication.report.sensitivity import SensitivityResult

#: Sections of the resolved config shown in the settings table (the settings the papers leave
#: open).
CONFIG_SECTIONS = ("features", "model")
#: The machine-readable provenance line (second line of the report).
COMMIT_LINE = "<!-- replication: commit={commit} dirty={dirty} -->"
COMMIT_RE = re.compile(r"<!--\s*replication:\s*commit=(?P<commit>\S+)\s+dirty=(?P<dirty>\S+)\s*-->")
_HEX40 = re.compile(r"^[0-9a-f]{40}$")
#: How many stems a list in the report names before it says "and N more".
LIST_LIMIT = 40
#: How many published cells the summary names as farthest from the replication.
DIVERGENCES = 5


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
    if not seen:
        return "missing"
    return seen[0] if len(seen) == 1 else "varies: " + "; ".join(seen)


def _names(items: list[str], limit: int = LIST_LIMIT) -> str:
    shown = ", ".join(f"`{s}`" for s in items[:limit])
    return shown + (f" and {len(items) - limit} more" if len(items) > limit else "")


# ---------------------------------------------------------------------------- provenance


@dataclass
class Provenance:
    """What the runs' ``provenance.json`` files say, gathered over every run.

    Attributes
    ----------
    commits : dict
        Commit (40 hex, or None when unknown) -> names of the runs made from it.
    dirty : dict
        Dirty flag (True, False or None) -> number of runs.
    versions : dict
        Package -> distinct versions seen (``lock_sha256`` excluded).
    locks : list of str or None
        Distinct ``versions.lock_sha256`` values.
    machines : list of dict
        Distinct ``machine`` records.
    without : list of str
        Runs without a readable ``provenance.json``.
    """

    commits: dict[str | None, list[str]] = field(default_factory=dict)
    dirty: dict[bool | None, int] = field(default_factory=dict)
    versions: dict[str, list[str]] = field(default_factory=dict)
    locks: list[str | None] = field(default_factory=list)
    machines: list[dict[str, Any]] = field(default_factory=list)
    without: list[str] = field(default_factory=list)

    @property
    def commit(self) -> str | None:
        """The one commit every run was made from, or None (unknown, or runs disagree)."""
        if len(self.commits) == 1:
            (c,) = self.commits
            return c
        return None

    @property
    def is_dirty(self) -> bool | None:
        """True if any run was made from a dirty tree, False if every run's tree was clean."""
        if True in self.dirty:
            return True
        if self.dirty and set(self.dirty) == {False} and not self.without:
            return False
        return None

    def line(self) -> str:
        """The machine-readable line :func:`report_commit` reads back."""
        dirty = {True: "true", False: "false", None: "unknown"}[self.is_dirty]
        return COMMIT_LINE.format(commit=self.commit or "unknown", dirty=dirty)


def _commit(value: Any) -> str | None:
    s = str(value).strip().lower() if isinstance(value, str) else ""
    return s if _HEX40.match(s) else None


def gather_provenance(runs: RunSet) -> Provenance:
    """Collect commit, dirty flag, versions, lock hash and machine of every run."""
    p = Provenance()
    for r in runs.runs:
        prov = r.provenance
        if not prov:
            p.without.append(r.name)
            p.commits.setdefault(None, []).append(r.name)
            continue
        git = prov.get("git") if isinstance(prov.get("git"), dict) else {}
        p.commits.setdefault(_commit(git.get("commit")), []).append(r.name)
        d = git.get("dirty")
        d = d if isinstance(d, bool) else None
        p.dirty[d] = p.dirty.get(d, 0) + 1
        versions = prov.get("versions") if isinstance(prov.get("versions"), dict) else {}
        for k, v in versions.items():
            if k == "lock_sha256":
                continue
            seen = p.versions.setdefault(str(k), [])
            if str(v) not in seen:
                seen.append(str(v))
        lock = versions.get("lock_sha256")
        if lock not in p.locks:
            p.locks.append(lock)
        machine = prov.get("machine") if isinstance(prov.get("machine"), dict) else None
        if machine is not None and machine not in p.machines:
            p.machines.append(machine)
    return p


def report_commit(path: Path) -> tuple[str | None, bool | None]:
    """Read the commit and dirty flag back from a report's machine-readable line.

    Parameters
    ----------
    path : Path
        A ``REPORT.md`` written by :func:`build_report`.

    Returns
    -------
    (commit, dirty) : (str or None, bool or None)
        The full 40-hex commit (None for ``unknown``, a malformed value, or a report without
        the line) and the dirty flag (None for ``unknown``).

    Raises
    ------
    DataError
        If the file cannot be read.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read the report ({exc})") from exc
    m = COMMIT_RE.search(text)
    if m is None:
        return None, None
    dirty = {"true": True, "false": False}.get(m["dirty"].lower())
    return _commit(m["commit"]), dirty


# ---------------------------------------------------------------------------- settings


def settings_table(runs: RunSet) -> pd.DataFrame:
    """The ``features`` and ``model`` settings of the runs' resolved config, per feature set.

    One row per key, one column per feature set; a key whose value differs between the runs of
    one feature set lists every value seen; ``Differs`` marks keys whose value is not the same
    for every feature set.
    """
    fsets = runs.feature_sets
    flat: dict[str, list[dict[str, Any]]] = {fs: [] for fs in fsets}
    for r in runs.runs:
        if r.config is None:
            continue
        f: dict[str, Any] = {}
        for section in CONFIG_SECTIONS:
            if section in r.config:
                f.update(_flatten(r.config[section], section))
        flat[r.features].append(f)
    keys = list(dict.fromkeys(k for fs in fsets for f in flat[fs] for k in f))
    rows = []
    for k in keys:
        row = {"Setting": k}
        for fs in fsets:
            row[fs] = _distinct(f.get(k) for f in flat[fs]) if flat[fs] else "missing"
        if len(fsets) > 1:
            row["Differs"] = "yes" if len({row[fs] for fs in fsets}) > 1 else ""
        rows.append(row)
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


def _settings_ids(runs: RunSet) -> str:
    """``features / protocol: `id``` of every group of runs (one id each: load_runs checks)."""
    groups = [(fs, p, runs.select(features=fs, protocol=p).runs)
              for fs in runs.feature_sets for p in runs.protocols]  # fmt: skip
    return "; ".join(
        f"{fs} / {p}: `{_distinct(r.settings for r in sel)}`" for fs, p, sel in groups if sel
    )


# ---------------------------------------------------------------------------- the template

#: The report's template, in ``templates/`` next to this module (package data).
TEMPLATE = "report.md.j2"


def anchor(title: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", title.strip().lower()).replace(" ", "-")


@functools.lru_cache(maxsize=1)
def template_environment() -> jinja2.Environment:
    """The Jinja2 environment of the report's template (undefined names are errors)."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(Path(__file__).parent / "templates"),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
    env.filters["anchor"] = anchor
    env.filters["code"] = lambda text: f"`{text}`"
    return env


def render_report(context: dict[str, Any]) -> str:
    """Render :data:`TEMPLATE` with ``context``.

    Parameters
    ----------
    context : dict
        What :func:`report_context` returns, plus ``elapsed`` (seconds, formatted) and
        ``no_benchmarks_folder`` (the default folder's path when it is absent, else None).

    Raises
    ------
    jinja2.UndefinedError
        If the template uses a name, key or attribute the context lacks.
    """
    return template_environment().get_template(TEMPLATE).render(context)


# ---------------------------------------------------------------------------- context


def _provenance_context(prov: Provenance) -> dict[str, Any]:
    """Run count, lock hash phrase and package-version table of the provenance section."""
    locks = [x for x in prov.locks if x]
    lock = ", ".join(f"`{x}`" for x in locks) if locks else "missing"
    versions = None
    if prov.versions:
        rows = [
            {"Package": k, "Version": "; ".join("missing" if v == "None" else v for v in vs)}
            for k, vs in prov.versions.items()
        ]
        versions = tables.markdown(pd.DataFrame(rows))
    return {
        "n_runs": sum(len(v) for v in prov.commits.values()),
        "lock": ("varies: " if len(locks) > 1 else "") + lock,
        "versions": versions,
    }


def _split_counts(sel: RunSet) -> dict[str, str] | None:
    """``n_train`` and ``n_test`` of a protocol's runs (None without runs)."""
    if not sel.runs:
        return None
    return {
        "n_train": _distinct(r.n_train for r in sel.runs),
        "n_test": _distinct(r.n_test for r in sel.runs),
    }


def _random_gaps(runs: RunSet, pub: Published) -> list[str]:
    """``variant / features (seeds)`` of every ``random`` run that is missing."""
    seeds = runs.select(protocol=RANDOM).seeds
    gaps = []
    for fs in runs.feature_sets:
        sel = runs.select(features=fs, protocol=RANDOM)
        for cue in pub.variants:
            have = {r.seed for r in sel.of(cue)}
            if not have:
                gaps.append(f"{cue} / {fs} (every seed)")
            elif missing := [s for s in seeds if s not in have]:
                gaps.append(f"{cue} / {fs} (seed {', '.join(map(str, missing))})")
    return gaps


def _data_context(runs: RunSet, pub: Published) -> dict[str, Any]:
    """Data set, protocols, feature sets, missing runs and the settings table."""
    datasets = sorted({str(r.dataset) for r in runs.runs})
    rnd = _split_counts(runs.select(protocol=RANDOM))
    t134 = _split_counts(runs.select(protocol=TEST134))
    protocols = []
    if rnd is not None:
        rnd["seeds"] = ", ".join(map(str, runs.select(protocol=RANDOM).seeds))
        protocols.append(f"`{RANDOM}` (the papers', split seeds {rnd['seeds'] or 'none'})")
    if t134 is not None:
        protocols.append(f"`{TEST134}` (Train400 -> Test134)")
    st = settings_table(runs)
    return {
        "datasets": datasets,
        "roots": sorted({str(r.dataset_root) for r in runs.runs}),
        "fingerprints": sorted({str(r.fingerprint) for r in runs.runs}),
        "synthetic": "synthetic" in datasets,
        "random": rnd,
        "test134": t134,
        "protocols": protocols,
        "feature_sets": ", ".join(f"`{f}`" for f in runs.feature_sets),
        "target": _distinct(r.target for r in runs.runs),
        "n_runs": len(runs.runs),
        "settings_ids": _settings_ids(runs),
        "gaps": _random_gaps(runs, pub),
        "ignored": runs.ignored,
        "absent": ", ".join(f"`{k}` ({n})" for k, n in runs.absent().items()),
        "settings": tables.markdown(st) if not st.empty else None,
    }


def _labels_record(pub: Published, runs: RunSet) -> dict[str, Any] | None:
    """What the runs' ``labels`` record says (None when no run carries one)."""
    labels = runs.labels()
    if labels is None:
        return None
    unused = tables.unused_labels(pub, runs) or {}
    unl = [str(s) for s in labels.get("unlabelled") or []]
    return {
        "labelled": labels.get("labelled"),
        "unused": ", ".join(f"`{k}` ({v} image{'' if v == 1 else 's'})" for k, v in unused.items()),
        "n_unlabelled": len(unl),
        "unlabelled": _names(unl),
    }


def _labels_context(pub: Published, runs: RunSet, per_image: pd.DataFrame) -> dict[str, Any]:
    """Environments table, labels record, data-set warnings, environments no paper uses."""
    sel = tables.paper_runs(runs, tables.primary_features(runs))
    extra = tables.unused_environment_table(pub, sel)
    return {
        "environments": tables.markdown(tables.environments_table(pub, runs, per_image)),
        "record": _labels_record(pub, runs),
        "warnings": runs.warnings(),
        "warnings_absent": "warnings" in runs.absent(),
        "unused_environments": None if extra.empty else tables.markdown(extra),
    }


def _papers_context(
    pub: Published, runs: RunSet, benches: list[Benchmark], tolerance: float, fsets: list[str]
) -> list[dict[str, str]]:
    """Title, authors and the Tables 1 and 2 of each paper."""
    return [
        {
            "id": paper,
            "title": info["title"],
            "authors": info.get("authors", "?"),
            "table1": tables.markdown(tables.table1(pub, runs, paper, tolerance, fsets)),
            "table2": tables.markdown(tables.table2(pub, runs, benches, paper, tolerance, fsets)),
        }
        for paper, info in pub.papers.items()
    ]


def _split_record(rec: dict[str, Any]) -> dict[str, Any]:
    """One Test134 split record: who, images used and expected, the images left out."""
    names = rec["runs"]
    left = rec["left_out"]
    shown = "; ".join(f"`{x.get('stem')}` ({x.get('reason')})" for x in left[:LIST_LIMIT])
    if len(left) > LIST_LIMIT:
        shown += f"; and {len(left) - LIST_LIMIT} more"
    return {
        "who": names[0] + (f" and {len(names) - 1} more" if len(names) > 1 else ""),
        "n_test": rec["n_test"],
        "expected": rec["test_expected"],
        "left_out": shown,
        "missing": rec["missing"],
    }


def _test134_context(pub: Published, runs: RunSet) -> dict[str, Any] | None:
    """The Test134 section's tables (None without ``train400_test134`` runs)."""
    t134 = runs.select(protocol=TEST134)
    if not t134.runs:
        return None
    counts = tables.benchmark_protocol_counts(runs)
    return {
        "published": tables.markdown(tables.benchmark_published_table(pub)),
        "synthetic": "synthetic" in {str(r.dataset) for r in t134.runs},
        "splits": [_split_record(rec) for rec in tables.benchmark_split(runs)],
        "scored": {
            fs: tables.markdown(df) for fs, df in tables.benchmark_tables(pub, runs).items()
        },
        "counts": tables.markdown(counts) if len(counts) else None,
        "readings": tables.markdown(tables.benchmark_table(pub, runs)),
        "deltas": tables.markdown(tables.benchmark_delta_table(pub, runs)),
    }


def _timing_context(
    pub: Published,
    benches: list[Benchmark],
    main: RunSet,
    fixed: RunSet,
    spans: Sequence[TimingSpan] | None = None,
) -> dict[str, Any]:
    """Where each time comes from, other benchmarks, and the runs' own stage times (the
    papers' protocol, and the Train400 -> Test134 runs, which also score the published
    protocols)."""
    cues = list(dict.fromkeys(c for p in pub.papers.values() for c in p["cues"]))
    stt = stage_timing_table(pub, main)
    fixed_stt = stage_timing_table(pub, fixed) if fixed.runs else None
    return {
        "stages_test134": tables.markdown(fixed_stt)
        if fixed_stt is not None and len(fixed_stt.columns) > 1
        else None,
        "sources": tables.markdown(tables.timing_sources_table(benches, cues, pub, spans))
        if benches
        else None,
        "other": sorted({b.measure or "?" for b in benches if b.cue is None}),
        "stages": tables.markdown(stt) if len(stt.columns) > 1 else None,
    }


def _short_commit(b: Benchmark) -> str:
    c = (b.commit_info or {}).get("id") or "?"
    return c[:12] + (" (dirty)" if (b.commit_info or {}).get("dirty") else "")


def _seconds(extra: dict[str, Any], key: str, digits: int = 1) -> str:
    return f"{float(extra.get(key, float('nan'))):.{digits}f}"


def _stages_context(stages: list[Benchmark]) -> dict[str, Any] | None:
    """The ``make replicate`` stage times (None when no stage was timed)."""
    if not stages:
        return None
    rows = [
        {
            "Stage": b.extra.get("stage", b.name),
            "Wall (s)": f"{b.stats.get('median', float('nan')):.1f}",
            "CPU (s)": _seconds(b.extra, "cpu_s"),
        }
        for b in stages
    ]
    total = sum(b.stats.get("median", 0.0) for b in stages)
    rows.append({"Stage": "**total of these**", "Wall (s)": f"**{total:.1f}**", "CPU (s)": ""})
    b0 = stages[0]
    return {
        "when": b0.datetime,
        "commit": _short_commit(b0),
        "cores": (b0.machine_info.get("cpu") or {}).get("count", "?"),
        "table": tables.markdown(pd.DataFrame(rows)),
        # `make replicate` writes the report before its report stage is timed
        "without_report": all(b.extra.get("stage") != "report" for b in stages),
    }


def _floors_table(benches: list[Benchmark]) -> str | None:
    """Each stage timed on its own beside its floor, measured in the same benchmark run.

    ``prepare`` (``make bench-prepare``) against the GEMM its normal equations need; the papers'
    sweep (``make bench-study``) against one 646-feature run; a Hydra job that does nothing
    (``make bench-jobs``) against its target. None when none of them has been run.
    """

    def source(b: Benchmark, target: str) -> str:
        return f"`make {target}`, {b.datetime[:16]}, commit {_short_commit(b)}"

    rows = []
    for b in benches:
        x = b.extra
        if b.measure == "prepare":
            passes = sum(x.get("passes") or [])
            # the memory of prepare and its worker processes together, when it was measured so
            peak = (
                f"peak memory with its worker processes {_seconds(x, 'peak_rss_gb', 2)} GB, "
                f"main process RSS {_seconds(x, 'main_peak_rss_gb', 2)} GB"
                if "main_peak_rss_gb" in x
                else f"peak RSS {_seconds(x, 'peak_rss_gb', 2)} GB"
            )
            over = x.get("peak_rss_gb", 0) > x.get("target_peak_rss_gb", float("inf"))
            peak += " (**over its target**)" if over else ""
            rows.append(
                {
                    "What": f"prepare of `{x.get('experiments', '?')}`: features cached, normal "
                    f"equations cold, on `{x.get('dataset_root', '?')}` ({peak}, target <= "
                    f"{x.get('target_peak_rss_gb', '?')} GB)",
                    "Time (s)": _seconds(x, "prepare_s"),
                    "Floor (s)": f"{_seconds(x, 'gemm_floor_s')}: the GEMM of one image's "
                    f"per-row products ({x.get('width', '?')} columns, one core, batched "
                    f"`np.matmul`) {_seconds(x, 'gemm_image_s', 3)} s x {passes} image passes "
                    f"/ {x.get('cores', '?')} cores",
                    "x floor": _seconds(x, "ratio", 2),
                    "Target": f"<= {x.get('target_ratio', '?')} x",
                    "Source": source(b, "bench-prepare"),
                }
            )
        elif b.measure == "study":
            rows.append(
                {
                    "What": f"the papers' sweep: prepare {_seconds(x, 'prepare_s')} s + "
                    f"{x.get('n_runs', '?')} jobs {_seconds(x, 'jobs_s')} s, Grams cold",
                    "Time (s)": _seconds(x, "sweep_s"),
                    "Floor (s)": f"{_seconds(x, 'single_run_s')}: one 646-feature run",
                    "x floor": _seconds(x, "ratio", 2),
                    "Target": f"<= {x.get('target_ratio', '?')} x",
                    "Source": source(b, "bench-study"),
                }
            )
        elif b.measure == "hydra_job":
            rows.append(
                {
                    "What": f"wall time per Hydra job that does nothing, launcher "
                    f"`{x.get('launcher')}` running {x.get('parallel', '?')} at a time: "
                    f"({_seconds(x, 'sweep_s', 2)} s for {x.get('n_jobs', '?')} jobs - "
                    f"{_seconds(x, 'one_job_s', 2)} s for 1) / {int(x.get('n_jobs', 2)) - 1}",
                    "Time (s)": _seconds(x, "per_job_s", 3),
                    "Floor (s)": "",
                    "x floor": "",
                    "Target": f"<= {x.get('target_per_job_s', '?')} s",
                    "Source": source(b, "bench-jobs"),
                }
            )
    return tables.markdown(pd.DataFrame(rows)) if rows else None


def _study_context(benches: list[Benchmark]) -> dict[str, Any]:
    """The whole study's cost: ``make replicate`` stage times, and stages beside their floors."""
    stages = sorted(
        (b for b in benches if b.measure == "replicate_stage"),
        key=lambda b: (b.extra.get("order", 0), b.name),
    )
    return {"stages": _stages_context(stages), "floors": _floors_table(benches)}


def _claims_context(
    pub: Published,
    runs: RunSet,
    per_image: pd.DataFrame,
    benches: list[Benchmark],
    fsets: list[str],
    sensitivity: SensitivityResult | None,
) -> dict[str, Any]:
    """The claims tables (the summary's verdicts too) and the numbers of the method paragraph."""
    summary, evidence, detail = tables.claims_tables(pub, runs, per_image, benches, fsets)
    per_claim = None if sensitivity is None else sensitivity.per_claim
    varied = None if sensitivity is None else sensitivity.features
    return {
        "verdicts": tables.markdown(tables.verdicts_table(summary, per_claim, varied)),
        "confidence": f"{100 * (1 - stats.ALPHA):g}",
        "resamples": tables.BOOTSTRAP_RESAMPLES,
        "seed": tables.BOOTSTRAP_SEED,
        "decision_rule": stats.DECISION_RULE,
        "claim_rule": stats.CLAIM_RULE,
        "alpha": f"{stats.ALPHA:g}",
        "corrected_column": tables.CORRECTED_COLUMN,
        "timing_rule": stats.TIMING_RULE,
        "summary": tables.markdown(summary),
        "evidence": tables.markdown(evidence),
        "detail": tables.markdown(detail),
    }


def _units_context(pub: Published, runs: RunSet, fsets: list[str]) -> list[dict[str, str]]:
    """Per feature set, every error reading and its distance from the published averages."""
    out = []
    for fs in fsets:
        values, nearness = tables.units_table(pub, tables.paper_runs(runs, fs))
        out.append(
            {
                "features": fs,
                "table": tables.markdown(values),
                "nearness": tables.markdown(nearness),
            }
        )
    return out


def _summary_context(pub: Published, runs: RunSet, primary: str) -> dict[str, Any]:
    """The published cells farthest from the replication (the claims come from ``claims``)."""
    div = tables.largest_divergences(pub, runs, primary, n=DIVERGENCES)
    return {
        "divergences": None if div.empty else tables.markdown(div),
        "n_divergences": len(div),
        "min_images": stats.MIN_IMAGES,
    }


def _figures_context(
    pub: Published, main: RunSet, per_image: pd.DataFrame, out: Path
) -> dict[str, Any]:
    """Draw the example depth maps and per-row curves of one feature set's ``random`` runs."""
    labels = {c: pub.label(c) for c in [*pub.variants, *main.cues]}
    fig_dir = out.parent / "figures"
    seed0 = 0 if 0 in main.seeds else (main.seeds[0] if main.seeds else 0)
    cues = tables.ordered_cues(pub, main)
    examples, notes = figures.example_figures(
        main, per_image, labels, fig_dir, variants=cues, seed=seed0
    )
    row_fig, row_notes = figures.per_row_figures(main, labels, fig_dir, variants=cues)
    return {
        "features": main.runs[0].features if main.runs else "default",
        "seed": seed0,
        "examples": [
            {
                "environment": ex.environment,
                "stem": ex.stem,
                "path": _rel(ex.path, out.parent),
                "label": pub.env_label(ex.environment),
                "photo": ex.photo,
                "variants": ", ".join(labels.get(v, v) for v in ex.variants),
            }
            for ex in examples
        ],
        "per_row": None if row_fig is None else _rel(row_fig, out.parent),
        "notes": [*notes, *row_notes],
    }


def _load_benches(benchmarks: Path | None, out: Path) -> tuple[list[Benchmark], str | None]:
    """The benchmarks, and the default folder's path when it is absent (None otherwise)."""
    if benchmarks is not None:
        return load_benchmarks(Path(benchmarks)), None
    default = out.parent / "benchmarks"
    if not default.is_dir():
        return [], str(default)
    return load_benchmarks(default), None


def report_context(
    runs: RunSet,
    pub: Published,
    benches: list[Benchmark],
    tolerance: float,
    out: Path,
    draw_figures: bool = True,
    sensitivity: SensitivityResult | None = None,
    spans: Sequence[TimingSpan] | None = None,
) -> dict[str, Any]:
    """Everything the template shows, computed: tables as markdown, numbers, short phrases.

    Parameters
    ----------
    runs : RunSet
        Every run read (both protocols, every feature set).
    pub : Published
        The published numbers and claims.
    benches : list of Benchmark
        The pytest-benchmark records.
    tolerance : float
        Relative tolerance beyond which a replicated value is flagged.
    out : Path
        The report's path (figures go to ``<out's folder>/figures/``, linked relative to it).
    draw_figures : bool
        Draw the figures (False: ``figures`` is None).
    sensitivity : SensitivityResult, optional
        The sensitivity study (``replication.report.sensitivity``); None: not run.

    Returns
    -------
    dict
        The template's context, without ``elapsed`` and ``no_benchmarks_folder``.
    """
    per_image = per_image_frame(runs)
    fsets = tables.feature_sets(runs)
    primary = tables.primary_features(runs)
    main = tables.paper_runs(runs, primary)
    prov = gather_provenance(runs)
    return {
        "commit_line": prov.line(),
        "generated": datetime.now().isoformat(timespec="seconds"),
        "runs_root": runs.root,
        "prov": prov,
        "provenance": _provenance_context(prov),
        "data": _data_context(runs, pub),
        "environment_rule": tables.ENVIRONMENT_RULE,
        "list_limit": LIST_LIMIT,
        "primary": primary,
        "labels": _labels_context(pub, runs, per_image),
        "coverage": tables.markdown(tables.coverage_table(pub, runs)),
        "tolerance": f"{100 * tolerance:g}%",
        "feature_sets_shown": ", ".join(f"`{f}`" for f in fsets),
        "papers": _papers_context(pub, runs, benches, tolerance, fsets),
        "test134": _test134_context(pub, runs),
        "timing": _timing_context(
            pub, benches, main, runs.select(features=primary, protocol=tables.TEST134), spans
        ),
        "study": _study_context(benches),
        "summary": _summary_context(pub, runs, primary),
        "claims": _claims_context(pub, runs, per_image, benches, fsets, sensitivity),
        "sensitivity": sensitivity,
        "units": _units_context(pub, runs, fsets),
        "contradictions": pub.contradictions,
        "figures": _figures_context(pub, main, per_image, out) if draw_figures else None,
    }


def build_report(
    runs: Path,
    out: Path,
    benchmarks: Path | None = None,
    tolerance: float = 0.10,
    figures: bool = True,
    sensitivity: SensitivityResult | Path | None = None,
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
    figures : bool
        Draw the figures (False: the report says they were left out; the tables are the same).
    sensitivity : SensitivityResult or Path, optional
        What the sensitivity study found (``replication.report.sensitivity.load_sensitivity``),
        or its runs folder (read here, against the main runs): its column in the summary's
        verdicts and the section "What each verdict depends on". None: the report says the
        study was not run.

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
    benches, no_folder = _load_benches(benchmarks, out)
    where = Path(benchmarks) if benchmarks is not None else out.parent / "benchmarks"
    spans = timing_spans(where) if benches else []
    if isinstance(sensitivity, str | Path):
        from replication.report.sensitivity import load_sensitivity

        sensitivity = load_sensitivity(Path(sensitivity), pub, out.parent, run_set, figures)
    context = report_context(
        run_set,
        pub,
        benches,
        tolerance,
        out,
        draw_figures=figures,
        sensitivity=sensitivity,
        spans=spans,
    )
    context["no_benchmarks_folder"] = no_folder
    context["elapsed"] = f"{time.perf_counter() - t0:.1f}"
    text = render_report(context)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    return out
