"""Where one compiled training step spends its time, by XLA operation, from a profiler trace.

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \\
      taskset -c 0 python benchmarks/trace_step.py qdot-icnn-bf16

``benchmarks/profile_qdot.py`` times the parts of Q-DOT's update compiled alone; this script traces
the fused step as training runs it (a chunk of updates in one compiled call, hopper shapes, batch
256) with ``jax.profiler`` and sums the time of every XLA thunk by kind: matrix products (``ynn_fusion``
is XLA's XNNPACK kernel, ``dot`` its own), the transposes built for the bf16 backward
(``concatenate_convert_fusion``), elementwise fusions, copies. Output:
``benchmarks/results/trace_<algo>.{json,md}`` with the commit and machine.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import shutil
import sys
import tempfile
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parent))
from throughput import HERE, SHAPES, _config, provenance, synthetic  # noqa: E402

from qdot.training import loop  # noqa: E402

#: Updates in the traced compiled call.
TRACED_UPDATES = 50
#: Rows of the per-operation table.
TOP_OPS = 25


def xla_events(trace_dir: str) -> list[dict]:
    path = glob.glob(f"{trace_dir}/**/*.trace.json.gz", recursive=True)[0]
    events = json.load(gzip.open(path))["traceEvents"]
    # XLA's thunks are named after HLO instructions; Python frames start with '$', runtime spans
    # (ThunkExecutor, PjitFunction, Execute...) contain those words
    skip = re.compile(r"^\$|Thunk|Pjit|Execute|shard_args")
    return [e for e in events if e.get("ph") == "X" and not skip.search(e["name"])]


def traced_chunk(algo_key: str):
    """``(algo, agent, chunk, data, key)``: the compiled call of ``TRACED_UPDATES`` updates at hopper
    shapes and batch 256, as training runs it, compiled and run once."""
    algo, cfg = _config(algo_key, None)
    obs_dim, act_dim = SHAPES["hopper"]
    data = synthetic(100_000, obs_dim, act_dim)
    agent = algo.create(cfg, obs_dim, act_dim, 0, 1_000_000)
    chunk = loop.make_train_chunk(algo.update, TRACED_UPDATES, 256)
    agent, key, m = chunk(agent, data, jax.random.PRNGKey(0))
    jax.block_until_ready(m)
    return algo, agent, chunk, data, key


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("algo", help="a key of throughput.ALGOS, e.g. qdot-icnn or qdot-icnn-bf16")
    opts = ap.parse_args()
    algo, agent, chunk, data, key = traced_chunk(opts.algo)
    trace_dir = tempfile.mkdtemp()
    with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
        agent, key, m = chunk(agent, data, key)
        jax.block_until_ready(m)
    events = xla_events(trace_dir)
    shutil.rmtree(trace_dir, ignore_errors=True)
    by_kind = collections.defaultdict(float)
    for e in events:
        by_kind[e["name"].split(".")[0]] += e["dur"] / TRACED_UPDATES / 1e3
    total = sum(by_kind.values())
    res = {**provenance(), "algo": opts.algo, "updates": TRACED_UPDATES, "ms_per_update": total,
           "by_kind_ms": dict(sorted(by_kind.items(), key=lambda kv: -kv[1])),
           "ops_per_update": len(events) / TRACED_UPDATES}
    out = HERE / "results" / f"trace_{opts.algo}"
    out.with_suffix(".json").write_text(json.dumps(res, indent=2))
    lines = [f"# Trace of the compiled {opts.algo} step (commit `{res['commit'][:10]}`, jax "
             f"{res['machine']['jax']}, {res['machine']['backend']})", "",
             f"Command: `{res['command']}`. Hopper shapes, batch 256, {TRACED_UPDATES} updates in one "
             f"compiled call; {res['ops_per_update']:.0f} XLA thunks and {total:.2f} ms of thunk time per "
             "update.", "", "| kind of XLA operation | ms/update | share |", "|---|---:|---:|"]
    for kind, ms in list(res["by_kind_ms"].items())[:TOP_OPS]:
        lines.append(f"| `{kind}` | {ms:.3f} | {100 * ms / total:.1f}% |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
