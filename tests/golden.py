"""Golden hashes: every agent's parameters after a fixed number of updates, and the bytes of small
generated datasets. Run single-threaded (the layout of the sweeps), in a fresh process.

    python tests/golden.py            # print the current hashes as JSON
    python tests/golden.py --update   # rewrite tests/golden.json (only when a change is meant to
                                      # alter the computation; say so in the commit message); the
                                      # agent hashes of this machine's CPU model (agents_class), and
                                      # of its class where none is recorded; the other records kept

``tests/test_golden.py`` compares the current hashes with ``tests/golden.json``: a refactor that
changes a single bit of any agent's parameters, or of a generated dataset, fails it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

GOLDEN = Path(__file__).with_name("golden.json")
UPDATES, BATCH, OBS, ACT, ROWS = 200, 64, 11, 3, 2048
#: Agent variants hashed: the paper configurations at small widths, so that the check is fast.
VARIANTS = {
    "qdot": ("qdot", dict(hidden_dims=(64, 64), psi_hidden_dims=(64, 64))),
    "qdot-picnn": ("qdot", dict(hidden_dims=(64, 64), psi="picnn", psi_hidden_dims=(64, 64))),
    "iql": ("iql", dict(hidden_dims=(64, 64))),
    "advw": ("advw", dict(hidden_dims=(64, 64), disc_hidden_dims=(64, 64), warmup_steps=50)),
    "bc": ("bc", dict(hidden_dims=(64, 64))),
    "pbc": ("pbc", dict(hidden_dims=(64, 64))),
    "td3bc": ("td3bc", dict(hidden_dims=(64, 64))),
    # CQL's Lagrange variant (every CQL network), with the warm start over the first quarter
    "cql": ("cql", dict(hidden_dims=(64, 64), lagrange=True, warmup_steps=50)),
    "dt": ("dt", dict(embed_dim=32, context_len=10, target_return=100.0)),
}
#: Trajectory ends every this many rows, for the algorithms that train on windows (DT).
WINDOW_EPISODE = 100
#: Generated datasets hashed: the third recipe's and the d4rl recipe's (lockstep) random and medium.
DATASETS = ("hopper-random-v5", "hopper-medium-v5", "hopper-random-d4rl-v5", "hopper-medium-d4rl-v5")
#: Made also with ``portable=False`` (hashed as ``<id>:no-portable``): the bytes an AVX-512 machine made
#: before the portable policy call, which Table 1's halfcheetah-medium row trained on.
NOT_PORTABLE = ("hopper-medium-d4rl-v5",)
DATASET_SIZE = 2000


def _digest(arrays) -> str:
    import numpy as np

    h = hashlib.sha256()
    for x in arrays:
        x = np.ascontiguousarray(np.asarray(x))
        h.update(str((x.dtype, x.shape)).encode())
        h.update(x.tobytes())
    return h.hexdigest()


def agent_hashes() -> dict:
    import jax
    import numpy as np

    from qdot import agents
    from qdot.data.transitions import Transitions
    from qdot.training import loop

    rng = np.random.default_rng(0)
    t = Transitions(observations=rng.normal(size=(ROWS, OBS)).astype(np.float32),
                    actions=rng.uniform(-0.99, 0.99, (ROWS, ACT)).astype(np.float32),
                    rewards=rng.normal(size=ROWS).astype(np.float32),
                    masks=(rng.uniform(size=ROWS) > 0.05).astype(np.float32),
                    next_observations=rng.normal(size=(ROWS, OBS)).astype(np.float32),
                    dones_float=np.zeros(ROWS, np.float32))
    data = loop.to_device(t)
    out = {}
    for name, (algo_name, extra) in VARIANTS.items():
        algo = agents.get(algo_name)
        cfg = dataclasses.replace(algo.config_cls(), **extra)
        agent = algo.create(cfg, OBS, ACT, 0, UPDATES)
        if algo.fit_data is not None:
            agent = algo.fit_data(agent, t)
        if algo.batch_kind == "transitions":
            agent, _, _ = loop.make_train_chunk(algo.update, UPDATES, BATCH)(agent, data, jax.random.PRNGKey(1))
        else:  # trajectory windows of the same rows, split into episodes of WINDOW_EPISODE rows
            episodes = dataclasses.replace(t, dones_float=(np.arange(ROWS) % WINDOW_EPISODE == WINDOW_EPISODE - 1)
                                           .astype(np.float32))
            chunk = loop.make_train_chunk(algo.update, UPDATES, BATCH, loop.batch_sampler(algo, cfg))
            agent, _, _ = chunk(agent, loop.device_data(algo, episodes, t.rewards), jax.random.PRNGKey(1))
        out[name] = _digest(jax.tree_util.tree_leaves(agent))
    return out


def dataset_hashes() -> dict:
    from qdot.behaviour import make

    out = {}
    with tempfile.TemporaryDirectory() as d:
        for ds in DATASETS:
            path = make.make_dataset(ds, d, size=DATASET_SIZE)
            out[ds] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        for ds in NOT_PORTABLE:
            path = make.make_dataset(ds, Path(d) / "no-portable", size=DATASET_SIZE, portable=False)
            out[f"{ds}:no-portable"] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return out


def versions() -> dict:
    """The installed versions of the packages ``constraints.txt`` pins (the hashes depend on them);
    the same set every run records (``test_the_pins_agree`` checks that the two agree)."""
    from qdot.training.provenance import package_versions

    return package_versions()


def machine_class() -> str:
    """The CPU class whose XLA numerics the agent hashes belong to (``qdot.training.provenance.cpu_class``,
    which every run records): the agent hashes are recorded per class, and so are the datasets whose
    bytes differ between classes (``datasets_by_class``: the d4rl recipe's medium made with
    ``portable=False``; the others once, under ``datasets``)."""
    from qdot.training.provenance import cpu_class

    return cpu_class()


def agents_class() -> str:
    """The key of this machine's agent hashes: its class and its CPU model (``x86_64-avx512/AuthenticAMD-26-2``;
    ``qdot.training.provenance.cpu_model``), since two models of one class can round differently."""
    from qdot.training.provenance import cpu_model

    model = cpu_model()
    return f"{machine_class()}/{model}" if model else machine_class()


def expected_agents(golden: dict, key: str, cls: str):
    """(the record's key, the agent hashes this machine must reproduce): its model's record where one is
    kept, else its class's (recorded on another model of the class, or before models were told apart);
    (None, None) when neither is."""
    agents = golden.get("agents", {})
    for k in (key, cls):
        if k in agents:
            return k, agents[k]
    return None, None


def current() -> dict:
    return {"machine_class": machine_class(), "agents_class": agents_class(), "agents": agent_hashes(),
            "datasets": dataset_hashes(), "versions": versions()}


def updated(golden: dict, hashes: dict) -> dict:
    """golden.json with this machine class's agent hashes (other classes kept), the datasets and versions.

    ``datasets`` holds one hash per dataset for every class; where this class's bytes differ from it
    (the d4rl recipe's medium: its batched policy call rounds per class), this class's hash goes under
    ``datasets_by_class``. A deliberate change to a dataset is recorded by ``--update`` on each class."""
    cls = hashes["machine_class"]
    agents = dict(golden.get("agents", {}))
    # this model's record, and its class's where the class has none yet
    agents[hashes.get("agents_class", cls)] = hashes["agents"]
    agents.setdefault(cls, hashes["agents"])
    shared = dict(golden.get("datasets") or {})
    for k, v in hashes["datasets"].items():
        shared.setdefault(k, v)
    shared = {k: shared[k] for k in hashes["datasets"]}
    by_class = {c: d for c, d in (golden.get("datasets_by_class") or {}).items() if c != cls}
    own = {k: v for k, v in hashes["datasets"].items() if shared[k] != v}
    if own:
        by_class[cls] = own
    out = {"agents": agents, "datasets": shared}
    if by_class:
        out["datasets_by_class"] = by_class
    return {**out, "versions": hashes["versions"]}


def expected_datasets(golden: dict, cls: str) -> dict:
    """The dataset hashes a machine of class ``cls`` must reproduce."""
    return {**golden["datasets"], **(golden.get("datasets_by_class") or {}).get(cls, {})}


if __name__ == "__main__":
    hashes = current()
    if "--update" in sys.argv:
        golden = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
        GOLDEN.write_text(json.dumps(updated(golden, hashes), indent=2) + "\n")
    print(json.dumps(hashes, indent=2))
