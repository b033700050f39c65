"""Read D4RL-layout HDF5 files with h5py, without the ``d4rl`` package.

A D4RL file is one flat HDF5 file with ``observations``, ``actions``, ``rewards``, ``terminals``,
``timeouts`` and optionally ``next_observations``, ``infos/*`` and ``metadata/*``. The conversion
to transitions reproduces ``d4rl.qlearning_dataset`` (rows ``i`` in ``[0, N-1)``, s' taken from row
``i+1``, rows that end in a time-out dropped) followed by IQL's preprocessing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import h5py
import numpy as np

from qdot.data.transitions import (
    DataError,
    Preprocessing,
    Transitions,
    check_finite,
    check_lengths,
    compute_dones_float,
)

REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals")


def _open(path: Path) -> h5py.File:
    if not path.exists():
        raise DataError(f"{path}: file not found (expected a D4RL-layout HDF5 file)")
    if path.is_dir():
        raise DataError(f"{path}: is a directory (expected a D4RL-layout HDF5 file)")
    try:
        return h5py.File(path, "r")
    except OSError as err:
        raise DataError(
            f"{path}: not a readable HDF5 file (truncated, or another format): {err}"
        ) from None


def _read(f: h5py.File, path: Path, key: str, ndim: int) -> np.ndarray:
    if key not in f:
        raise DataError(f"{path}: key '{key}' is missing (a D4RL file has {', '.join(REQUIRED_KEYS)}, "
                        f"timeouts); found keys: {sorted(f.keys())}")
    node = f[key]
    if not isinstance(node, h5py.Dataset):
        raise DataError(f"{path}: key '{key}' is a group, expected an array")
    try:
        arr = node[()]
    except (OSError, ValueError) as err:
        raise DataError(f"{path}: key '{key}' cannot be read (file truncated?): {err}") from None
    if arr.ndim != ndim:
        raise DataError(f"{path}: key '{key}': expected a {ndim}-d array, found shape {arr.shape}")
    return arr


def read_attrs(path: Path) -> dict:
    """The root attributes of a file (generated datasets keep their metadata there)."""
    with _open(path) as f:
        return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}


def read_raw(path: Path) -> dict[str, np.ndarray]:
    """The raw arrays of a D4RL file, validated for presence, shape, length and finiteness."""
    path = Path(path)
    with _open(path) as f:
        raw = {
            "observations": _read(f, path, "observations", 2),
            "actions": _read(f, path, "actions", 2),
            "rewards": _read(f, path, "rewards", 1),
            "terminals": _read(f, path, "terminals", 1),
        }
        if "timeouts" in f:
            raw["timeouts"] = _read(f, path, "timeouts", 1)
        if "next_observations" in f:
            raw["next_observations"] = _read(f, path, "next_observations", 2)
    n = check_lengths(raw, str(path))
    if n == 0:
        raise DataError(f"{path}: key 'observations': the dataset is empty (expected at least 2 rows)")
    check_finite({k: raw[k] for k in ("observations", "actions", "rewards")
                  if k in raw} | ({"next_observations": raw["next_observations"]}
                                  if "next_observations" in raw else {}), str(path))
    if "next_observations" in raw and raw["next_observations"].shape[1] != raw["observations"].shape[1]:
        raise DataError(f"{path}: key 'next_observations': expected width "
                        f"{raw['observations'].shape[1]} like 'observations', found "
                        f"{raw['next_observations'].shape[1]}")
    return raw


def _final_steps_without_timeouts(terminals: np.ndarray, max_episode_steps: int) -> np.ndarray:
    """D4RL's fallback when a file has no ``timeouts``: an episode ends after max_episode_steps."""
    final = np.zeros(len(terminals), dtype=bool)
    step = 0
    for i in range(len(terminals)):
        final[i] = step == max_episode_steps - 1
        step = 0 if (final[i] or terminals[i]) else step + 1
    return final


def to_transitions(raw: dict[str, np.ndarray], prep: Preprocessing, source: str,
                   max_episode_steps: int = 1000) -> Transitions:
    """``d4rl.qlearning_dataset`` semantics, then IQL's dones and action clipping (not rewards)."""
    obs, terminals = raw["observations"], raw["terminals"].astype(bool)
    n = len(terminals)
    if prep.next_obs_from_next_row:
        idx = np.arange(n - 1)
        next_obs = obs[idx + 1]
    else:
        if "next_observations" not in raw:
            raise DataError(f"{source}: key 'next_observations' is missing, needed because "
                            f"next_obs_from_next_row is off")
        idx = np.arange(n)
        next_obs = raw["next_observations"]
    if "timeouts" in raw:
        final = raw["timeouts"].astype(bool)
    else:
        final = _final_steps_without_timeouts(terminals, max_episode_steps)
    keep = ~final[idx] if prep.drop_timeouts else np.ones(len(idx), dtype=bool)
    rows = idx[keep]
    if len(rows) == 0:
        raise DataError(f"{source}: key 'observations': no transitions left after dropping time-outs "
                        f"(expected at least one non-time-out row)")
    t_obs = obs[rows].astype(np.float32)
    t_next = next_obs[keep].astype(np.float32)
    t_term = terminals[rows].astype(np.float32)
    t = Transitions(
        observations=t_obs,
        actions=raw["actions"][rows].astype(np.float32),
        rewards=raw["rewards"][rows].astype(np.float32),
        masks=1.0 - t_term,
        next_observations=t_next,
        dones_float=compute_dones_float(t_obs, t_next, t_term),
    )
    return t
