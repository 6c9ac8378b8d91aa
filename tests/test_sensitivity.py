"""The sensitivity study: its variations compose, and each claim's line is computed from verdicts.

The report-side tests write minimal run folders (``metrics.json`` with per-image errors and the
composed config in ``provenance.json``): the main (default) runs and a variation's runs, with the
per-image differences chosen so that the verdicts are known by construction.
"""

from __future__ import annotations

import copy
import functools
import json
from pathlib import Path

import pytest

from replication.config import compose_plain
from replication.errors import ConfigError
from replication.report.published import load_published
from replication.report.runs import load_runs
from replication.report.sensitivity import load_sensitivity, summary_line
from replication.sensitivity import (
    Variation,
    check_variations,
    load_variations,
    main,
    study_experiment,
)

# ---------------------------------------------------------------------------- the list


def test_every_variation_composes_and_changes_exactly_its_own_keys() -> None:
    variations = load_variations()
    assert len(variations) >= 10
    changed = check_variations(variations, study_experiment())
    for v in variations:
        keys = {o.split("=", 1)[0] for o in v.overrides}
        assert set(changed[v.name]) == keys, v.name


def test_the_study_varies_the_settings_the_papers_leave_open() -> None:
    keys = {o.split("=", 1)[0] for v in load_variations() for o in v.overrides}
    for key in ("features.padding", "features.round_ycbcr", "features.mask_scaling",
                "features.powers", "features.canny_thresholds", "features.canny_blur_sigma",
                "features.canny_output", "model.target", "model.ridge", "model.clip",
                "split.stratify"):  # fmt: skip
        assert key in keys


def test_a_variation_that_changes_nothing_is_refused() -> None:
    same = Variation("same", ("model.target=log",), "no change")
    with pytest.raises(ConfigError, match=r"'same'.*changes no setting"):
        check_variations([same], study_experiment())


def test_a_variation_that_does_not_compose_is_refused() -> None:
    bad = Variation("bad", ("features.padding=sideways",), "not a mode")
    with pytest.raises(ConfigError, match=r"'bad'.*padding"):
        check_variations([bad], study_experiment())


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("variations: 3\n", "needs a list"),
        ("variations:\n  - {name: a, overrides: [x=1]}\n", "`open` must say why"),
        ("variations:\n  - {name: A b, overrides: [x=1], open: o}\n", "lower-case"),
        ("variations:\n  - {name: a, overrides: [x], open: o}\n", "key=value"),
        (
            "variations:\n  - {name: a, overrides: [x=1], open: o}\n"
            "  - {name: a, overrides: [y=1], open: o}\n",
            "given twice",
        ),
        ("variations: [\n", "not valid YAML"),
    ],
)
def test_bad_variation_files_name_the_file(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "sens.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as err:
        load_variations(path)
    assert str(path) in str(err.value)


def test_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--list"]) == 0
    names = capsys.readouterr().out.split()
    assert names == [v.name for v in load_variations()]
    assert main(["--overrides", "powers_2_4"]) == 0
    assert capsys.readouterr().out.splitlines() == ["features.powers=[2,4]"]
    assert main(["--overrides", "nope"]) == 2
    assert "no sensitivity variation 'nope'" in capsys.readouterr().err


# ---------------------------------------------------------------------------- summary line


def test_summary_line_names_the_one_flipped_verdict() -> None:
    verdicts = {"a": "supported", "b": "not supported", "c": "supported"}
    assert summary_line("supported", verdicts) == "changes under: b"


def test_summary_line_same_everywhere_and_missing() -> None:
    assert summary_line("inconclusive", {"a": "inconclusive", "b": "inconclusive"}) == (
        "same verdict under all 2 variations"
    )
    line = summary_line("supported", {"a": "supported", "b": None})
    assert line == "same verdict under the 1 variations run; not run or not used: b"
    assert summary_line("supported", {"a": None}).startswith("none of its variations used")


# ---------------------------------------------------------------------------- from runs

ENVS = ("forest", "campus", "forest_campus", "indoor")
#: The commit the fake runs say made them (the same on both sides: the same code).
COMMIT = "c" * 40


@functools.cache
def _compose(*overrides: str) -> dict:
    return compose_plain(["+experiment=all_variants", *overrides])


def _write_run(folder: Path, cfg: dict, shift: float) -> None:
    """One run of cue ``cfg.cue`` with 12 test images per environment; ``shift`` is added to
    canny's per-image error (negative: canny is lower on every image)."""
    cue = cfg["cue"]["name"]
    per_image = []
    for env in ENVS:
        for i in range(12):
            base = 0.5 + 0.01 * i
            per_image.append({"stem": f"{env}{i}", "category": env, "n_patches": 100,
                              "rms_ln": base + (shift + 0.001 * i if cue == "canny" else 0.0)})  # fmt: skip
    m = {"cue": cue, "features": cfg["features"]["name"], "protocol": "random",
         "split_seed": cfg["split"]["seed"], "n_features": {"canny": 456, "saxena_nb": 646}[cue],
         "fingerprint": "fp", "metrics": {"all": {"rms_ln": 0.5}}, "per_image": per_image}  # fmt: skip
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps(m))
    git = {"commit": COMMIT, "dirty": False}
    (folder / "provenance.json").write_text(json.dumps({"config": cfg, "git": git}))


