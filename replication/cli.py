"""Command line: ``python -m replication data|extract|prepare|features|predict|report ...``.

Every command's entry point is here: ``data verify|synthesize|fetch|label``, ``extract``,
``prepare``, ``features``, ``predict``, ``report`` (the Hydra app is ``replication.run``).

Every sub-command is a thin wrapper around a plain function. User errors
(:class:`replication.errors.ReplicationError`) become one ``error:`` line on stderr and exit
status 2; a traceback means a bug.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from replication.errors import ReplicationError


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}{'es' if word.endswith('s') else 's'}"


def verify(
    root: Path,
    categories: Path | str | None = None,
    max_depth: float | None = None,
    show_all: bool = False,
) -> int:
    """``data verify``: fully check every pair under ``root``; print what is wrong and the counts.

    Runs the checks of :func:`~replication.data.make3d.open_dataset`, which decode every image
    strictly (a decoder warning is a bad file). Prints one ``bad: FILE: reason`` line per bad file and one ``warning: ...`` line
    per warning (stems without a label: one line for all of them), then per Make3D set its
    valid pairs against the expected count (Make3D's 400 and 134; a synthetic set's own
    counts, from its ``synthetic.json``), then e.g. ``"534 valid pairs (train400 400, test134
    134) in 4 environments (forest 150, ...); 0 bad files"``. ``show_all`` prints a table
    of every pair (stem, set, image, depth, category, status) first.

    Returns
    -------
    int
        0 when every file is good (warnings allowed), 1 when any file is bad.
    """
    from collections import Counter

    from tabulate import tabulate

    from replication.data.make3d import UNLABELLED_NOTE, scan_dataset
    from replication.data.make3d_spec import LASER_MAX_M, SETS
    from replication.synthetic.writer import expected_pairs

    scan = scan_dataset(
        root, categories=categories, max_depth=LASER_MAX_M if max_depth is None else max_depth
    )

    def rel(p: Path | None) -> str:
        if p is None:
            return "-"
        try:
            return str(p.relative_to(scan.root))
        except ValueError:
            return str(p)

    if show_all:
        table = []
        for r in scan.records:
            status = "ok" if r.ok else "; ".join(f"{rel(b.path)}: {b.reason}" for b in r.problems)
            status += "".join(f"; warning: {rel(b.path)}: {b.reason}" for b in r.notices)
            table.append([r.stem, r.subset, rel(r.image), rel(r.depth), r.category or "-", status])
        for w in scan.warnings:
            table.append(["-", "-", "-", "-", "-", f"warning: {rel(w.path)}: {w.reason}"])
        print(tabulate(table, headers=["stem", "set", "image", "depth", "category", "status"]))

    bad: dict[Path, list[str]] = {}
    for b in (b for r in scan.records for b in r.problems):
        bad.setdefault(b.path, []).append(b.reason)
    notices = [n for r in scan.records for n in r.notices]
    unlabelled = [n.stem for n in notices if n.reason.endswith(UNLABELLED_NOTE)]
    if not show_all:
        for path, reasons in bad.items():
            print(f"bad: {rel(path)}: {'; '.join(reasons)}")
        for w in [n for n in notices if not n.reason.endswith(UNLABELLED_NOTE)] + scan.warnings:
            print(f"warning: {rel(w.path)}: {w.reason}")
        if unlabelled:
            shown = ", ".join(str(s) for s in unlabelled[:5])
            more = (
                f" and {len(unlabelled) - 5} more (--all lists them)" if len(unlabelled) > 5 else ""
            )
            print(
                f"warning: {_plural(len(unlabelled), 'stem')} without a label, counted as "
                f"'unlabelled': {shown}{more}"
            )

    good = [r for r in scan.records if r.ok]
    expected = expected_pairs(scan.root) or {name: s.size for name, s in SETS.items()}
    for name in SETS:
        n, want = sum(r.subset == name for r in good), expected.get(name, 0)
        line = f"{name}: {_plural(n, 'valid pair')}"
        print(f"{line} (as expected)" if n == want else f"{line}: expected {want} ({n - want:+d})")
    counts = Counter(r.category for r in good)
    envs = ", ".join(f"{c} {n}" for c, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
    sets = ", ".join(f"{name} {sum(r.subset == name for r in good)}" for name in SETS)
    n_bad = len(bad)
    n_warn = len(scan.warnings) + len(notices)
    summary = f"{_plural(len(good), 'valid pair')} ({sets}) in "
    summary += f"{_plural(len(counts), 'environment')}"
    summary += f" ({envs}); " if envs else "; "
    summary += _plural(n_bad, "bad file")
    if n_warn:
        summary += f", {_plural(n_warn, 'warning')}"
    print(summary)
    return 1 if n_bad else 0


def _data_verify(args: argparse.Namespace) -> int:
    return verify(
        Path(args.dir), categories=args.categories, max_depth=args.max_depth, show_all=args.all
    )


def _data_synthesize(args: argparse.Namespace) -> int:
    from replication.synthetic import is_complete, synthesize

    params = {
        "n_train": args.n_train,
        "n_test": args.n_test,
        "seed": args.seed,
        "image_size": (args.height, args.width),
        "grid_shape": (args.rows, args.cols),
        "quality": args.quality,
    }
    if not args.force and is_complete(Path(args.out), **params):
        print(f"{args.out}: synthetic set with these settings already complete (--force to redo)")
        return 0
    synthesize(Path(args.out), workers=args.workers, force=args.force, **params)
    print(
        f"{args.out}: {args.n_train} train (Train400Img/, Train400Depth/) and {args.n_test} test "
        "(Test134/, Gridlaserdata/) synthetic image/depth pairs written"
    )
    return 0


def fetch(
    dest: Path,
    archives_file: Path | str | None = None,
    base_url: str | None = None,
    pin: Path | str | None = None,
) -> int:
    """``data fetch``: download, verify and unpack the archives; print what was found.

    Prints, per archive, its size, SHA-256 and the URL used, and per Make3D set the pair
    counts against the expected ones; with ``pin``, also writes an archive list with the exact
    URLs, sizes and hashes fetched (read it back with ``--archives``).
    """
    import json

    from replication.data.fetch import fetch as fetch_archives
    from replication.data.fetch import fetch_report, load_archives, pin_archives

    archives = load_archives(archives_file, base_url=base_url)
    manifest_path = fetch_archives(Path(dest), archives)
    manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    for line in fetch_report(manifest):
        print(line)
    print(f"manifest: {manifest_path}")
    if pin is not None:
        out = pin_archives(manifest_path, pin, archives)
        print(f"pinned: {out} (fetch these exact bytes again with --archives {out})")
    return 0


def _data_fetch(args: argparse.Namespace) -> int:
    return fetch(Path(args.dest), args.archives, args.base_url, args.pin)


def _data_label(args: argparse.Namespace) -> int:
    from replication.data.labels import POOLED, known_labels, write_label_kit
    from replication.data.make3d import scan_dataset

    scan = scan_dataset(Path(args.dir), categories=args.categories)
    csv_path, sheets = write_label_kit(scan, Path(args.out))
    n = sum(r.image is not None for r in scan.records)
    labels = ", ".join(x for x in known_labels() if x != POOLED)
    print(
        f"{csv_path}: {n} stems to label (fill the category column with one of {labels}; "
        f"then copy the file to {Path(args.dir) / 'categories.csv'}: its set and sheet "
        "columns are ignored)"
    )
    print(f"{len(sheets)} contact sheet(s): {', '.join(str(p) for p in sheets)}")
    return 0


def extract(
    data: Path, cache: Path, workers: int | None = None, on_bad: str = "raise", overrides=()
) -> int:
    """``extract``: warm the feature cache of every pair of a data set (in parallel)."""
    from replication.config import compose_plain
    from replication.data.make3d import open_dataset
    from replication.features.cache import ensure_cached
    from replication.features.cues import FeatureSettings

    settings = FeatureSettings.from_mapping(compose_plain(list(overrides))["features"])
    dataset = open_dataset(Path(data), on_bad=on_bad)
    stems = [p.stem for p in dataset.pairs]
    _, computed, cached = ensure_cached(dataset, stems, settings, Path(cache), workers)
    print(
        f"features: {computed} computed, {cached} already cached, in {cache} "
        f"(settings {settings.key()})"
    )
    return 0


def _extract(args: argparse.Namespace) -> int:
    return extract(Path(args.data), Path(args.cache), args.workers, args.on_bad, args.overrides)


def _prepare(args: argparse.Namespace) -> int:
    """``prepare``: every job's union normal equations of a sweep, in one pass per feature set."""
    import time

    from replication.config import compose_jobs, sweep_jobs, validate_config
    from replication.gram import prepare

    t0 = time.perf_counter()
    cfgs = compose_jobs(sweep_jobs(args.overrides))
    for cfg in cfgs:
        validate_config(cfg)
    s = prepare(cfgs)
    # one pass per feature set (and data set) that reads energies; bias-only statistics read none
    passes = (
        f" in {_plural(len(s.passes), 'pass')} over their energies "
        f"({' + '.join(map(str, s.passes))} images)"
        if s.passes
        else ""
    )
    print(
        f"prepare: {len(cfgs)} jobs; {s.built} Gram(s) built from {s.images} distinct training "
        f"images{passes}, {s.cached} already cached, {s.not_shared} job(s) without a shared "
        f"Gram; {time.perf_counter() - t0:.1f} s"
    )
    return 0


