"""What each verdict depends on: every claim checked again under each sensitivity variation.

A variation (:mod:`replication.sensitivity`) is one open setting changed alone from the default;
its runs (the papers' protocol, every cue variant and split seed) are in ``<root>/<name>/``. Each
claim is decided on them by the same rule as on the main runs
(``tables.rms_claim_comparisons``), and its *effect* is shown per environment and comparison: the
difference of ``rms_ln`` pooled over the test patches (claimed-better minus other) with its
bootstrap CI over distinct images. The reference is the main runs of the same feature set (the default).

Nothing is dropped: a variation without runs is *missing*; one with a ``<name>.part`` folder is
*incomplete*; runs that cannot be compared with the default's are *not used*, each with the
reason (:func:`_refusal`: other data, labelling or run code; settings that differ in more or
less than the variation's own keys; another variant and seed grid; less recorded; other test
images or splits unless the split is varied). A variation not used never counts as a changed
verdict. Timing claims are not re-measured per variation (the benchmarks time the default).
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from replication.errors import ReplicationError
from replication.identity_of_run import settings as run_settings
from replication.report import tables
from replication.report.published import Claim, Published
from replication.report.runs import Run, RunSet, load_runs, per_image_frame
from replication.report.stats import MIN_IMAGES, PairedResult
from replication.sensitivity import Variation, load_variations, override_keys

__all__ = ["SensitivityResult", "VariationRuns", "load_sensitivity", "summary_line"]

#: Verdict shown for a claim the variations cannot re-decide (timing: benchmarks of the default).
NOT_RETIMED = "not re-timed"
#: Claim kinds decided from the runs (the others are timing claims).
RUN_KINDS = ("rms_lower", "fewer_features", "feature_counts")
#: Status of a variation whose runs are used.
USED = "used"


@dataclass
class VariationRuns:
    """One variation and what was found of its runs.

    Attributes
    ----------
    variation : Variation
    status : str
        ``used``, or why not: ``missing``, ``incomplete``, ``not used: <reason>``.
    runs : RunSet or None
        Its runs when used.
    coverage : str
        Runs found against the default's (cue, seed) grid, and which are absent.
    """

    variation: Variation
    status: str
    runs: RunSet | None = None
    coverage: str = ""

    @property
    def outcome(self) -> str:
        """The status in a word or two (``used``, ``missing``, ``incomplete``, ``not used``):
        the verdict cell and the figure's row label of a variation whose runs are not used."""
        return self.status.split(" (")[0].split(":")[0]


@dataclass
class SensitivityResult:
    """The section "What each verdict depends on", computed.

    Attributes
    ----------
    n_variations : int
        Variations defined (used or not).
    per_claim : dict
        Claim id -> its summary line (:func:`summary_line`).
    section_md : str
        The section's body (markdown).
    figure : str or None
        The figure's path relative to the report's folder.
    verdicts : pandas.DataFrame
        One row per claim and variation (``default`` first): claim, variation, verdict.
    effects : pandas.DataFrame
        One row per RMS claim, variation, environment and comparison: mean, CI, images.
    features : str
        The feature set each variation changes one setting of.
    """

    n_variations: int
    per_claim: dict[str, str]
    section_md: str
    figure: str | None
    verdicts: pd.DataFrame = field(default_factory=pd.DataFrame)
    effects: pd.DataFrame = field(default_factory=pd.DataFrame)
    features: str = "default"


def summary_line(default: str, verdicts: Mapping[str, str | None]) -> str:
    """One claim's line: does its verdict survive every variation?

    Parameters
    ----------
    default : str
        The verdict on the default runs.
    verdicts : mapping
        Variation name -> its verdict, None when the variation's runs are not used (missing,
        incomplete or refused).

    Returns
    -------
    str
        ``same verdict under all N variations``, or ``changes under: a, b`` (naming every
        variation whose verdict differs from ``default``), or ``none of its variations used``,
        with ``; not run or not used: ...`` appended when some are missing.
    """
    missing = [n for n, v in verdicts.items() if v is None]
    changed = [n for n, v in verdicts.items() if v is not None and v != default]
    have = len(verdicts) - len(missing)
    if changed:
        line = f"changes under: {', '.join(changed)}"
    elif have == 0:
        line = "none of its variations used"
    elif missing:
        line = f"same verdict under the {have} variations run"
    else:
        line = f"same verdict under all {have} variations"
    if missing:
        line += f"; not run or not used: {', '.join(missing)}"
    return line