def _runs(root: Path, overrides: tuple[str, ...], shift: float) -> None:
    for cue in ("canny", "saxena_nb"):
        cfg = copy.deepcopy(_compose(f"cue={cue}", *overrides))
        _write_run(root / cue, cfg, shift)


def test_one_flipped_variation_is_named(tmp_path: Path) -> None:
    """Canny is lower in every environment by default and under one variation, higher under
    the other: the claim's line names exactly that one, and a variation never run is listed."""
    variations = [
        Variation("padding_reflect", ("features.padding=reflect",), "open"),
        Variation("ridge_big", ("model.ridge=0.1",), "open"),
        Variation("never_run", ("model.clip=false",), "open"),
    ]
    _runs(tmp_path / "main", (), -0.05)
    _runs(tmp_path / "sens" / "padding_reflect", ("features.padding=reflect",), -0.05)
    _runs(tmp_path / "sens" / "ridge_big", ("model.ridge=0.1",), +0.05)
    pub = load_published()
    res = load_sensitivity(tmp_path / "sens", pub, tmp_path, load_runs(tmp_path / "main"),
                           figures=True, variations=variations)  # fmt: skip
    line = res.per_claim["000-canny-lower-rms"]
    assert line == "changes under: ridge_big; not run or not used: never_run"
    v = res.verdicts.set_index(["claim", "variation"])["verdict"]
    assert v["000-canny-lower-rms", "default"] == "supported"
    assert v["000-canny-lower-rms", "padding_reflect"] == "supported"
    assert v["000-canny-lower-rms", "ridge_big"] == "not supported"
    assert res.per_claim["000-feature-counts"].startswith("same verdict under the 2 variations")
    assert "missing (not run" in res.section_md and "never_run" in res.section_md
    assert res.figure == "figures/sensitivity.png" and (tmp_path / res.figure).is_file()


def test_runs_with_more_than_the_variation_changed_are_not_used(tmp_path: Path) -> None:
    """A variation folder whose runs also changed another setting is refused, with the key."""
    variations = [Variation("padding_reflect", ("features.padding=reflect",), "open")]
    _runs(tmp_path / "main", (), -0.05)
    _runs(tmp_path / "sens" / "padding_reflect",
          ("features.padding=reflect", "model.target=linear"), -0.05)  # fmt: skip
    res = load_sensitivity(tmp_path / "sens", load_published(), tmp_path,
                           load_runs(tmp_path / "main"), figures=False, variations=variations)  # fmt: skip
    assert "not used" in res.section_md and "model.target" in res.section_md
    assert (
        res.per_claim["000-canny-lower-rms"]
        == "none of its variations used; not run or not used: padding_reflect"
    )


def test_an_unfinished_variation_is_listed_incomplete(tmp_path: Path) -> None:
    variations = [Variation("padding_reflect", ("features.padding=reflect",), "open")]
    _runs(tmp_path / "main", (), -0.05)
    _runs(tmp_path / "sens" / "padding_reflect.part", ("features.padding=reflect",), -0.05)
    res = load_sensitivity(tmp_path / "sens", load_published(), tmp_path,
                           load_runs(tmp_path / "main"), figures=False, variations=variations)  # fmt: skip
    assert "incomplete" in res.section_md


def test_a_group_override_that_changes_more_than_it_names_is_refused() -> None:
    """The report takes a variation's runs only when they differ in exactly the keys named."""
    group = Variation("code", ("features=make3d_code",), "all conventions at once")
    with pytest.raises(ConfigError, match=r"'code'.*name features but change.*padding"):
        check_variations([group], study_experiment())


def _one_variation(tmp_path: Path) -> tuple[list[Variation], Path]:
    variations = [Variation("ridge_big", ("model.ridge=0.1",), "open")]
    _runs(tmp_path / "main", (), -0.05)
    return variations, tmp_path / "sens" / "ridge_big"


def _status(tmp_path: Path, variations: list[Variation]) -> tuple[str, str]:
    res = load_sensitivity(tmp_path / "sens", load_published(), tmp_path,
                           load_runs(tmp_path / "main"), figures=False, variations=variations)  # fmt: skip
    row = next(ln for ln in res.section_md.splitlines() if ln.startswith("| ridge_big "))
    return row.split("|")[5].strip(), res.per_claim["000-canny-lower-rms"]


def test_other_seeds_than_the_default_are_not_used(tmp_path: Path) -> None:
    """Runs of other split seeds than the default's would move the effect by the seeds alone."""
    variations, folder = _one_variation(tmp_path)
    for cue in ("canny", "saxena_nb"):
        cfg = copy.deepcopy(_compose(f"cue={cue}", "model.ridge=0.1", "split.seed=1"))
        _write_run(folder / cue, cfg, -0.05)
    status, line = _status(tmp_path, variations)
    assert status.startswith("not used: its runs do not match the default's variants and seeds")
    assert "absent: canny seed 0" in status
    assert line == "none of its variations used; not run or not used: ridge_big"


