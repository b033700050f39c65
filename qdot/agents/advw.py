"""AdvW: the paper's adversarial Wasserstein baseline (BRAC-style W_1 policy regularisation:
the Wasserstein-1 distance between the policy and the data, estimated by a critic c through the
Kantorovich-Rubinstein dual).

Value learning is IQL's (V by expectile regression on the target twin-Q minimum, Q by TD on V).
The policy is a reparameterised tanh-squashed Gaussian (as in BRAC). Per step:

1. V and Q exactly as IQL.
2. ``disc_steps`` discriminator steps: c maximises the W_1 dual
       E[c(s, a_pi)] - E[c(s, a_D)] - gp_weight * E[max(||grad_a c(s, a_hat)|| - 1, 0)^2],
   a_hat = u * a_pi + (1 - u) * a_D at the same state, u ~ U(0, 1) (one-sided gradient penalty).
3. The policy maximises E[min_k Q_k(s, a_pi)] - alpha * (E[c(s, a_pi)] - E[c(s, a_D)]); during the
   first ``warmup_steps`` it only minimises the divergence (BRAC's warm start).
4. Polyak update of the target critic.

BRAC also trains an entropy temperature; the paper's description of AdvW does not mention one, so
AdvW here has none.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import jax
import jax.numpy as jnp
import optax
from flax import struct
from flax.training.train_state import TrainState

from qdot.agents import common
from qdot.networks.policy import SquashedGaussianActor, sample_squashed
from qdot.networks.critics import Critic, DoubleCritic, ValueCritic


@dataclasses.dataclass(frozen=True)
class AdvWConfig(common.ValueLearningConfig):
    """AdvW hyperparameters (paper: alpha 3 locomotion, 1 antmaze, 30 kitchen; BRAC's discriminator)."""

    alpha: float = 3.0
    """Weight of the W_1 estimate in the policy objective."""
    disc_hidden_dims: tuple[int, ...] = (300, 300)
    """Hidden sizes of the discriminator c(s, a) (BRAC: 300 x 300)."""
    disc_lr: float = 1e-3
    """Adam learning rate of the discriminator (BRAC: 1e-3)."""
    disc_steps: int = 3
    """Discriminator steps per policy step (BRAC: 3)."""
    gp_weight: float = 5.0
    """Weight of the one-sided gradient penalty (BRAC: 5)."""
    warmup_steps: Optional[int] = None
    """Initial steps in which the policy only minimises the divergence. ``None`` (default):
    ``warmup_fraction`` of the run's steps, resolved when the run starts and recorded in
    ``config.json``."""
    warmup_fraction: float = 0.02
    """Warm-up as a share of the run when ``warmup_steps`` is not given (BRAC: 20k of 1M = 2%)."""


PRESETS = {"locomotion": dict(expectile=0.7, alpha=3.0), "antmaze": dict(expectile=0.9, alpha=1.0),
           "kitchen": dict(expectile=0.7, alpha=30.0)}


class AdvWAgent(struct.PyTreeNode):
    actor: TrainState
    critic: TrainState
    target_critic_params: dict
    value: TrainState
    disc: TrainState
    step: jax.Array
    rng: jax.Array
    config: AdvWConfig = struct.field(pytree_node=False)


def resolve_config(config: AdvWConfig, total_steps: int) -> AdvWConfig:
    """Fix the warm-up length of a run of ``total_steps``: ``warmup_fraction * total_steps`` unless
    ``warmup_steps`` is given (20,000 at the paper's 1M steps, 2,000 at 100k)."""
    if config.warmup_steps is not None:
        return config
    return dataclasses.replace(config, warmup_steps=int(round(config.warmup_fraction * total_steps)))


def create(config: AdvWConfig, obs_dim: int, act_dim: int, seed: int, total_steps: int) -> AdvWAgent:
    config = resolve_config(config, total_steps)
    if config.matmul_dtype != "float32":
        raise ValueError("AdvW: matmul_dtype other than float32 is not implemented (IQL and Q-DOT have it)")
    rng, k1, k2, k3, k4 = jax.random.split(jax.random.PRNGKey(seed), 5)
    obs, act_ = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    actor = SquashedGaussianActor(tuple(config.hidden_dims), act_dim)
    critic, value = DoubleCritic(config.hidden_dims), ValueCritic(config.hidden_dims)
    disc = Critic(tuple(config.disc_hidden_dims))
    cp = critic.init(k2, obs, act_)
    return AdvWAgent(
        actor=common.new_state(actor, actor.init(k1, obs), common.actor_optimizer(config, total_steps)),
        critic=common.new_state(critic, cp, optax.adam(config.critic_lr)), target_critic_params=cp,
        value=common.new_state(value, value.init(k3, obs), optax.adam(config.value_lr)),
        disc=common.new_state(disc, disc.init(k4, obs, act_), optax.adam(config.disc_lr)),
        step=jnp.zeros((), jnp.int32), rng=rng, config=config)


def w1_estimate(disc: TrainState, params, s, a_pi, a_data):
    """E[c(s, a_pi)] - E[c(s, a_D)]."""
    return jnp.mean(disc.apply_fn(params, s, a_pi)) - jnp.mean(disc.apply_fn(params, s, a_data))


def gradient_penalty(disc: TrainState, params, s, a_hat, weight: float):
    """weight * E[max(||grad_a c(s, a_hat)|| - 1, 0)^2] (one-sided)."""
    g = jax.grad(lambda a: jnp.sum(disc.apply_fn(params, s, a)))(a_hat)
    return weight * jnp.mean(jnp.maximum(jnp.linalg.norm(g, axis=-1) - 1.0, 0.0) ** 2)


def discriminator_step(disc: TrainState, mu, log_std, s, a, key, gp_weight: float):
    """One ascent step of the W_1 dual on a_pi ~ pi(.|s) (from the actor's Gaussian (mu, log_std),
    held constant) against the data actions a. Returns the new state and (loss, W_1 estimate).

    ``update`` runs ``disc_steps`` of these in a ``lax.scan``. XLA's cost analysis counts the body of a
    loop once, so the FLOP of an AdvW update are ``cost(update) + (disc_steps - 1) * cost(this)``
    (``benchmarks/throughput.py`` counts them so)."""
    k1, k2 = jax.random.split(key)
    a_pi = jax.lax.stop_gradient(sample_squashed(mu, log_std, k1)[0])
    u = jax.random.uniform(k2, (a.shape[0], 1))
    a_hat = u * a_pi + (1.0 - u) * a

    def loss_fn(p):
        w1 = w1_estimate(disc, p, s, a_pi, a)
        return -w1 + gradient_penalty(disc, p, s, a_hat, gp_weight), w1

    (loss, w1), g = jax.value_and_grad(loss_fn, has_aux=True)(disc.params)
    return disc.apply_gradients(grads=g), (loss, w1)


def update(agent: AdvWAgent, batch):
    cfg = agent.config
    s, a = batch["observations"], batch["actions"]
    rng, k_disc, k_pi = jax.random.split(agent.rng, 3)
    target_q_min = jnp.min(agent.critic.apply_fn(agent.target_critic_params, s, a), axis=0)
    value, v_info = common.value_update(agent.value, target_q_min, batch, cfg.expectile)
    critic, c_info = common.critic_update(agent.critic, value, batch, cfg.discount)

    # The actor's parameters do not change during the discriminator steps: its Gaussian at s is
    # computed once, and each step draws its own noise from it.
    mu, log_std = agent.actor.apply_fn(agent.actor.params, s)
    step = lambda disc, key: discriminator_step(disc, mu, log_std, s, a, key, cfg.gp_weight)
    disc, (d_loss, _) = jax.lax.scan(step, agent.disc, jax.random.split(k_disc, cfg.disc_steps))
    warm = agent.step < cfg.warmup_steps

    def actor_loss(p):
        mu, log_std = agent.actor.apply_fn(p, s)
        a_pi = sample_squashed(mu, log_std, k_pi)[0]
        w1 = w1_estimate(disc, disc.params, s, a_pi, a)
        q = jnp.mean(jnp.min(critic.apply_fn(critic.params, s, a_pi), axis=0))
        return jnp.where(warm, 0.0, -q) + cfg.alpha * w1, (w1, q)

    (a_loss, (w1, q_pi)), g = jax.value_and_grad(actor_loss, has_aux=True)(agent.actor.params)
    actor = agent.actor.apply_gradients(grads=g)
    target = common.polyak(critic.params, agent.target_critic_params, cfg.target_update_rate)
    agent = agent.replace(actor=actor, critic=critic, target_critic_params=target, value=value, disc=disc,
                          step=agent.step + 1, rng=rng)
    return agent, {**v_info, **c_info, "disc_loss": d_loss[-1], "w1": w1, "actor_loss": a_loss, "q_pi": q_pi}


def act(agent, observations):
    mu, _ = agent.actor.apply_fn(agent.actor.params, observations)
    return jnp.tanh(mu)
