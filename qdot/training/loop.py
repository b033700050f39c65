"""The compiled training program: several updates per call, minibatches sampled on the device.

``make_train_chunk(update, n_steps, batch_size)`` returns one jitted function that runs ``n_steps``
updates with ``jax.lax.scan``. Each step draws ``batch_size`` row indices with ``jax.random`` and
gathers them from the dataset arrays already on the device, so sampling is O(batch) and the dataset
is never copied per step. Metrics come back averaged over the chunk.

An algorithm whose ``batch_kind`` is ``"windows"`` (Decision Transformer) samples trajectory windows
instead (:func:`sample_windows`, from :func:`windows_to_device`'s arrays): ``device_data`` and
``batch_sampler`` pick the data and the sampler by the algorithm's declared kind.
"""

from __future__ import annotations

import functools
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from qdot.data.transitions import Transitions
from qdot.data.windows import Windows, build_windows
from qdot.envs.rollout import StatefulPolicy

BATCH_KEYS = ("observations", "actions", "rewards", "masks", "next_observations")


def to_device(t: Transitions) -> dict:
    return {k: jax.device_put(np.asarray(getattr(t, k), dtype=np.float32)) for k in BATCH_KEYS}


def sample_batch(data: dict, key: jax.Array, batch_size: int) -> dict:
    n = data["rewards"].shape[0]
    idx = jax.random.randint(key, (batch_size,), 0, n)
    return {k: jnp.take(v, idx, axis=0) for k, v in data.items()}


def windows_to_device(w: Windows) -> dict:
    return {"observations": jax.device_put(np.asarray(w.observations, np.float32)),
            "actions": jax.device_put(np.asarray(w.actions, np.float32)),
            "returns_to_go": jax.device_put(np.asarray(w.returns_to_go, np.float32)),
            "timesteps": jax.device_put(np.asarray(w.timesteps, np.int32)),
            "trajectory_end": jax.device_put(np.asarray(w.trajectory_end, np.int32))}


def sample_windows(data: dict, key: jax.Array, batch_size: int, context: int) -> dict:
    """``batch_size`` windows of ``context`` steps, each starting at a row drawn uniformly (DT's
    sampling: a trajectory with probability proportional to its length, then a start within it) and
    ending at ``context`` steps or its trajectory's end, whichever comes first. Short windows are
    left-padded (DT's padding) with zeros and ``mask`` 0; the real steps keep their order at the right.
    Returns observations (B, K, obs), actions (B, K, act), returns_to_go (B, K), timesteps (B, K),
    mask (B, K)."""
    n = data["timesteps"].shape[0]
    start = jax.random.randint(key, (batch_size,), 0, n)
    length = jnp.minimum(data["trajectory_end"][start] - start, context)  # >= 1
    pad = context - length
    pos = jnp.arange(context)
    valid = pos[None, :] >= pad[:, None]  # (B, K)
    rows = jnp.clip(start[:, None] + pos[None, :] - pad[:, None], 0, n - 1)

    def gather(x):
        got = jnp.take(x, rows, axis=0)
        keep = valid.reshape(valid.shape + (1,) * (got.ndim - 2))
        return jnp.where(keep, got, jnp.zeros((), got.dtype))

    return {"observations": gather(data["observations"]), "actions": gather(data["actions"]),
            "returns_to_go": gather(data["returns_to_go"]), "timesteps": gather(data["timesteps"]),
            "mask": valid.astype(jnp.float32)}


def device_data(algo, transitions: Transitions, raw_rewards: np.ndarray) -> dict:
    """What ``algo``'s update samples from, on the device: the transitions, or (``batch_kind``
    ``"windows"``) their trajectory windows, with returns-to-go summed over the raw rewards."""
    if algo.batch_kind == "windows":
        return windows_to_device(build_windows(transitions, raw_rewards))
    return to_device(transitions)


def batch_sampler(algo, agent_config) -> Optional[Callable]:
    """The sampler of ``algo``'s batches: None for transitions (:func:`sample_batch`), else
    :func:`sample_windows` with the config's ``context_len``."""
    if algo.batch_kind == "windows":
        return functools.partial(sample_windows, context=int(agent_config.context_len))
    return None


