"""The published Test134 criteria as data (``protocols.yaml``) and the one evaluator for them.

Each protocol says how a published script turns a laser grid into a 460 x 345 map, which pixels
count and how errors are pooled; :func:`score_protocols` applies those rules to a run's
predictions (one value per laser cell, resized to the map with MATLAB's 'bilinear', as the
scripts do with a network's output) and the stored ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from replication.errors import ConfigError
from replication.evaluation.resize import METHODS, Resizer

PROTOCOLS_YAML = Path(__file__).with_name("protocols.yaml")
POOLINGS = ("pixels", "images")
QUANTIZE = ("none", "uint16_minmax")
#: The three errors every protocol reports.
PROTOCOL_METRICS = ("rel", "log10", "rms_m")


@dataclass(frozen=True)
class Protocol:
    """One published script's scoring rules (see ``protocols.yaml`` for the fields)."""

    name: str
    label: str
    criterion: str
    map_size: tuple[int, int]
    gt_quantize: str
    gt_resize: str
    pred_resize: str
    mask: tuple[float, float] | None
    pooling: str
    expect_images: int | None
    sources: tuple[dict[str, str], ...] = field(default_factory=tuple)


def _protocol(path: Path, i: int, r: Any) -> Protocol:
    where = f"{path}: protocol {i}"
    if not isinstance(r, dict):
        raise ConfigError(f"{where} is not a mapping")
    missing = [k for k in ("name", "label", "criterion", "map_size", "gt", "pred", "mask",
                           "pooling", "expect_images", "sources") if k not in r]  # fmt: skip
    if missing:
        raise ConfigError(f"{where} ({r.get('name', '?')}) lacks {', '.join(missing)}")
    name = str(r["name"])
    size = r["map_size"]
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(x, int) and x > 0
                                                              for x in size)):  # fmt: skip
        raise ConfigError(f"{where} ({name}): map_size must be [rows, cols] positive integers")
    gt, pred = dict(r["gt"] or {}), dict(r["pred"] or {})
    if gt.get("resize") not in METHODS or pred.get("resize") not in METHODS:
        raise ConfigError(f"{where} ({name}): gt/pred resize must be one of {', '.join(METHODS)}")
    if gt.get("quantize", "none") not in QUANTIZE:
        raise ConfigError(f"{where} ({name}): gt quantize must be one of {', '.join(QUANTIZE)}")
    if r["pooling"] not in POOLINGS:
        raise ConfigError(f"{where} ({name}): pooling must be one of {', '.join(POOLINGS)}")
    mask = r["mask"]
    if mask is not None:
        if not isinstance(mask, dict) or set(mask) != {"gt_above", "gt_below"}:
            raise ConfigError(f"{where} ({name}): mask needs gt_above and gt_below (or null)")
        mask = (float(mask["gt_above"]), float(mask["gt_below"]))
    if not r["sources"]:
        raise ConfigError(f"{where} ({name}): names no source")
    exp = r["expect_images"]
    return Protocol(name=name, label=str(r["label"]), criterion=str(r["criterion"]),
                    map_size=(size[0], size[1]), gt_quantize=str(gt.get("quantize", "none")),
                    gt_resize=str(gt["resize"]), pred_resize=str(pred["resize"]), mask=mask,
                    pooling=str(r["pooling"]), expect_images=None if exp is None else int(exp),
                    sources=tuple(dict(s) for s in r["sources"]))  # fmt: skip


def load_protocols(path: Path | None = None) -> tuple[Protocol, ...]:
    """Read and check ``protocols.yaml`` (default: the one next to this module).

    Raises
    ------
    ConfigError
        Unreadable file, a protocol lacking a field or with an unknown rule, repeated names.
    """
    path = PROTOCOLS_YAML if path is None else Path(path)
    return _load(path.resolve())


@cache
def _load(path: Path) -> tuple[Protocol, ...]:
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read evaluation protocols ({exc})") from exc
    if not isinstance(raw, dict) or not isinstance(raw.get("protocols"), list):
        raise ConfigError(f"{path}: expected a mapping with a 'protocols' list")
    out = tuple(_protocol(path, i, r) for i, r in enumerate(raw["protocols"]))
    names = [p.name for p in out]
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: duplicate protocol names {names}")
    return out


def quantize_uint16_minmax(d: np.ndarray) -> np.ndarray:
    """DepthTransfer's storage of a depth map: ``uint16(round(65535 * imnormalize(d)))`` read
    back as ``png / 65535 * (max - min) + min`` (``createData.m``, ``loadData.m``).

    Parameters
    ----------
    d : np.ndarray
        Depth map, metres, any shape. NaN is ignored by min/max as in MATLAB.

    Returns
    -------
    np.ndarray, float64, same shape
    """
    d = np.asarray(d, dtype=np.float64)
    lo, hi = np.nanmin(d), np.nanmax(d)
    if abs(hi - lo) < 1e-8:  # imnormalize leaves a flat map unchanged; uint16() saturates
        return np.full_like(d, lo)
    # MATLAB's round() takes halves away from zero; the normalised values are >= 0
    stored = np.floor(65535.0 * (d - lo) / (hi - lo) + 0.5)
    return stored / 65535.0 * (hi - lo) + lo


