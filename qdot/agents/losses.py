"""The losses of IQL and Q-DOT as pure functions of arrays, each with the equation it implements.

References: IQL (Kostrikov, Nair & Levine, ICLR 2022), eqs. (5)-(7); Q-DOT (Omura et al., RLC 2025),
eqs. (psi), (pi), (v), (q) of Sec. 4.
"""

from __future__ import annotations

import jax.numpy as jnp

#: IQL clips the exponentiated advantage weights above at this value.
MAX_AWR_WEIGHT = 100.0


def expectile_loss(diff: jnp.ndarray, expectile: float) -> jnp.ndarray:
    """L_tau^2(u) = |tau - 1(u < 0)| * u^2, averaged; u = Q_target(s, a) - V(s) (eq. v)."""
    weight = jnp.where(diff > 0, expectile, 1.0 - expectile)
    return jnp.mean(weight * diff**2)


def td_target(rewards, masks, next_values, discount: float) -> jnp.ndarray:
    """y = r + gamma * mask * V(s'), mask = 1 - terminal (eq. q)."""
    return rewards + discount * masks * next_values


def td_loss(qs: jnp.ndarray, target: jnp.ndarray) -> jnp.ndarray:
    """sum over Q heads of E[(y - Q_k(s, a))^2]; ``qs`` has the heads on axis 0 (IQL sums them)."""
    return jnp.sum(jnp.mean((qs - target[None]) ** 2, axis=-1))


def awr_weights(advantages: jnp.ndarray, beta: float, max_weight: float = MAX_AWR_WEIGHT):
    """w = min(exp(beta * (Q - V)), max_weight) (IQL eq. 7, Q-DOT eq. pi)."""
    return jnp.minimum(jnp.exp(beta * advantages), max_weight)


def awr_loss(weights: jnp.ndarray, log_probs: jnp.ndarray) -> jnp.ndarray:
    """L_pi = -E[w * log pi(a_target | s)], weights held constant."""
    return -jnp.mean(weights * log_probs)


def squared_transport_cost(actions: jnp.ndarray, transported: jnp.ndarray) -> jnp.ndarray:
    """||a - T(s, a)||^2 per sample; its mean is the W_2^2 estimate (Brenier, Sec. 4.1)."""
    return jnp.sum((actions - transported) ** 2, axis=-1)


def psi_objective(q_transported: jnp.ndarray, actions: jnp.ndarray, transported: jnp.ndarray,
                  alpha: float) -> jnp.ndarray:
    """J_psi = E[Q_target(s, T(s, a)) - alpha * ||a - T(s, a)||^2], to be maximised (eq. psi)."""
    return jnp.mean(q_transported - alpha * squared_transport_cost(actions, transported))
