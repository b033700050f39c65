"""The d4rl recipe's medium-replay files without SAC's uniform-random warm-up, and qdot's BC (and IQL) on them.

    python results/datasets/warmup.py make [--data-dir D]     # writes <data_dir>/derived/<id>-nowarmup.hdf5
    bash results/datasets/warmup.sh                           # qdot sweep: BC on them (results/datasets/warmup/)
    python results/datasets/warmup.py summary                 # warmup.md, beside the table's BC on the whole files

qdot's SAC runs start with ``learning_starts`` (10,000) steps of uniform random actions before any
update (``policies.json``, "training"); rlkit's D4RL scripts, which made D4RL's buffers, used 1,000
(``docs/datasets.md``, "Where the recipe stands"). A medium-replay file is the buffer up to the medium
snapshot, so it opens with those random steps. ``make`` drops every episode that begins before row
``learning_starts`` (so no episode is cut), keeps every array of the D4RL layout (``infos/*`` too) and
the attributes, with ``dataset_id`` renamed and the rows dropped recorded. Nothing here is chosen by an
offline score: the cut is the SAC run's own setting, and the runs only measure what it does to BC.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
ROOT = HERE.parent.parent
ROWS = ("halfcheetah-medium-replay-d4rl-v5", "hopper-medium-replay-d4rl-v5", "walker2d-medium-replay-d4rl-v5")
ENV_IDS = {"halfcheetah": "HalfCheetah-v5", "hopper": "Hopper-v5", "walker2d": "Walker2d-v5"}
RUNS = HERE / "warmup"
TABLE_RUNS = ROOT / "results" / "table1_d4rl" / "runs"
SUFFIX = "-nowarmup"


def first_episode_at_or_after(terminals: np.ndarray, timeouts: np.ndarray, row: int) -> int:
    """The first row at or after ``row`` that starts an episode (row 0, or one after a terminal or time-out);
    ``len`` when none does."""
    ends = np.flatnonzero(np.logical_or(terminals, timeouts))
    starts = np.concatenate([[0], ends + 1])
    later = starts[starts >= row]
    return int(later[0]) if len(later) else len(terminals)


def learning_starts(env_id: str) -> int:
    """The SAC run's random warm-up steps (the shipped d4rl policies' training settings)."""
    from qdot.behaviour import shipped

    return int(json.loads((shipped.policy_dir(env_id, recipe="d4rl") / "policies.json").read_text())
               ["training"]["learning_starts"])


def without_warmup(src: Path, dst: Path, warmup: int) -> dict:
    """Write ``dst``: ``src`` from the first episode that starts at or after row ``warmup``."""
    import h5py

    from qdot.behaviour.make import write_d4rl_file

    with h5py.File(src, "r") as f:
        rows = len(f["terminals"])
        cut = first_episode_at_or_after(np.asarray(f["terminals"]), np.asarray(f["timeouts"]), warmup)
        arrays = {}

        def keep(name, obj):  # per-row arrays from the cut on; anything else (metadata/*) whole
            if isinstance(obj, h5py.Dataset):
                x = np.asarray(obj)
                arrays[name] = x[cut:] if x.ndim and len(x) == rows else x

        f.visititems(keep)
        attrs = dict(f.attrs)
    n = len(arrays["terminals"])
    attrs.update(dataset_id=str(attrs.get("dataset_id", src.stem)) + SUFFIX, size=np.int64(n),
                 derived_from=src.name, rows_dropped=np.int64(cut),
                 rows_dropped_why=f"the episodes that begin in SAC's first {warmup} steps (uniform random actions)")
    write_d4rl_file(dst, arrays, attrs)
    return {"rows_dropped": cut, "rows": n}


def algo_runs(root: Path, algo: str, dataset: str) -> dict:
    """{'s<seed>': {'final', 'last3'}} of the finished ``algo`` runs on ``dataset`` (the id their config.json
    records: a file's ``dataset_id``) under ``root`` (:func:`qdot.experiments.runs.find_runs`)."""
    from qdot.experiments.runs import find_runs

    out = {}
    for r in sorted(find_runs([root]), key=lambda r: r.seed):
        if r.algo == algo and r.dataset == dataset:
            ev = [e["normalized_score"] for e in r.evaluations]
            out[f"s{r.seed}"] = {"final": ev[-1], "last3": float(np.mean(ev[-3:]))}
    return out


def _cell(runs: dict) -> str:
    if not runs:
        return "—"
    l3 = [v["last3"] for v in runs.values()]
    return f"{np.mean(l3):.1f} ({', '.join(f'{x:.1f}' for x in l3)})"


#: The paper's Table 1 on D4RL v2's medium-replay datasets.
PAPER = {"bc": {"halfcheetah": 36.6, "hopper": 18.1, "walker2d": 26.0},
         "iql": {"halfcheetah": 44.2, "hopper": 94.7, "walker2d": 73.9}}
NAMES = {"bc": "BC", "iql": "IQL"}


def summary(made: dict, paper: dict = PAPER) -> str:
    """The table: BC on every row; another algorithm on the rows it was run on without the warm-up."""
    lines = ["# The medium-replay files without SAC's random warm-up", "",
             "`python results/datasets/warmup.py summary`; runs in `results/datasets/warmup/runs/` (`warmup.sh`: "
             "100k steps, 10 episodes every 5k, D4RL's scale; each run's config.json has its commit and "
             "machine). Whole files: `results/table1_d4rl/runs/`. Last three evaluations, mean (seeds).", "",
             "| algorithm | row | rows dropped (of) | whole file | without the warm-up | the paper (D4RL v2) |",
             "|---|---|---:|---|---|---:|"]
    for algo in paper:
        for row in ROWS:
            without = algo_runs(RUNS / "runs", algo, row + SUFFIX)
            if algo != "bc" and not without:
                continue
            m = made.get(row, {})
            dropped = f"{m['rows_dropped']:,} ({m['rows_dropped'] + m['rows']:,})" if m else "—"
            lines.append(f"| {NAMES[algo]} | {row} | {dropped} | {_cell(algo_runs(TABLE_RUNS / algo / row, algo, row))} | "
                         f"{_cell(without)} | {paper[algo][row.split('-')[0]]} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=("make", "summary"))
    p.add_argument("--data-dir", default=None, help="qdot's data directory (default: QDOT_DATA_DIR or ~/.qdot/data)")
    args = p.parse_args(argv)
    made_file = HERE / "warmup.json"
    if args.what == "make":
        from qdot.data import registry

        made = {}
        for row in ROWS:
            src = registry.resolve(row, args.data_dir).path
            if not src.exists():
                sys.exit(f"warmup.py: {src}: not made here (qdot data make {row})")
            dst = src.parent.parent / "derived" / (row + SUFFIX + ".hdf5")
            made[row] = without_warmup(src, dst, learning_starts(ENV_IDS[row.split("-")[0]])) | {"file": str(dst)}
            print(row, made[row], flush=True)
        made_file.write_text(json.dumps(made, indent=1))
    else:
        made = json.loads(made_file.read_text()) if made_file.exists() else {}
        (HERE / "warmup.md").write_text(summary(made))


if __name__ == "__main__":
    main()
