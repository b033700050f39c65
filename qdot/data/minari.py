"""Read Minari datasets from local disk with h5py (the ``minari`` package is not needed).

Layout: ``<root>/<namespace>/<name>-vN/data/{main_data.hdf5, metadata.json}``. ``main_data.hdf5``
holds one group per episode (``episode_0``, ``episode_1``, ...) with ``observations`` of length T+1
and ``actions``, ``rewards``, ``terminations``, ``truncations`` of length T. Reference scores are
``ref_min_score`` / ``ref_max_score`` in ``metadata.json`` when present.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py
import numpy as np

from qdot.data.transitions import DataError, Transitions, check_finite

EPISODE_KEY = re.compile(r"^episode_(\d+)$")


def data_path(root: Path) -> Path:
    root = Path(root)
    return root / "data" if (root / "data").is_dir() else root


def read_metadata(root: Path) -> dict:
    meta_file = data_path(root) / "metadata.json"
    if not meta_file.exists():
        raise DataError(f"{meta_file}: file not found (expected a Minari metadata.json)")
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as err:
        raise DataError(f"{meta_file}: not valid JSON: {err}") from None
    env_spec = meta.get("env_spec")
    if isinstance(env_spec, str):
        try:
            env_spec = json.loads(env_spec)
        except json.JSONDecodeError:
            env_spec = None
    meta["env_id"] = env_spec.get("id") if isinstance(env_spec, dict) else None
    return meta


def _read(group, source: str, key: str) -> np.ndarray:
    if key not in group:
        raise DataError(f"{source}: key '{group.name.strip('/')}/{key}' is missing "
                        f"(a Minari episode has observations, actions, rewards, terminations, truncations)")
    node = group[key]
    if not isinstance(node, h5py.Dataset):
        raise DataError(f"{source}: key '{node.name.strip('/')}' is a group; only Box observation "
                        f"and action spaces are supported (expected an array)")
    try:
        return node[()]
    except (OSError, ValueError) as err:
        raise DataError(f"{source}: key '{node.name.strip('/')}' cannot be read (truncated?): {err}") from None


def read_transitions(root: Path) -> Transitions:
    main = data_path(root) / "main_data.hdf5"
    if not main.exists():
        raise DataError(f"{main}: file not found (expected a Minari main_data.hdf5)")
    source = str(main)
    try:
        f = h5py.File(main, "r")
    except OSError as err:
        raise DataError(f"{source}: not a readable HDF5 file (truncated, or another format): {err}") from None
    parts = {k: [] for k in ("obs", "act", "rew", "term", "next", "done")}
    with f:
        episodes = sorted((int(m.group(1)), k) for k in f.keys() if (m := EPISODE_KEY.match(k)))
        if not episodes:
            raise DataError(f"{source}: key 'episode_0': the dataset is empty (expected episode groups)")
        for _, key in episodes:
            g = f[key]
            obs = _read(g, source, "observations")
            act = _read(g, source, "actions")
            rew = _read(g, source, "rewards")
            term = _read(g, source, "terminations")
            trunc = _read(g, source, "truncations")
            steps = len(rew)
            for name, arr in (("actions", act), ("terminations", term), ("truncations", trunc)):
                if len(arr) != steps:
                    raise DataError(f"{source}: key '{key}/{name}': expected {steps} rows like "
                                    f"'{key}/rewards', found {len(arr)}")
            if len(obs) != steps + 1:
                raise DataError(f"{source}: key '{key}/observations': expected {steps + 1} rows "
                                f"(T+1 for T={steps} steps), found {len(obs)}")
            if steps == 0:
                continue
            check_finite({f"{key}/observations": obs, f"{key}/actions": act, f"{key}/rewards": rew}, source)
            done = term.astype(np.float32).copy()
            done[-1] = 1.0
            parts["obs"].append(obs[:-1]); parts["next"].append(obs[1:])
            parts["act"].append(act.reshape(steps, -1)); parts["rew"].append(rew)
            parts["term"].append(term.astype(np.float32)); parts["done"].append(done)
    if not parts["rew"]:
        raise DataError(f"{source}: key 'episode_0/rewards': the dataset is empty (all episodes have 0 steps)")
    term = np.concatenate(parts["term"])
    return Transitions(
        observations=np.concatenate(parts["obs"]).astype(np.float32),
        actions=np.concatenate(parts["act"]).astype(np.float32),
        rewards=np.concatenate(parts["rew"]).astype(np.float32),
        masks=1.0 - term,
        next_observations=np.concatenate(parts["next"]).astype(np.float32),
        dones_float=np.concatenate(parts["done"]),
    )
