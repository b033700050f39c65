"""Where Q-DOT's update spends its time: each part of one step compiled and timed on its own.

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \
      taskset -c 0 python benchmarks/profile_qdot.py

For every part of ``qdot.agents.qdot.update`` (hopper shapes, batch 256, the paper's settings) it
reports XLA's FLOP count and its time per call, against the whole step, so that the parts' sum
can be compared with the fused step. Output:
``benchmarks/results/profile_qdot.{json,md}`` with the commit and machine.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from throughput import HERE, SHAPES, provenance, synthetic  # noqa: E402

from qdot.agents import common, iql  # noqa: E402
from qdot.agents import qdot as Q  # noqa: E402
from qdot.training import loop  # noqa: E402

#: Calls of each part inside one compiled fori_loop per timing.
REPEATS = 200
BATCH = 256


def _timed(f, *args) -> tuple[float, float]:
    """(GFLOP per call, ms per call) of the jitted ``f(*args)``, best of 3 x REPEATS calls.

    Calls are dispatched asynchronously and waited on once, so the per-call dispatch overhead
    (tens of microseconds) is included; the whole step is timed the same way."""
    jf = jax.jit(f)
    cost = jf.lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    jax.block_until_ready(jf(*args))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        outs = [jf(*args) for _ in range(REPEATS)]
        jax.block_until_ready(outs)
        best = min(best, (time.perf_counter() - t0) / REPEATS * 1e3)
    return cost["flops"] / 1e9, best


def main():
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--matmul-dtype", default="float32", choices=["float32", "bfloat16"],
                    help="precision of the matrix products (qdot.networks.precision)")
    opts = ap.parse_args()
    obs_dim, act_dim = SHAPES["hopper"]
    data = synthetic(10_000, obs_dim, act_dim)
    batch = loop.sample_batch(data, jax.random.PRNGKey(0), BATCH)
    cfg = Q.QDOTConfig(matmul_dtype=opts.matmul_dtype)
    ag = Q.create(cfg, obs_dim, act_dim, 0, 1_000_000)
    s, a = batch["observations"], batch["actions"]
    parts = {
        "1. target twin-Q at (s, a)": (lambda c, p: c.apply_fn(p, s, a), ag.critic, ag.target_critic_params),
        "1. V update (expectile)": (lambda v, q: common.value_update(v, q, batch, cfg.expectile)[0].params,
                                    ag.value, jnp.zeros(BATCH)),
        "2. Q update (TD, V(s'))": (lambda c, v: common.critic_update(c, v, batch, cfg.discount)[0].params,
                                    ag.critic, ag.value),
        "3. psi update (T, Q_hat(s, T), 2nd order)": (
            lambda p, c, t: Q.psi_update(p, c, t, batch, cfg.alpha)[0].params, ag.psi, ag.critic,
            ag.target_critic_params),
        "4. T with the new psi": (lambda p: Q.transport_map(p, s, a), ag.psi),
        "4. Q(s, T) and V(s) for the advantage": (
            lambda c, v: jnp.min(c.apply_fn(c.params, s, a), axis=0) - v.apply_fn(v.params, s), ag.critic, ag.value),
        "4. pi update (AWR)": (lambda p, k: iql.awr_actor_update(p, k, batch, a, jnp.zeros(BATCH), cfg.beta,
                                                                 cfg.max_weight)[0].params,
                               ag.actor, jax.random.PRNGKey(0)),
        "5. Polyak": (lambda c, t: common.polyak(c.params, t, cfg.target_update_rate), ag.critic,
                      ag.target_critic_params),
    }
    rows = []
    for name, (f, *args) in parts.items():
        gf, ms = _timed(f, *args)
        rows.append({"part": name, "gflop": gf, "ms": ms})
        print(json.dumps(rows[-1]), flush=True)
    gf, ms = _timed(lambda agent: Q.update(agent, batch)[0], ag)
    whole = {"part": "whole step (fused)", "gflop": gf, "ms": ms}
    print(json.dumps(whole), flush=True)
    res = {**provenance(), "matmul_dtype": opts.matmul_dtype, "batch": BATCH, "shape": "hopper", "rows": rows, "whole": whole}
    out = HERE / "results" / ("profile_qdot" + ("" if opts.matmul_dtype == "float32" else "_bf16"))
    out.with_suffix(".json").write_text(json.dumps(res, indent=2))
    total_ms = sum(r["ms"] for r in rows)
    lines = [f"# Q-DOT step profile (commit `{res['commit'][:10]}`, jax {res['machine']['jax']}, "
             f"{res['machine']['backend']}, matmul {opts.matmul_dtype})", "", f"Command: `{res['command']}`. Hopper shapes, batch {BATCH}, "
             "each part compiled alone and timed over "
             f"{REPEATS} calls (dispatch included); GFLOP from XLA's cost analysis.", "",
             "| part | GFLOP | ms | share of parts' time | GFLOP/s |", "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['part']} | {r['gflop']:.3f} | {r['ms']:.2f} | {100 * r['ms'] / total_ms:.0f}% | "
                     f"{r['gflop'] / r['ms'] * 1e3:.0f} |")
    lines.append(f"| sum of parts | {sum(r['gflop'] for r in rows):.3f} | {total_ms:.2f} | 100% | |")
    lines.append(f"| {whole['part']} | {whole['gflop']:.3f} | {whole['ms']:.2f} | | "
                 f"{whole['gflop'] / whole['ms'] * 1e3:.0f} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
