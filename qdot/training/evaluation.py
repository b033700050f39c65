"""Evaluation in the real MuJoCo simulator through Gymnasium, batched across episodes.

All episodes of one evaluation step in lockstep: one policy call per time step for the whole
batch (fixed shape, so one compilation), deterministic actions, fixed per-episode seeds.
Environments come from :func:`qdot.envs.make_env` (flat observations in the dataset's layout;
Gymnasium-Robotics registered on demand).

What an episode scores, per domain (SPEC §8):

* locomotion: the undiscounted return;
* kitchen: the return, which is the number of tasks completed (FrankaKitchen rewards each task once),
  so the normalised score (reference 0 / 4) is tasks × 25;
* antmaze: the success indicator, 1 if the ant reached the goal (``info['success']``, else a sparse
  reward of 1) and 0 otherwise; the episode ends at the goal. With reference 0 / 1 the normalised
  score of an evaluation is the success rate × 100. This does not depend on the environment's
  ``continuing_task`` setting (Minari's AntMaze recreations keep going after the goal).
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from qdot import envs
from qdot.data import registry

#: Seeds of evaluation episodes start here (away from dataset-generation seeds).
EVAL_SEED_BASE = 1_000_000
#: Seed stride between runs, so different run seeds use different start states.
EVAL_SEED_STRIDE = 1_000


def episode_seeds(run_seed: int, episodes: int) -> list[int]:
    return [EVAL_SEED_BASE + run_seed * EVAL_SEED_STRIDE + i for i in range(episodes)]


def evaluate(policy: Callable[[np.ndarray], np.ndarray], env_id: str, episodes: int, run_seed: int,
             max_episode_steps: Optional[int] = None) -> np.ndarray:
    """Scores of ``episodes`` deterministic episodes; ``policy`` maps (N, obs) -> (N, act)."""
    return run_episodes(policy, env_id, episode_seeds(run_seed, episodes), max_episode_steps)


def run_episodes(policy: Callable[[np.ndarray], np.ndarray], env_id: str, seeds: list[int],
                 max_episode_steps: Optional[int] = None, domain: Optional[str] = None) -> np.ndarray:
    """One episode per reset seed, all in lockstep; returns their scores in order (see the module
    docstring: the return, or for AntMaze the success indicator). ``domain`` defaults to the one
    the environment id names."""
    domain = domain or registry.domain_of_env(env_id)
    success_only = domain == "antmaze"
    kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    episodes = len(seeds)
    envs_ = [envs.make_env(env_id, **kwargs) for _ in range(episodes)]
    try:
        obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs_, seeds)])
        returns = np.zeros(episodes)
        alive = np.ones(episodes, dtype=bool)
        while alive.any():
            actions = np.asarray(policy(obs.astype(np.float32)))
            for i in np.flatnonzero(alive):
                o, r, term, trunc, info = envs_[i].step(actions[i])
                obs[i] = o
                if success_only:
                    reached = envs.is_success(info, r, domain)
                    returns[i] = max(returns[i], float(reached))
                    term = term or reached
                else:
                    returns[i] += float(r)
                alive[i] = not (term or trunc)
    finally:
        for env in envs_:
            env.close()
    return returns
