"""Evaluation on CPU worker processes while training goes on (``qdot train --eval-workers N``).

Inline (the default, ``--eval-workers 0``), the training process stops at every evaluation step,
runs the episodes in MuJoCo and writes the checkpoint. With N workers it hands each seed's agent to a
pool of N processes instead, and trains on. That is the layout for a machine whose accelerator trains
faster than one CPU core can simulate: on a GPU the physics of a 1M-step run (100 evaluations of 10
episodes, ~1M MuJoCo steps per seed) would otherwise take longer than its training.

What stays as inline:

* **the scores.** A worker evaluates one seed with the same compiled policy as a single-seed run
  evaluates inline (:class:`qdot.training.loop.SeedGroup`, ``unroll``, one seed) on the same reset
  seeds, on the CPU; so a single-seed CPU run's ``evaluations.jsonl`` is the same as inline, bit for
  bit. With several seeds in the ``vmap`` layout, inline evaluates the seeds in one vectorised call
  and a worker one seed at a time: equal to round-off, as the layout's training is.
* **the files.** ``evaluations.jsonl`` gets one record per evaluation step, in step order.
* **what a kill leaves.** The checkpoint of a step is written when that step's evaluation is, in
  step order. So the checkpoint on disk is always the last evaluated step, and a killed run resumes
  from it with its evaluations complete up to it (the metrics after it are dropped on resume, as
  for any resume). The training state of a pending step waits in host memory.

The workers import JAX on the CPU (``JAX_PLATFORMS=cpu``), single-threaded (:data:`qdot.xla.SINGLE_THREAD_XLA`),
and build each algorithm's parameter structure once from its config (as ``qdot eval`` does).
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections import deque
from contextlib import contextmanager
from typing import Optional

import jax
import numpy as np
from flax import serialization

from qdot.training import evaluation
from qdot.xla import SINGLE_THREAD_XLA

#: Evaluations waiting per worker before the training process waits for the oldest one (bounds the
#: training states held in host memory).
PENDING_PER_WORKER = 4

# -- worker side ----------------------------------------------------------------------------------

_TEMPLATES: dict = {}


def _template(algo_name: str, agent_config, obs_dim: int, act_dim: int, seed: int, steps: int):
    key = (algo_name, repr(agent_config), obs_dim, act_dim, seed, steps)
    if key not in _TEMPLATES:
        from qdot import agents

        _TEMPLATES[key] = agents.get(algo_name).create(agent_config, obs_dim, act_dim, seed, steps)
    return _TEMPLATES[key]


def evaluate_agent(job: dict) -> np.ndarray:
    """One seed's evaluation episodes (a worker's task): the agent from its bytes, then the episodes
    in lockstep with the single-seed policy of :func:`qdot.training.run._evaluate_and_checkpoint`."""
    from qdot import agents

    algo = agents.get(job["algo"])
    template = _template(job["algo"], job["agent_config"], job["obs_dim"], job["act_dim"], job["seed"], job["steps"])
    agent = serialization.from_bytes(template, job["agent"])
    policy = _group(algo).policy([agent], len(job["seeds"]))
    return evaluation.run_episodes(policy, job["env_id"], job["seeds"], job["max_episode_steps"])


_GROUPS: dict = {}


def _group(algo):
    """One SeedGroup per algorithm and worker, so that its compiled policy is reused."""
    from qdot.training import loop

    if algo.name not in _GROUPS:
        _GROUPS[algo.name] = loop.SeedGroup(algo, "unroll", 1)
    return _GROUPS[algo.name]


# -- training side --------------------------------------------------------------------------------


@contextmanager
def _cpu_environment():
    """Spawned workers inherit os.environ: CPU JAX, one thread each, while the pool starts."""
    saved = {k: os.environ.get(k) for k in ("JAX_PLATFORMS", "XLA_FLAGS")}
    os.environ["JAX_PLATFORMS"] = "cpu"
    os.environ["XLA_FLAGS"] = SINGLE_THREAD_XLA
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class AsyncEvaluator:
    """A pool of ``workers`` spawned processes evaluating the seeds' agents of a training loop.

    :meth:`submit` queues one evaluation step (every seed); :meth:`drain` writes, in step order, every
    finished step (``write(step, returns_per_seed, states)``, which logs and checkpoints), waiting
    for them all when ``block``. :meth:`close` stops the workers; pending steps are dropped."""

    def __init__(self, workers: int, algo_name: str, agent_config, obs_dim: int, act_dim: int,
                 env_id: str, max_episode_steps: Optional[int], write):
        self.workers, self.write = workers, write
        self.spec = {"algo": algo_name, "agent_config": agent_config, "obs_dim": obs_dim, "act_dim": act_dim,
                     "env_id": env_id, "max_episode_steps": max_episode_steps}
        with _cpu_environment():
            self.pool = multiprocessing.get_context("spawn").Pool(workers)
        self.pending: deque = deque()
        self.wait_s = 0.0

    def submit(self, step: int, agents_list, keys, runs) -> None:
        """Queue step ``step``'s evaluation of every seed; its training states wait in host memory."""
        states = [{"agent": jax.device_get(a), "key": jax.device_get(k), "step": np.int64(step)}
                  for a, k in zip(agents_list, keys)]
        results = [self.pool.apply_async(evaluate_agent, ({
            **self.spec, "agent": serialization.to_bytes(st["agent"]), "seed": r.seed, "steps": r.steps,
            "seeds": evaluation.episode_seeds(r.seed, r.eval_episodes)},)) for st, r in zip(states, runs)]
        self.pending.append((step, results, states))
        while len(self.pending) > self.workers * PENDING_PER_WORKER:
            self._write_oldest()

    def drain(self, block: bool = False) -> Optional[float]:
        """Write the finished steps in order (all of them when ``block``); the last one's mean score
        as ``write`` returns it, or None if none was written."""
        score = None
        while self.pending and (block or all(r.ready() for r in self.pending[0][1])):
            score = self._write_oldest()
        return score

    def _write_oldest(self):
        step, results, states = self.pending.popleft()
        t0 = time.perf_counter()
        returns = [np.asarray(r.get()) for r in results]
        self.wait_s += time.perf_counter() - t0
        return self.write(step, returns, states)

    def close(self) -> None:
        self.pending.clear()
        self.pool.terminate()
        self.pool.join()
