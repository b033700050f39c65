"""Soft Actor-Critic (Haarnoja et al. 2018) for training behaviour policies online.

A compact SAC inside qdot, sharing its networks (``DoubleCritic``, the tanh-squashed Gaussian
``SquashedGaussianActor`` of :mod:`qdot.networks.policy`, which AdvW uses too) and optimisers (Optax),
so that the behaviour policies of the generated datasets load and run with qdot alone. Settings follow
Stable-Baselines3's SAC defaults (which Minari's datasets used): Adam 3e-4, batch 256, gamma 0.99,
Polyak 0.005, 2 x 256 ReLU networks, automatic entropy tuning with target entropy -dim(A), a
tanh-squashed Gaussian with log-std clipped to [-20, 2].
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import linen as nn
from flax import struct
from flax.training.train_state import TrainState

from qdot.agents import common
from qdot.networks.critics import DoubleCritic
from qdot.networks.policy import SquashedGaussianActor, sample_squashed


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """SAC hyperparameters (defaults: Stable-Baselines3)."""

    hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden sizes of the actor and the critics."""
    lr: float = 3e-4
    """Adam learning rate of actor, critics and temperature."""
    discount: float = 0.99
    """Discount factor gamma."""
    target_update_rate: float = 0.005
    """Polyak rate of the target critics."""
    init_temperature: float = 1.0
    """Initial entropy temperature (SB3's 'auto' starts at 1)."""


class Temperature(nn.Module):
    initial: float = 1.0

    @nn.compact
    def __call__(self):
        return jnp.exp(self.param("log_temp", lambda _: jnp.log(jnp.asarray(self.initial))))


class SACAgent(struct.PyTreeNode):
    actor: TrainState
    critic: TrainState
    target_critic_params: dict
    temp: TrainState
    rng: jax.Array
    target_entropy: float = struct.field(pytree_node=False)
    config: SACConfig = struct.field(pytree_node=False)


def create(config: SACConfig, obs_dim: int, act_dim: int, seed: int) -> SACAgent:
    rng, k1, k2, k3 = jax.random.split(jax.random.PRNGKey(seed), 4)
    obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    actor = SquashedGaussianActor(tuple(config.hidden_dims), act_dim)
    critic = DoubleCritic(tuple(config.hidden_dims))
    temp = Temperature(config.init_temperature)
    cp = critic.init(k2, obs, act)
    return SACAgent(
        actor=common.new_state(actor, actor.init(k1, obs), optax.adam(config.lr)),
        critic=common.new_state(critic, cp, optax.adam(config.lr)),
        target_critic_params=cp,
        temp=common.new_state(temp, temp.init(k3), optax.adam(config.lr)),
        rng=rng, target_entropy=-float(act_dim), config=config,
    )


def update(agent: SACAgent, batch):
    """One SAC step: critics on the soft TD target, then actor, then temperature, then targets."""
    cfg = agent.config
    rng, k_next, k_pi = jax.random.split(agent.rng, 3)
    s, a, s2 = batch["observations"], batch["actions"], batch["next_observations"]
    alpha = agent.temp.apply_fn(agent.temp.params)
    mu2, ls2 = agent.actor.apply_fn(agent.actor.params, s2)
    a2, logp2 = sample_squashed(mu2, ls2, k_next)
    q2 = jnp.min(agent.critic.apply_fn(agent.target_critic_params, s2, a2), axis=0)
    target = batch["rewards"] + cfg.discount * batch["masks"] * (q2 - alpha * logp2)

    def critic_loss(p):
        qs = agent.critic.apply_fn(p, s, a)
        return 0.5 * jnp.sum(jnp.mean((qs - target[None]) ** 2, axis=-1)), jnp.mean(qs)

    (c_loss, q_mean), g = jax.value_and_grad(critic_loss, has_aux=True)(agent.critic.params)
    critic = agent.critic.apply_gradients(grads=g)

    def actor_loss(p):
        mu, ls = agent.actor.apply_fn(p, s)
        pi, logp = sample_squashed(mu, ls, k_pi)
        q = jnp.min(critic.apply_fn(critic.params, s, pi), axis=0)
        return jnp.mean(alpha * logp - q), jnp.mean(logp)

    (a_loss, logp_mean), g = jax.value_and_grad(actor_loss, has_aux=True)(agent.actor.params)
    actor = agent.actor.apply_gradients(grads=g)

    def temp_loss(p):
        return -agent.temp.apply_fn(p) * (jax.lax.stop_gradient(logp_mean) + agent.target_entropy)

    t_loss, g = jax.value_and_grad(temp_loss)(agent.temp.params)
    temp = agent.temp.apply_gradients(grads=g)
    target_params = common.polyak(critic.params, agent.target_critic_params, cfg.target_update_rate)
    agent = agent.replace(actor=actor, critic=critic, target_critic_params=target_params, temp=temp, rng=rng)
    return agent, {"critic_loss": c_loss, "actor_loss": a_loss, "temp": alpha, "q": q_mean,
                   "entropy": -logp_mean}


def act(actor_apply, actor_params, observations, key=None):
    """Deterministic tanh(mu) without a key; a stochastic sample with one."""
    mu, log_std = actor_apply(actor_params, observations)
    if key is None:
        return jnp.tanh(mu)
    return sample_squashed(mu, log_std, key)[0]