def predict(image: Path, model: Path, out: Path, png: bool = False) -> int:
    """``predict``: depth grid (R, C) in metres of IMAGE with MODEL, saved as ``.npy``.

    Prints one ``warning:`` line (stderr) per thing the prediction cannot vouch for: a model
    trained on the synthetic scenes (its depths mean nothing for a real photo), an image
    without colour for a model that reads colour (refused when it reads nothing else), an
    image of another aspect ratio than the training images (stretched). The PNG title says
    the same. See :func:`replication.predict.check_image`.
    """
    import numpy as np

    from replication.data.make3d import load_image
    from replication.errors import DataError
    from replication.model import RowModels
    from replication.predict import predict_image, training_note, write_png

    m = RowModels.load(model)
    if not Path(image).is_file():
        raise DataError(f"{image}: no such image file")
    note = training_note(m)
    result = predict_image(load_image(Path(image)), m, name=str(image))
    if note:
        print(f"warning: {model}: {note}", file=sys.stderr)
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    depth = result.depth
    out = Path(out)
    if out.suffix != ".npy":
        out = out.with_suffix(".npy")
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, depth)
    print(
        f"{out}: depth grid {depth.shape[0]} x {depth.shape[1]}, "
        f"{depth.min():.2f}-{depth.max():.2f} m"
    )
    if png:
        title = f"{Path(image).name}, {m.meta.get('cue')}"
        if note and "synthetic" in note:
            title += "\nmodel trained on SYNTHETIC scenes, not Make3D"
        if result.assumptions:
            title += "\n" + "; ".join(result.assumptions)
        p = write_png(depth, out.with_suffix(".png"), title)
        print(f"{p}: colour-mapped depth")
    return 0


