"""Train/test splits of a data set's stems: seeded and stratified, or fixed in a JSON file."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from replication.atomic import write_json
from replication.errors import ConfigError

#: Split protocols (``split.protocol``): the papers' seeded draw from Train400, and the later
#: literature's fixed Train400 -> Test134 benchmark.
PROTOCOLS = ("random", "train400_test134")
#: The Make3D sets each protocol may put in train and in test (a split file is checked too).
PROTOCOL_SETS: dict[str, dict[str, tuple[str, ...]]] = {
    "random": {"train": ("train400",), "test": ("train400",)},
    "train400_test134": {"train": ("train400",), "test": ("test134",)},
}
_SET_NAMES = {"train400": "Train400", "test134": "Test134"}

#: ``split.n_train`` / ``split.n_test`` value that fits the sizes to the usable data.
AUTO = "auto"
#: The papers' sizes, taken by ``auto`` when all of Train400 is usable.
PAPERS_SIZES = (300, 100)
PAPERS_POOL = sum(PAPERS_SIZES)
#: Fewest usable Train400 pairs ``auto`` draws a split from (3 to train, 1 to test).
MIN_AUTO_POOL = 4
#: How a split's sizes were chosen (``Split.sizes_rule``).
SIZES_RULES = {
    "papers": "auto: the papers' 300/100 (all 400 Train400 pairs usable)",
    "three_to_one": "auto: 3:1 of the usable Train400 pairs",
    "explicit": "split.n_train and split.n_test as given",
    "file": "the split file's own lists",
    "every_usable_pair": "every usable Train400 pair to train, every usable Test134 pair to test",
}


@dataclass(frozen=True)
class Split:
    """A train/test split of stems.

    Attributes
    ----------
    train, test : tuple of str
        Stems, each sorted; the two are disjoint.
    seed : int or None
        The seed that drew the split (None when it was not drawn).
    source : str
        Where it came from: "random", "stratified", "train400_test134" or ``"file:<path>"``.
    left_out : tuple of (stem, reason)
        Stems the protocol or the split file wanted but the data set could not give (skipped
        as bad, or not found), with the reason.
    sizes_rule : str or None
        Which rule gave the sizes: a key of :data:`SIZES_RULES` ("papers", "three_to_one",
        "explicit", "file", "every_usable_pair"); None when not recorded.
    sizes_note : str
        The rule in words, with the counts it used (usable and skipped Train400 pairs).
    """

    train: tuple[str, ...]
    test: tuple[str, ...]
    seed: int | None
    source: str
    left_out: tuple[tuple[str, str], ...] = ()
    sizes_rule: str | None = None
    sizes_note: str = ""

    def __post_init__(self) -> None:
        for name in ("train", "test"):
            stems = getattr(self, name)
            if isinstance(stems, str) or not all(isinstance(s, str) for s in stems):
                raise ConfigError(f"split {name} must be a list of stem strings")
            if len(set(stems)) != len(stems):
                raise ConfigError(f"split {name} names a stem twice")
            object.__setattr__(self, name, tuple(sorted(stems)))
        overlap = sorted(set(self.train) & set(self.test))
        if overlap:
            raise ConfigError(f"split train and test share stems: {', '.join(overlap[:5])}")
        if self.sizes_rule is not None and self.sizes_rule not in SIZES_RULES:
            raise ConfigError(
                f"split sizes_rule {self.sizes_rule!r}: use one of {', '.join(SIZES_RULES)}"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form: ``{"train": [...], "test": [...], "seed": ..., "source": ...,
        "left_out": [{"stem", "reason"}, ...], "sizes_rule": ..., "sizes_note": ...}``."""
        return {
            "train": list(self.train),
            "test": list(self.test),
            "seed": self.seed,
            "source": self.source,
            "left_out": [{"stem": s, "reason": r} for s, r in self.left_out],
            "sizes_rule": self.sizes_rule,
            "sizes_note": self.sizes_note,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "split") -> Split:
        """Build a split from :meth:`to_dict` output; ConfigError (naming ``where``) if malformed."""
        if not isinstance(data, Mapping) or "train" not in data or "test" not in data:
            raise ConfigError(f"{where}: expected an object with 'train' and 'test' lists")
        seed = data.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ConfigError(f"{where}: seed must be an integer or null, got {seed!r}")
        for key in ("train", "test"):
            if not isinstance(data[key], list):
                raise ConfigError(f"{where}: {key!r} must be a list of stems")
        left_out = data.get("left_out") or []
        if not isinstance(left_out, list) or not all(
            isinstance(e, Mapping) and isinstance(e.get("stem"), str) for e in left_out
        ):
            raise ConfigError(f"{where}: 'left_out' must be a list of {{stem, reason}} objects")
        try:
            return cls(
                tuple(data["train"]),
                tuple(data["test"]),
                seed,
                str(data.get("source", where)),
                tuple((e["stem"], str(e.get("reason", ""))) for e in left_out),
                data.get("sizes_rule"),
                str(data.get("sizes_note") or ""),
            )
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    def to_json(self, path: Path | str) -> Path:
        """Write the split as JSON (atomically: a reader never sees half a file); return path."""
        return write_json(path, self.to_dict())


