"""The report's shape lives in one Jinja2 template: sections in its order, the summary first and
the provenance last, every name it uses supplied by the context (StrictUndefined), every link
to a section resolving, and the sensitivity study's hook.

The runs are hand-written ``metrics.json`` files (placeholder numbers, no config): the template
is under test here, not the numbers (``tests/test_report.py`` checks those on real runs).
"""

from __future__ import annotations

import fnmatch
import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import jinja2
import pytest

from replication.cli import main
from replication.report import build, tables
from replication.report.build import COMMIT_RE, anchor, build_report, render_report
from replication.report.published import load_published
from replication.report.runs import load_runs

PUB = load_published()
ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = Path(build.__file__).parent / "templates" / build.TEMPLATE
CUES = ("saxena_nb", "canny", "haze", "texture_energy", "texture_gradient")
ENVS = ("forest", "campus", "forest_campus", "indoor", "all")
PAPERS = [f"Paper {p}: {info['title']}" for p, info in PUB.papers.items()]
#: The report's sections, in order: the answer first, where the numbers come from last.
ORDER = [
    "Summary",
    "How to read the comparison tables",
    *PAPERS,
    "The papers' claims, checked",
    "What each verdict depends on",
    "Make3D Test134",
    "Which error reading? (environment `all`)",
    "Timing: where each time was measured",
    "Contradictions inside the papers",
    "Figures",
    "Runs present and missing",
    "Labels and environments",
    "Data and settings",
    "Provenance",
]


@dataclass
class FakeSensitivity:
    """The shape ``replication.report.sensitivity.SensitivityResult`` promises the report."""

    n_variations: int = 3
    per_claim: dict[str, str] = field(default_factory=dict)
    section_md: str = "SENSITIVITY BODY"
    figure: str | None = "figures/sensitivity.png"
    features: str = "default"


