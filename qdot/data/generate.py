"""Datasets qdot makes itself with D4RL's recipe on Gymnasium MuJoCo ``-v5`` tasks.

This module makes the ``random`` datasets (uniform actions, D4RL's recipe). Datasets from
behaviour policies (medium, medium-replay, expert, medium-expert) need trained SAC policies, which
are not shipped yet: asking for them gives a clear error.

Files are written in D4RL's layout (observations, actions, next_observations, rewards, terminals,
timeouts, infos/qpos, infos/qvel) with metadata as root attributes. The same id, size and seed give
a byte-identical file: HDF5 object timestamps are off and no wall-clock time is stored.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import h5py
import numpy as np

from qdot.data import registry
from qdot.data.transitions import DataError

#: D4RL's datasets hold 1M transitions.
DEFAULT_SIZE = 1_000_000
#: Reference returns are the mean over this many episodes (SPEC §6).
REFERENCE_EPISODES = 100
#: Seed offset for the reference-return episodes, so they never share seeds with the data.
REFERENCE_SEED_OFFSET = 10_000


def _uniform_policy(env, rng: np.random.Generator):
    low, high = env.action_space.low, env.action_space.high
    return lambda obs: rng.uniform(low, high).astype(np.float32)


def rollout_steps(env, policy, n_steps: int, seed: int) -> dict[str, np.ndarray]:
    """Collect exactly ``n_steps`` transitions, resetting on termination or truncation."""
    data = {k: [] for k in ("observations", "actions", "next_observations", "rewards", "terminals",
                            "timeouts", "infos/qpos", "infos/qvel")}
    episode = 0
    obs, _ = env.reset(seed=seed)
    for _ in range(n_steps):
        u = env.unwrapped
        qpos, qvel = u.data.qpos.copy(), u.data.qvel.copy()
        action = policy(obs)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        data["observations"].append(obs); data["actions"].append(action)
        data["next_observations"].append(next_obs); data["rewards"].append(reward)
        data["terminals"].append(terminated); data["timeouts"].append(truncated and not terminated)
        data["infos/qpos"].append(qpos); data["infos/qvel"].append(qvel)
        obs = next_obs
        if terminated or truncated:
            episode += 1
            obs, _ = env.reset(seed=seed + episode)
    # D4RL marks the last row of a file as a time-out when the episode did not end there.
    if not (data["terminals"][-1] or data["timeouts"][-1]):
        data["timeouts"][-1] = True
    dtypes = {"terminals": bool, "timeouts": bool}
    return {k: np.asarray(v, dtype=dtypes.get(k, np.float32)) for k, v in data.items()}


def episode_returns(env, policy, episodes: int, seed: int) -> np.ndarray:
    out = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs))
            total += float(r)
            done = term or trunc
        out.append(total)
    return np.asarray(out)


def write_d4rl_file(path: Path, arrays: dict[str, np.ndarray], attrs: dict) -> None:
    """Write a D4RL-layout HDF5 file atomically and reproducibly (no timestamps)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with h5py.File(tmp, "w", track_order=False) as f:
        for key in sorted(arrays):
            f.create_dataset(key, data=arrays[key], track_times=False)
        for key in sorted(attrs):
            f.attrs[key] = attrs[key]
    os.replace(tmp, path)


def make_dataset(dataset_id: str, data_dir=None, seed: int = 0, size: Optional[int] = None,
                 force: bool = False) -> Path:
    """Make a generated ``-v5`` dataset and return its path (cached: an existing file is kept)."""
    import gymnasium as gym
    import mujoco

    from qdot import __version__

    spec = registry.resolve(dataset_id, data_dir)
    if not spec.generated:
        raise DataError(f"{dataset_id}: not a generated dataset id (expected one of "
                        f"{', '.join(registry.generated_ids())})")
    kind = dataset_id.split("-", 1)[1].rsplit("-v", 1)[0]
    if kind != "random":
        raise DataError(f"{dataset_id}: the '{kind}' datasets need qdot's trained behaviour policies, "
                        f"which are not shipped yet; only the *-random-v5 datasets can be made")
    size = size or DEFAULT_SIZE
    path = spec.path if size == DEFAULT_SIZE else spec.path.with_name(f"{dataset_id}-n{size}.hdf5")
    if path.exists() and not force:
        return path
    env = gym.make(spec.env_id)
    env.action_space.seed(seed)
    arrays = rollout_steps(env, _uniform_policy(env, np.random.default_rng(seed)), size, seed)
    ref_env = gym.make(spec.env_id)
    ref_rng = np.random.default_rng(seed + REFERENCE_SEED_OFFSET)
    random_returns = episode_returns(ref_env, _uniform_policy(ref_env, ref_rng), REFERENCE_EPISODES,
                                     seed + REFERENCE_SEED_OFFSET)
    env_name = dataset_id.split("-")[0]
    attrs = {
        "env_id": spec.env_id,
        "dataset_id": dataset_id,
        "gymnasium_version": gym.__version__,
        "mujoco_version": mujoco.__version__,
        "qdot_version": __version__,
        "behaviour_policy": "uniform random actions",
        "behaviour_policy_step": 0,
        "seed": seed,
        "size": size,
        "ref_min_score": float(random_returns.mean()),
        "ref_min_source": f"uniform random policy on {spec.env_id}, mean of {REFERENCE_EPISODES} episodes",
        # Provisional until qdot's own expert exists: D4RL's expert return for the same robot.
        "ref_max_score": float(registry.D4RL_REF[env_name][1]),
        "ref_max_source": "D4RL v2 expert reference (provisional: qdot's expert is not trained yet)",
    }
    write_d4rl_file(path, arrays, attrs)
    return path