def _check_count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def largest_remainder(total: int, weights: Mapping[str, int]) -> dict[str, int]:
    """Share ``total`` among keys in proportion to ``weights`` so the shares sum to ``total``.

    Each key gets the floor of its quota; the units left over go to the largest fractional
    remainders (ties: the key that sorts first). Exact integer arithmetic, no float rounding.

    Parameters
    ----------
    total : int
        Units to share, 0 <= total <= sum of weights.
    weights : mapping of str to int
        Non-negative weights (for a split: stems per category).

    Returns
    -------
    dict of str to int
        Key -> share; a share never exceeds its weight.
    """
    whole = sum(weights.values())
    if whole == 0:
        return dict.fromkeys(weights, 0)
    shares = {k: total * w // whole for k, w in weights.items()}
    remainders = sorted(weights, key=lambda k: (-(total * weights[k] % whole), k))
    for k in remainders[: total - sum(shares.values())]:
        shares[k] += 1
    return shares


def make_split(
    stems: Iterable[str],
    categories: Mapping[str, str] | None = None,
    n_train: int = 300,
    n_test: int = 100,
    seed: int = 0,
) -> Split:
    """Draw a seeded train/test split, stratified by category when there are categories.

    With categories, ``n_train + n_test`` stems are first shared among categories in
    proportion to their sizes, then each category's share among train and test, both by
    largest remainder so the totals are exact. Within a category the stems are drawn by a
    permutation from ``numpy.random.default_rng(seed)``; categories are visited in sorted
    order, so the split depends only on the stems, categories, sizes and seed.

    Parameters
    ----------
    stems : iterable of str
        The data set's stems (order does not matter; no duplicates).
    categories : mapping of str to str, optional
        stem -> category for every stem; None (or one category) draws a plain random split.
    n_train, n_test : int
        Sizes; ``n_train >= 1``, ``n_test >= 0``, ``n_train + n_test <= len(stems)``.
    seed : int
        Seed of the draw.

    Returns
    -------
    Split
        ``source`` is "stratified" or "random".

    Raises
    ------
    ConfigError
        Bad sizes or seed, duplicate stems, or a stem without a category.
    """
    pool = sorted(stems)
    if len(set(pool)) != len(pool):
        raise ConfigError("make_split: the stems contain duplicates")
    n_train = _check_count("n_train", n_train, 1)
    n_test = _check_count("n_test", n_test, 0)
    seed = _check_count("seed", seed, 0)
    if n_train + n_test > len(pool):
        raise ConfigError(
            f"n_train + n_test = {n_train} + {n_test} = {n_train + n_test} is more than the "
            f"{len(pool)} stems to draw from"
        )
    groups: dict[str, list[str]] = {}
    if categories is None:
        groups["all"] = pool
    else:
        missing = [s for s in pool if s not in categories]
        if missing:
            raise ConfigError(f"make_split: stems without a category: {', '.join(missing[:5])}")
        for s in pool:
            groups.setdefault(str(categories[s]), []).append(s)
        groups = dict(sorted(groups.items()))
    sizes = {c: len(g) for c, g in groups.items()}
    n_select = largest_remainder(n_train + n_test, sizes)
    n_trains = largest_remainder(n_train, n_select)
    rng = np.random.default_rng(seed)
    train: list[str] = []
    test: list[str] = []
    for c, members in groups.items():
        drawn = [members[i] for i in rng.permutation(len(members))[: n_select[c]]]
        train += drawn[: n_trains[c]]
        test += drawn[n_trains[c] :]
    source = "stratified" if len(groups) > 1 else "random"
    return Split(tuple(train), tuple(test), seed, source)


def _read_split_file(path: Path) -> Split:
    """The split file as written: its own ``seed`` and ``source`` (ConfigError if unusable)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: split file does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the split file ({exc})") from None
    return Split.from_dict(data, where=str(path))


def load_split(
    path: Path | str,
    stems: Sequence[str] | Iterable[str] | None = None,
    missing: Mapping[str, str] | None = None,
) -> Split:
    """Read a fixed split written by :meth:`Split.to_json`.

    Parameters
    ----------
    path : Path or str
        The JSON file.
    stems : iterable of str, optional
        The data set's usable stems; when given, every stem of the split must be among them,
        or in ``missing``.
    missing : mapping of str to str, optional
        Stems the data set has but could not use (skipped as bad), with the reason: these are
        left out of the split and listed in its ``left_out``, not refused.

    Returns
    -------
    Split
        ``source`` is ``"file:<path>"``; ``seed`` as stored.

    Raises
    ------
    ConfigError
        The file is missing, not JSON, malformed, or names stems not in ``stems``.
    """
    path = Path(path)
    split = _read_split_file(path)
    split = Split(
        split.train,
        split.test,
        split.seed,
        f"file:{path}",
        sizes_rule="file",
        sizes_note=f"{SIZES_RULES['file']} ({path})",
    )
    if stems is not None:
        known = set(stems)
        missing = dict(missing or {})
        gone = {
            s: missing[s] for s in (*split.train, *split.test) if s not in known and s in missing
        }
        if gone:
            split = replace(
                split,
                train=tuple(s for s in split.train if s not in gone),
                test=tuple(s for s in split.test if s not in gone),
                left_out=tuple(sorted(gone.items())),
            )
        unknown = sorted(s for s in (*split.train, *split.test) if s not in known)
        if unknown:
            more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
            raise ConfigError(
                f"{path}: the split names {len(unknown)} stem(s) not in the data set: "
                f"{', '.join(unknown[:5])}{more}"
            )
    return split


def _size_value(key: str, value: object) -> int | str:
    """``auto`` or a positive integer; ConfigError naming ``split.<key>`` otherwise."""
    if value == AUTO:
        return AUTO
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ConfigError(f"split.{key}={value!r}: must be {AUTO} or a positive integer")
    return int(value)


def check_split_config(sp: Mapping[str, Any]) -> None:
    """Check a resolved ``split`` config group; ConfigError naming the key.

    ``protocol: random`` needs ``seed`` and sizes ``n_train``, ``n_test``: both ``auto`` (fit
    to the usable data, see :func:`auto_sizes`) or both positive integers (taken exactly);
    a ``file`` fixes the split instead. ``protocol: train400_test134`` takes every usable
    pair and refuses a seed, sizes or a file.
    """
    protocol = sp.get("protocol", "random")
    if protocol not in PROTOCOLS:
        raise ConfigError(f"split.protocol={protocol!r}: use one of {', '.join(PROTOCOLS)}")
    if protocol == "train400_test134":
        extra = [k for k in ("n_train", "n_test") if sp.get(k) not in (None, AUTO)]
        if sp.get("file") is not None:
            extra.append("file")
        if sp.get("seed") is not None:
            extra.insert(0, "seed")
        if extra:
            raise ConfigError(
                f"split=train400_test134 uses every usable Train400 and Test134 pair: "
                f"split.{', split.'.join(extra)} cannot be set"
            )
        return
    sizes = {k: _size_value(k, sp.get(k, AUTO)) for k in ("n_train", "n_test")}
    if (sizes["n_train"] == AUTO) != (sizes["n_test"] == AUTO):
        raise ConfigError(
            f"split.n_train={sizes['n_train']} with split.n_test={sizes['n_test']}: give both "
            f"sizes as integers, or both as {AUTO} (3:1 of the usable Train400 pairs; the "
            f"papers' 300/100 when all 400 are usable)"
        )
    seed = sp.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"split.seed={seed!r}: must be an integer >= 0")


def auto_sizes(n_usable: int) -> tuple[int, int, str]:
    """The sizes ``split.n_train=auto split.n_test=auto`` give on ``n_usable`` Train400 pairs.

    The papers' 300/100 when exactly 400 pairs are usable (all of Train400), otherwise 3:1:
    ``n_train = floor(3 n / 4)``, ``n_test = n - n_train`` (at 400 the two rules agree).

    Parameters
    ----------
    n_usable : int
        Usable Train400 pairs, >= :data:`MIN_AUTO_POOL`.

    Returns
    -------
    (n_train, n_test, rule)
        ``rule`` is "papers" or "three_to_one" (keys of :data:`SIZES_RULES`).
    """
    if n_usable < MIN_AUTO_POOL:
        raise ConfigError(f"auto split sizes need at least {MIN_AUTO_POOL} pairs, got {n_usable}")
    if n_usable == PAPERS_POOL:
        return (*PAPERS_SIZES, "papers")
    n_train = 3 * n_usable // 4
    return n_train, n_usable - n_train, "three_to_one"


def _count(n: int, what: str) -> str:
    return f"{n} {what}" if n == 1 else f"{n} {what}s"


def _held_out(dataset) -> dict[str, str]:
    """Valid pairs no split may use (stems of the Test134 list found in the Train400 folders:
    ``Make3DDataset.held_out``), with the reason."""
    held = getattr(dataset, "held_out", None)
    return dict(held()) if held is not None else {}


def _train400_pool(dataset) -> list[str]:
    """The Train400 stems a split may use: the usable Train400 pairs but the held-out ones."""
    held = _held_out(dataset)
    return [s for s in dataset.stems("train400") if s not in held]


def _pool_words(dataset) -> str:
    """What split=random can draw from: usable and skipped Train400 pairs, and the Test134
    pairs it never draws, e.g. "399 usable Train400 pairs (1 skipped as bad; the 134 Test134
    pairs are never drawn by split=random)"."""
    usable = len(_train400_pool(dataset))
    skipped = len(dataset.missing("train400"))
    n134 = len(dataset.stems("test134"))
    held = len(_held_out(dataset))
    held_words = (
        f"; {_count(held, 'Test134-list stem')} in the Train400 folders never used" if held else ""
    )
    return (
        f"{_count(usable, 'usable Train400 pair')} ({skipped} skipped as bad{held_words}; the "
        f"{_count(n134, 'Test134 pair')} {'is' if n134 == 1 else 'are'} never drawn by "
        f"split=random)"
    )