def test_a_variation_missing_a_variant_is_not_used_not_changed(tmp_path: Path) -> None:
    """A variant absent from a variation must not read as a changed verdict."""
    variations, folder = _one_variation(tmp_path)
    _write_run(folder / "canny", copy.deepcopy(_compose("cue=canny", "model.ridge=0.1")), -0.05)
    status, line = _status(tmp_path, variations)
    assert status.startswith("not used") and "absent: saxena_nb seed 0" in status
    assert "changes under" not in line


def test_runs_made_by_other_code_are_not_used(tmp_path: Path) -> None:
    variations, folder = _one_variation(tmp_path)
    _runs(folder, ("model.ridge=0.1",), -0.05)
    for prov in folder.glob("*/provenance.json"):
        d = json.loads(prov.read_text())
        d["git"] = {"commit": "0123456789abcdef", "dirty": True}
        prov.write_text(json.dumps(d))
    status, _ = _status(tmp_path, variations)
    assert (
        "made from a tree with uncommitted changes (0123456789ab (dirty), cccccccccccc)" in status
    )


def test_an_unfinished_rerun_beside_older_runs_is_incomplete(tmp_path: Path) -> None:
    """Older runs of a variation whose rerun did not finish are never used."""
    variations, folder = _one_variation(tmp_path)
    _runs(folder, ("model.ridge=0.1",), -0.05)
    (folder.parent / "ridge_big.part").mkdir()
    status, _ = _status(tmp_path, variations)
    assert status.startswith("incomplete")


def test_a_refused_variation_shows_its_status_as_verdict(tmp_path: Path) -> None:
    variations, _ = _one_variation(tmp_path)
    res = load_sensitivity(tmp_path / "sens", load_published(), tmp_path,
                           load_runs(tmp_path / "main"), figures=False, variations=variations)  # fmt: skip
    rows = [ln for ln in res.section_md.splitlines() if ln.startswith("| ridge_big ")]
    # the variations table, and one row per claim decided from runs (4); no verdict is empty
    assert len(rows) == 1 + 4
    assert all(ln.split("|")[2].strip() for ln in rows[1:])
    assert all(ln.split("|")[2].strip() == "missing" for ln in rows[1:])


def test_a_variation_may_not_be_called_default(tmp_path: Path) -> None:
    path = tmp_path / "sens.yaml"
    path.write_text("variations:\n  - {name: default, overrides: [model.ridge=0.1], open: o}\n")
    with pytest.raises(ConfigError, match="unvaried runs"):
        load_variations(path)


def test_an_axis_override_is_refused_by_the_check() -> None:
    """The report compares settings without the split seed: a seed variation could never be."""
    seed = Variation("seed7", ("split.seed=7",), "open")
    with pytest.raises(ConfigError, match="changes no setting"):
        check_variations([seed], study_experiment())


def _edit_runs(folder: Path, edit) -> None:
    for m in folder.glob("*/metrics.json"):
        d = json.loads(m.read_text())
        edit(d)
        m.write_text(json.dumps(d))


def test_runs_that_lost_their_labels_are_not_used(tmp_path: Path) -> None:
    """Per-image rows without environments would read as 'all' only: an undecidable claim,
    which must not show as a changed verdict."""
    variations, folder = _one_variation(tmp_path)
    _runs(folder, ("model.ridge=0.1",), -0.05)

    def unlabel(d: dict) -> None:
        for row in d["per_image"]:
            row["category"] = "unlabelled"

    _edit_runs(folder, unlabel)
    status, line = _status(tmp_path, variations)
    assert "tested other images or labels than the default's seed 0" in status
    assert "changes under" not in line


def test_runs_without_what_the_default_records_are_not_used(tmp_path: Path) -> None:
    variations, folder = _one_variation(tmp_path)
    _runs(folder, ("model.ridge=0.1",), -0.05)
    _edit_runs(folder, lambda d: d.update(n_features=None))
    status, _ = _status(tmp_path, variations)
    assert "records no feature count" in status


def test_a_labelling_recorded_on_one_side_only_is_not_used(tmp_path: Path) -> None:
    variations, folder = _one_variation(tmp_path)
    _runs(folder, ("model.ridge=0.1",), -0.05)
    _edit_runs(tmp_path / "main", lambda d: d.update(labels={"sha256": "L1"}))
    status, _ = _status(tmp_path, variations)
    assert "records no labelling" in status


def test_same_run_code_reads_the_history() -> None:
    """f109bfd -> ce68ca1 changed only the report and the variation list: the same run code;
    df139a2 -> f109bfd changed the Canny features: other code."""
    from replication.report.sensitivity import same_run_code

    report_only = same_run_code({"f109bfd", "ce68ca1"})
    if report_only is None:
        pytest.skip("no git history of this repository here")
    assert report_only is True
    assert same_run_code({"df139a2", "f109bfd"}) is False
    assert same_run_code({"f109bfd"}) is True
    assert same_run_code({"f109bfd", "0" * 40}) is None
