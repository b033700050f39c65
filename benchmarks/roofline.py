"""What stands between a compiled training step and a share of the matmul peak, operation by operation.

    # per-core layout (one pinned single-threaded process)
    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \\
      taskset -c 0 python benchmarks/roofline.py iql --target 0.85 --layout per_core
    # one process on all cores
    python benchmarks/roofline.py iql --target 0.85 --layout all_cores

The step is traced as training runs it (``loop.make_train_chunk``: a chunk of updates in one compiled
call, hopper shapes, batch 256) with ``jax.profiler``. Every XLA thunk of the trace is matched to its
HLO instruction in the compiled module, and each matrix product's FLOPs are read from the instruction
itself: ``2 * prod(output dims) * prod(contracted dims)`` for every ``dot`` in the instruction (or in the
fusion it calls). Each distinct product (shapes, contracted dimensions, kernel) is then timed again
alone, in a compiled loop of the same product, to give the rate that XLA's kernel reaches at that
shape with nothing else around it.

The report splits one update's time into the products (in the step, and what they would take at their
stand-alone rate) and everything else (elementwise fusions, copies, transposes, reductions, the loop),
and sets both against the time the target share of the measured peak allows:
``FLOP per update / (target * peak)``. Output: ``benchmarks/results/roofline_<algo>_<layout>.{json,md}``.

XLA's own cost analysis is not used for the per-operation FLOPs because it reports one total for the
module; the HLO text is the only place where each thunk's shapes are stated.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from throughput import HERE, flops_per_update, matmul_peak, provenance  # noqa: E402
from trace_step import TRACED_UPDATES, traced_chunk, xla_events  # noqa: E402

#: Repetitions of a product in its stand-alone loop.
ALONE_REPS = 400

_SHAPE = re.compile(r"^(\w+)\[([\d,]*)\]")
_INSTR = re.compile(r"^\s*(?:ROOT )?%([\w.\-]+) = (.*)$")
_OP = re.compile(r"^(\S+?)(?:\{[\d,]*\})? (\w[\w\-]*)\((.*)$")


def _split_instruction(line: str):
    """``(name, shape, op, rest)`` of an HLO instruction line, tuple shapes included, or None."""
    m = _INSTR.match(line)
    if not m:
        return None
    name, tail = m.groups()
    if tail.startswith("("):  # a tuple shape: skip to its closing parenthesis
        depth = 0
        for i, c in enumerate(tail):
            depth += {"(": 1, ")": -1}.get(c, 0)
            if depth == 0:
                break
        op = re.match(r"^ (\w[\w\-]*)\((.*)$", tail[i + 1:])
        return (name, tail[:i + 1], *op.groups()) if op else None
    op = _OP.match(tail)
    return (name, *op.groups()) if op else None


def _operands(rest: str) -> list[str]:
    """The instruction names in an operand list (up to its closing parenthesis)."""
    depth, end = 1, len(rest)
    for i, c in enumerate(rest):
        depth += {"(": 1, ")": -1}.get(c, 0)
        if depth == 0:
            end = i
            break
    return re.findall(r"%([\w.\-]+)", rest[:end])
_COMP = re.compile(r"^(?:ENTRY )?%([\w.\-]+) .*\{$")


def _dims(shape: str) -> tuple[int, ...]:
    m = _SHAPE.match(shape)
    return tuple(int(d) for d in m.group(2).split(",") if d) if m else ()


def _attr(rest: str, name: str) -> tuple[int, ...]:
    m = re.search(name + r"=\{([\d,]*)\}", rest)
    return tuple(int(d) for d in m.group(1).split(",") if d) if m else ()


def parse_hlo(text: str) -> dict[str, dict]:
    """Every instruction of the module: ``{name: {op, shape, computation, dots, calls, label}}``, where
    ``dots`` lists the products it computes itself (lhs/rhs shapes, dimension numbers, FLOPs)."""
    comps: dict[str, dict[str, dict]] = collections.defaultdict(dict)
    comp = None
    for line in text.splitlines():
        cm = _COMP.match(line)
        if cm:
            comp = cm.group(1)
            continue
        parts = _split_instruction(line)
        if not parts or comp is None:
            continue
        name, shape, op, rest = parts
        label = re.search(r'op_name="([^"]*)"', rest)
        calls = re.search(r"calls=%([\w.\-]+)", rest)
        kind = re.search(r'"kind":"(\w+)"', rest)
        comps[comp][name] = {"op": op, "shape": shape, "computation": comp, "rest": rest,
                             "operands": _operands(rest),
                             "calls": calls.group(1) if calls else None,
                             "fusion_kind": kind.group(1) if kind else None,
                             "label": label.group(1) if label else ""}
    instrs = {}
    for cname, body in comps.items():
        for name, ins in body.items():
            ins["dots"] = []
            if ins["op"] == "dot":
                lhs, rhs = (body[o]["shape"] for o in ins["operands"][:2])
                contract = _attr(ins["rest"], "lhs_contracting_dims")
                k = math.prod(_dims(lhs)[d] for d in contract)
                ins["dots"].append({"lhs": lhs, "rhs": rhs, "out": ins["shape"],
                                    "lhs_batch": _attr(ins["rest"], "lhs_batch_dims"),
                                    "lhs_contract": contract,
                                    "rhs_batch": _attr(ins["rest"], "rhs_batch_dims"),
                                    "rhs_contract": _attr(ins["rest"], "rhs_contracting_dims"),
                                    "flops": 2 * math.prod(_dims(ins["shape"])) * k})
            instrs[name] = ins
    for ins in instrs.values():  # a fusion computes the products of the computation it calls
        if ins["calls"] and ins["calls"] in comps:
            ins["fused_dots"] = [d for sub in comps[ins["calls"]].values() for d in sub["dots"]]
    return instrs


def products(ins: dict) -> list[dict]:
    return ins.get("fused_dots") or ins["dots"]


def _trace(fn, *args) -> list[dict]:
    trace_dir = tempfile.mkdtemp()
    with jax.profiler.trace(trace_dir):
        jax.block_until_ready(fn(*args))
    events = xla_events(trace_dir)
    shutil.rmtree(trace_dir, ignore_errors=True)
    return events


def exclusive(events: list[dict]) -> list[dict]:
    """The events with ``self``: their duration less that of the events nested in them on the same
    thread (a ``while`` thunk contains its body's thunks; a kernel can contain its own spans)."""
    out = []
    by_tid = collections.defaultdict(list)
    for e in events:
        by_tid[e["tid"]].append(dict(e, self=e["dur"]))
    for evs in by_tid.values():
        evs.sort(key=lambda e: (e["ts"], -e["dur"]))
        stack = []
        for e in evs:
            while stack and e["ts"] >= stack[-1]["ts"] + stack[-1]["dur"]:
                stack.pop()
            if stack:
                stack[-1]["self"] -= e["dur"]
            stack.append(e)
        out += evs
    return out


def signature(d: dict) -> str:
    """``[b x] m x k @ k x n`` of a product, with the operands' layouts as XLA states them."""
    lhs, rhs = _dims(d["lhs"]), _dims(d["rhs"])
    b = math.prod(lhs[i] for i in d["lhs_batch"])
    k = math.prod(lhs[i] for i in d["lhs_contract"])
    m = math.prod(s for i, s in enumerate(lhs) if i not in d["lhs_batch"] + d["lhs_contract"])
    n = math.prod(s for i, s in enumerate(rhs) if i not in d["rhs_batch"] + d["rhs_contract"])
    t = ("" if d["lhs_contract"] == (len(lhs) - 1,) else "T") + "·" + \
        ("" if d["rhs_contract"] == (len(rhs) - 2 if len(rhs) >= 2 else 0,) else "T")
    return (f"{b}×" if b > 1 else "") + f"{m}×{k} @ {k}×{n}" + (f" ({t.strip('·')})" if "T" in t else "")


def alone_us(d: dict) -> tuple[float, str]:
    """Microseconds of one product of this shape and dimension numbers, alone in a compiled loop
    (the thunk time from the trace, so that the loop's own bookkeeping is not counted), and the kind
    of thunk XLA used for it."""
    lhs = jnp.ones(_dims(d["lhs"]), jnp.float32)
    rhs = jnp.ones(_dims(d["rhs"]), jnp.float32) * 1e-3
    dn = ((d["lhs_contract"], d["rhs_contract"]), (d["lhs_batch"], d["rhs_batch"]))

    def body(i, carry):  # the scale keeps the product inside the loop (no hoisting)
        x, acc = carry
        y = jax.lax.dot_general(x, rhs, dn)
        return x * 1.0000001, acc + jnp.sum(y)

    f = jax.jit(lambda x: jax.lax.fori_loop(0, ALONE_REPS, body, (x, 0.0)))
    jax.block_until_ready(f(lhs))
    hlo = parse_hlo(f.lower(lhs).compile().as_text())
    names = {n for n, ins in hlo.items() if products(ins)}
    events = [e for e in exclusive(_trace(f, lhs)) if e["name"] in names]
    kinds = collections.Counter(hlo[e["name"]]["op"] if hlo[e["name"]]["op"] == "dot" else
                                hlo[e["name"]]["fusion_kind"] or "fusion" for e in events)
    return sum(e["self"] for e in events) / ALONE_REPS, ",".join(kinds)


def loop_body(hlo: dict[str, dict], trips: int) -> str:
    """The computation of the training loop's body: the ``while`` with ``trips`` iterations."""
    for ins in hlo.values():
        if ins["op"] == "while" and f'"known_trip_count":{{"n":"{trips}"}}' in ins["rest"]:
            body = re.search(r"body=%([\w.\-]+)", ins["rest"])
            if body:
                return body.group(1)
    raise ValueError(f"no while loop of {trips} iterations in the module")


def schedule(hlo: dict[str, dict], comp: str, us: dict[str, float], threads: int) -> dict:
    """Lower bounds on one iteration of ``comp`` from its dependency graph, each instruction taking
    ``us[name]`` and none split across threads: the critical path (any number of threads) and a greedy
    list schedule on ``threads`` threads, highest remaining path first (a schedule that exists, so an
    upper bound on the best one)."""
    nodes = {n: ins for n, ins in hlo.items() if ins["computation"] == comp}
    deps = {n: [o for o in ins["operands"] if o in nodes] for n, ins in nodes.items()}
    users = collections.defaultdict(list)
    for n, ds in deps.items():
        for d in ds:
            users[d].append(n)
    order, seen = [], set()
    for n in nodes:  # iterative post-order: operands before users
        stack = [(n, False)]
        while stack:
            x, done = stack.pop()
            if done:
                order.append(x)
            elif x not in seen:
                seen.add(x)
                stack.append((x, True))
                stack.extend((d, False) for d in deps[x] if d not in seen)
    t = {n: us.get(n, 0.0) for n in nodes}
    bottom = {}
    for n in reversed(order):
        bottom[n] = t[n] + max((bottom[u] for u in users[n]), default=0.0)
    finish, pending = {}, {n: len(deps[n]) for n in nodes}
    ready = [n for n in nodes if pending[n] == 0]
    free = [0.0] * threads
    earliest = collections.defaultdict(float)
    while ready:
        ready.sort(key=lambda n: (-bottom[n], n))
        n = ready.pop(0)
        i = min(range(threads), key=lambda j: max(free[j], earliest[n]))
        start = max(free[i], earliest[n])
        finish[n] = free[i] = start + t[n]
        for u in users[n]:
            earliest[u] = max(earliest[u], finish[n])
            pending[u] -= 1
            if pending[u] == 0:
                ready.append(u)
    return {"serial_us": sum(t.values()), "critical_path_us": max(bottom.values(), default=0.0),
            "list_schedule_us": max(finish.values(), default=0.0), "threads": threads,
            "instructions": len(nodes)}


def where(label: str) -> str:
    """The first three levels of an instruction's ``op_name`` (the network and layer it belongs to);
    optimiser and target-network updates are tree maps, whose ``op_name`` is the bare primitive."""
    label = re.sub(r"^jit\(chunk\)/while/body/closed_call/", "", label)
    label = re.sub(r"\['[^]]*'\]", "", label)
    return "/".join(label.split("/")[:3]) or "(no op_name)"


def kernel(ins: dict) -> str:
    return "dot" if ins["op"] == "dot" else (ins["fusion_kind"] or ins["op"]).strip("_")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("algo", help="a key of throughput.ALGOS, e.g. iql or qdot-icnn")
    ap.add_argument("--target", type=float, default=0.85, help="share of the measured matmul peak")
    ap.add_argument("--layout", default="per_core", choices=["per_core", "all_cores"],
                    help="label of the layout the XLA_FLAGS/taskset of the command set up")
    opts = ap.parse_args()
    algo, agent, chunk, data, key = traced_chunk(opts.algo)
    hlo = parse_hlo(chunk.lower(agent, data, key).compile().as_text())
    walls = []
    for _ in range(5):
        t0 = time.perf_counter()
        agent, key, m = chunk(agent, data, key)
        jax.block_until_ready(m)
        walls.append((time.perf_counter() - t0) / TRACED_UPDATES * 1e6)
    wall_us = min(walls)
    events = _trace(chunk, agent, data, key)
    batch = {k: v[:256] for k, v in data.items()}
    flops = flops_per_update(algo, agent, batch)
    peak = matmul_peak()

    per_ins = collections.defaultdict(float)  # exclusive time: no nested thunk counted twice
    inclusive = collections.defaultdict(float)  # with nested thunks: a node of the schedule
    for e in exclusive(events):
        per_ins[e["name"]] += e["self"] / TRACED_UPDATES
        inclusive[e["name"]] += e["dur"] / TRACED_UPDATES
    matmul_rows = collections.OrderedDict()
    other = collections.defaultdict(float)
    other_where = collections.defaultdict(float)
    unmatched = 0.0
    for name, us in sorted(per_ins.items(), key=lambda kv: -kv[1]):
        ins = hlo.get(name)
        if ins is None:
            unmatched += us
            continue
        prods = products(ins)
        if not prods:
            other[name.split(".")[0]] += us
            other_where[where(ins["label"])] += us
            continue
        sig = " + ".join(signature(d) for d in prods) + f" [{kernel(ins)}]"
        row = matmul_rows.setdefault(sig, {"count": 0, "us": 0.0, "flops": 0, "dots": prods, "labels": set()})
        row["count"] += 1
        row["us"] += us
        row["flops"] += sum(d["flops"] for d in prods)
        row["labels"].add(re.sub(r"^jit\(chunk\)/while/body/closed_call/", "", ins["label"]))

    for sig, row in matmul_rows.items():
        us, kinds = zip(*(alone_us(d) for d in row["dots"]))
        row["alone_us_each"] = sum(us)
        row["alone_kernel"] = ",".join(kinds)
    matmul_us = sum(r["us"] for r in matmul_rows.values())
    matmul_alone_us = sum(r["alone_us_each"] * r["count"] for r in matmul_rows.values())
    matmul_flops = sum(r["flops"] for r in matmul_rows.values())
    other_us = sum(other.values()) + unmatched
    target_us = flops / (opts.target * peak * 1e9) * 1e6
    res = {**provenance(), "algo": opts.algo, "layout": opts.layout, "target": opts.target,
           "peak_gflops": peak, "flops_per_update": flops, "matmul_flops_per_update": matmul_flops,
           "wall_us_per_update": wall_us, "thunk_us_per_update": sum(per_ins.values()),
           "matmul_us": matmul_us, "matmul_alone_us": matmul_alone_us, "other_us": other_us,
           "target_us": target_us,
           "matmuls": [{"product": s, "count": r["count"], "us": r["us"], "mflop": r["flops"] / 1e6,
                        "alone_us_each": r["alone_us_each"], "alone_kernel": r["alone_kernel"],
                        "labels": sorted(r["labels"])} for s, r in matmul_rows.items()],
           "other_by_kind_us": dict(sorted(other.items(), key=lambda kv: -kv[1])),
           "other_by_where_us": dict(sorted(other_where.items(), key=lambda kv: -kv[1])),
           "threads": 1 if opts.layout == "per_core" else (os.cpu_count() or 1), "unmatched_us": unmatched}
    body = loop_body(hlo, TRACED_UPDATES)
    res["schedule"] = schedule(hlo, body, inclusive, os.cpu_count() or 1)
    out = HERE / "results" / f"roofline_{opts.algo}_{opts.layout}"
    out.with_suffix(".json").write_text(json.dumps(res, indent=2))
    md = to_markdown(res)
    out.with_suffix(".md").write_text(md)
    print(md)


def gap_sentence(r: dict) -> str:
    """The account of the gap between the wall clock and the target, in words."""
    n = r.get("threads", 1)
    wall, tgt, other = r["wall_us_per_update"], r["target_us"], r["other_us"]
    idle = n * wall - r["thunk_us_per_update"]
    s = (f"The target allows {tgt:.0f} µs per update; the step takes {wall:.0f} µs "
         f"({'%+.0f' % (wall - tgt)} µs). ")
    if n == 1:
        s += (f"On one core the products take {r['matmul_us']:.0f} µs of thunk time "
              f"({100 * r['matmul_us'] / tgt:.0f}% of the allowed time) and everything else {other:.0f} µs. ")
        if r["thunk_us_per_update"] > 1.02 * wall:
            s += (f"The thunk times sum to {r['thunk_us_per_update']:.0f} µs, more than the wall clock measured "
                  "without the profiler: tracing adds its own cost to every thunk. ")
    else:
        s += (f"With {n} threads the operations overlap (the executor runs independent thunks at once): "
              f"{r['thunk_us_per_update']:.0f} µs of thread time in {wall:.0f} µs, so {max(idle, 0):.0f} "
              f"thread-µs of the {n * wall:.0f} available are idle, waiting on dependencies. Thread time: "
              f"products {r['matmul_us']:.0f} µs, everything else {other:.0f} µs. ")
    return s


def schedule_sentence(r: dict) -> str:
    sch = r["schedule"]
    return (f"The loop body's {sch['instructions']} instructions as a dependency graph, each taking its "
            f"time in this trace and none split across threads: {sch['serial_us']:.0f} µs in series, a "
            f"critical path of {sch['critical_path_us']:.0f} µs, and a greedy schedule on {sch['threads']} "
            f"threads of {sch['list_schedule_us']:.0f} µs. (The instructions outside the body, the loop's "
            "own bookkeeping, are not in these figures.)")


def to_markdown(r: dict) -> str:
    peak, tgt = r["peak_gflops"], r["target"]
    pct = lambda flops, us: 100 * flops / (us * 1e-6) / (peak * 1e9) if us else float("nan")
    best = r["matmul_alone_us"] + 0.0
    lines = [f"# Roofline of the compiled {r['algo']} step, {r['layout']} (commit `{r['commit'][:10]}`, "
             f"jax {r['machine']['jax']}, {r['machine']['backend']}, {r['machine'].get('cpus', '?')} CPUs)", "",
             f"Command: `{r['command']}`. Hopper shapes, batch 256, {TRACED_UPDATES} updates per compiled "
             f"call. fp32 matmul peak measured in this run: {peak:.1f} GFLOP/s. One update: "
             f"{r['flops_per_update'] / 1e9:.4f} GFLOP (XLA's count; the products below: "
             f"{r['matmul_flops_per_update'] / 1e9:.4f}).", "",
             "| per update | µs | % of peak |", "|---|---:|---:|",
             f"| wall clock (best of 5 calls) | {r['wall_us_per_update']:.0f} | {pct(r['flops_per_update'], r['wall_us_per_update']):.0f}% |",
             f"| sum of XLA thunk times (nested thunks counted once) | {r['thunk_us_per_update']:.0f} | |",
             f"| matrix products, in the step | {r['matmul_us']:.0f} | {pct(r['matmul_flops_per_update'], r['matmul_us']):.0f}% (products only) |",
             f"| matrix products, each alone at its shape | {r['matmul_alone_us']:.0f} | {pct(r['matmul_flops_per_update'], r['matmul_alone_us']):.0f}% (products only) |",
             f"| everything else (elementwise, copies, reductions, loop) | {r['other_us']:.0f} | |",
             f"| **the target, {100 * tgt:.0f}% of peak** | **{r['target_us']:.0f}** | {100 * tgt:.0f}% |",
             f"| products alone, nothing else at all | {best:.0f} | {pct(r['flops_per_update'], best):.0f}% |",
             "", gap_sentence(r), "", schedule_sentence(r), "",
             "Products, largest time first (µs per update; 'alone' is the same product in a compiled loop "
             "by itself; % of peak at that rate):", "",
             "| product (lhs @ rhs, T = transposed operand) [kernel] | n | MFLOP | µs in step | % peak | µs alone | % peak alone | where |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for row in sorted(r["matmuls"], key=lambda x: -x["us"]):
        each = row["mflop"] / row["count"] * 1e6
        lines.append(f"| {row['product']} | {row['count']} | {row['mflop']:.2f} | {row['us']:.1f} | "
                     f"{pct(row['mflop'] * 1e6, row['us']):.0f}% | {row['alone_us_each'] * row['count']:.1f} | "
                     f"{pct(each, row['alone_us_each']):.0f}% | {'; '.join(row['labels'])[:90]} |")
    lines += ["", "Everything else, by where it comes from (the instruction's `op_name`; bare primitives such "
              "as `add` are the optimiser's and the target network's tree maps), µs per update:", "",
              "| where | µs |", "|---|---:|"]
    for w, us in list(r["other_by_where_us"].items())[:12]:
        lines.append(f"| `{w}` | {us:.1f} |")
    if r["unmatched_us"]:
        lines.append(f"| (thunks not in the module text: the loop, kernel ends, argument handling) | {r['unmatched_us']:.1f} |")
    lines += ["", "Everything else, by kind of XLA operation (µs per update):", "",
              "| kind | µs |", "|---|---:|"]
    for kind, us in list(r["other_by_kind_us"].items())[:12]:
        lines.append(f"| `{kind}` | {us:.1f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