def _random_sizes(dataset, sp: Mapping[str, Any]) -> tuple[int, int, str, str]:
    """(n_train, n_test, rule, note) of a ``random`` split on ``dataset``; ConfigError, with
    the counts of usable, skipped and never-drawn pairs, when they do not fit."""
    usable = len(_train400_pool(dataset))
    n_train, n_test = sp.get("n_train", AUTO), sp.get("n_test", AUTO)
    pool = _pool_words(dataset)
    if n_train == AUTO:
        if usable < MIN_AUTO_POOL:
            raise ConfigError(
                f"{dataset.root}: split=random needs at least {MIN_AUTO_POOL} usable Train400 "
                f"pairs (3 to train, 1 to test); the data set has {pool}; see `python -m "
                f"replication data verify {dataset.root}`"
            )
        n_train, n_test, rule = auto_sizes(usable)
        return n_train, n_test, rule, f"{SIZES_RULES[rule]}: {n_train}/{n_test} of {pool}"
    n_train, n_test = int(n_train), int(n_test)
    if n_train + n_test > usable:
        hint = ""
        if usable >= MIN_AUTO_POOL:
            a_train, a_test, _ = auto_sizes(usable)
            hint = f"; split.n_train=auto split.n_test=auto takes {a_train}/{a_test}"
        raise ConfigError(
            f"{dataset.root}: split.n_train + split.n_test = {n_train} + {n_test} = "
            f"{n_train + n_test} is more than the {pool}{hint}"
        )
    return n_train, n_test, "explicit", f"{SIZES_RULES['explicit']}: {n_train}/{n_test} of {pool}"


