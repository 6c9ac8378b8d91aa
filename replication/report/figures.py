"""The report's figures: example depth maps per environment and per-row error curves.

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg backend (no pyplot
state), at ~100 dpi, and written as PNG.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from replication.report.runs import Run, RunSet, per_row_curve

DPI = 100
PANEL = (1.5, 2.0)  # inches per depth panel (width, height): the Make3D photos are portrait


@dataclass(frozen=True)
class Example:
    """One example figure: the environment, the test image's stem and the PNG written."""

    environment: str
    stem: str
    path: Path
    variants: tuple[str, ...]
    photo: bool


def load_photo(path: str | Path | None, max_width: int = 240) -> np.ndarray | None:
    """Read an image with ``cv2.imread`` as RGB uint8 (H, W, 3), shrunk to ``max_width``.

    Returns None if OpenCV is unavailable, the path is empty or the file is unreadable.
    """
    if not path:
        return None
    try:
        import cv2
    except ImportError:  # pragma: no cover - opencv is a dependency
        return None
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        return None
    h, w = img.shape[:2]
    if w > max_width:
        img = cv2.resize(
            img, (max_width, max(1, round(h * max_width / w))), interpolation=cv2.INTER_AREA
        )
    return np.ascontiguousarray(img[:, :, ::-1])


