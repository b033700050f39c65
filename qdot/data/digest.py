"""The content hash of a dataset, recorded in each run's ``config.json`` (``data.sha256``) so that a
result names the exact bytes it was trained on, and ``--resume`` refuses data that changed since.

* a file (a D4RL-layout HDF5 file, a generated dataset): the SHA-256 of its bytes, the value
  ``sha256sum FILE`` prints;
* a directory (a Minari dataset): the SHA-256 over its files in sorted order of their paths
  relative to it, each contributing its relative path (UTF-8), a NUL byte, its size as 8 bytes
  little-endian and its bytes, so that renaming, moving or editing any file changes the hash.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_BLOCK = 1 << 22


def _update(h, path: Path) -> None:
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_BLOCK), b""):
            h.update(block)


def content_sha256(path) -> str:
    """The dataset's content hash (module docstring); a path that is neither a file nor a directory
    raises ``FileNotFoundError``."""
    path = Path(path)
    h = hashlib.sha256()
    if path.is_file():
        _update(h, path)
    elif path.is_dir():
        for f in sorted((p for p in path.rglob("*") if p.is_file()), key=lambda p: p.relative_to(path).as_posix()):
            rel = f.relative_to(path).as_posix().encode()
            h.update(rel + b"\0" + f.stat().st_size.to_bytes(8, "little"))
            _update(h, f)
    else:
        raise FileNotFoundError(str(path))
    return h.hexdigest()