def _check_sets(split: Split, dataset, protocol: str, where: str) -> None:
    """Refuse a split that puts a stem of a Make3D set in a part the protocol does not draw
    it for (``random``: Train400 only), naming the stems and their set."""
    # usable pairs and the pairs skipped as bad: a file must not name either in the wrong part
    subset = {b.stem: b.subset for b in dataset.skipped if b.stem and b.subset}
    subset |= {p.stem: p.subset for p in dataset.pairs}
    allowed = PROTOCOL_SETS[protocol]
    wrong = []
    for part in ("train", "test"):
        by_set: dict[str, list[str]] = {}
        for s in getattr(split, part):
            if s in subset and subset[s] not in allowed[part]:
                by_set.setdefault(subset[s], []).append(s)
        for name, bad in sorted(by_set.items()):
            more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
            wrong.append(
                f"{_count(len(bad), _SET_NAMES[name] + ' stem')} in {part}: "
                f"{', '.join(sorted(bad)[:5])}{more}"
            )
    if wrong:
        sets = " and ".join(_SET_NAMES[s] for s in sorted(set(allowed["train"] + allowed["test"])))
        hint = " (split=train400_test134 is the Test134 benchmark)" if protocol == "random" else ""
        raise ConfigError(
            f"{where}: split={protocol} draws from {sets} only, but the split names "
            f"{'; '.join(wrong)}{hint}"
        )