def _check_pred(pred: np.ndarray, depth: np.ndarray) -> None:
    if pred.ndim != 3 or pred.shape != depth.shape:
        raise ValueError(f"expected (N, R, C) pred and depth, got {pred.shape}, {depth.shape}")
    if np.any(~(pred > 0)) or not np.all(np.isfinite(pred)):
        raise ValueError("predicted depth must be finite and > 0 on every grid cell")


_LN10 = float(np.log(10.0))


class _ImageScorer:
    """One image's ground-truth map under a protocol and the sums of any prediction's errors
    against it, in buffers reused from image to image (each fresh map-sized temporary would
    fault in its pages again)."""

    def __init__(self, p: Protocol, grid: tuple[int, int]):
        self.p = p
        self.resizers = {m: Resizer(grid, p.map_size, m) for m in {p.gt_resize, p.pred_resize}}
        self.gm, self.log_gm, self.d, self.a, self.b = (np.empty(p.map_size) for _ in range(5))
        self.drop = np.empty(p.map_size, bool)

    def truth(self, depth: np.ndarray) -> None:
        """Take image ``depth`` (R, C) as the ground truth the next :meth:`sums` score."""
        p = self.p
        gt = quantize_uint16_minmax(depth) if p.gt_quantize == "uint16_minmax" else depth
        self.resizers[p.gt_resize](gt, out=self.gm)
        if p.mask is not None:
            lo, hi = p.mask
            np.logical_not((self.gm > lo) & (self.gm < hi), out=self.drop)
            self.n = float(self.drop.size - np.count_nonzero(self.drop))
        else:
            self.n = float(self.gm.size)
        with np.errstate(invalid="ignore", divide="ignore"):
            np.log(self.gm, out=self.log_gm)

    def sums(self, pred: np.ndarray) -> dict[str, float]:
        """Sums over the kept pixels of ``|gt - pred| / gt``, ``(gt - pred)^2`` and
        ``|log10 gt - log10 pred|`` for prediction ``pred`` (R, C), and their count."""
        gm, d, a, b = self.gm, self.d, self.a, self.b
        self.resizers[self.p.pred_resize](pred, out=b)
        with np.errstate(invalid="ignore", divide="ignore"):
            np.subtract(gm, b, out=d)
            np.log(b, out=b)
            np.subtract(self.log_gm, b, out=b)  # ln(gt / pred); the sum is divided by ln 10
            np.abs(b, out=b)
            np.abs(d, out=a)
            np.divide(a, gm, out=a)
            np.multiply(d, d, out=d)
        if self.p.mask is not None:  # where(), not a product: a dropped pixel may be inf or NaN
            for t in (a, d, b):
                np.copyto(t, 0.0, where=self.drop)
        return {"n": self.n, "rel": float(a.sum()), "sq": float(d.sum()),
                "log10": float(b.sum()) / _LN10}  # fmt: skip


def _score(p: Protocol, preds: list[np.ndarray], depth: np.ndarray) -> list[dict[str, Any]]:
    """:func:`score_protocol` of several predictions of the same ground truth (each ground-truth
    map is resized, masked and its log taken once for all of them)."""
    n, grid = depth.shape[0], depth.shape[1:]
    out: dict[str, Any] = {
        "label": p.label,
        "criterion": p.criterion,
        "map_size": list(p.map_size),
        "grid_shape": list(grid),
        "n_images": n,
        "n_images_expected": p.expect_images,
        "images_as_expected": None if p.expect_images is None else n == p.expect_images,
    }
    if grid[0] > p.map_size[0] or grid[1] > p.map_size[1]:
        reason = (f"grid {grid[0]} x {grid[1]} is larger than the {p.map_size[0]} x "
                  f"{p.map_size[1]} map on some axis: MATLAB would antialias, not implemented")  # fmt: skip
        return [out | {"scored": False, "reason": reason, "n_pixels": 0,
                       **{k: None for k in PROTOCOL_METRICS}} for _ in preds]  # fmt: skip
    scorer = _ImageScorer(p, grid)
    per_image: list[list[dict[str, float]]] = [[] for _ in preds]
    for i in range(n):
        scorer.truth(depth[i])
        for k, pred in enumerate(preds):
            per_image[k].append(scorer.sums(pred[i]))
    return [out | _pooled(p, s) for s in per_image]