def _write_run(folder: Path, cue: str, seed: int | None, value: float) -> None:
    folder.mkdir(parents=True)
    m = {"cue": cue, "features": "default", "split_seed": seed, "n_features": 76,
         "protocol": "random" if seed is not None else "train400_test134",
         "fingerprint": "fp", "dataset": "synthetic",
         "metrics": {e: {"rms_ln": value + 0.01 * (seed or 0), "n_images": 12}
                     for e in ENVS}}  # fmt: skip
    (folder / "metrics.json").write_text(json.dumps(m))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every variant at two seeds (``random``) and haze on Train400 -> Test134."""
    root = tmp_path_factory.mktemp("template") / "runs"
    for i, cue in enumerate(CUES):
        for seed in (0, 1):
            _write_run(root / f"{cue}_seed{seed}", cue, seed, 0.5 + 0.1 * i)
    _write_run(root / "haze_t134", "haze", None, 0.7)
    return root


@pytest.fixture(scope="module")
def report(runs: Path) -> str:
    return build_report(runs, runs.parent / "out" / "R.md", figures=False).read_text()


def headings(text: str, level: int = 2) -> list[str]:
    return re.findall(rf"^{'#' * level} (.+)$", text, re.M)


def section(text: str, title: str) -> str:
    """The body of the level-2 section ``title``."""
    body = text.split(f"\n## {title}\n", 1)[1]
    return body.split("\n## ", 1)[0]


def test_sections_in_the_template_order(report: str) -> None:
    assert headings(report) == ORDER
    in_template = []
    for h in headings(TEMPLATE.read_text(encoding="utf-8")):
        in_template += PAPERS if h == "Paper {{ paper.id }}: {{ paper.title }}" else [h]
    assert in_template == ORDER


def test_commit_line_right_under_the_title(report: str) -> None:
    lines = report.splitlines()
    assert lines[0].startswith("# Replication report")
    assert COMMIT_RE.fullmatch(lines[1]), lines[1]
    assert report.endswith(" s._\n") and "\n\n\n" not in report


def test_summary_gives_data_verdicts_and_divergences(
    report: str, runs: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    top = section(report, "Summary")
    assert top.index("Warning: these runs use the synthetic data set") < top.index("| Paper")
    assert "Under every variation" not in top
    assert "The sensitivity study was not run (`make sensitivity`)" in top
    for claim in PUB.claims:
        assert claim.text in top
    assert "not run for this report" in section(report, "What each verdict depends on")
    assert "Warning: these runs use the synthetic data set" not in section(
        report, "Data and settings"
    )
    rs = load_runs(runs)
    div = tables.largest_divergences(PUB, rs, "default")
    assert len(div) == build.DIVERGENCES and tables.markdown(div) in top
    # with fewer test images than a flag needs, no cell is ranked, and the summary says why
    monkeypatch.setattr(tables, "MIN_IMAGES", 13)
    assert tables.largest_divergences(PUB, rs, "default").empty
    small = build_report(runs, runs.parent / "few" / "R.md", figures=False).read_text()
    assert "has a replicated value resting on at least" in section(small, "Summary")
    # the same cells and differences the paper tables show, the largest first
    shown = []
    for paper in PUB.papers:
        for t in (tables.table1(PUB, rs, paper, 0.1), tables.table2(PUB, rs, [], paper, 0.1)):
            diffs = t["Difference (default)"].str.extract(r"\(([-+][\d.]+)%\)")[0].dropna()
            shown += [float(x) for x in diffs]
    expected = sorted(shown, key=abs, reverse=True)[: build.DIVERGENCES]
    assert [float(x.rstrip("%")) for x in div["Relative difference"]] == expected


def test_links_reach_a_section(report: str) -> None:
    targets = re.findall(r"\]\(#([^)]+)\)", report)
    assert len(targets) >= len(ORDER)
    anchors = {anchor(h) for level in (2, 3) for h in headings(report, level)}
    assert set(targets) <= anchors, set(targets) - anchors
    assert anchor("Which error reading? (environment `all`)") == (
        "which-error-reading-environment-all"
    )


def test_a_missing_context_name_is_an_error(runs: Path, tmp_path: Path) -> None:
    rs = load_runs(runs)
    ctx = build.report_context(rs, PUB, [], 0.1, tmp_path / "R.md", draw_figures=False)
    ctx |= {"elapsed": "0.0", "no_benchmarks_folder": None}
    assert render_report(ctx).startswith("# Replication report")
    with pytest.raises(jinja2.UndefinedError, match="claims"):
        render_report({k: v for k, v in ctx.items() if k != "claims"})
    with pytest.raises(jinja2.UndefinedError, match="verdicts"):
        render_report(ctx | {"claims": {k: v for k, v in ctx["claims"].items() if k != "verdicts"}})

    @dataclass
    class NoFigure:
        n_variations: int = 1
        per_claim: dict = field(default_factory=dict)
        section_md: str = ""
        features: str = "default"

    with pytest.raises(jinja2.UndefinedError, match="figure"):
        render_report(ctx | {"sensitivity": NoFigure()})


def test_sensitivity_column_and_section(runs: Path, tmp_path: Path) -> None:
    first = PUB.claims[0]
    sens = FakeSensitivity(per_claim={first.id: "same verdict under all 3 variations"})
    text = build_report(runs, tmp_path / "R.md", figures=False, sensitivity=sens).read_text()
    assert headings(text) == ORDER
    top = section(text, "Summary")
    (head,) = [ln for ln in top.splitlines() if ln.startswith("| Paper ") and "Claim" in ln]
    assert head.rstrip(" |").endswith("Under every variation (of `default`)")
    texts = {c.text for c in PUB.claims}
    table = [ln for ln in top.splitlines() if ln.startswith("| ")]
    rows = {c: ln for ln in table if (c := ln.split("|")[2].strip()) in texts}
    assert len(rows) == len(texts)
    assert "same verdict under all 3 variations" in rows[first.text]
    assert all(ln.rstrip(" |").endswith("missing") for c, ln in rows.items() if c != first.text)
    assert "each of the 3 variations" in top and "not run" not in top
    body = section(text, "What each verdict depends on")
    assert "SENSITIVITY BODY" in body and "](figures/sensitivity.png)" in body
    no_fig = build_report(
        runs, tmp_path / "R2.md", figures=False, sensitivity=FakeSensitivity(figure=None)
    ).read_text()
    assert "SENSITIVITY BODY" in no_fig and "sensitivity.png" not in no_fig


def test_cli_sensitivity_folder(runs: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """The report reads the study's folder against the main runs: a folder without any
    variation's runs gives every variation as missing, in the summary and in the section."""
    argv = ["report", "--runs", str(runs), "--out", str(tmp_path / "R.md")]
    assert main([*argv, "--sensitivity", str(tmp_path / "nope")]) == 2
    assert f"{tmp_path / 'nope'}: no such sensitivity folder" in capsys.readouterr().err
    (tmp_path / "sens").mkdir()
    assert main([*argv, "--sensitivity", str(tmp_path / "sens")]) == 0
    text = (tmp_path / "R.md").read_text()
    summary = section(text, "Summary")
    assert "Under every variation" in summary and "none of its variations used" in summary
    body = section(text, "What each verdict depends on")
    assert "missing (not run: `make sensitivity`)" in body


def test_template_is_package_data() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = cfg["tool"]["setuptools"]["package-data"]["replication"]
    rel = TEMPLATE.relative_to(ROOT / "replication").as_posix()
    assert any(fnmatch.fnmatch(rel, p) for p in patterns), (rel, patterns)


def test_benchmarks_are_optional(report: str) -> None:
    """No benchmarks folder beside the report: the template still gets every name it uses."""
    assert "No benchmarks folder" in report and "_No pytest-benchmark JSON found" in report