def make_train_chunk(update: Callable, n_steps: int, batch_size: int, sample: Optional[Callable] = None):
    """(agent, data, key) -> (agent, key, mean metrics) after ``n_steps`` updates, one compiled call.
    ``sample(data, key, batch_size)`` draws each step's batch (default :func:`sample_batch`)."""

    def chunk(agent, data, key):
        draw = sample_batch if sample is None else sample

        def body(agent, step_key):
            agent, metrics = update(agent, draw(data, step_key, batch_size))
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


def make_vmapped_train_chunk(update: Callable, n_steps: int, batch_size: int, sample: Optional[Callable] = None):
    """K independent seeds in one compiled call: ``make_train_chunk`` vectorised over the seed axis
    of the agent and the key; the dataset is shared."""
    chunk = make_train_chunk(update, n_steps, batch_size, sample).__wrapped__
    return jax.jit(jax.vmap(chunk, in_axes=(0, None, 0)))


class SeedGroup:
    """K seeds trained in one compiled call, in one of two layouts.

    * ``unroll``: the K updates side by side in one program (no batching). Each seed computes
      exactly what it computes alone, bit for bit.
    * ``vmap``:   the update vectorised over a seed axis (``jax.vmap``). Batched matrix products
      reorder float sums, so seeds match their single runs to round-off (about 1e-7 after 20
      steps), not bitwise; on a GPU this is the layout whose throughput grows with K.
    """

    def __init__(self, algo, layout: str, n_seeds: int, sample: Optional[Callable] = None):
        if layout not in ("unroll", "vmap"):
            raise ValueError(f"unknown seed layout {layout!r} (expected 'unroll' or 'vmap')")
        self.algo, self.layout, self.k, self.sample = algo, layout, n_seeds, sample
        self._chunks = {}
        if layout == "vmap" and n_seeds > 1:
            self._act = jax.jit(jax.vmap(algo.act))
        else:
            self._act = jax.jit(lambda agents, obs: [algo.act(a, o) for a, o in zip(agents, obs)])
        if algo.step_context is not None:
            if layout == "vmap" and n_seeds > 1:
                self._step = jax.jit(jax.vmap(algo.step_context))
            else:
                self._step = jax.jit(lambda agents, ctxs, obs, rew: tuple(zip(*[
                    algo.step_context(a, c, obs[i], rew[i]) for i, (a, c) in enumerate(zip(agents, ctxs))])))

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
                self._chunks[n_steps] = make_vmapped_train_chunk(self.algo.update, n_steps, batch_size, self.sample)
            else:
                one = make_train_chunk(self.algo.update, n_steps, batch_size, self.sample).__wrapped__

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

    def policy(self, agents, episodes: int):
        """What evaluates ``episodes`` episodes per seed in lockstep, (K * E, obs) -> (K * E, act): the
        batched :meth:`act`, or for an algorithm with a context per episode (DT) :meth:`context_policy`."""
        if self.algo.step_context is not None:
            return self.context_policy(agents, episodes)
        return lambda obs: self.act(agents, obs.reshape(self.k, episodes, -1)).reshape(self.k * episodes, -1)

    def context_policy(self, agents, episodes: int) -> "SeedContextPolicy":
        """The seeds' context policies (``algo.step_context``) as one batched
        :class:`~qdot.envs.rollout.StatefulPolicy` over K x ``episodes`` episodes."""
        return SeedContextPolicy(self, agents, episodes)


class SeedContextPolicy(StatefulPolicy):
    """K seeds' policies with a context per episode (DT), as one policy over (K * E) episodes:
    observations and rewards (K * E, ...) are split by seed, seed i's E episodes keep its contexts."""

    def __init__(self, group: SeedGroup, agents, episodes: int):
        self.group, self.agents, self.episodes = group, agents, episodes

    def init(self, n: int):
        g, e = self.group, self.episodes
        if n != g.k * e:
            raise ValueError(f"expected {g.k} x {e} episodes, got {n}")
        if g.vectorised():
            return jax.vmap(lambda a: g.algo.init_context(a, e))(self.agents)
        return [g.algo.init_context(a, e) for a in self.agents]

    def step(self, state, observations, rewards):
        g, e = self.group, self.episodes
        obs = jnp.asarray(observations, jnp.float32).reshape(g.k, e, -1)
        rew = jnp.asarray(rewards, jnp.float32).reshape(g.k, e)
        state, actions = g._step(self.agents, state, obs, rew)
        if not g.vectorised():
            state, actions = list(state), jnp.stack(actions)
        return state, np.asarray(actions).reshape(g.k * e, -1)
