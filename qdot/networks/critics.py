"""Value networks: V(s), Q(s, a) and IQL's twin critic (two independent heads)."""

from __future__ import annotations

from typing import Sequence

import jax.numpy as jnp
from flax import linen as nn

from qdot.networks.mlp import MLP
from qdot.networks.precision import MatmulDtype


class ValueCritic(nn.Module):
    """V_phi(s): an MLP with a scalar output."""

    hidden_dims: Sequence[int]
    matmul_dtype: MatmulDtype = "float32"

    @nn.compact
    def __call__(self, observations: jnp.ndarray) -> jnp.ndarray:
        return MLP((*self.hidden_dims, 1), matmul_dtype=self.matmul_dtype)(observations).squeeze(-1)


class Critic(nn.Module):
    """Q_theta(s, a): an MLP on concat(s, a) with a scalar output."""

    hidden_dims: Sequence[int]
    matmul_dtype: MatmulDtype = "float32"

    @nn.compact
    def __call__(self, observations: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
        x = jnp.concatenate([observations, actions], axis=-1)
        return MLP((*self.hidden_dims, 1), matmul_dtype=self.matmul_dtype)(x).squeeze(-1)


class DoubleCritic(nn.Module):
    """Two independent Q heads (vmapped parameters). Returns ``(q1, q2)`` stacked on axis 0."""

    hidden_dims: Sequence[int]
    num_qs: int = 2
    matmul_dtype: MatmulDtype = "float32"

    @nn.compact
    def __call__(self, observations: jnp.ndarray, actions: jnp.ndarray) -> jnp.ndarray:
        vmapped = nn.vmap(Critic, variable_axes={"params": 0}, split_rngs={"params": True},
                          in_axes=None, out_axes=0, axis_size=self.num_qs)
        return vmapped(self.hidden_dims, self.matmul_dtype)(observations, actions)
