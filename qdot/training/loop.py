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
