"""Atomic checkpoints of a training state with Flax's msgpack serialisation.

The file is written to a temporary name in the same directory, flushed and fsynced, then renamed
over the old one, so a kill at any moment leaves either the old or the new checkpoint, never half.
"""

from __future__ import annotations

import os
from pathlib import Path

from flax import serialization

CHECKPOINT_NAME = "checkpoint.msgpack"


def save(workdir: Path, state) -> Path:
    path = Path(workdir) / CHECKPOINT_NAME
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(serialization.to_bytes(state))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def exists(workdir: Path) -> bool:
    return (Path(workdir) / CHECKPOINT_NAME).exists()


def load(workdir: Path, template):
    return serialization.from_bytes(template, (Path(workdir) / CHECKPOINT_NAME).read_bytes())
