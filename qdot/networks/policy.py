"""IQL's Gaussian policy: tanh-bounded mean, state-independent log-std, no tanh squashing."""

from __future__ import annotations

from typing import Sequence

import jax.numpy as jnp
from flax import linen as nn

from qdot.networks.mlp import MLP, default_init
from qdot.networks.precision import MatmulDtype, dense_dot_general

#: IQL clips the log standard deviation to this range.
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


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