# ---------------------------------------------------------------------------- reading the runs


def _differing_keys(a: Mapping, b: Mapping) -> set[str]:
    return {k for k in set(a) | set(b) if a.get(k) != b.get(k)}


def _default_reference(main: RunSet, features: str) -> tuple[dict | None, RunSet]:
    sel = tables.paper_runs(main, features)
    configs = [r.config for r in sel.runs if r.config is not None]
    return (run_settings(configs[0]) if configs else None), sel


def _coverage(runs: RunSet, reference: RunSet) -> str:
    want = {(r.cue, r.seed) for r in reference.runs}
    have = {(r.cue, r.seed) for r in runs.runs}
    absent = sorted(want - have, key=lambda cs: (cs[0], -1 if cs[1] is None else cs[1]))
    text = f"{len(have & want)} of {len(want)} runs"
    if absent:
        shown = ", ".join(f"{c} seed {s}" for c, s in absent[:6])
        text += f"; absent: {shown}" + (f" and {len(absent) - 6} more" if len(absent) > 6 else "")
    return text


#: What can shape a run's numbers, as git pathspecs: the package but the report and the study's
#: variation list (which only read runs), and the locked environment. Two commits whose trees
#: agree on these made runs by the same code.
RUN_CODE = (
    "replication",
    "pyproject.toml",
    "uv.lock",
    ":(exclude)replication/report",
    ":(exclude)replication/sensitivity.py",
)
#: The repository the package lies in (git compares the runs' commits there).
REPO = Path(__file__).resolve().parents[2]


def _code(r: Run) -> tuple[str | None, bool | None]:
    """(git commit, dirty) of the code that made a run (None, None without provenance)."""
    git = (r.provenance or {}).get("git")
    git = git if isinstance(git, dict) else {}
    return git.get("commit"), git.get("dirty")


def same_run_code(commits: set[str], repo: Path = REPO) -> bool | None:
    """Whether runs made at ``commits`` ran the same code (:data:`RUN_CODE`).

    Returns
    -------
    bool or None
        True for one commit, or commits whose trees agree on :data:`RUN_CODE`; False when they
        differ; None when git cannot tell (no repository, an unknown commit).
    """
    first, *rest = sorted(commits)
    for other in rest:
        try:
            rc = subprocess.run(
                ["git", "-C", str(repo), "diff", "--quiet", first, other, "--", *RUN_CODE],
                capture_output=True,
                check=False,
            ).returncode
        except OSError:
            return None
        if rc not in (0, 1):
            return None
        if rc == 1:
            return False
    return True


def _code_refusal(runs: Sequence[Run], ref: Sequence[Run]) -> str | None:
    codes = {_code(r) for r in (*runs, *ref)}
    shown = ", ".join(
        f"{str(c)[:12] if c else 'unknown'}{' (dirty)' if d else ''}"
        for c, d in sorted(codes, key=str)
    )
    if any(c is None for c, _ in codes):
        return f"the code of some runs is unknown (no git commit recorded: {shown})"
    if any(d for _, d in codes):
        return f"made from a tree with uncommitted changes ({shown}): which code is unknown"
    same = same_run_code({str(c) for c, _ in codes})
    if same is None:
        return f"git cannot compare the code of the runs' commits ({shown})"
    if not same:

        def commits(rs: Sequence[Run]) -> str:
            return ", ".join(sorted({str(_code(r)[0])[:12] for r in rs}))

        return (
            f"made by other code than the main runs (this variation at {commits(runs)}, the main "
            f"runs at {commits(ref)}): remake the side made by the older code (`make replicate` "
            "the main runs, `make sensitivity` the variations)"
        )
    return None


def _grid(runs: Sequence[Run]) -> set[tuple[str, int | None]]:
    return {(r.cue, r.seed) for r in runs}


def _tested(r: Run) -> set[tuple[str, str]]:
    return {(str(p.get("stem")), str(p.get("category"))) for p in r.per_image}


