"""Divergence checks of the training loop: after every compiled call the chunk's metrics and every
floating-point leaf of the agents (parameters, optimiser state) must be finite. A run that diverges
stops with a :class:`DivergenceError` before it evaluates or checkpoints, so the checkpoint on disk
stays the last finite one."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from qdot.errors import DivergenceError


def _float_leaves(tree) -> list:
    return [x for x in jax.tree_util.tree_leaves(tree)
            if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating)]


@jax.jit
def _finite_per_agent(agents_list):
    flags = []
    for agent in agents_list:
        leaves = _float_leaves(agent)
        flags.append(jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves])) if leaves
                     else jnp.bool_(True))
    return jnp.stack(flags)


def first_nonfinite_metric(metrics: dict) -> Optional[tuple[str, float]]:
    for name, value in metrics.items():
        if not math.isfinite(float(value)):
            return name, float(value)
    return None


def first_nonfinite_leaf(agent) -> Optional[str]:
    for path, leaf in jax.tree_util.tree_flatten_with_path(agent)[0]:
        arr = np.asarray(leaf)
        if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
            return jax.tree_util.keystr(path)
    return None


def check_chunk(agents_list, per_seed: list[dict], workdirs: list[Path], step: int, n: int,
                last_checkpoint: list[Optional[int]]) -> None:
    """Raise :class:`DivergenceError` if a seed's metrics or agent are not finite after ``step``."""
    flags = np.asarray(_finite_per_agent(list(agents_list)))
    for i, (metrics, workdir) in enumerate(zip(per_seed, workdirs)):
        bad_metric = first_nonfinite_metric(metrics)
        if bad_metric is None and flags[i]:
            continue
        if bad_metric is not None:
            what = f"loss '{bad_metric[0]}' is {bad_metric[1]}"
        else:
            what = f"parameters {first_nonfinite_leaf(agents_list[i]) or ''} became non-finite".replace("  ", " ")
        ckpt = last_checkpoint[i]
        kept = (f"the last finite checkpoint (step {ckpt}) is kept in {Path(workdir) / 'checkpoint.msgpack'}"
                if ckpt is not None else "no checkpoint had been written yet")
        raise DivergenceError(f"{workdir}: training diverged by step {step} (in the {n} updates after step "
                              f"{step - n}): {what}; {kept}; lower the learning rates or check the "
                              f"dataset's rewards")
