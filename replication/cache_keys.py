"""Cache keys derived from the resolved configuration, not from a hand-kept list of settings.

A cached array must be keyed by every config value that can change it. The key of the shared
normal equations (the union Gram of one training set) therefore takes *every* leaf of the
``dataset``, ``features``, ``model`` and ``split`` groups, except the few in
:data:`GRAM_INDEPENDENT`, each of which a test shows cannot change the cached arrays. A new
setting is in the key the day it is added. Per-image feature energies are keyed by the image's
bytes and :meth:`FeatureSettings.key` (every field of the settings), see
:mod:`replication.features.cache`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["GRAM_INDEPENDENT", "GRAM_VERSION", "KEY_GROUPS", "bucket_key", "gram_key", "leaves"]

#: Bumped when the content or layout of a cached Gram changes (3: every pass's float64 updates
#: on one BLAS thread, the first pass of a process too, so it has the bits of the later ones).
GRAM_VERSION = "3"
#: Config groups whose leaves can shape what is cached.
KEY_GROUPS = ("dataset", "features", "model", "split")
#: Leaves that cannot change a union Gram: they act after it (the solve, the clipping), only
#: choose whether it is shared, or are labels. ``tests/test_cache_keys.py`` shows each one.
GRAM_INDEPENDENT = frozenset(
    {"model.ridge", "model.clip", "model.share_gram", "features.name", "split.name"}
)


def leaves(cfg: Mapping[str, Any], groups: Iterable[str] = KEY_GROUPS) -> dict[str, Any]:
    """Every leaf of ``groups`` of a resolved config, as ``{"group.key.sub": value}``.

    Lists are leaves (``features.scales``); an empty mapping is a leaf too.
    """
    out: dict[str, Any] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, Mapping) and node:
            for k in sorted(node):
                walk(node[k], f"{prefix}.{k}")
        else:
            out[prefix] = node

    for g in groups:
        walk(cfg.get(g, {}), g)
    return out


def _digest(payload: dict) -> str:
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _keyed_leaves(cfg: Mapping[str, Any], groups: Iterable[str]) -> dict[str, Any]:
    return {k: v for k, v in leaves(cfg, groups).items() if k not in GRAM_INDEPENDENT}


def gram_key(cfg: Mapping[str, Any], fingerprint: str, train: Iterable[str]) -> str:
    """Key of the union Gram of one training set.

    Parameters
    ----------
    cfg : mapping
        The resolved configuration of the run.
    fingerprint : str
        The data set's fingerprint (the contents of its valid pairs).
    train : iterable of str
        The training stems.
    """
    from replication.features.cues import FEATURE_VERSION

    return _digest(
        {
            "v": GRAM_VERSION,
            "feature_code": FEATURE_VERSION,
            "fingerprint": fingerprint,
            "train": sorted(train),
            "config": _keyed_leaves(cfg, KEY_GROUPS),
        }
    )


def bucket_key(cfg: Mapping[str, Any], fingerprint: str) -> str:
    """What runs must share to have their normal equations built in one pass: everything in
    :func:`gram_key` but the split (the training sets differ, the energies do not)."""
    from replication.features.cues import FEATURE_VERSION

    groups = [g for g in KEY_GROUPS if g != "split"]
    return _digest(
        {
            "v": GRAM_VERSION,
            "feature_code": FEATURE_VERSION,
            "fingerprint": fingerprint,
            "config": _keyed_leaves(cfg, groups),
        }
    )
