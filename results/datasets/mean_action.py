"""What behaviour cloning can reach on the d4rl recipe's medium data: the shipped medium policies' scores
when they act with their mean action, beside the stochastic data's score and qdot's BC on the row.

    python results/datasets/mean_action.py [--episodes 50] [--samples 256]

Behaviour cloning fits the conditional mean of the data's actions (least squares, or the Gaussian
likelihood with a state-independent variance that qdot's BC maximises). On a medium dataset, made by
one stochastic SAC policy a = tanh(mu(s) + sigma(s) z), that mean is

    a_bar(s) = E_z[tanh(mu(s) + sigma(s) z)],  z ~ N(0, I),

estimated here with ``--samples`` fixed normal draws. A clone of the data can score about what a_bar
scores, whatever the stochastic policy's return; tanh(mu(s)) (SAC's deterministic action) is shown
too. Both run ``--episodes`` episodes (reset seeds 900000, 900001, ...) on D4RL's reference scale.
Only the shipped policies and the simulator are used: no offline algorithm picks anything here.

Writes ``mean_action.md`` and ``mean_action.json`` next to this script, with the commit, the machine
and the command. The BC column reads ``results/table1_d4rl/runs/bc/<row>/default/s*/evaluations.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from warmup import algo_runs  # results/datasets/warmup.py (beside this script): the reader of the runs' scores

HERE = Path(__file__).parent
ROOT = HERE.parent.parent
ENVS = {"Hopper-v5": "hopper", "HalfCheetah-v5": "halfcheetah", "Walker2d-v5": "walker2d"}
#: The paper's BC column (Table 1, from the IQL paper, which took it from Decision Transformer's) on D4RL v2.
PAPER_BC = {"hopper": 52.9, "halfcheetah": 42.6, "walker2d": 75.3}
SEED0 = 900_000


def mean_action(mu, log_std, z):
    """E_z[tanh(mu + exp(log_std) z)] by the sample mean over ``z`` (shape (samples, 1, ..., 1))."""
    import jax.numpy as jnp

    return jnp.mean(jnp.tanh(mu[None] + jnp.exp(log_std)[None] * z), 0)


def policy_scores(env_id: str, episodes: int, samples: int) -> dict:
    """{'deterministic': (mean, se), 'mean_action': (mean, se)} of the shipped d4rl medium policy."""
    import jax
    import jax.numpy as jnp

    from qdot.behaviour import shipped
    from qdot.data import registry
    from qdot.envs.rollout import lockstep_episodes

    actor, params = shipped.load_policy(env_id, "medium", recipe="d4rl")
    z = jax.random.normal(jax.random.PRNGKey(0), (samples, 1, 1))
    det = jax.jit(lambda o: jnp.tanh(actor.apply(params, o)[0]))
    avg = jax.jit(lambda o: mean_action(*actor.apply(params, o), z))
    lo, hi = registry.D4RL_REF[ENVS[env_id]]
    seeds = list(range(SEED0, SEED0 + episodes))
    out = {}
    for name, f in (("deterministic", det), ("mean_action", avg)):
        r = lockstep_episodes(lambda o: np.asarray(f(jnp.asarray(o))), env_id, seeds, max_episode_steps=1000)
        s = 100.0 * (r - lo) / (hi - lo)
        out[name] = (float(s.mean()), float(s.std(ddof=1) / np.sqrt(len(s))))
    return out


def bc_scores(row: str, runs: Path = ROOT / "results" / "table1_d4rl" / "runs") -> dict | None:
    """qdot's BC on ``row``: final and last-three scores per seed (None when no seed has finished)."""
    return algo_runs(runs / "bc" / row, "bc", row) or None


def render(results: dict, header: str) -> str:
    lines = [header, "",
             "| row | stochastic data (card) | D4RL v2 data | mean action a_bar | tanh(mu) | qdot BC, last three (seeds) "
             "| qdot BC, final | the paper's BC (D4RL v2) |",
             "|---|---:|---:|---:|---:|---|---:|---:|"]
    for row, r in results.items():
        bc = r["bc"]
        seeds = ", ".join(f"{v['last3']:.1f}" for v in bc.values()) if bc else "—"
        bc_l3 = f"{np.mean([v['last3'] for v in bc.values()]):.1f} ({seeds})" if bc else "—"
        bc_f = f"{np.mean([v['final'] for v in bc.values()]):.1f}" if bc else "—"
        m, d = r["policy"]["mean_action"], r["policy"]["deterministic"]
        lines.append(f"| {row} | {r['data_score']:.1f} | {r['d4rl_v2_data']} | {m[0]:.1f} ± {m[1]:.1f} | "
                     f"{d[0]:.1f} ± {d[1]:.1f} | {bc_l3} | {bc_f} | {PAPER_BC[row.split('-')[0]]} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=50, help="episodes per policy (default 50)")
    p.add_argument("--samples", type=int, default=256, help="normal draws in the mean action (default 256)")
    args = p.parse_args(argv)
    if args.episodes < 2 or args.samples < 1:
        p.error("--episodes must be >= 2 and --samples >= 1")
    from qdot.training.provenance import cpu_class

    cards = json.loads((HERE / "d4rl_cards.json").read_text())
    results = {}
    for env_id, name in ENVS.items():
        row = f"{name}-medium-d4rl-v5"
        card = cards[row]["card"]
        results[row] = {"policy": policy_scores(env_id, args.episodes, args.samples),
                        "data_score": card["d4rl_score_mean"], "d4rl_v2_data": card["d4rl_v2"]["return"],
                        "bc": bc_scores(row)}
        print(row, results[row]["policy"], flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=ROOT).stdout.strip()
    command = "python results/datasets/mean_action.py " + " ".join(argv if argv is not None else sys.argv[1:])
    header = (f"# The medium policies' mean action against qdot's BC (d4rl recipe)\n\n"
              f"`{command.strip()}` at commit `{commit}`, {cpu_class()}; {args.episodes} episodes per policy "
              f"(reset seeds {SEED0}..{SEED0 + args.episodes - 1}), {args.samples} draws in the mean action; "
              "scores on D4RL's scale, mean ± standard error over episodes. BC: `results/table1_d4rl/runs/bc/` "
              "(100k steps, 10 episodes per evaluation).")
    (HERE / "mean_action.md").write_text(render(results, header))
    (HERE / "mean_action.json").write_text(json.dumps({"commit": commit, "command": command.strip(),
                                                       "machine": cpu_class(), "episodes": args.episodes,
                                                       "samples": args.samples, "rows": results}, indent=1))


if __name__ == "__main__":
    main()
