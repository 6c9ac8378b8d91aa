"""Cue variants as data: which filter banks each variant uses, and the feature settings.

A *bank* is a group of filters on one or two channels; the four banks in canonical (union)
order are ``laws_y`` (9 Laws masks on Y), ``haze_cbcr`` (the averaging mask on Cb, then Cr),
``nb_y`` (6 Nevatia-Babu masks on Y) and ``canny_y`` (one Canny edge map on Y). A variant
(:class:`Cue`) is only a tuple of bank names, read from its ``conf/cue/<name>.yaml``; no
variant has its own code path. Counts and names of its features: :mod:`replication.features.layout`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, fields

from replication.errors import ConfigError
from replication.features.filters import (
    CANNY_THRESHOLD_RULES,
    LAWS_NAMES,
    MASK_SCALINGS,
    NB_NAMES,
    PADDING_MODES,
    CannySettings,
)

__all__ = [
    "BANKS",
    "CUES",
    "FEATURE_VERSION",
    "UNION",
    "Bank",
    "Cue",
    "FeatureSettings",
    "check_banks",
    "get_cue",
]

#: Bumped whenever the numbers the feature code produces change; part of the cache key.
#: 2: energies are per-patch means (not sums); exact uint8 Y for Canny; round_ycbcr,
#: mask_scaling and padding=valid_copy. 3: the column-band sums on one BLAS thread in every
#: process (an entry computed in a process with more threads had other last bits).
FEATURE_VERSION = "3"


@dataclass(frozen=True)
class Bank:
    """One filter bank.

    Attributes
    ----------
    name : str
        e.g. ``"laws_y"``.
    channels : tuple of str
        YCbCr channels the bank reads.
    filters : tuple of str
        Names of its outputs, in order (``"E3L3"``, ``"Cb"``, ``"NB30"``, ``"canny"``).
    """

    name: str
    channels: tuple[str, ...]
    filters: tuple[str, ...]

    @property
    def n_filters(self) -> int:
        """Number of filter outputs."""
        return len(self.filters)


#: The banks in canonical (union) order.
BANKS: dict[str, Bank] = {
    "laws_y": Bank("laws_y", ("Y",), LAWS_NAMES),
    "haze_cbcr": Bank("haze_cbcr", ("Cb", "Cr"), ("Cb", "Cr")),
    "nb_y": Bank("nb_y", ("Y",), NB_NAMES),
    "canny_y": Bank("canny_y", ("Y",), ("canny",)),
}
#: Bank names of the union of all variants, in canonical order.
UNION: tuple[str, ...] = tuple(BANKS)


def check_banks(banks: Iterable[str]) -> tuple[str, ...]:
    """Validate bank names and return them in canonical order (duplicates removed).

    Raises
    ------
    ConfigError
        On an unknown bank name.
    """
    banks = tuple(banks)
    unknown = [b for b in banks if b not in BANKS]
    if unknown:
        raise ConfigError(
            f"unknown filter bank(s) {', '.join(map(repr, unknown))}; valid: {', '.join(UNION)}"
        )
    return tuple(b for b in UNION if b in banks)


@dataclass(frozen=True)
class Cue:
    """A cue variant: a name and the banks (canonical order) its features come from."""

    name: str
    banks: tuple[str, ...]


def _load_cues() -> dict[str, Cue]:
    """The variants, read from the cue group of the package's configs (``conf/cue/*.yaml``).

    The YAML files are the one definition of which banks a variant uses; the file name is the
    variant's name and must equal its ``name`` field.
    """
    from importlib import resources

    import yaml

    cues = {}
    folder = resources.files("replication.conf").joinpath("cue")
    for entry in sorted(folder.iterdir(), key=lambda p: p.name):
        if not entry.name.endswith(".yaml"):
            continue
        doc = yaml.safe_load(entry.read_text(encoding="utf-8")) or {}
        name = entry.name[: -len(".yaml")]
        if doc.get("name") != name or not isinstance(doc.get("banks"), list):
            raise ConfigError(f"conf/cue/{entry.name}: needs name: {name} and a banks list")
        cues[name] = Cue(name, check_banks(doc["banks"]))
    return cues


#: The variants of the two papers (and SCN's bias-only floor), from ``conf/cue/``.
CUES: dict[str, Cue] = _load_cues()


def get_cue(name: str) -> Cue:
    """The :class:`Cue` called ``name``.

    Raises
    ------
    ConfigError
        If ``name`` is not a key of :data:`CUES`; the message lists the valid names.
    """
    try:
        return CUES[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown cue {name!r}; valid cues: {', '.join(CUES)}") from None


def _numbers(name: str, values, what: str = "a list of finite numbers") -> tuple[float, ...]:
    """``values`` as finite floats; :class:`ConfigError` naming ``features.<name>`` otherwise."""
    bad = ConfigError(f"features.{name}: need {what}, got {values!r}")
    if isinstance(values, str | bytes | Mapping):
        raise bad
    try:
        items = list(values)
    except TypeError:
        raise bad from None
    out = []
    for v in items:
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise bad
        if not math.isfinite(float(v)):
            raise bad
        out.append(float(v))
    return tuple(out)


def _flag(name: str, value) -> bool:
    """``value`` as a bool (``true``/``false``, or 0/1); :class:`ConfigError` otherwise."""
    if isinstance(value, bool):
        return value
    if isinstance(value, int | numbers.Integral) and value in (0, 1):
        return bool(value)
    raise ConfigError(f"features.{name}: need true or false, got {value!r}")


@dataclass(frozen=True)
class FeatureSettings:
    """Every choice the papers leave open about the features (defaults: see conf/features/).

    Attributes
    ----------
    scales : tuple of int
        Down-sampling factors, odd, strictly increasing, starting with 1.
    powers : tuple of float
        Exponents k of the energies, the per-patch mean of |I * F|^k (SCN and both papers:
        k = 1, 2; the Make3D code's feature generation: k = 2, 4).
    padding : {"replicate", "reflect", "valid_copy"}
        Border handling of every mask: pad the image (``cv2.BORDER_REPLICATE`` /
        ``cv2.BORDER_REFLECT``), or the Make3D code's 'valid' response with its outermost rows
        and columns copied outward (replicate along an axis shorter than the mask; Canny's
        smoothing uses replicate).
    round_ycbcr : bool
        Round Y, Cb, Cr to integers before filtering, as MATLAB's ``rgb2ycbcr`` on a uint8
        image does (exact round half up; see :mod:`replication.features.color`).
    mask_scaling : {"plain", "make3d_code"}
        ``plain``: integer Laws masks, averaging mask L3'L3 / 16, Nevatia-Babu / 2000.
        ``make3d_code``: the Make3D code's L3 = [1 2 1] / 25.6 in the Laws and averaging masks
        (Nevatia-Babu / 2000 as well). See :mod:`replication.features.filters`.
    canny_thresholds : {"fixed", "matlab_auto"}
        ``fixed``: the hysteresis thresholds are ``canny_low``, ``canny_high``.
        ``matlab_auto``: computed per image by the rule of MATLAB's ``edge(I, 'canny')``
        without thresholds (:func:`replication.features.energies.matlab_auto_thresholds`);
        ``canny_low`` and ``canny_high`` must then be None (null).
    canny_low, canny_high : float or None
        Canny hysteresis thresholds on the uint8 Y channel (Sobel gradient magnitude units),
        under ``canny_thresholds="fixed"``.
    canny_blur_sigma : float
        Gaussian pre-smoothing sigma in pixels (0 = none).
    canny_l2 : bool
        L2 gradient norm in Canny.
    canny_output : {"binary", "magnitude"}
        0/1 edge map, or gradient magnitude on the edges.
    color : {"bt601_studio"}
        Colour transform: MATLAB ``rgb2ycbcr`` (studio-range BT.601), the only one implemented;
        a field so that runs and reports name it.

    Raises
    ------
    ConfigError
        On any value outside the above (the message names ``features.<field>``): every field
        that exists changes the energies or refuses the value.
    """

    scales: tuple[int, ...] = (1, 3, 9)
    powers: tuple[float, ...] = (1, 2)
    padding: str = "replicate"
    canny_thresholds: str = "fixed"
    canny_low: float | None = 50.0
    canny_high: float | None = 150.0
    canny_blur_sigma: float = 1.0
    canny_l2: bool = True
    canny_output: str = "binary"
    color: str = "bt601_studio"
    round_ycbcr: bool = False
    mask_scaling: str = "plain"

    def __post_init__(self) -> None:
        if not isinstance(self.color, str) or self.color != "bt601_studio":
            raise ConfigError(f"features.color: {self.color!r} is not one of bt601_studio")
        if not isinstance(self.mask_scaling, str) or self.mask_scaling not in MASK_SCALINGS:
            raise ConfigError(
                f"features.mask_scaling: {self.mask_scaling!r} is not one of "
                f"{', '.join(MASK_SCALINGS)}"
            )
        if not isinstance(self.padding, str) or self.padding not in PADDING_MODES:
            raise ConfigError(
                f"features.padding: {self.padding!r} is not one of "
                f"{', '.join(sorted(PADDING_MODES))}"
            )
        scales = _numbers("scales", self.scales)
        powers = _numbers("powers", self.powers)
        if (
            not scales
            or any(s != int(s) for s in scales)
            or scales[0] != 1
            or any(int(s) % 2 == 0 for s in scales)
            or any(b <= a for a, b in itertools.pairwise(scales))
        ):
            raise ConfigError(
                f"features.scales: need odd integers, strictly increasing, starting with 1; "
                f"got {self.scales!r}"
            )
        if not powers or any(not p > 0 for p in powers) or len(set(powers)) != len(powers):
            raise ConfigError(
                f"features.powers: need distinct positive numbers, got {self.powers!r}"
            )
        object.__setattr__(self, "scales", tuple(int(s) for s in scales))
        object.__setattr__(self, "powers", tuple(int(p) if p == int(p) else p for p in powers))
        for name in ("round_ycbcr", "canny_l2"):
            object.__setattr__(self, name, _flag(name, getattr(self, name)))
        if (
            not isinstance(self.canny_thresholds, str)
            or self.canny_thresholds not in CANNY_THRESHOLD_RULES
        ):
            raise ConfigError(
                f"features.canny_thresholds: {self.canny_thresholds!r} is not one of "
                f"{', '.join(CANNY_THRESHOLD_RULES)}"
            )
        finite = ["canny_blur_sigma"]
        if self.canny_thresholds == "fixed":
            finite = ["canny_low", "canny_high", *finite]
        elif self.canny_low is not None or self.canny_high is not None:
            raise ConfigError(
                "features.canny_low/canny_high: not used under "
                "features.canny_thresholds=matlab_auto (the thresholds come from each image); "
                f"set them to null, got {self.canny_low!r}, {self.canny_high!r}"
            )
        for name in finite:
            value = getattr(self, name)
            bad = ConfigError(f"features.{name}: need a finite number, got {value!r}")
            if isinstance(value, str | bytes | bool) or not isinstance(value, numbers.Real):
                raise bad
            if not math.isfinite(float(value)):
                raise bad
            object.__setattr__(self, name, float(value))
        self.canny  # validates the Canny fields  # noqa: B018

    @property
    def canny(self) -> CannySettings:
        """The Canny fields as a :class:`~replication.features.filters.CannySettings`."""
        return CannySettings(
            low=self.canny_low,
            high=self.canny_high,
            blur_sigma=self.canny_blur_sigma,
            l2=self.canny_l2,
            output=self.canny_output,
            thresholds=self.canny_thresholds,
        )

    def to_dict(self) -> dict:
        """The settings as plain JSON-able values."""
        d = asdict(self)
        d["scales"] = list(self.scales)
        d["powers"] = list(self.powers)
        return d

    def key(self) -> str:
        """A stable hex digest of every setting and :data:`FEATURE_VERSION` (cache key).

        ``canny_thresholds`` is left out of the digest when it is ``"fixed"``: the keys made
        before that field existed described the fixed rule (``canny_low``, ``canny_high``),
        so a ``fixed`` key is the key those settings always had and the feature cache written
        then stays valid. ``matlab_auto`` is in the digest (and ``canny_low``, ``canny_high``
        are null there), so a key still tells apart every pair of settings whose energies
        differ.
        """
        fields_ = self.to_dict()
        if fields_["canny_thresholds"] == "fixed":
            del fields_["canny_thresholds"]
        payload = json.dumps(
            {"version": FEATURE_VERSION, **fields_}, sort_keys=True, separators=(",", ":")
        )
        return hashlib.sha256(payload.encode()).hexdigest()[:20]

    @classmethod
    def from_mapping(cls, mapping: Mapping | None) -> FeatureSettings:
        """Build settings from a config mapping; unknown keys raise :class:`ConfigError`.

        ``name`` (the preset's label, e.g. ``default``) is not a setting and is ignored.
        """
        mapping = dict(mapping or {})
        mapping.pop("name", None)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(mapping) - known)
        if unknown:
            raise ConfigError(
                f"features: unknown key(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}"
            )
        for name in ("scales", "powers"):
            if name in mapping and not isinstance(mapping[name], str | bytes):
                try:
                    mapping[name] = tuple(mapping[name])
                except TypeError:
                    raise ConfigError(
                        f"features.{name}: need a list, got {mapping[name]!r}"
                    ) from None
        return cls(**mapping)
