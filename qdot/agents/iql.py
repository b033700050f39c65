"""Implicit Q-Learning (Kostrikov, Nair & Levine, ICLR 2022), as the official JAX code does it.

Per step, on one minibatch, in the official order: V by expectile regression on the target twin-Q
minimum, then the policy by advantage-weighted regression with that same minimum and the new V,
then Q by TD on the new V, then the Polyak target update. The target minimum is computed once
and shared by the V loss and the advantage.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct
from flax.training.train_state import TrainState

from qdot.agents import common, losses
from qdot.networks.critics import DoubleCritic, ValueCritic
from qdot.networks.policy import GaussianPolicy, gaussian_log_prob


@dataclasses.dataclass(frozen=True)
class IQLConfig(common.ValueLearningConfig):
    """IQL hyperparameters (defaults: the IQL paper's locomotion settings)."""

    beta: float = 3.0
    """Inverse temperature beta of the advantage weights exp(beta * (Q - V))."""
    max_weight: float = losses.MAX_AWR_WEIGHT
    """Upper clip of the advantage weights (IQL: 100)."""


#: Per-domain presets from the IQL paper (its appendix B).
PRESETS = {
    "locomotion": dict(expectile=0.7, beta=3.0),
    "antmaze": dict(expectile=0.9, beta=10.0),
    "kitchen": dict(expectile=0.7, beta=0.5, dropout_rate=0.1),
}


class IQLAgent(struct.PyTreeNode):
    actor: TrainState
    critic: TrainState
    target_critic_params: dict
    value: TrainState
    rng: jax.Array
    config: IQLConfig = struct.field(pytree_node=False)


def create(config: IQLConfig, obs_dim: int, act_dim: int, seed: int, total_steps: int) -> IQLAgent:
    rng = jax.random.PRNGKey(seed)
    rng, k_actor, k_critic, k_value = jax.random.split(rng, 4)
    obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    actor_net = GaussianPolicy(config.hidden_dims, act_dim, config.dropout_rate, config.matmul_dtype)
    critic_net = DoubleCritic(config.hidden_dims, matmul_dtype=config.matmul_dtype)
    value_net = ValueCritic(config.hidden_dims, config.matmul_dtype)
    critic_params = critic_net.init(k_critic, obs, act)
    return IQLAgent(
        actor=common.new_state(actor_net, actor_net.init(k_actor, obs),
                               common.actor_optimizer(config, total_steps)),
        critic=common.new_state(critic_net, critic_params, optax.adam(config.critic_lr)),
        target_critic_params=critic_params,
        value=common.new_state(value_net, value_net.init(k_value, obs), optax.adam(config.value_lr)),
        rng=rng,
        config=config,
    )


def awr_actor_update(actor: TrainState, rng, batch, targets, advantages, beta, max_weight):
    """Minimise -E[min(exp(beta * A), max_weight) * log pi(target | s)] (IQL eq. 7)."""
    weights = losses.awr_weights(advantages, beta, max_weight)

    def loss_fn(params):
        mean, log_std = actor.apply_fn(params, batch["observations"], training=True,
                                       rngs={"dropout": rng})
        return losses.awr_loss(weights, gaussian_log_prob(mean, log_std, targets))

    loss, grads = jax.value_and_grad(loss_fn)(actor.params)
    metrics = {"actor_loss": loss, **common.advantage_stats(advantages, weights, max_weight)}
    return actor.apply_gradients(grads=grads), metrics


def update(agent: IQLAgent, batch) -> tuple[IQLAgent, dict]:
    cfg = agent.config
    rng, k_actor = jax.random.split(agent.rng)
    target_qs = agent.critic.apply_fn(agent.target_critic_params, batch["observations"], batch["actions"])
    target_q_min = jnp.min(target_qs, axis=0)  # shared by the V loss and the advantage

    value, v_info = common.value_update(agent.value, target_q_min, batch, cfg.expectile)
    advantages = target_q_min - value.apply_fn(value.params, batch["observations"])
    actor, a_info = awr_actor_update(agent.actor, k_actor, batch, batch["actions"], advantages,
                                     cfg.beta, cfg.max_weight)
    critic, c_info = common.critic_update(agent.critic, value, batch, cfg.discount)
    target = common.polyak(critic.params, agent.target_critic_params, cfg.target_update_rate)
    agent = agent.replace(actor=actor, critic=critic, target_critic_params=target, value=value, rng=rng)
    return agent, {**v_info, **a_info, **c_info}


def act(agent, observations: jnp.ndarray) -> jnp.ndarray:
    """Deterministic action tanh(mean), clipped to [-1, 1] (IQL's evaluation policy)."""
    mean, _ = agent.actor.apply_fn(agent.actor.params, observations)
    return jnp.clip(mean, -1.0, 1.0)