def _pooled(p: Protocol, per_image: list[dict[str, float]]) -> dict[str, Any]:
    """The protocol's three errors from the per-image sums (:meth:`_ImageScorer.sums`), pooled
    by its rule."""
    n_pix = sum(s["n"] for s in per_image)
    if p.pooling == "pixels":
        tot = {k: sum(s[k] for s in per_image) for k in ("rel", "sq", "log10")}
        vals = {"rel": tot["rel"] / n_pix, "log10": tot["log10"] / n_pix,
                "rms_m": float(np.sqrt(tot["sq"] / n_pix))} if n_pix else  \
            {k: float("nan") for k in PROTOCOL_METRICS}  # fmt: skip
    else:
        vals = {
            "rel": float(np.mean([s["rel"] / s["n"] for s in per_image])),
            "log10": float(np.mean([s["log10"] / s["n"] for s in per_image])),
            "rms_m": float(np.mean([np.sqrt(s["sq"] / s["n"]) for s in per_image])),
        }
    return {"scored": True, "n_pixels": int(n_pix), **vals}


def score_protocol(p: Protocol, pred: np.ndarray, depth: np.ndarray) -> dict[str, Any]:
    """One protocol's rel, log10 and rms (m) of N test images.

    Parameters
    ----------
    p : Protocol
    pred : np.ndarray, shape (N, R, C)
        Predicted depth per laser cell, metres, finite and > 0 everywhere.
    depth : np.ndarray, shape (N, R, C)
        Ground truth as stored (``Position3DGrid(:,:,4)``, invalid cells keep their value).

    Returns
    -------
    dict
        ``label``, ``criterion``, ``map_size``, ``grid_shape``, ``rel``, ``log10``, ``rms_m``,
        ``n_images``, ``n_pixels`` (pixels counted), ``n_images_expected`` and
        ``images_as_expected`` (None when the script asserts no count), ``scored``; when the
        grid cannot be resized by MATLAB's enlarging rules (it is larger than the map on some
        axis) ``scored`` is False, the errors are None and ``reason`` says why.
    """
    pred = np.asarray(pred, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    _check_pred(pred, depth)
    return _score(p, [pred], depth)[0]


def score_protocols(
    pred: np.ndarray, depth: np.ndarray, protocols: tuple[Protocol, ...] | None = None
) -> dict[str, dict[str, Any]]:
    """Every protocol's block (:func:`score_protocol`), keyed by protocol name.

    Each block also holds ``oracle``: the same protocol's rel / log10 / rms_m when the
    prediction is the ground-truth grid itself (None if some stored cell is not finite and
    > 0). It is the protocol's floor for any per-cell predictor: a protocol that resizes
    ground truth and prediction by different rules (``laina_c1``: nearest against bilinear)
    does not score a perfect grid prediction as zero. It depends on the protocol, the ground
    truth and the BLAS threads alone (the bilinear resize is a matrix product, whose last bits
    depend on the threads), so a process keeps the oracles of its last 16 (protocol, every byte
    of ``depth``, BLAS threads) and scores each of them once.
    """
    protocols = load_protocols() if protocols is None else protocols
    depth = np.asarray(depth, dtype=np.float64)
    exact = bool(np.all(np.isfinite(depth)) and np.all(depth > 0))
    pred = np.asarray(pred, dtype=np.float64)
    _check_pred(pred, depth)
    digest = _digest(depth) + "|" + _blas_threads() if exact else None
    out = {}
    for p in protocols:
        key = (repr(p), digest)
        known = _ORACLES.get(key) if exact else None
        if exact and known is None:
            # the oracle is scored in the same pass over the ground-truth maps
            blocks = _score(p, [pred, depth], depth)
            known = ({k: blocks[1][k] for k in PROTOCOL_METRICS} if blocks[0]["scored"] else None,)
            while len(_ORACLES) >= _ORACLES_KEPT:
                del _ORACLES[next(iter(_ORACLES))]  # the oldest
            _ORACLES[key] = known
        else:
            blocks = _score(p, [pred], depth)
        block = blocks[0]
        oracle = known[0] if known is not None else None
        block["oracle"] = dict(oracle) if exact and block["scored"] and oracle else None
        out[p.name] = block
    return out


#: Oracle blocks already scored in this process, by (protocol, ground truth and BLAS threads):
#: the oracle does not depend on the prediction, and every run of a sweep scores the same test
#: set's.
_ORACLES: dict[tuple[str, str], tuple[dict[str, float] | None]] = {}
_ORACLES_KEPT = 16


def _blas_threads() -> str:
    """The BLAS/OpenMP libraries and their thread counts, as a run records them
    (:func:`replication.provenance.threads`), as text."""
    from replication.provenance import threads

    return repr(threads()["blas"])


def _digest(depth: np.ndarray) -> str:
    """sha256 of a ground-truth array's shape, dtype and every byte."""
    import hashlib

    a = np.ascontiguousarray(depth)
    h = hashlib.sha256(f"{a.shape}|{a.dtype.str}|".encode())
    h.update(memoryview(a).cast("B"))
    return h.hexdigest()
