"""A fast, deterministic fingerprint of the files of a data set.

Depth files are small (about 0.5 MB each) and hashed whole; images are large, so only their
byte size and first and last 64 KiB are hashed. Any re-encode, crop or truncation of a JPEG
changes those, which is what the fingerprint must catch; a flipped byte mid-file would not be.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

EDGE_BYTES = 64 * 1024
_VERSION = b"make3d-fingerprint-v1\n"


class PairDigest(NamedTuple):
    """What the fingerprint records of one image/depth pair."""

    stem: str
    image_bytes: int
    depth_bytes: int
    image_sha256: str  # of the image's size, first and last 64 KiB
    depth_sha256: str  # of the whole depth file


def image_digest(path: Path) -> tuple[int, str]:
    """Return (byte size, sha256 hex of size + first and last 64 KiB) of an image file."""
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        h = hashlib.sha256(size.to_bytes(8, "little"))
        h.update(f.read(EDGE_BYTES))
        if size > 2 * EDGE_BYTES:
            f.seek(-EDGE_BYTES, os.SEEK_END)
        h.update(f.read())
    return size, h.hexdigest()


def pair_digest(stem: str, image: Path, depth: Path, depth_raw: bytes | None = None) -> PairDigest:
    """Digest one pair; pass ``depth_raw`` when the depth file's bytes are already in memory."""
    if depth_raw is None:
        depth_raw = Path(depth).read_bytes()
    image_size, image_hash = image_digest(image)
    return PairDigest(
        stem, image_size, len(depth_raw), image_hash, hashlib.sha256(depth_raw).hexdigest()
    )


def combine(digests: Iterable[PairDigest]) -> str:
    """Fingerprint (sha256 hex, 64 characters) of a set of pair digests, in stem order."""
    h = hashlib.sha256(_VERSION)
    for d in sorted(digests):
        h.update(f"{d.stem}\t{d.image_bytes}\t{d.depth_bytes}\t".encode())
        h.update(f"{d.image_sha256}\t{d.depth_sha256}\n".encode())
    return h.hexdigest()


def dataset_fingerprint(pairs: Iterable[tuple[str, Path, Path]]) -> str:
    """Fingerprint of (stem, image path, depth path) triples, read afresh from disk.

    Parameters
    ----------
    pairs : iterable of (str, Path, Path)
        For example the ``pairs`` of a :class:`~replication.data.make3d.Make3DDataset`
        (a ``Pair`` unpacks as stem, image, depth, category; only the first three are used).

    Returns
    -------
    str
        sha256 hex digest; the same files give the same string on any machine.
    """
    return combine(pair_digest(p[0], Path(p[1]), Path(p[2])) for p in pairs)
