"""Policies: IQL's Gaussian (tanh-bounded mean, state-independent log-std, no tanh squashing) and
the tanh-squashed Gaussian of SAC (the behaviour policies) and AdvW."""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn

from qdot.networks.mlp import MLP, default_init
from qdot.networks.precision import MatmulDtype, dense_dot_general

#: IQL clips the log standard deviation to this range.
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
#: The squashed Gaussian's log-std range (Stable-Baselines3's SAC).
SAC_LOG_STD_MIN, SAC_LOG_STD_MAX = -20.0, 2.0
#: Guard inside log(1 - tanh(u)^2).
TANH_EPS = 1e-6


def gaussian_log_prob(mean: jnp.ndarray, log_std: jnp.ndarray, x: jnp.ndarray) -> jnp.ndarray:
    """log N(x; mean, diag(exp(log_std))^2), summed over the action dimension."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi), axis=-1)


class GaussianPolicy(nn.Module):
    """pi_rho(a|s) = N(tanh(f(s)), diag(exp(clip(log_std, -5, 2)))^2). Returns (mean, log_std)."""

    hidden_dims: Sequence[int]
    action_dim: int
    dropout_rate: float = 0.0
    matmul_dtype: MatmulDtype = "float32"

    @nn.compact
    def __call__(self, observations: jnp.ndarray, training: bool = False):
        h = MLP(self.hidden_dims, activate_final=True, dropout_rate=self.dropout_rate,
                matmul_dtype=self.matmul_dtype)(
            observations, training=training)
        mean = nn.tanh(nn.Dense(self.action_dim, kernel_init=default_init(),
                                dot_general=dense_dot_general(self.matmul_dtype))(h))
        log_std = self.param("log_std", nn.initializers.zeros, (self.action_dim,))
        log_std = jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)
        return mean, jnp.broadcast_to(log_std, mean.shape)


class SquashedGaussianActor(nn.Module):
    """pi(a|s) = tanh(N(mu(s), sigma(s)^2)); returns (mu, log_std)."""

    hidden_dims: tuple
    action_dim: int

    @nn.compact
    def __call__(self, observations):
        h = MLP(self.hidden_dims, activate_final=True)(observations)
        mu = nn.Dense(self.action_dim, kernel_init=default_init(1.0))(h)
        log_std = nn.Dense(self.action_dim, kernel_init=default_init(1.0))(h)
        return mu, jnp.clip(log_std, SAC_LOG_STD_MIN, SAC_LOG_STD_MAX)


def sample_squashed(mu, log_std, key):
    """a = tanh(mu + sigma * eps) and log pi(a|s) with the tanh change of variables:
    log pi(a|s) = log N(u; mu, sigma^2) - sum_i log(1 - tanh(u_i)^2)."""
    u = mu + jnp.exp(log_std) * jax.random.normal(key, mu.shape)
    logp = jnp.sum(-0.5 * ((u - mu) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)
    a = jnp.tanh(u)
    return a, logp - jnp.sum(jnp.log(1.0 - a**2 + TANH_EPS), -1)
