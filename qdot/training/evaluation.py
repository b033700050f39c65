"""Evaluation in the real MuJoCo simulator through Gymnasium, batched across episodes.

All episodes of one evaluation step in lockstep: one policy call per time step for the whole
batch (fixed shape, so one compilation), deterministic actions, fixed per-episode seeds.
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np

#: Seeds of evaluation episodes start here (away from dataset-generation seeds).
EVAL_SEED_BASE = 1_000_000
#: Seed stride between runs, so different run seeds use different start states.
EVAL_SEED_STRIDE = 1_000


def episode_seeds(run_seed: int, episodes: int) -> list[int]:
    return [EVAL_SEED_BASE + run_seed * EVAL_SEED_STRIDE + i for i in range(episodes)]


def evaluate(policy: Callable[[np.ndarray], np.ndarray], env_id: str, episodes: int, run_seed: int,
             max_episode_steps: Optional[int] = None) -> np.ndarray:
    """Undiscounted returns of ``episodes`` deterministic episodes; ``policy`` maps (N, obs) -> (N, act)."""
    return run_episodes(policy, env_id, episode_seeds(run_seed, episodes), max_episode_steps)


def run_episodes(policy: Callable[[np.ndarray], np.ndarray], env_id: str, seeds: list[int],
                 max_episode_steps: Optional[int] = None) -> np.ndarray:
    """One episode per reset seed, all in lockstep; returns their undiscounted returns in order."""
    import gymnasium as gym

    kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    episodes = len(seeds)
    envs = [gym.make(env_id, **kwargs) for _ in range(episodes)]
    obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, seeds)])
    returns = np.zeros(episodes)
    alive = np.ones(episodes, dtype=bool)
    while alive.any():
        actions = np.asarray(policy(obs.astype(np.float32)))
        for i in np.flatnonzero(alive):
            o, r, term, trunc, _ = envs[i].step(actions[i])
            obs[i] = o
            returns[i] += float(r)
            alive[i] = not (term or trunc)
    for env in envs:
        env.close()
    return returns
