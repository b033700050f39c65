"""Multi-layer perceptrons with IQL's initialisation (orthogonal, scale sqrt(2), zero bias)."""

from __future__ import annotations

from typing import Callable, Sequence

import jax.numpy as jnp
from flax import linen as nn

from qdot.networks.precision import MatmulDtype, dense_dot_general

#: IQL's ``default_init``: orthogonal kernels with scale sqrt(2).
ORTHOGONAL_SCALE = jnp.sqrt(2.0)


def default_init(scale: float = ORTHOGONAL_SCALE):
    return nn.initializers.orthogonal(scale)


class MLP(nn.Module):
    """``Dense -> act`` for each hidden size, then (if ``activate_final`` is off) a linear output."""

    hidden_dims: Sequence[int]
    activations: Callable = nn.relu
    activate_final: bool = False
    dropout_rate: float = 0.0
    matmul_dtype: MatmulDtype = "float32"
    """Precision of the matrix products (:mod:`qdot.networks.precision`)."""

    @nn.compact
    def __call__(self, x: jnp.ndarray, training: bool = False) -> jnp.ndarray:
        for i, size in enumerate(self.hidden_dims):
            x = nn.Dense(size, kernel_init=default_init(), dot_general=dense_dot_general(self.matmul_dtype))(x)
            if i + 1 < len(self.hidden_dims) or self.activate_final:
                x = self.activations(x)
                if self.dropout_rate > 0.0:
                    x = nn.Dropout(rate=self.dropout_rate)(x, deterministic=not training)
        return x
