"""Small file helpers shared by the exporter and the packaging tool. No bpy."""
from __future__ import annotations

import hashlib


def sha256_of(path: str) -> str:
    """The sha256 hex digest of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
