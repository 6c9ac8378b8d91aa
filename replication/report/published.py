"""The papers' published numbers (``published.yaml``) as a tidy table, plus their contradictions.

Nothing here knows about runs: this module only reads and checks the transcription.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from replication.errors import ConfigError

PUBLISHED_YAML = Path(__file__).with_name("published.yaml")

ENTRY_FIELDS = (
    "id",
    "paper",
    "table",
    "row",
    "column",
    "quantity",
    "value",
    "printed",
    "unit",
    "cue",
    "source",
    "note",
)
QUANTITIES = ("rms", "average_rms", "n_features", "time_s")
UNITS = {
    "rms": "unspecified (read as rms_ln)",
    "average_rms": "unspecified (read as rms_ln)",
    "n_features": "count",
    "time_s": "seconds",
}


@dataclass(frozen=True)
class Contradiction:
    """One place where a paper disagrees with itself or with the data set.

    Attributes
    ----------
    id, paper, kind, text : str
        Key, paper id ("000"/"001"), category (e.g. ``swapped_cells``) and our description.
    entries : tuple of str
        Ids of the published entries concerned.
    extra : dict
        Any further fields of the YAML record (e.g. ``text_reading``, ``text_value``).
    """

    id: str
    paper: str
    kind: str
    text: str
    entries: tuple[str, ...]
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Published:
    """The transcription of both papers.

    Attributes
    ----------
    entries : pandas.DataFrame
        One row per printed table cell, columns :data:`ENTRY_FIELDS` plus ``environment``,
        ``text_base``, ``paper_title`` and ``decimals`` (digits after the point as printed).
    contradictions : list of Contradiction
    papers : dict
        Paper id -> dict with ``short_title``, ``title``, ``cues``, ``environments``...
    variants : dict
        Variant name -> dict with ``label``, ``base`` and ``papers``.
    environments : dict
        Environment name -> display label.
    """

    entries: pd.DataFrame
    contradictions: list[Contradiction]
    papers: dict[str, dict[str, Any]]
    variants: dict[str, dict[str, Any]]
    environments: dict[str, str]

    def value(
        self, paper: str, table: int, quantity: str, cue: str, environment: str | None = None
    ) -> float | None:
        """Return one published value, or None if the paper prints no such cell."""
        df = self.entries
        sel = (
            (df["paper"] == paper)
            & (df["table"] == table)
            & (df["quantity"] == quantity)
            & (df["cue"] == cue)
        )
        if environment is not None:
            sel &= df["environment"] == environment
        hit = df[sel]
        return None if hit.empty else float(hit["value"].iloc[0])

    def contradictions_for(self, entry_id: str) -> list[Contradiction]:
        """Return the contradictions that name the entry ``entry_id``."""
        return [c for c in self.contradictions if entry_id in c.entries]

    def label(self, cue: str) -> str:
        """Return the display label of a variant (the name itself if unknown)."""
        return str(self.variants.get(cue, {}).get("label", cue))

    def env_label(self, env: str) -> str:
        """Return the display label of an environment (the name itself if unknown)."""
        return str(self.environments.get(env, env))


def decimals(printed: str) -> int:
    """Return the number of digits after the decimal point of a printed number ("0.840" -> 3)."""
    exp = Decimal(printed).as_tuple().exponent
    return max(0, -int(exp))


def load_published(path: Path | None = None) -> Published:
    """Read and check ``published.yaml``.

    Parameters
    ----------
    path : Path, optional
        Defaults to the ``published.yaml`` next to this module.

    Returns
    -------
    Published

    Raises
    ------
    ConfigError
        If the file is unreadable, or an entry lacks a field, repeats an id, or a contradiction
        names an unknown entry.
    """
    path = PUBLISHED_YAML if path is None else Path(path)
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read published numbers ({exc})") from exc
    if not isinstance(raw, dict) or "entries" not in raw:
        raise ConfigError(f"{path}: expected a mapping with an 'entries' list")

    papers = {str(k): dict(v) for k, v in (raw.get("papers") or {}).items()}
    rows: list[dict[str, Any]] = []
    for i, e in enumerate(raw["entries"]):
        missing = [f for f in ENTRY_FIELDS if f not in e]
        if missing:
            raise ConfigError(f"{path}: entry {i} ({e.get('id', '?')}) lacks {', '.join(missing)}")
        if e["quantity"] not in QUANTITIES:
            raise ConfigError(f"{path}: entry {e['id']}: unknown quantity {e['quantity']!r}")
        paper = str(e["paper"])
        if paper not in papers:
            raise ConfigError(f"{path}: entry {e['id']}: unknown paper {paper!r}")
        row = {f: e[f] for f in ENTRY_FIELDS}
        row["paper"] = paper
        row["id"] = str(e["id"])
        row["printed"] = str(e["printed"])
        row["environment"] = e.get("environment")
        row["text_base"] = e.get("text_base")
        row["paper_title"] = papers[paper].get("short_title", paper)
        row["decimals"] = decimals(row["printed"])
        rows.append(row)
    entries = pd.DataFrame(rows)
    entries["text_base"] = entries["text_base"].astype("Int64")
    dup = entries["id"][entries["id"].duplicated()].tolist()
    if dup:
        raise ConfigError(f"{path}: duplicate entry ids {dup}")

    known = set(entries["id"])
    contradictions = []
    for c in raw.get("contradictions") or []:
        ids = tuple(str(x) for x in c.get("entries", []))
        unknown = [x for x in ids if x not in known]
        if unknown:
            raise ConfigError(
                f"{path}: contradiction {c.get('id')} names unknown entries {unknown}"
            )
        extra = {k: v for k, v in c.items() if k not in {"id", "paper", "kind", "text", "entries"}}
        contradictions.append(
            Contradiction(
                id=str(c["id"]),
                paper=str(c["paper"]),
                kind=str(c["kind"]),
                text=" ".join(str(c["text"]).split()),
                entries=ids,
                extra=extra,
            )
        )
    return Published(
        entries=entries,
        contradictions=contradictions,
        papers=papers,
        variants={str(k): dict(v) for k, v in (raw.get("variants") or {}).items()},
        environments={str(k): str(v) for k, v in (raw.get("environments") or {}).items()},
    )


def published_frame(path: Path | None = None) -> pd.DataFrame:
    """Return the tidy table of published numbers (see :class:`Published`)."""
    return load_published(path).entries


def contradictions(path: Path | None = None) -> list[Contradiction]:
    """Return the recorded contradictions of both papers."""
    return load_published(path).contradictions