def _content_refusal(runs: Sequence[Run], ref: Sequence[Run], split_varied: bool) -> str | None:
    """Per (variant, seed): what the default's run records, the variation's must record too,
    and unless the split is varied, of the same test images with the same labels and split."""
    by_key = {(r.cue, r.seed): r for r in ref}
    for r in runs:
        d = by_key[(r.cue, r.seed)]
        name = f"`{r.path.name}`"
        if d.n_features is not None and r.n_features is None:
            return f"{name} records no feature count (the default's run does)"
        if d.per_image and not r.per_image:
            return f"{name} records no per-image errors (the default's run does)"
        if (d.labels or {}).get("sha256") and not (r.labels or {}).get("sha256"):
            return f"{name} records no labelling (the default's run does)"
        if d.split_stems is not None and r.split_stems is None:
            return f"{name} has no split.json (the default's run does)"
        if split_varied:
            continue
        if d.split_stems is not None and r.split_stems != d.split_stems:
            return f"{name} drew another split than the default's seed {r.seed}"
        if _tested(r) != _tested(d):
            return f"{name} tested other images or labels than the default's seed {r.seed}"
    return None


def _refusal(runs: RunSet, v: Variation, main: RunSet, features: str) -> str | None:
    """Why a variation's runs cannot be compared with the default runs (None: they can).

    They must come from the same data, labelling and run code (:func:`same_run_code`; runs of
    unknown or uncommitted code are refused), be runs of ``features`` whose settings differ
    from the default's in exactly the variation's own keys, cover exactly the default's
    (variant, split seed) grid, record what the default's runs record, and, unless the
    variation changes the split, have tested the same images with the same labels.
    """
    fps = {r.fingerprint for r in runs.runs} | {r.fingerprint for r in main.runs}
    if len(fps) > 1:
        return f"made on other data than the main runs (fingerprints {', '.join(sorted(map(str, fps)))})"
    labels = {(r.labels or {}).get("sha256") for r in (*runs.runs, *main.runs)} - {None}
    if len(labels) > 1:
        return "made with another environment labelling than the main runs"
    ref_settings, ref = _default_reference(main, features)
    if runs.feature_sets != [features] or ref_settings is None:
        return f"no runs of feature set `{features}` on both sides to compare"
    why = _code_refusal(runs.runs, ref.runs)
    if why is not None:
        return why
    expected = override_keys(v)
    for r in runs.runs:
        got = _differing_keys(run_settings(r.config or {}), ref_settings)
        if got != expected:
            return (
                f"`{r.path.name}` differs from the default runs in "
                f"{', '.join(sorted(got)) or 'nothing'}, not exactly in "
                f"{', '.join(sorted(expected))} (mismatch: {', '.join(sorted(got ^ expected))})"
            )
    if _grid(runs.runs) != _grid(ref.runs):
        return f"its runs do not match the default's variants and seeds: {_coverage(runs, ref)}"
    return _content_refusal(runs.runs, ref.runs, any(k.startswith("split.") for k in expected))


def _read_variation(folder: Path, v: Variation, main: RunSet, features: str) -> VariationRuns:
    part = folder.with_name(folder.name + ".part")
    if part.is_dir():
        return VariationRuns(v, f"incomplete (its sweep did not finish: `{part.name}`)")
    if not folder.is_dir():
        return VariationRuns(v, "missing (not run: `make sensitivity`)")
    try:
        runs = load_runs(folder)
    except ReplicationError as exc:
        return VariationRuns(v, f"not used: {exc}")
    why = _refusal(runs, v, main, features)
    if why is not None:
        return VariationRuns(v, f"not used: {why}")
    _, ref = _default_reference(main, features)
    status = USED
    if runs.ignored:
        status += f" ({len(runs.ignored)} older duplicate run(s) in the folder ignored)"
    return VariationRuns(v, status, runs, _coverage(runs, ref))


# ---------------------------------------------------------------------------- deciding


def _rms_effects(
    pub: Published, claim: Claim, per_image: pd.DataFrame, features: str
) -> tuple[str, list[dict]]:
    verdict, comps = tables.rms_claim_comparisons(pub, claim, per_image, features)
    rows = [
        {"env": c.env, "other": c.other, **_effect(c.result, c.corrected)}
        for c in comps
        if c.env != "all"
    ]
    return verdict, rows