def _predict(args: argparse.Namespace) -> int:
    return predict(Path(args.image), model=Path(args.model), out=Path(args.out), png=args.png)


def features(image: Path, out: Path, overrides: Sequence[str] = ()) -> int:
    """``features``: one image's base energies at every scale, as ``.npz``.

    Writes ``energies`` float32 (n_scales, R, C, n_base) per-patch means on Make3D's 55 x 305
    grid, ``names`` (the base energies of :attr:`Layout.base_names`, e.g. ``laws_y_E3L3_k2``),
    ``scales``, ``image_shape`` (H, W) and the patch edges ``row_edges`` (R + 1,) and
    ``col_edges`` (C + 1,) in pixels of that image. The banks are the union of all variants, or
    the cue's (``cue=haze``); feature settings come from the overrides
    (``features=make3d_code``, ``features.scales=[1,3]``). An image smaller than the grid is
    first enlarged (bicubic) to the smallest size that gives every patch a pixel.
    """
    import numpy as np

    from replication.atomic import save_npz
    from replication.config import compose_plain
    from replication.data.make3d import load_image
    from replication.data.make3d_spec import GRID_SHAPE
    from replication.features.cues import FeatureSettings, get_cue
    from replication.features.energies import base_energies, grid_edges
    from replication.features.layout import Layout

    overrides = list(overrides)
    cfg = compose_plain(overrides)
    settings = FeatureSettings.from_mapping(cfg["features"])
    chose_cue = any(o.split("=")[0].lstrip("+") == "cue" for o in overrides)
    banks = get_cue(cfg["cue"]["name"]).banks if chose_cue else None
    layout = Layout.of(banks, settings) if banks is not None else Layout.union(settings)
    rgb = load_image(Path(image))
    shape = rgb.shape[:2]
    fit = (max(shape[0], GRID_SHAPE[0]), max(shape[1], GRID_SHAPE[1]))
    if fit != shape:
        import cv2

        rgb = cv2.resize(rgb, (fit[1], fit[0]), interpolation=cv2.INTER_CUBIC)
        print(f"{image}: {shape[1]} x {shape[0]} px is smaller than the grid: enlarged to "
              f"{fit[1]} x {fit[0]}")  # fmt: skip
    energies = base_energies(rgb, GRID_SHAPE, layout.banks, settings)
    out = Path(out)
    if out.suffix != ".npz":
        out = out.with_suffix(".npz")
    save_npz(
        out,
        energies=energies,
        names=np.array(layout.base_names),
        scales=np.array(settings.scales),
        image_shape=np.array(rgb.shape[:2]),
        row_edges=grid_edges(rgb.shape[0], GRID_SHAPE[0]),
        col_edges=grid_edges(rgb.shape[1], GRID_SHAPE[1]),
        features=np.array(cfg["features"].get("name", "default")),
    )
    print(
        f"{out}: energies {energies.shape} (scales x rows x columns x base energies) of "
        f"{Path(image).name} ({rgb.shape[1]} x {rgb.shape[0]} px), features "
        f"{cfg['features'].get('name', 'default')}"
    )
    return 0


