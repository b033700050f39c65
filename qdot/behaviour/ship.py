"""Choosing the behaviour policies from a SAC run and shipping them inside the package.

``ship(run_dir, env_id)`` turns a behaviour run (:mod:`qdot.behaviour.train`) into
``qdot/behaviour/policies/<env_id>/`` (read back by :mod:`qdot.behaviour.shipped`):

* ``expert.msgpack``   the final SAC actor;
* ``medium.msgpack``   the snapshot whose deterministic return is closest to one third of the
                       expert's. The 10-episode returns of ``evals.jsonl`` only shortlist the
                       candidates (``MEDIUM_CANDIDATES`` closest); each candidate is then re-measured
                       over ``REFERENCE_EPISODES`` episodes, because a 10-episode mean of a
                       half-trained policy is too noisy to choose on (measured: Hopper's 280k
                       snapshot scored 1146 on 10 episodes, its stochastic rollouts average 2270);
* ``replay_actions.npz`` the actions of the training run up to the medium snapshot, from which
                       medium-replay is rebuilt by re-simulation (``qdot.behaviour.train.replay_actions``);
* ``policies.json``    steps, measured returns (expert and random over 100 episodes), the training
                       config and the versions.

The actors are qdot's own ``SquashedGaussianActor``: loading them needs nothing but qdot.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import jax
import numpy as np
from flax import serialization

from qdot.behaviour import sac
from qdot.behaviour.shipped import POLICY_ROOT, REFERENCE_EPISODES, load_policy, policy_dir, random_returns
from qdot.envs import rollout

#: Seed offset (added to the behaviour run's seed) of every return measured when shipping: expert,
#: medium candidates and random. Distinct from make.DATASET_REFERENCE_SEED_OFFSET; the shipped
#: policies.json files were measured with it.
SHIP_REFERENCE_SEED_OFFSET = 20_000
#: Snapshots (closest to the target on their 10-episode evaluation) re-measured to choose medium.
MEDIUM_CANDIDATES = 8
#: How the medium snapshot is matched to a third of the expert's deterministic return:
#: "deterministic" (the default: the snapshot's own deterministic return) or "stochastic"
#: (the return of the stochastic policy that actually generates the dataset).
MEDIUM_CRITERIA = ("deterministic", "stochastic")


def policy_returns(actor, params, env_id: str, episodes: int, seed: int, stochastic: bool) -> np.ndarray:
    """Returns of ``episodes`` lockstep episodes (reset seeds ``rollout.episode_seeds(seed, episodes)``,
    the seeds of an evaluation), deterministic tanh(mu) or stochastic (one key split per step)."""
    seeds = rollout.episode_seeds(seed, episodes)
    if not stochastic:
        det = jax.jit(lambda o: sac.act(actor.apply, params, o))
        return rollout.lockstep_episodes(lambda o: np.asarray(det(o)), env_id, seeds)
    sample = jax.jit(lambda o, k: sac.act(actor.apply, params, o, k))
    state = {"key": jax.random.PRNGKey(seed)}

    def policy(o):
        state["key"], k = jax.random.split(state["key"])
        return np.asarray(sample(o, k))

    return rollout.lockstep_episodes(policy, env_id, seeds)


def ship(run_dir, env_id: str, root: Path = POLICY_ROOT, episodes: int = REFERENCE_EPISODES,
         candidates: int = MEDIUM_CANDIDATES, medium_criterion: str = "deterministic") -> dict:
    """Choose expert and medium from a behaviour run and copy them (with replay actions) into ``root``.

    ``episodes`` is the sample size of every measured return (expert, random and each medium
    candidate, deterministic and stochastic); ``medium_criterion`` is one of ``MEDIUM_CRITERIA``.
    """
    if medium_criterion not in MEDIUM_CRITERIA:
        raise ValueError(f"medium_criterion must be one of {MEDIUM_CRITERIA}, got {medium_criterion!r}")
    run_dir = Path(run_dir)
    evals = [json.loads(x) for x in (run_dir / "evals.jsonl").read_text().splitlines() if x.strip()]
    cfg = json.loads((run_dir / "config.json").read_text())
    final_step = evals[-1]["step"]
    out = policy_dir(env_id, root)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run_dir / "policies" / f"step_{final_step:07d}.msgpack", out / "expert.msgpack")
    actor, expert = load_policy(env_id, "expert", root)
    seed = cfg["seed"] + SHIP_REFERENCE_SEED_OFFSET
    expert_det = policy_returns(actor, expert, env_id, episodes, seed, stochastic=False)
    expert_sto = policy_returns(actor, expert, env_id, episodes, seed, stochastic=True)
    target = expert_det.mean() / 3.0
    pool = sorted(evals[:-1] or evals, key=lambda e: abs(e["return_mean"] - target))[:candidates]
    measured = []
    for e in sorted(pool, key=lambda e: e["step"]):
        params = serialization.from_bytes(expert, (run_dir / "policies" / f"step_{e['step']:07d}.msgpack").read_bytes())
        det = policy_returns(actor, params, env_id, episodes, seed, stochastic=False).mean()
        sto = policy_returns(actor, params, env_id, episodes, seed, stochastic=True).mean()
        measured.append({"step": e["step"], "snapshot_return": e["return_mean"],
                         "deterministic": float(det), "stochastic": float(sto)})
    medium = min(measured, key=lambda m: abs(m[medium_criterion] - target))
    shutil.copyfile(run_dir / "policies" / f"step_{medium['step']:07d}.msgpack", out / "medium.msgpack")
    actions = np.load(run_dir / "actions.npy")[: medium["step"]]
    np.savez_compressed(out / "replay_actions.npz", actions=actions)
    rnd = random_returns(env_id, episodes, seed)
    meta = {
        "env_id": env_id, "algorithm": "SAC (qdot.behaviour.sac)", "training": cfg,
        "expert_step": final_step, "medium_step": medium["step"],
        "medium_snapshot_return": medium["snapshot_return"],
        "medium_criterion": medium_criterion,
        "medium_return_deterministic": medium["deterministic"],
        "medium_return_stochastic": medium["stochastic"],
        "medium_candidates": measured,
        "expert_return_deterministic": float(expert_det.mean()),
        "expert_return_stochastic": float(expert_sto.mean()),
        "random_return": float(rnd.mean()), "reference_episodes": episodes,
        "replay_seed": cfg["seed"],
    }
    (out / "policies.json").write_text(json.dumps(meta, indent=2))
    return meta


def main(argv=None) -> None:
    """``python -m qdot.behaviour.ship RUN_DIR ENV_ID [--criterion stochastic]``: ship a behaviour run."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m qdot.behaviour.ship", description=main.__doc__)
    ap.add_argument("run_dir")
    ap.add_argument("env_id")
    ap.add_argument("--criterion", choices=MEDIUM_CRITERIA, default="deterministic")
    ap.add_argument("--candidates", type=int, default=MEDIUM_CANDIDATES)
    a = ap.parse_args(argv)
    print(json.dumps(ship(a.run_dir, a.env_id, candidates=a.candidates, medium_criterion=a.criterion), indent=2))


if __name__ == "__main__":
    main()