def _decide(
    pub: Published, claim: Claim, runs: RunSet, per_image: pd.DataFrame, features: str
) -> tuple[str, list[dict]]:
    if claim.kind == "rms_lower":
        return _rms_effects(pub, claim, per_image, features)
    if claim.kind in ("fewer_features", "feature_counts"):
        verdict, _ = tables._count_verdict(tables.paper_runs(runs, features), claim, pub)
        return verdict, []
    return NOT_RETIMED, []


def _effect(res: PairedResult | None, corrected: PairedResult | None = None) -> dict:
    """A comparison's effect as plain columns (NaN and "no data" when there is none); the
    decision names the comparison's direction at the claim's corrected level where that is
    not the same test."""
    if res is None:
        return {"mean": np.nan, "lo": np.nan, "hi": np.nan, "n": 0, "decision": "no data"}
    decision = res.reason
    if corrected is not None and corrected is not res:
        decision += f"; at {corrected.alpha:.3g}: {corrected.direction}"
    return {"mean": res.mean_diff, "lo": res.ci_low, "hi": res.ci_high, "n": res.n,
            "decision": decision}  # fmt: skip


def _effect_cell(e: Mapping) -> str:
    if not e["n"]:
        return tables.MISSING
    return f"{e['mean']:+.4f} [{e['lo']:+.4f}, {e['hi']:+.4f}] (n={e['n']}; {e['decision']})"


# ---------------------------------------------------------------------------- the section


def load_sensitivity(
    root: Path,
    pub: Published,
    out_dir: Path,
    main: RunSet,
    figures: bool = True,
    variations: Sequence[Variation] | None = None,
) -> SensitivityResult:
    """Check every claim under each variation whose runs are under ``root``.

    Parameters
    ----------
    root : Path
        The sensitivity runs folder (``<root>/<variation name>/``).
    pub : Published
    out_dir : Path
        The report's folder (the figure goes to ``<out_dir>/figures/sensitivity.png``).
    main : RunSet
        The main runs; the default feature set's papers'-protocol runs are the reference.
    figures : bool
        Draw the figure.
    variations : sequence of Variation, optional
        Default: :func:`replication.sensitivity.load_variations` (the study's list).
    """
    variations = list(load_variations() if variations is None else variations)
    features = _default_features(main)
    found = [_read_variation(Path(root) / v.name, v, main, features) for v in variations]
    ref_runs = tables.paper_runs(main, features)
    ref_pi = per_image_frame(main)
    verdict_rows, effect_rows = [], []
    per_claim: dict[str, str] = {}
    frames = {f.variation.name: per_image_frame(f.runs) for f in found if f.runs is not None}
    for claim in tables.paper_claims(pub):
        default, eff = _decide(pub, claim, ref_runs, ref_pi, features)
        verdict_rows.append({"claim": claim.id, "variation": "default", "verdict": default,
                             "shown": default})  # fmt: skip
        effect_rows += [{"claim": claim.id, "variation": "default", **e} for e in eff]
        seen: dict[str, str | None] = {}
        for f in found:
            name = f.variation.name
            if f.runs is None:
                seen[name] = None
                verdict_rows.append({"claim": claim.id, "variation": name, "verdict": None,
                                     "shown": f.outcome})  # fmt: skip
                continue
            verdict, eff = _decide(pub, claim, f.runs, frames[name], features)
            seen[name] = verdict
            verdict_rows.append({"claim": claim.id, "variation": name, "verdict": verdict,
                                 "shown": verdict})  # fmt: skip
            effect_rows += [{"claim": claim.id, "variation": name, **e} for e in eff]
        if claim.kind in RUN_KINDS:
            per_claim[claim.id] = summary_line(default, seen)
        else:
            per_claim[claim.id] = "timed on the default only (variations are not benchmarked)"
    verdicts, effects = pd.DataFrame(verdict_rows), pd.DataFrame(effect_rows)
    figure = None
    if figures and not effects.empty:
        from replication.report.figures import sensitivity_figure

        path = Path(out_dir) / "figures" / "sensitivity.png"
        rows = ["default"] + [
            f.variation.name if f.runs is not None else f"{f.variation.name} ({f.outcome})"
            for f in found
        ]
        sensitivity_figure(_figure_frame(pub, effects), path, rows)
        figure = path.relative_to(out_dir).as_posix()
    md = _section(pub, found, verdicts, effects, per_claim, features, Path(root))
    return SensitivityResult(len(variations), per_claim, md, figure, verdicts, effects, features)


