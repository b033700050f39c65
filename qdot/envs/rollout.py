"""Every rollout of a policy in an environment: one stepping loop for one environment, one for a batch.

* :func:`steps` is the single-environment loop: an endless sequence of :class:`Step` records in which
  episode k starts with ``env.reset(seed=seed + k)``; the policy is called as ``policy(obs, i)`` with
  ``i`` the step index counted from the first reset. Two consumers:

  - :func:`rollout_steps`: exactly ``n_steps`` transitions, recorded in D4RL's layout (with the
    simulator's ``qpos`` and ``qvel`` before each step): dataset making and replaying the recorded
    actions of a behaviour run;
  - :func:`episode_returns`: the undiscounted returns of the first ``episodes`` episodes, one after
    the other: reference returns (the uniform random policy).

* :func:`lockstep_episodes` runs one episode per reset seed, all in lockstep, with one batched policy
  call ``policy(obs[N, obs_dim]) -> actions[N, act_dim]`` per time step (fixed shape, so one
  compilation): evaluation of an agent, and the returns measured when shipping a behaviour policy.
  An episode scores its return, or (``success_only``) whether it reached the goal.

Environments for the lockstep loop come from :func:`qdot.envs.make_env`.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Callable, Iterator, Optional

import numpy as np

from qdot import envs

#: A single-observation policy: ``policy(obs, i) -> action`` (``i``: the step index).
Policy = Callable[[np.ndarray, int], np.ndarray]
#: Reset seeds of lockstep episodes start here (away from dataset-generation seeds).
EVAL_SEED_BASE = 1_000_000
#: Seed stride between runs, so different run seeds use different start states.
EVAL_SEED_STRIDE = 1_000
#: The columns of :func:`rollout_steps`, in D4RL's layout.
D4RL_KEYS = ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts",
             "infos/qpos", "infos/qvel")


@dataclasses.dataclass
class Step:
    index: int
    observation: np.ndarray
    action: np.ndarray
    next_observation: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    qpos: Optional[np.ndarray] = None
    qvel: Optional[np.ndarray] = None


def steps(env, policy: Policy, seed: int, record_state: bool = False) -> Iterator[Step]:
    """The steps of ``env`` under ``policy``, episode k reset with ``seed + k``, without end.

    The next episode's reset happens when the step after an episode's end is requested, so a
    consumer that stops after the last step of an episode leaves the environment there."""
    episode, i = 0, 0
    obs, _ = env.reset(seed=seed)
    while True:
        qpos = qvel = None
        if record_state:
            u = env.unwrapped
            qpos, qvel = u.data.qpos.copy(), u.data.qvel.copy()
        action = np.asarray(policy(obs, i), np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        yield Step(i, obs, action, next_obs, reward, terminated, truncated, qpos, qvel)
        obs, i = next_obs, i + 1
        if terminated or truncated:
            episode += 1
            obs, _ = env.reset(seed=seed + episode)


def rollout_steps(env, policy: Policy, n_steps: int, seed: int, progress=None) -> dict[str, np.ndarray]:
    """Exactly ``n_steps`` transitions in D4RL's layout (``D4RL_KEYS``); ``progress(done, total)``
    (optional) is called every 1000 steps and at the end. A time-out is a truncation that is not
    also a termination."""
    data = {k: [] for k in D4RL_KEYS}
    for s in itertools.islice(steps(env, policy, seed, record_state=True), n_steps):
        data["observations"].append(s.observation); data["actions"].append(s.action)
        data["next_observations"].append(s.next_observation); data["rewards"].append(s.reward)
        data["terminals"].append(s.terminated); data["timeouts"].append(s.truncated and not s.terminated)
        data["infos/qpos"].append(s.qpos); data["infos/qvel"].append(s.qvel)
        if progress is not None and ((s.index + 1) % 1000 == 0 or s.index + 1 == n_steps):
            progress(s.index + 1, n_steps)
    dtypes = {"terminals": bool, "timeouts": bool}
    return {k: np.asarray(v, dtype=dtypes.get(k, np.float32)) for k, v in data.items()}


def episode_returns(env, policy: Policy, episodes: int, seed: int) -> np.ndarray:
    """Undiscounted returns of ``episodes`` consecutive episodes (episode k reset with ``seed + k``)."""
    out, total = [], 0.0
    if episodes <= 0:
        return np.asarray(out)
    for s in steps(env, policy, seed):
        total += float(s.reward)
        if s.terminated or s.truncated:
            out.append(total)
            total = 0.0
            if len(out) == episodes:
                break
    return np.asarray(out)


def episode_seeds(run_seed: int, episodes: int) -> list[int]:
    """The reset seeds of an evaluation of run seed ``run_seed``: EVAL_SEED_BASE + run_seed * EVAL_SEED_STRIDE + i."""
    return [EVAL_SEED_BASE + run_seed * EVAL_SEED_STRIDE + i for i in range(episodes)]


def lockstep_episodes(policy: Callable[[np.ndarray], np.ndarray], env_id: str, seeds: list[int],
                      max_episode_steps: Optional[int] = None, success_only: bool = False,
                      is_success: Callable = envs.is_success, domain: Optional[str] = None) -> np.ndarray:
    """One episode per reset seed, all in lockstep; their scores in order: the return, or with
    ``success_only`` 1 if ``is_success(info, reward, domain)`` held at some step (the episode then
    ends) and 0 otherwise."""
    kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    n = len(seeds)
    envs_ = [envs.make_env(env_id, **kwargs) for _ in range(n)]
    try:
        obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs_, seeds)])
        returns = np.zeros(n)
        alive = np.ones(n, dtype=bool)
        while alive.any():
            actions = np.asarray(policy(obs.astype(np.float32)))
            for i in np.flatnonzero(alive):
                o, r, term, trunc, info = envs_[i].step(actions[i])
                obs[i] = o
                if success_only:
                    reached = is_success(info, r, domain)
                    returns[i] = max(returns[i], float(reached))
                    term = term or reached
                else:
                    returns[i] += float(r)
                alive[i] = not (term or trunc)
    finally:
        for env in envs_:
            env.close()
    return returns