def _check_file_draw(recorded: Split, dataset, sp: Mapping[str, Any], where: str) -> None:
    """Refuse ``split.seed`` / ``split.stratify`` that contradict what the split file records.

    A split file fixes the split, while ``split.seed`` names the run folder (``seed<N>``) and
    is part of the run's identity, and metrics.json records the file's seed: so a file that
    records a seed takes only that ``split.seed``. Its ``source`` tells how it was drawn:
    ``stratified`` takes only ``split.stratify=true``; ``random`` (a plain draw) only
    ``split.stratify=false``, unless the data set's Train400 pairs have at most one
    environment (then stratifying draws the same plain split). A file that records no seed,
    or another source (hand-made, or ``file:<path>`` of a run that read a file), has nothing
    to contradict.
    """
    seed = sp.get("seed")
    if recorded.seed is not None and seed != recorded.seed:
        raise ConfigError(
            f"{where}: the split file records seed {recorded.seed}, but split.seed={seed}; a "
            f"split file fixes the split, so split.seed must say the seed it was drawn with "
            f"(it names the run folder and run id; metrics.json records the file's): set "
            f"split.seed={recorded.seed}"
        )
    stratify = bool(sp.get("stratify", True))
    if recorded.source == "stratified" and not stratify:
        raise ConfigError(
            f"{where}: the split file was drawn stratified by environment (source "
            f"'stratified'), but split.stratify=false; set split.stratify=true"
        )
    if recorded.source == "random" and stratify:
        pool = _train400_pool(dataset)
        envs = sorted({dataset.categories.get(s) for s in pool} - {None})
        if len(envs) > 1:
            raise ConfigError(
                f"{where}: the split file was drawn without stratification (source 'random'), "
                f"but split.stratify=true, which stratifies the {len(envs)} environments of "
                f"this data set ({', '.join(envs[:5])}); set split.stratify=false"
            )