def _default_features(main: RunSet) -> str:
    fsets = tables.feature_sets(main)
    return "default" if "default" in fsets else tables.primary_features(main)


def _figure_frame(pub: Published, effects: pd.DataFrame) -> pd.DataFrame:
    out = effects[["claim", "variation", "mean", "lo", "hi"]].copy()
    out["series"] = [
        f"{pub.env_label(env)}: − {pub.label(other)}"
        for env, other in zip(effects["env"], effects["other"], strict=True)
    ]
    return out


def _stages(root: Path) -> str:
    try:
        data = json.loads((root / "stages.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    total = sum(float(b["stats"]["median"]) for b in data.get("benchmarks", []))
    commit = (data.get("commit_info") or {}).get("id")
    n = len(data.get("benchmarks", []))
    at = f" at commit `{str(commit)[:12]}`" if commit else ""
    return (
        f"The last `make sensitivity` spent {total:.0f} s on its {n} variations (features, "
        f"normal equations and runs; the report not included){at} (`{root}/stages.json`)."
    )


def _section(
    pub: Published,
    found: Sequence[VariationRuns],
    verdicts: pd.DataFrame,
    effects: pd.DataFrame,
    per_claim: Mapping[str, str],
    features: str,
    root: Path,
) -> str:
    out = [
        f"Each variation changes one setting the papers leave open and reruns the papers' "
        f"protocol (every variant, every split seed) from the `{features}` configuration; each "
        "claim is then decided on those runs by the rule of the claims section (at least "
        f"{MIN_IMAGES} distinct images, CI and sign test agreeing; a contradiction at the "
        "claim's Bonferroni level). Each cell is the difference of `rms_ln` pooled over the "
        "test patches (claimed-better minus other) with its CI. *default* is the main "
        "runs. The variations, their overrides and why each is open are in "
        "`replication/conf/sensitivity.yaml`.",
        "",
    ]
    timing = _stages(root)
    if timing:
        out += [timing, ""]
    out += ["Per claim:", ""]
    for claim in tables.paper_claims(pub):
        out.append(f"- **{claim.text}** (paper {claim.paper}): {per_claim[claim.id]}")
    out += ["", _variations_table(found), ""]
    for claim in tables.paper_claims(pub):
        if claim.kind not in RUN_KINDS:
            continue
        out += [f"**{claim.text}** (paper {claim.paper}):", "",
                _claim_table(pub, claim, verdicts, effects), ""]  # fmt: skip
    return "\n".join(out).rstrip() + "\n"


def _variations_table(found: Sequence[VariationRuns]) -> str:
    rows = [
        {
            "Variation": f.variation.name,
            "Overrides": " ".join(f"`{o}`" for o in f.variation.overrides),
            "Why it is open": f.variation.open.replace("|", "\\|"),  # a table cell
            "Runs": f.coverage or "—",
            "Status": f.status,
        }
        for f in found
    ]
    return tables.markdown(pd.DataFrame(rows))


def _claim_table(
    pub: Published, claim: Claim, verdicts: pd.DataFrame, effects: pd.DataFrame
) -> str:
    v = verdicts[verdicts["claim"] == claim.id]
    rows = []
    for _, row in v.iterrows():
        cells = {"Variation": row["variation"], "Verdict": row["shown"]}
        if claim.kind == "rms_lower":
            e = effects[(effects["claim"] == claim.id) & (effects["variation"] == row["variation"])]
            for env in pub.papers[claim.paper]["environments"]:
                for other in claim.others:
                    hit = e[(e["env"] == env) & (e["other"] == other)]
                    col = f"{pub.env_label(env)}: {pub.label(claim.a)} − {pub.label(other)}"
                    cells[col] = _effect_cell(hit.iloc[0]) if len(hit) else "—"
        rows.append(cells)
    return tables.markdown(pd.DataFrame(rows))
