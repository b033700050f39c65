"""Behaviour cloning: maximum likelihood of the dataset actions under IQL's Gaussian policy.

``pbc`` (10%BC, :mod:`qdot.agents.pbc`) is the same agent trained on the best trajectories only.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct
from flax.training.train_state import TrainState

from qdot.agents import common
from qdot.networks.policy import GaussianPolicy, gaussian_log_prob


@dataclasses.dataclass(frozen=True)
class BCConfig:
    """Behaviour-cloning hyperparameters."""

    hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden sizes of the policy MLP."""
    actor_lr: float = 3e-4
    """Adam learning rate."""
    cosine_decay: bool = True
    """Cosine-decay the learning rate to 0 over the run (as IQL's actor)."""
    dropout_rate: float = 0.0
    """Dropout in the policy (kitchen: 0.1, as IQL)."""


PRESETS = {"locomotion": {}, "antmaze": {}, "kitchen": dict(dropout_rate=0.1)}


class BCAgent(struct.PyTreeNode):
    actor: TrainState
    rng: jax.Array
    config: BCConfig = struct.field(pytree_node=False)


def create(config: BCConfig, obs_dim: int, act_dim: int, seed: int, total_steps: int) -> BCAgent:
    rng, k = jax.random.split(jax.random.PRNGKey(seed))
    net = GaussianPolicy(config.hidden_dims, act_dim, config.dropout_rate)
    tx = optax.adam(optax.cosine_decay_schedule(config.actor_lr, max(total_steps, 1))
                    if config.cosine_decay else config.actor_lr)
    return BCAgent(common.new_state(net, net.init(k, jnp.zeros((1, obs_dim))), tx), rng, config)


def update(agent: BCAgent, batch):
    """Minimise -E[log pi(a | s)] over dataset pairs."""
    rng, k = jax.random.split(agent.rng)

    def loss_fn(params):
        mean, log_std = agent.actor.apply_fn(params, batch["observations"], training=True, rngs={"dropout": k})
        return -jnp.mean(gaussian_log_prob(mean, log_std, batch["actions"])), jnp.mean((mean - batch["actions"]) ** 2)

    (loss, mse), grads = jax.value_and_grad(loss_fn, has_aux=True)(agent.actor.params)
    return agent.replace(actor=agent.actor.apply_gradients(grads=grads), rng=rng), {"actor_loss": loss, "mse": mse}


def act(agent, observations):
    mean, _ = agent.actor.apply_fn(agent.actor.params, observations)
    return jnp.clip(mean, -1.0, 1.0)
