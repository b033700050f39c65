"""Atomic checkpoints of a training state with Flax's msgpack serialisation.

The file is written to a temporary name in the same directory, flushed and fsynced, then renamed
over the old one, so a kill at any moment leaves either the old or the new checkpoint, never half.
"""

from __future__ import annotations

import os
from pathlib import Path

from flax import serialization

from qdot.errors import DataError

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
    """The state saved in ``workdir``, in the structure of ``template``; a :class:`DataError` names
    the file when it is missing, truncated, not a checkpoint, or of another configuration."""
    path = Path(workdir) / CHECKPOINT_NAME
    try:
        data = path.read_bytes()
    except OSError as err:
        raise DataError(f"{path}: cannot be read (expected a checkpoint written by `qdot train`): "
                        f"{err.strerror or err}") from None
    try:
        state = serialization.from_bytes(template, data)
    except Exception as err:  # msgpack and flax raise many types (ValueError, ExtraData, KeyError, ...)
        raise DataError(f"{path}: not a readable checkpoint (truncated, damaged, or not written by "
                        f"`qdot train`): {' '.join(f'{type(err).__name__}: {err}'.split())[:300]}") from None
    import jax
    import numpy as np

    got, want = jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(template)
    for i, (a, b) in enumerate(zip(got, want)):
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape:
            raise DataError(f"{path}: array {i} has shape {a.shape}, expected {b.shape} "
                            f"(a checkpoint of another configuration?)")
    return state