def protocol_split(dataset, sp: Mapping[str, Any]) -> Split:
    """The split a resolved ``split`` config asks for, on ``dataset`` (a Make3DDataset).

    - ``random``: drawn from the data set's usable Train400 pairs only (never Test134),
      stratified by environment when there is more than one; sizes ``auto`` (see
      :func:`auto_sizes`) or as given (refused when they do not fit). Or read from
      ``split.file``, which may name Train400 stems only, leaving out (and listing) the stems
      the data set skipped as bad; its recorded seed (and how it was drawn) must agree with
      ``split.seed`` and ``split.stratify`` (:func:`_check_file_draw`).
    - ``train400_test134``: every usable Train400 pair to train, every usable Test134 pair to
      test; the Test134 stems that were skipped or are missing are listed in ``left_out``.

    Under both, a stem of Make3D's Test134 list whose files lie in the Train400 folders
    (``dataset.held_out()``) is never trained on (nor tested on): it is in no part and is
    listed in ``left_out`` with the reason.

    Returns
    -------
    Split
        With ``sizes_rule`` and ``sizes_note`` saying how the sizes were chosen.

    Raises
    ------
    ConfigError
        A bad ``split`` config, sizes that do not fit the usable pairs, or a split file naming
        stems the data set lacks or the protocol does not draw, or whose seed or stratification
        contradicts ``split.seed`` / ``split.stratify``.
    """
    check_split_config(sp)
    protocol = sp.get("protocol", "random")
    held = _held_out(dataset)
    if protocol == "train400_test134":
        train, test = _train400_pool(dataset), dataset.stems("test134")
        if not train or not test:
            raise ConfigError(
                f"{dataset.root}: split=train400_test134 needs Train400 and Test134 pairs; "
                f"found {len(train)} and {len(test)} (see `python -m replication data verify`)"
            )
        left_out = tuple(sorted((dataset.missing("test134") | held).items()))
        note = (
            f"{SIZES_RULES['every_usable_pair']}: {len(train)}/{len(test)} "
            f"({len(dataset.missing('train400'))} Train400 and {len(left_out)} Test134 pairs "
            f"skipped or missing)"
        )
        return Split(
            tuple(train),
            tuple(test),
            None,
            "train400_test134",
            left_out,
            sizes_rule="every_usable_pair",
            sizes_note=note,
        )
    if sp.get("file"):
        path = Path(sp["file"])
        listed = load_split(path)  # the file's own lists, before skipped stems are left out
        _check_sets(listed, dataset, protocol, str(path))
        _check_file_draw(_read_split_file(path), dataset, sp, str(path))
        for key, part in (("n_train", "train"), ("n_test", "test")):
            want, got = sp.get(key, AUTO), len(getattr(listed, part))
            if want != AUTO and int(want) != got:
                raise ConfigError(
                    f"{path}: split.{key}={want}, but the split file lists {got} {part} "
                    f"stems; leave split.{key}={AUTO} with split.file"
                )
        usable = [s for s in dataset.stems() if s not in held]
        split = load_split(path, stems=usable, missing=dataset.missing() | held)
        for part in ("train", "test"):
            if not getattr(split, part):
                gone = f" ({len(split.left_out)} left out as bad)" if split.left_out else ""
                raise ConfigError(f"{path}: the split file leaves no {part} stems{gone}")
        return split
    n_train, n_test, rule, note = _random_sizes(dataset, sp)
    pool = _train400_pool(dataset)
    cats = dataset.categories if sp.get("stratify", True) else None
    if cats is not None:
        cats = {s: cats[s] for s in pool}
        if len(set(cats.values())) <= 1:
            cats = None
    split = make_split(pool, cats, n_train=n_train, n_test=n_test, seed=int(sp["seed"]))
    return replace(split, left_out=tuple(sorted(held.items())), sizes_rule=rule, sizes_note=note)