def depth_figure(
    out: Path,
    depth: np.ndarray,
    valid: np.ndarray,
    preds: Mapping[str, np.ndarray],
    title: str,
    photo: np.ndarray | None = None,
) -> Path:
    """Draw photo, ground truth and predictions on one shared ln-depth colour scale.

    Parameters
    ----------
    out : Path
        PNG to write.
    depth : np.ndarray
        Shape (R, C), metres.
    valid : np.ndarray
        Shape (R, C) bool; invalid ground truth is masked (drawn grey).
    preds : mapping
        Panel label -> predicted depth, shape (R, C), metres.
    title : str
    photo : np.ndarray, optional
        RGB uint8 (H, W, 3); no photo panel without it.

    Returns
    -------
    Path
        ``out``.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        gt = np.where(valid & (depth > 0), np.log(depth), np.nan)
        logs = {k: np.where(p > 0, np.log(p), np.nan) for k, p in preds.items()}
    pool = np.concatenate(
        [a[np.isfinite(a)].ravel() for a in [gt, *logs.values()]] or [np.zeros(1)]
    )
    if pool.size == 0:
        pool = np.zeros(1)
    vmin, vmax = np.percentile(pool, [1, 99])
    if not vmax > vmin:
        vmin, vmax = vmin - 0.5, vmax + 0.5
    n = (photo is not None) + 1 + len(logs)
    width = PANEL[0] * n + 0.8
    fig = Figure(figsize=(width, PANEL[1] + 0.5), dpi=DPI)
    # fixed margins (constrained layout doubles the drawing time); colour bar in the last 0.8 in
    right = 1 - 0.8 / width
    fig.subplots_adjust(left=0.01, right=right, bottom=0.02, top=0.82, wspace=0.06)
    axes = fig.subplots(1, n, squeeze=False)[0]
    i = 0
    if photo is not None:
        axes[0].imshow(photo, aspect="auto")
        axes[0].set_title("image", fontsize=8)
        i = 1
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.6")
    im = None
    for ax, (label, arr) in zip(axes[i:], [("ground truth", gt), *logs.items()], strict=True):
        im = ax.imshow(np.ma.masked_invalid(arr), cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto",
                       interpolation="nearest")  # fmt: skip
        ax.set_title(label, fontsize=8)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    cax = fig.add_axes((right + 0.15 / width, 0.06, 0.12 / width, 0.72))
    cb = fig.colorbar(im, cax=cax)
    cb.set_label("ln depth (ln m)", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=9)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    return out


def per_row_figure(out: Path, curves: Mapping[str, np.ndarray], title: str) -> Path:
    """Plot per-row RMS error against the patch row, one line per variant.

    Parameters
    ----------
    curves : mapping
        Label -> shape (R,) errors (NaN rows are gaps).
    """
    fig = Figure(figsize=(6.4, 3.2), dpi=DPI, layout="constrained")
    ax = fig.subplots()
    for label, y in curves.items():
        ax.plot(np.arange(y.size), y, marker=".", markersize=3, linewidth=1, label=label)
    ax.set_xlabel("patch row (0 = top of the image)")
    ax.set_ylabel("RMS error of ln depth")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(fontsize=7)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    return out


def _resolve_image(run: Run, value: object) -> Path | None:
    if not isinstance(value, str) or not value:
        return None
    p = Path(value)
    if p.is_file():
        return p
    if not p.is_absolute() and run.dataset_root:
        q = Path(run.dataset_root) / p
        if q.is_file():
            return q
    return None


def example_figures(
    runs: RunSet, per_image: pd.DataFrame, labels: Mapping[str, str], fig_dir: Path,
    variants: Sequence[str] | None = None, seed: int = 0,
) -> tuple[list[Example], list[str]]:  # fmt: skip
    """One depth figure per environment, for a test image shared by every variant's seed run.

    ``runs`` should hold one feature set and protocol (the figures use the first run found of
    each variant for ``seed``); ``per_image`` rows of other feature sets or protocols are
    ignored.

    The image is the one of that environment (``per_image`` category) whose mean ``rms_ln``
    over the variants is the median, so the example is typical rather than best or worst.

    Parameters
    ----------
    runs : RunSet
    per_image : pandas.DataFrame
        From :func:`replication.report.runs.per_image_frame`.
    labels : mapping
        Variant -> display label.
    fig_dir : Path
        Folder for ``example_<env>.png``.
    variants : sequence of str, optional
        Variants to draw, in order (default: all present).
    seed : int
        Split seed whose runs give the predictions.

    Returns
    -------
    (examples, notes) : (list of Example, list of str)
        ``notes`` says what could not be drawn and why.
    """
    notes: list[str] = []
    order = [v for v in (variants or runs.cues) if runs.get(v, seed) is not None]
    chosen = [runs.get(v, seed) for v in order]
    chosen = [r for r in chosen if r is not None and r.predictions.is_file()]
    if not chosen:
        return [], [f"no seed-{seed} run with predictions.npz: no example figures"]
    skipped = [v for v in order if v not in {r.cue for r in chosen}]
    if skipped:
        notes.append(f"no predictions.npz for seed {seed} of: {', '.join(skipped)}")
    data = {}
    for i, r in enumerate(chosen):
        keys = ("stems", "pred", "depth", "valid") if i == 0 else ("stems", "pred")
        with np.load(r.predictions, allow_pickle=False) as z:
            data[r.cue] = {k: z[k] for k in keys if k in z.files}
    stem_sets = [set(map(str, d["stems"])) for d in data.values()]
    common = set.intersection(*stem_sets)
    keep = per_image["seed"].eq(seed).fillna(False).astype(bool) & per_image["cue"].isin(list(data))
    for col, value in (("features", chosen[0].features), ("protocol", chosen[0].protocol)):
        if col in per_image:
            keep &= per_image[col] == value
    pim = per_image[keep]
    pim = pim[pim["stem"].astype(str).isin(common)]
    envs = [e for e in runs.environments() if e != "all"] or ["all"]
    examples = []
    first = chosen[0]
    for env in envs:
        cand = pim if env == "all" else pim[pim["category"] == env]
        if cand.empty:
            notes.append(f"{env}: no test image of this category shared by all seed-{seed} runs")
            continue
        if "rms_ln" in cand:
            score = cand.groupby("stem")["rms_ln"].mean().sort_values(kind="stable")
            stem = str(score.index[(len(score) - 1) // 2])
        else:
            stem = sorted(cand["stem"].astype(str))[0]
        ref = data[first.cue]
        j = list(map(str, ref["stems"])).index(stem)
        if "depth" not in ref or "valid" not in ref:
            notes.append(f"{env}: predictions.npz of {first.cue} lacks depth/valid")
            continue
        preds = {}
        for cue, d in data.items():
            k = list(map(str, d["stems"])).index(stem)
            preds[labels.get(cue, cue)] = np.asarray(d["pred"][k], dtype=float)
        row = pim[(pim["stem"].astype(str) == stem) & (pim["cue"] == first.cue)]
        img_value = row["image"].iloc[0] if "image" in row and not row.empty else None
        photo = load_photo(_resolve_image(first, img_value))
        out = fig_dir / f"example_{env}.png"
        depth_figure(out, np.asarray(ref["depth"][j], float), np.asarray(ref["valid"][j], bool),
                     preds, f"{env}: test image {stem} (split seed {seed})", photo)  # fmt: skip
        examples.append(Example(env, stem, out, tuple(data), photo is not None))
    return examples, notes


def per_row_figures(
    runs: RunSet, labels: Mapping[str, str], fig_dir: Path, variants: Sequence[str] | None = None
) -> tuple[Path | None, list[str]]:
    """Per-row RMS (``per_row["rms_ln"]``, mean over seeds) of every variant in one plot."""
    curves = {}
    missing = []
    for cue in variants or runs.cues:
        c = per_row_curve(runs.of(cue), "rms_ln")
        if c is None:
            missing.append(cue)
        else:
            curves[f"{labels.get(cue, cue)} (n={len(runs.of(cue))})"] = c
    notes = [f"no per_row rms_ln for: {', '.join(missing)}"] if missing else []
    if not curves:
        return None, notes
    out = per_row_figure(fig_dir / "per_row_rms_ln.png", curves,
                         "RMS error of ln depth per patch row, mean over split seeds")  # fmt: skip
    return out, notes


def sensitivity_figure(effects: pd.DataFrame, out: Path, rows: Sequence[str] | None = None) -> Path:
    """Per RMS claim, each variation's paired effects with their CIs, and the zero line.

    Parameters
    ----------
    effects : pandas.DataFrame
        Columns ``claim``, ``variation`` (rows of each panel, in order of appearance),
        ``series`` (an environment and comparison: one marker per row), ``mean``, ``lo``,
        ``hi`` (difference of ``rms_ln`` pooled over patches, and its CI; NaN when missing).
    out : Path
        PNG to write.
    rows : sequence of str, optional
        Row labels, top to bottom, one per variation (a variation without effects, e.g. not
        run, keeps its row, empty); a label may extend its variation's name, as in
        ``"name (missing)"``. Default: the variations of ``effects`` in order.
    """
    claims = list(dict.fromkeys(effects["claim"]))
    labels = list(rows) if rows is not None else list(dict.fromkeys(effects["variation"]))
    variations = [lab.split(" (")[0] for lab in labels]
    # the legend goes below each panel, so it never covers a variation's points
    n_series = max(effects.groupby("claim")["series"].nunique().max(), 1)
    legend_in = 0.14 * ((n_series + 1) // 2) + 0.3
    fig = Figure(figsize=(5.0 * len(claims), 0.32 * len(variations) + 1.6 + legend_in), dpi=DPI)
    axes = fig.subplots(1, len(claims), squeeze=False)[0]
    for ax, claim in zip(axes, claims, strict=True):
        sub = effects[effects["claim"] == claim]
        series = list(dict.fromkeys(sub["series"]))
        step = 0.7 / max(len(series), 1)
        for k, name in enumerate(series):
            s = sub[sub["series"] == name].set_index("variation").reindex(variations)
            y = np.arange(len(variations)) + (k - (len(series) - 1) / 2) * step
            err = np.vstack([s["mean"] - s["lo"], s["hi"] - s["mean"]]).astype(float)
            ax.errorbar(s["mean"].astype(float), y, xerr=err, fmt="o", ms=3, lw=0.8,
                        capsize=1.5, label=name)  # fmt: skip
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_yticks(np.arange(len(variations)), labels, fontsize=7)
        ax.invert_yaxis()
        ax.set_title(claim, fontsize=8)
        ax.set_xlabel("difference of pooled rms_ln (a − b), 95% CI", fontsize=7)
        ax.tick_params(axis="x", labelsize=7)
        ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, frameon=False)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out
