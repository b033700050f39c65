"""Matrix-multiply precision of the networks: fp32 (default) or bf16 products with fp32 accumulation.

``matmul_dtype="bfloat16"`` is a speed option, not the paper's setting: parameters,
activations, optimiser state and every non-matmul operation stay fp32; only the operands of the
hidden-layer matrix products are rounded to bfloat16, and the products are accumulated in fp32
(``preferred_element_type=float32``). On CPUs with AVX512-BF16 / AMX-BF16 XLA runs such products
about 1.8x faster than fp32 ones (``benchmarks/results/throughput.md``).

Both products of the backward pass, the input gradient g @ w^T and the weight gradient x^T @ g, use
the same rule (operands, cotangents included, rounded to bf16; fp32 accumulation), as mixed-precision
training does on accelerators. Without the custom VJP, JAX would transpose the product into mixed
bf16 x fp32 products, which run at the fp32 speed or slower; with transposes left to XLA, the bf16
backward products would also run at the fp32 rate (:func:`transposed_copy`).
The backward rule is written with the same function, so second-order gradients (Q-DOT's psi step
differentiates through T = grad_a psi) keep the rule at every order.
"""

from __future__ import annotations

from typing import Literal, Optional

import jax
import jax.numpy as jnp

MatmulDtype = Literal["float32", "bfloat16"]


#: Products with an output narrower than this stay fp32: XLA's CPU runtime has no bf16 x bf16 -> fp32
#: kernel for the narrow products it does not fuse (output layers of width 1 or the action size);
#: they are a negligible share of the FLOPs.
MIN_BF16_WIDTH = 16


def _wide(x, w) -> bool:
    """Whether the product x @ w is wide enough for bf16 (see MIN_BF16_WIDTH)."""
    return min(x.shape[-1], w.shape[-1]) >= MIN_BF16_WIDTH


def _bf16_dot(x, w):
    if not _wide(x, w):
        return x @ w
    return jnp.matmul(x.astype(jnp.bfloat16), w.astype(jnp.bfloat16), preferred_element_type=jnp.float32)


@jax.custom_vjp
def bf16_matmul(x: jnp.ndarray, w: jnp.ndarray) -> jnp.ndarray:
    """x @ w with both operands rounded to bfloat16 and the sum accumulated in float32."""
    return _bf16_dot(x, w)


def _fwd(x, w):
    return bf16_matmul(x, w), (x, w)


#: Width of the column blocks from which :func:`transposed_copy` assembles a transpose.
TRANSPOSE_BLOCK = 32


@jax.custom_vjp
def transposed_copy(m: jnp.ndarray) -> jnp.ndarray:
    """m with its last two axes swapped, materialised as a concatenation of transposed column blocks.

    Why not ``swapaxes``: XLA folds a transpose into the dimension numbers of the product that reads
    it, and its CPU runtime runs a bf16 product whose operand is transposed that way at the fp32 rate
    (it converts the operands to fp32; 236 us against 109 us for a 256 x 256 x 256 product on one core
    of this machine). A concatenation is not folded, so the product keeps the bf16 kernel; building it
    costs about 55 us per 256 x 256 matrix. Same values, any shape. Its VJP is itself (the transpose
    of a transpose), not the pads and sums JAX would derive from the slices."""
    return _block_transpose(m)


def _block_transpose(m):
    n = m.shape[-1]
    if n == 1:  # a transpose of a single column is a reshape
        return jnp.swapaxes(m, -1, -2)
    # at least two blocks: a single block would be a plain transpose, which XLA folds
    width = min(TRANSPOSE_BLOCK, -(-n // 2))
    blocks = [jnp.swapaxes(m[..., i:i + width], -1, -2) for i in range(0, n, width)]
    return jnp.concatenate(blocks, axis=-2)


transposed_copy.defvjp(lambda m: (transposed_copy(m), None), lambda _, ct: (transposed_copy(ct),))


def _round(x):
    return x.astype(jnp.bfloat16).astype(x.dtype)


def _rule_dot(a, b):
    """a @ b with bf16-rounded operands and fp32 accumulation, whatever its shape (a product narrower
    than MIN_BF16_WIDTH, e.g. a weight gradient over a batch of 8, is the fp32 product of the rounded
    operands, which has the same value)."""
    return bf16_matmul(a, b) if _wide(a, b) else bf16_matmul(_round(a), _round(b))


def _bwd(res, g):
    """dx = g @ w^T and dw = x^T @ g, both with the forward's rule (bf16 operands, fp32 accumulation)
    when the forward product was wide, on materialised transposes (:func:`transposed_copy`);
    plain fp32 products otherwise."""
    x, w = res
    x2, g2 = x.reshape((-1, x.shape[-1])), g.reshape((-1, g.shape[-1]))
    if not _wide(x, w):
        return g @ jnp.swapaxes(w, -1, -2), x2.T @ g2
    dx = _rule_dot(g, transposed_copy(w))
    dw = _rule_dot(transposed_copy(x2), g2)
    return dx.astype(x.dtype), dw.astype(w.dtype)


bf16_matmul.defvjp(_fwd, _bwd)


def matmul(x: jnp.ndarray, w: jnp.ndarray, dtype: MatmulDtype = "float32") -> jnp.ndarray:
    """x @ w at the requested precision (``float32``: the plain product)."""
    if dtype == "float32":
        return x @ w
    if dtype == "bfloat16":
        return bf16_matmul(x, w)
    raise ValueError(f"unknown matmul dtype {dtype!r} (expected 'float32' or 'bfloat16')")


def dense_dot_general(dtype: MatmulDtype) -> Optional[callable]:
    """A ``dot_general`` for ``flax.linen.Dense`` at the requested precision (None: Flax's own)."""
    if dtype == "float32":
        return None

    def dot_general(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None):
        (contract_l, contract_r), (batch_l, batch_r) = dimension_numbers
        if tuple(contract_l) != (lhs.ndim - 1,) or tuple(contract_r) != (0,) or batch_l or batch_r:
            raise ValueError(f"bf16 matmuls support Dense's contraction only, got {dimension_numbers}")
        return matmul(lhs, rhs, dtype)

    return dot_general
