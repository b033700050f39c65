"""The compiled training program: several updates per call, minibatches sampled on the device.

``make_train_chunk(update, n_steps, batch_size)`` returns one jitted function that runs ``n_steps``
updates with ``jax.lax.scan``. Each step draws ``batch_size`` row indices with ``jax.random`` and
gathers them from the dataset arrays already on the device, so sampling is O(batch) and the dataset
is never copied per step. Metrics come back averaged over the chunk.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from qdot.data.transitions import Transitions

BATCH_KEYS = ("observations", "actions", "rewards", "masks", "next_observations")


def to_device(t: Transitions) -> dict:
    return {k: jax.device_put(np.asarray(getattr(t, k), dtype=np.float32)) for k in BATCH_KEYS}


def sample_batch(data: dict, key: jax.Array, batch_size: int) -> dict:
    n = data["rewards"].shape[0]
    idx = jax.random.randint(key, (batch_size,), 0, n)
    return {k: jnp.take(v, idx, axis=0) for k, v in data.items()}


def make_train_chunk(update: Callable, n_steps: int, batch_size: int):
    """(agent, data, key) -> (agent, key, mean metrics) after ``n_steps`` updates, one compiled call."""

    def chunk(agent, data, key):
        def body(agent, step_key):
            agent, metrics = update(agent, sample_batch(data, step_key, batch_size))
            return agent, metrics

        key, sub = jax.random.split(key)
        agent, metrics = jax.lax.scan(body, agent, jax.random.split(sub, n_steps))
        return agent, key, jax.tree_util.tree_map(jnp.nanmean, metrics)

    return jax.jit(chunk)


def stack_agents(agents_list):
    """Stack K agents of one configuration along a new leading seed axis.

    Each ``create`` call builds its own optimiser objects (static pytree metadata), so agents are
    stacked leaf by leaf under the first agent's tree structure."""
    treedef = jax.tree_util.tree_structure(agents_list[0])
    leaves = zip(*[jax.tree_util.tree_leaves(a) for a in agents_list])
    return jax.tree_util.tree_unflatten(treedef, [jnp.stack(x) for x in leaves])


def unstack_agent(stacked, index: int):
    return jax.tree_util.tree_map(lambda x: x[index], stacked)


def make_vmapped_train_chunk(update: Callable, n_steps: int, batch_size: int):
    """K independent seeds in one compiled call: ``make_train_chunk`` vectorised over the seed axis
    of the agent and the key; the dataset is shared."""
    chunk = make_train_chunk(update, n_steps, batch_size).__wrapped__
    return jax.jit(jax.vmap(chunk, in_axes=(0, None, 0)))


class SeedGroup:
    """K seeds trained in one compiled call, in one of two layouts.

    * ``unroll``: the K updates side by side in one program (no batching). Each seed computes
      exactly what it computes alone, bit for bit.
    * ``vmap``:   the update vectorised over a seed axis (``jax.vmap``). Batched matrix products
      reorder float sums, so seeds match their single runs to round-off (about 1e-7 after 20
      steps), not bitwise; on a GPU this is the layout whose throughput grows with K.
    """

    def __init__(self, algo, layout: str, n_seeds: int):
        if layout not in ("unroll", "vmap"):
            raise ValueError(f"unknown seed layout {layout!r} (expected 'unroll' or 'vmap')")
        self.algo, self.layout, self.k = algo, layout, n_seeds
        self._chunks = {}
        if layout == "vmap" and n_seeds > 1:
            self._act = jax.jit(jax.vmap(algo.act))
        else:
            self._act = jax.jit(lambda agents, obs: [algo.act(a, o) for a, o in zip(agents, obs)])

    def vectorised(self) -> bool:
        return self.layout == "vmap" and self.k > 1

    def pack(self, agents_list, keys):
        if self.vectorised():
            return stack_agents(agents_list), jnp.stack(keys)
        return list(agents_list), list(keys)

    def unpack(self, agents, keys):
        if self.vectorised():
            return [unstack_agent(agents, i) for i in range(self.k)], [keys[i] for i in range(self.k)]
        return list(agents), list(keys)

    def chunk(self, n_steps: int, batch_size: int):
        if n_steps not in self._chunks:
            if self.vectorised():
                self._chunks[n_steps] = make_vmapped_train_chunk(self.algo.update, n_steps, batch_size)
            else:
                one = make_train_chunk(self.algo.update, n_steps, batch_size).__wrapped__

                def unrolled(agents, data, keys):
                    outs = [one(a, data, k) for a, k in zip(agents, keys)]
                    return [o[0] for o in outs], [o[1] for o in outs], [o[2] for o in outs]

                self._chunks[n_steps] = jax.jit(unrolled)
        return self._chunks[n_steps]

    def metrics(self, metrics) -> list[dict]:
        m = jax.device_get(metrics)
        if self.vectorised():
            return [{k: float(v[i]) for k, v in m.items()} for i in range(self.k)]
        return [{k: float(v) for k, v in d.items()} for d in m]

    def act(self, agents, obs: np.ndarray) -> np.ndarray:
        """obs (K, E, obs_dim) -> actions (K, E, act_dim)."""
        if self.vectorised():
            return np.asarray(self._act(agents, obs))
        return np.stack([np.asarray(a) for a in self._act(agents, list(obs))])