def _features(args: argparse.Namespace) -> int:
    return features(Path(args.image), Path(args.out), args.overrides)


def _report(args: argparse.Namespace) -> int:
    from replication.report.build import build_report

    out = Path(args.out)
    sensitivity = None
    if args.sensitivity:
        from replication.errors import DataError

        sensitivity = Path(args.sensitivity)
        if not sensitivity.is_dir():
            raise DataError(
                f"{sensitivity}: no such sensitivity folder (`make sensitivity` writes it)"
            )
    build_report(
        Path(args.runs),
        out=out,
        benchmarks=Path(args.benchmarks) if args.benchmarks else None,
        tolerance=args.tolerance,
        sensitivity=sensitivity,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``python -m replication`` command."""
    p = argparse.ArgumentParser(prog="python -m replication", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    data = sub.add_parser("data", help="verify, synthesize or fetch a Make3D-layout data set")
    dsub = data.add_subparsers(dest="data_command", required=True)

    v = dsub.add_parser(
        "verify", help="check every image/depth pair in DIR; print bad files and pair counts"
    )
    v.add_argument("dir")
    v.add_argument(
        "--categories", default=None, help="categories.csv (default: DIR/categories.csv)"
    )
    v.add_argument("--max-depth", type=float, default=None, help="largest valid depth, metres")
    v.add_argument("--all", action="store_true", help="also print a table row for every pair")
    v.set_defaults(func=_data_verify)

    s = dsub.add_parser("synthesize", help="write a synthetic data set in the Make3D layout")
    s.add_argument("--out", required=True)
    s.add_argument(
        "--n-train", type=int, default=400, help="pairs of the train part (Train400Img/)"
    )
    s.add_argument("--n-test", type=int, default=134, help="pairs of the test part (Test134/)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--height", type=int, default=2272, help="image height in pixels")
    s.add_argument("--width", type=int, default=1704, help="image width in pixels")
    s.add_argument("--rows", type=int, default=55, help="depth grid rows")
    s.add_argument("--cols", type=int, default=305, help="depth grid columns")
    s.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    s.add_argument("--quality", type=int, default=90, help="JPEG quality")
    s.add_argument(
        "--force",
        action="store_true",
        help="regenerate even when complete, and replace a synthetic set of other settings",
    )
    s.set_defaults(func=_data_synthesize)

    f = dsub.add_parser("fetch", help="download and extract the Make3D archives")
    f.add_argument("--dest", required=True)
    f.add_argument("--archives", default=None, help="YAML list of archives (default: built in)")
    f.add_argument("--base-url", default=None, help="replace the archives' host (mirrors, tests)")
    f.add_argument(
        "--pin",
        default=None,
        metavar="FILE",
        help="also write an archive list pinning the fetched URLs, sizes and SHA-256 "
        "(read it back with --archives)",
    )
    f.set_defaults(func=_data_fetch)

    lb = dsub.add_parser(
        "label", help="write a categories.csv template and contact sheets to label environments"
    )
    lb.add_argument("dir")
    lb.add_argument("--out", required=True, help="folder for categories.csv and contact-NN.png")
    lb.add_argument("--categories", default=None, help="an existing categories.csv to pre-fill")
    lb.set_defaults(func=_data_label)

    e = sub.add_parser("extract", help="warm the feature cache for every image of a data set")
    e.add_argument("data")
    e.add_argument("--cache", default=".cache/features")
    e.add_argument("--workers", type=int, default=None)
    e.add_argument("--on-bad", choices=["raise", "skip"], default="raise")
    e.add_argument("overrides", nargs="*", help="feature overrides, e.g. features=make3d_code")
    e.set_defaults(func=_extract)

    g = sub.add_parser(
        "prepare",
        help="build the shared normal equations of every job of a sweep in one pass",
        description="Takes the overrides of `python -m replication.run -m ...` (comma lists, "
        "glob(), +experiment=...) and caches every job's union Gram, so the jobs only solve.",
    )
    g.add_argument("overrides", nargs="*", help="Hydra overrides, as for the sweep")
    g.set_defaults(func=_prepare)

    pr = sub.add_parser("predict", help="predict a depth grid (metres) for an image")
    pr.add_argument("image")
    pr.add_argument("--model", required=True)
    pr.add_argument("--out", required=True, help="output .npy")
    pr.add_argument("--png", action="store_true", help="also write a colour-mapped PNG")
    pr.set_defaults(func=_predict)

    fe = sub.add_parser("features", help="write one image's per-patch energies to an .npz")
    fe.add_argument("image")
    fe.add_argument("--out", required=True, help="output .npz")
    fe.add_argument("overrides", nargs="*", help="e.g. features=make3d_code, cue=haze")
    fe.set_defaults(func=_features)

    r = sub.add_parser("report", help="build reports/REPORT.md from run outputs")
    r.add_argument("--runs", required=True)
    r.add_argument("--out", default="reports/REPORT.md")
    r.add_argument("--benchmarks", default=None, help="pytest-benchmark JSON file or folder")
    r.add_argument("--tolerance", type=float, default=0.10, help="relative tolerance for flags")
    r.add_argument(
        "--sensitivity",
        default=None,
        metavar="DIR",
        help="sensitivity study's folder: its verdict column and section in the report",
    )
    r.set_defaults(func=_report)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    # Hydra-style overrides may come after options (features IMG --out F cue=haze)
    overrides = [a for a in extra if "=" in a and not a.startswith("-")]
    if len(overrides) != len(extra) or (overrides and not hasattr(args, "overrides")):
        parser.parse_args(argv)  # the usual error message and exit status 2
    if overrides:
        args.overrides = [*args.overrides, *overrides]
    try:
        return int(args.func(args) or 0)
    except ReplicationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
