"""Q-DOT: Q-learning regularised by Direct Optimal Transport modelling (Omura et al., RLC 2025).

Per step, on one minibatch (s, a, r, s', mask), in Algorithm 1's order:

1. V:   min_phi  E[L_tau^2(Q_hat(s, a) - V_phi(s))],  Q_hat = min of the two target heads   (eq. v)
2. Q:   min_theta sum_k E[(r + gamma * mask * V_phi(s') - Q_theta_k(s, a))^2]               (eq. q)
3. psi: max_omega E[Q_hat(s, T_omega(s, a)) - alpha * ||a - T_omega(s, a)||^2],
        T_omega = grad_a psi_omega; the gradient flows through T into omega (second order)  (eq. psi)
4. pi:  min_rho -E[min(exp(beta * (Q(s, T) - V(s))), 100) * log pi_rho(T | s)], T held constant
        and computed with the psi just updated                                               (eq. pi)
5. Polyak update of Q_hat.

Choices where the paper is silent or departs from IQL, each a named option of :class:`QDOTConfig`:
``advantage_critic`` (paper: online Q_theta in eq. pi; IQL: target), ``clip_transport`` (the paper
does not say whether T(s, a) may leave the action box: clip T to the box before the policy uses it;
default off),
``reuse_transport`` (speed: one T per step instead of two; default off, the paper's order).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp
import optax
from flax import struct
from flax.training.train_state import TrainState

from qdot.agents import common, iql, losses
from qdot.networks.critics import DoubleCritic, ValueCritic
from qdot.networks.policy import GaussianPolicy
from qdot.networks.potentials import identity_init, make_potential, transport

#: The action box of every supported task.
ACTION_LOW, ACTION_HIGH = -1.0, 1.0


@dataclasses.dataclass(frozen=True)
class QDOTConfig(common.ValueLearningConfig):
    """Q-DOT hyperparameters (defaults: the paper's locomotion settings, appendix A)."""

    alpha: float = 20.0
    """Weight alpha of the W_2^2 regulariser in the psi objective (paper: 20 locomotion/antmaze, 400 kitchen)."""
    beta: float = 3.0
    """Inverse temperature beta of the AWR weights (paper: 3 locomotion, 20 antmaze, 0.5 kitchen)."""
    max_weight: float = losses.MAX_AWR_WEIGHT
    """Upper clip of the advantage weights (as IQL: 100)."""
    psi: Literal["icnn", "picnn"] = "icnn"
    """Convex potential: ``icnn`` (OTT-JAX ICNN on concat(s, a), the paper) or ``picnn`` (convex in a only)."""
    icnn_impl: Literal["matmul", "ott"] = "matmul"
    """How the ``icnn`` potential is evaluated: OTT's module (``ott``) or the same function with
    matrix products (``matmul``, equal to round-off, 2.8x faster psi step on a CPU). Parameters and
    initialisation are OTT's either way."""
    psi_lr: float = 3e-4
    """Adam learning rate of psi."""
    psi_hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden sizes of psi (paper: 2 x 256)."""
    advantage_critic: Literal["online", "target"] = "online"
    """Q in the advantage of eq. (pi): ``online`` Q_theta as the paper writes, or ``target`` as IQL does."""
    reuse_transport: bool = False
    """Speed option, a departure from Algorithm 1: the policy step regresses on the T computed in the
    psi step (before psi's update) instead of recomputing T with the updated psi."""
    clip_transport: bool = False
    """Clip T(s, a) to the action box before the policy regresses on it (paper silent; default off)."""


#: Per-domain presets from the paper (appendix A) and IQL (expectile, kitchen dropout).
PRESETS = {
    "locomotion": dict(expectile=0.7, alpha=20.0, beta=3.0),
    "antmaze": dict(expectile=0.9, alpha=20.0, beta=20.0),
    "kitchen": dict(expectile=0.7, alpha=400.0, beta=0.5, dropout_rate=0.1),
}


class QDOTAgent(struct.PyTreeNode):
    actor: TrainState
    critic: TrainState
    target_critic_params: dict
    value: TrainState
    psi: TrainState
    rng: jax.Array
    config: QDOTConfig = struct.field(pytree_node=False)


def create(config: QDOTConfig, obs_dim: int, act_dim: int, seed: int, total_steps: int) -> QDOTAgent:
    rng = jax.random.PRNGKey(seed)
    rng, k_actor, k_critic, k_value, k_psi = jax.random.split(rng, 5)
    obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    actor_net = GaussianPolicy(config.hidden_dims, act_dim, config.dropout_rate, config.matmul_dtype)
    critic_net = DoubleCritic(config.hidden_dims, matmul_dtype=config.matmul_dtype)
    value_net = ValueCritic(config.hidden_dims, config.matmul_dtype)
    psi_net = make_potential(config.psi, config.psi_hidden_dims, config.icnn_impl, config.matmul_dtype)
    critic_params = critic_net.init(k_critic, obs, act)
    return QDOTAgent(
        actor=common.new_state(actor_net, actor_net.init(k_actor, obs),
                               common.actor_optimizer(config, total_steps)),
        critic=common.new_state(critic_net, critic_params, optax.adam(config.critic_lr)),
        target_critic_params=critic_params,
        value=common.new_state(value_net, value_net.init(k_value, obs), optax.adam(config.value_lr)),
        psi=common.new_state(psi_net, identity_init(psi_net.init(k_psi, obs, act)),
                             optax.adam(config.psi_lr)),
        rng=rng,
        config=config,
    )


def transport_map(psi: TrainState, observations, actions):
    """T(s, a) = grad_a psi_omega(s, a)."""
    return transport(psi.apply_fn, psi.params, observations, actions)


def psi_update(psi: TrainState, critic: TrainState, target_critic_params, batch, alpha: float):
    """Maximise E[Q_hat(s, T) - alpha * ||a - T||^2] over omega, through T = grad_a psi_omega (eq. psi)."""
    s, a = batch["observations"], batch["actions"]

    def loss_fn(params):
        t = transport(psi.apply_fn, params, s, a)
        q_t = jnp.min(critic.apply_fn(target_critic_params, s, t), axis=0)
        return -losses.psi_objective(q_t, a, t, alpha), t

    (loss, t), grads = jax.value_and_grad(loss_fn, has_aux=True)(psi.params)
    cost = losses.squared_transport_cost(a, t)
    metrics = {
        "psi_loss": loss,
        "w2_sq": jnp.mean(cost),  # the W_2^2 estimate E||a - T||^2
        "transport_dist": jnp.mean(jnp.sqrt(cost)),  # mean ||a - T||
        "transport_outside_frac": jnp.mean(jnp.any((t < ACTION_LOW) | (t > ACTION_HIGH), axis=-1)),
    }
    return psi.apply_gradients(grads=grads), metrics, t


def update(agent: QDOTAgent, batch) -> tuple[QDOTAgent, dict]:
    cfg = agent.config
    s = batch["observations"]
    rng, k_actor = jax.random.split(agent.rng)
    # 1. V on the target twin-Q minimum at dataset actions.
    target_q_min = jnp.min(agent.critic.apply_fn(agent.target_critic_params, s, batch["actions"]), axis=0)
    value, v_info = common.value_update(agent.value, target_q_min, batch, cfg.expectile)
    # 2. Q by TD on the new V.
    critic, c_info = common.critic_update(agent.critic, value, batch, cfg.discount)
    # 3. psi through T, against the target critic.
    psi, p_info, t_before = psi_update(agent.psi, critic, agent.target_critic_params, batch, cfg.alpha)
    # 4. pi by AWR on the transported actions of the new psi (or, with reuse_transport, of the
    #    psi before its update), held constant.
    t = t_before if cfg.reuse_transport else transport_map(psi, s, batch["actions"])
    t = jax.lax.stop_gradient(t)
    if cfg.clip_transport:
        t = jnp.clip(t, ACTION_LOW, ACTION_HIGH)
    q_params = critic.params if cfg.advantage_critic == "online" else agent.target_critic_params
    q_t = jnp.min(critic.apply_fn(q_params, s, t), axis=0)
    advantages = q_t - value.apply_fn(value.params, s)
    actor, a_info = iql.awr_actor_update(agent.actor, k_actor, batch, t, advantages, cfg.beta,
                                         cfg.max_weight)
    # 5. Polyak target update.
    target = common.polyak(critic.params, agent.target_critic_params, cfg.target_update_rate)
    agent = agent.replace(actor=actor, critic=critic, target_critic_params=target, value=value,
                          psi=psi, rng=rng)
    return agent, {**v_info, **c_info, **p_info, **a_info}


def transport_actions(agent: QDOTAgent, observations, actions):
    """The trained map T(s, a) for a batch of states and actions."""
    return transport_map(agent.psi, observations, actions)
