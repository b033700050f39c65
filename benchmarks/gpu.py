"""Training throughput on an accelerator: the figures of issue 14's GPU run, in one command.

    bash benchmarks/gpu.sh                 # on the GPU machine (installs carried wheels, then this)
    DRY_RUN=1 bash benchmarks/gpu.sh       # the same code on the CPU, tiny timings, output in /tmp

Measures, on the default JAX device:

* the matmul peak: chained (n x n) products in one compiled call, fp32 operands at JAX's default
  precision (the agents' setting; on NVIDIA GPUs that allows TF32) and bf16, at n = 256, 1024, 4096;
* IQL and Q-DOT (the paper's step: ICNN psi, fp32) updates/s at batch 256 and 1024, one seed;
* vectorised seeds: K = 1, 8, 64 seeds in one program (``loop.make_vmapped_train_chunk``), batch 256,
  total updates/s of all seeds.

Every figure comes with XLA's FLOP count of one update (the agents' updates have no loops, so the
count is exact) and is saved as soon as it is measured; a deadline (``--budget-s``) skips what would
not fit, so the command ends within its ten minutes. Output: ``benchmarks/results/gpu.{json,md}``
with the device, the commit and the command.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from throughput import HERE, SHAPES, _config, provenance, synthetic  # noqa: E402

from qdot.training import loop  # noqa: E402

ALGOS = ("iql", "qdot-icnn")
BATCHES = (256, 1024)
KS = (1, 8, 64)
PEAK_WIDTHS = (256, 1024, 4096)


def _flops(compiled) -> float:
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return float(cost.get("flops", float("nan")))


def matmul_peak(width: int, dtype, seconds: float) -> dict:
    """GFLOP/s of chained (width x width) products in one compiled call (result fed back in)."""
    chain = max(8, int(2e11 // (2 * width**3))) if jax.default_backend() != "cpu" else 4
    w = (jax.random.normal(jax.random.PRNGKey(0), (width, width)) / np.sqrt(width)).astype(dtype)
    x0 = jax.random.normal(jax.random.PRNGKey(1), (width, width)).astype(dtype)
    f = jax.jit(lambda x: jax.lax.fori_loop(0, chain, lambda i, x: jnp.tanh(x @ w), x))
    jax.block_until_ready(f(x0))
    best, t_end = 0.0, time.perf_counter() + seconds
    for i in range(1000):
        t0 = time.perf_counter()
        jax.block_until_ready(f(x0))
        best = max(best, 2 * width**3 * chain / (time.perf_counter() - t0) / 1e9)
        if i >= 2 and time.perf_counter() > t_end:
            break
    return {"width": width, "dtype": jnp.dtype(dtype).name, "gflops": best}


_FLOPS: dict = {}


def updates_per_s(algo_key: str, batch: int, k: int | None, seconds: float, steps_per_call: int) -> dict:
    """Updates/s of all seeds together after compilation. ``k=None``: one seed, ``make_train_chunk``;
    ``k``: k seeds in ``make_vmapped_train_chunk`` (K = 1 too, to compare the layouts)."""
    algo, cfg = _config(algo_key, None)
    obs, act = SHAPES["hopper"]
    data = synthetic(100_000, obs, act)
    n = 1 if k is None else k
    made = [algo.create(cfg, obs, act, s, 1_000_000) for s in range(n)]
    if (algo_key, batch) not in _FLOPS:  # per seed; the same program for every layout
        _FLOPS[algo_key, batch] = _flops(jax.jit(algo.update).lower(
            made[0], loop.sample_batch(data, jax.random.PRNGKey(0), batch)).compile())
    flops = _FLOPS[algo_key, batch]
    if k is None:
        agent, key = made[0], jax.random.PRNGKey(0)
        chunk = loop.make_train_chunk(algo.update, steps_per_call, batch)
    else:
        agent, key = loop.stack_agents(made), jax.random.split(jax.random.PRNGKey(0), k)
        chunk = loop.make_vmapped_train_chunk(algo.update, steps_per_call, batch)
    t0 = time.perf_counter()
    agent, key, m = chunk(agent, data, key)
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t0
    calls, t0 = 0, time.perf_counter()
    while calls < 2 or time.perf_counter() - t0 < seconds:
        agent, key, m = chunk(agent, data, key)
        jax.block_until_ready(m)
        calls += 1
    dt = time.perf_counter() - t0
    finite = bool(all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree_util.tree_leaves(m)))
    rate = calls * steps_per_call * n / dt
    return {"algo": algo_key, "batch": batch, "layout": "single" if k is None else f"vmap_{k}", "k": n,
            "updates_per_s": rate, "gflop_per_update": flops / 1e9, "gflops": rate * flops / 1e9,
            "compile_s": compile_s, "timed_s": dt, "steps_per_call": steps_per_call, "metrics_finite": finite}


def to_markdown(res: dict) -> str:
    dev = res["device"]
    lines = [f"# GPU throughput (commit `{res['commit'][:10]}`, {dev['kind']}, {dev['platform']}, "
             f"jax {res['machine']['jax']})", "",
             f"Command: `{res['command']}`{' (DRY RUN on the CPU: timings meaningless)' if res['dry_run'] else ''}. "
             "Hopper shapes (11, 3), synthetic data, the paper's fp32 settings; Q-DOT is the paper's step "
             "(ICNN psi). Figures after compilation.", "", "## Matmul peak (chained n x n products)", "",
             "| n | dtype | GFLOP/s |", "|---:|---|---:|"]
    for p in res["peak"]:
        lines.append(f"| {p['width']} | {p['dtype']} | {p['gflops']:.0f} |")
    lines += ["", "## Updates per second", "",
              "| algo | batch | layout | seeds | updates/s (all seeds) | GFLOP/update | GFLOP/s | compile s |",
              "|---|---:|---|---:|---:|---:|---:|---:|"]
    for r in res["rows"]:
        lines.append(f"| {r['algo']} | {r['batch']} | {r['layout']} | {r['k']} | {r['updates_per_s']:.0f} | "
                     f"{r['gflop_per_update']:.3f} | {r['gflops']:.0f} | {r['compile_s']:.1f} |")
    if res.get("skipped"):
        lines += ["", f"Skipped for the time budget: {', '.join(res['skipped'])}."]
    lines += ["", f"Total wall time {res['wall_s']:.0f} s."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dry-run", action="store_true",
                   help="the same code with tiny timings (for a CPU check); writes to --out (default /tmp)")
    p.add_argument("--seconds", type=float, default=None, help="timed seconds per figure (default 5, dry run 0)")
    p.add_argument("--steps-per-call", type=int, default=None, help="updates per compiled call (200, dry run 2)")
    p.add_argument("--budget-s", type=float, default=480.0,
                   help="skip figures that would start after this many seconds (gpu.sh stops at 590)")
    p.add_argument("--algos", default=",".join(ALGOS))
    p.add_argument("--batches", default=",".join(map(str, BATCHES)))
    p.add_argument("--ks", default=",".join(map(str, KS)), help="seed counts of the vmap rows")
    p.add_argument("--out", default=None, help="output path without suffix (default benchmarks/results/gpu)")
    a = p.parse_args(argv)
    seconds = a.seconds if a.seconds is not None else (0.0 if a.dry_run else 5.0)
    steps = a.steps_per_call or (2 if a.dry_run else 200)
    out = Path(a.out or ("/tmp/qdot_gpu_dryrun" if a.dry_run else HERE / "results" / "gpu"))
    out.parent.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    d = jax.devices()[0]
    res = {**provenance(), "dry_run": a.dry_run, "seconds": seconds, "steps_per_call": steps,
           "device": {"kind": d.device_kind, "platform": d.platform, "count": jax.device_count(), "str": str(d)},
           "peak": [], "rows": [], "skipped": []}
    print(f"device: {res['device']}", flush=True)

    def save():
        res["wall_s"] = time.perf_counter() - t_start
        out.with_suffix(".json").write_text(json.dumps(res, indent=2))
        out.with_suffix(".md").write_text(to_markdown(res))

    def timed(name: str, fn, section: str):
        if time.perf_counter() - t_start > a.budget_s:
            res["skipped"].append(name)
            print(f"skipped (budget): {name}", flush=True)
            return
        try:
            value = fn()
        except Exception as err:  # keep the other figures (e.g. out of memory at K = 64)
            value = {"name": name, "error": f"{type(err).__name__}: {str(err)[:300]}"}
            res["skipped"].append(f"{name} ({value['error'][:80]})")
            print(json.dumps(value), flush=True)
            save()
            return
        res[section].append(value)
        print(json.dumps(value), flush=True)
        save()

    for width in PEAK_WIDTHS if not a.dry_run else (64, 256):  # a CPU takes seconds per 4096^3 product
        for dtype in (jnp.float32, jnp.bfloat16):
            timed(f"peak {width} {jnp.dtype(dtype).name}", lambda: matmul_peak(width, dtype, max(seconds, 0.0)), "peak")
    algos, batches, ks = a.algos.split(","), [int(x) for x in a.batches.split(",")], [int(x) for x in a.ks.split(",")]
    for algo in algos:
        for batch in batches:
            timed(f"{algo} batch {batch}", lambda: updates_per_s(algo, batch, None, seconds, steps), "rows")
    for algo in algos:
        for k in ks:
            timed(f"{algo} vmap K={k}", lambda: updates_per_s(algo, 256, k, seconds, steps), "rows")
    save()
    print(to_markdown(res), flush=True)
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.md')}", flush=True)


if __name__ == "__main__":
    main()
