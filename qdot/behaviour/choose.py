"""Choosing the d4rl recipe's medium and expert snapshots by the data's statistics alone.

    python -m qdot.behaviour.choose behaviour/hopper Hopper-v5 --target medium [--ship]
    python -m qdot.behaviour.choose /work/sac/behaviour/walker2d Walker2d-v5 --target expert --last 5 --ship

For every candidate snapshot of a SAC run (``RUN_DIR/policies/step_<N>.msgpack``), the *stochastic*
policy, the one that generates the data, is rolled out in lockstep batches of episodes (20, 80, then
:data:`BATCH`; the same reset seeds and noise for every candidate, so that candidates are compared on
common random numbers) until the standard error of its mean return is at most ``--se`` normalised points
on D4RL's reference scale (default 0.5, so that one point is resolved) over at least
:data:`MIN_EPISODES` episodes, or the candidate is clearly
outside the band (its mean more than 3 standard errors outside it), or ``--max-episodes`` is reached.
Each measurement is appended to ``RUN_DIR/d4rl_candidates.jsonl`` with every episode's return; a
rerun resumes from it (a snapshot file that changed is measured afresh).

The choice (:func:`pick`) is the candidate closest to D4RL v2's data return
(:func:`qdot.behaviour.recipes.target`) inside the band (:data:`qdot.behaviour.recipes.BANDS`); when
none is inside, the closest one, flagged ``in_band: false``. ``--ship`` copies it into the package
(``qdot/behaviour/policies/<env_id>/d4rl/<target>.msgpack``, with the run's actions up to the medium
snapshot as ``replay_actions.npz`` and the expert's deterministic return, qdot's own reference, for
the expert) and records the choice and its measurements in ``policies.json`` there.

No offline algorithm's score enters the choice: only the returns of the behaviour policy itself.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np

from qdot.behaviour import recipes, shipped
from qdot.data import registry
from qdot.data.digest import content_sha256
from qdot.data.info import D4RL_V2
from qdot.errors import ConfigError, DataError

#: Version of the measuring protocol (seeds, batches, noise); a record of another version is redone.
PROTOCOL = 2
#: Episodes per lockstep batch after the first 100 (:func:`batch_plan`).
BATCH = 100
#: Reset seed of measuring episode i: CHOOSE_SEED_BASE + i (its noise: see :func:`stochastic_returns`).
CHOOSE_SEED_BASE = 500_000_000
#: Reset seeds of the expert's deterministic reference return measured when shipping.
REFERENCE_SEED_BASE = 510_000_000
CANDIDATES_FILE = "d4rl_candidates.jsonl"
#: Episodes before a candidate may stop on its standard error (one far outside the band stops after 20).
MIN_EPISODES = 100


def snapshot_steps(run_dir: Path) -> list[int]:
    """The steps of a run's policy snapshots, ascending."""
    steps = []
    for p in (Path(run_dir) / "policies").glob("step_*.msgpack"):
        m = re.fullmatch(r"step_(\d+)\.msgpack", p.name)
        if m:
            steps.append(int(m.group(1)))
    return sorted(steps)


def snapshot_path(run_dir: Path, step: int) -> Path:
    return Path(run_dir) / "policies" / f"step_{step:07d}.msgpack"


def sha256(path: Path) -> str:
    return content_sha256(path)  # a file's: the sha256 of its bytes


def batch_plan(first: int) -> int:
    """Episodes of the measuring batch that starts at episode ``first``: 20 (a screening batch:
    candidates far outside the band stop there), then 80, then BATCH at a time."""
    return 20 if first == 0 else (80 if first == 20 else BATCH)


def stochastic_returns(env_id: str, params_bytes: bytes, first: int, count: int) -> np.ndarray:
    """Returns of measuring episodes ``first .. first + count - 1`` of the stochastic policy
    ``params_bytes``: episode i starts from reset seed ``CHOOSE_SEED_BASE + i`` with its own noise
    table (as the d4rl recipe's data: ``tanh(mu + sigma z)``, ``z`` from
    ``default_rng([CHOOSE_SEED_BASE + i, NOISE_STREAM])``), in lockstep
    (:func:`qdot.envs.rollout.lockstep_transitions`, one jitted batched call per time step)."""
    from qdot.behaviour import make
    from qdot.data.info import episode_stats
    from qdot.envs import rollout

    actor, params = shipped.actor_of(env_id, params_bytes)
    policy = make.lockstep_policy(actor, params)
    act_dim = actor.action_dim

    def noise(j: int, limit: int) -> np.ndarray:
        rng = np.random.default_rng([CHOOSE_SEED_BASE + first + j, recipes.NOISE_STREAM])
        return rng.standard_normal((limit, act_dim), dtype=np.float32)

    rows = rollout.lockstep_transitions(env_id, policy, None, CHOOSE_SEED_BASE + first, min(count, 64), noise,
                                        episodes=count)
    return episode_stats(rows["rewards"], rows["terminals"], rows["timeouts"])["returns"]


def deterministic_returns(env_id: str, params_bytes: bytes, episodes: int) -> np.ndarray:
    """Returns of the deterministic policy tanh(mu) over ``episodes`` lockstep episodes (the
    expert's reference return, qdot's own scale)."""
    import jax

    from qdot.behaviour import sac
    from qdot.envs import rollout

    actor, params = shipped.actor_of(env_id, params_bytes)
    det = jax.jit(lambda o: sac.act(actor.apply, params, o))
    return rollout.lockstep_episodes(lambda o: np.asarray(det(o)), env_id,
                                     [REFERENCE_SEED_BASE + i for i in range(episodes)])


def summarise(env: str, kind: str, returns: np.ndarray) -> dict:
    """Mean, standard deviation and standard error of returns, raw and on D4RL's scale, against the band."""
    n = len(returns)
    mean = float(np.mean(returns))
    std = float(np.std(returns, ddof=1)) if n > 1 else float("nan")
    se = std / np.sqrt(n) if n > 1 else float("nan")
    lo, hi = recipes.band(env, kind)
    score = float(recipes.d4rl_normalise(env, mean))
    ref_lo, ref_hi = registry.D4RL_REF[env]
    scale = 100.0 / (ref_hi - ref_lo)
    return {"episodes": n, "return_mean": mean, "return_std": std, "return_se": se,
            "d4rl_score": score, "d4rl_se": se * scale, "target_score": recipes.target(env, kind),
            "band": [lo, hi], "in_band": bool(lo <= score <= hi)}


def stop_reason(s: dict, se_target: float, max_episodes: int) -> Optional[str]:
    """Why a candidate needs no more episodes (None: measure another batch)."""
    if s["d4rl_se"] <= se_target and s["episodes"] >= MIN_EPISODES:
        return "standard error"
    lo, hi = s["band"]
    outside = max(lo - s["d4rl_score"], s["d4rl_score"] - hi)
    if outside > 3.0 * s["d4rl_se"]:
        return "outside the band"
    if s["episodes"] >= max_episodes:
        return "max episodes"
    return None


def read_records(path: Path) -> list[dict]:
    if not Path(path).exists():
        return []
    return [json.loads(ln) for ln in Path(path).read_text().splitlines() if ln.strip()]


def latest(records: list[dict], env_id: str, kind: str) -> dict[int, dict]:
    """The last record of each step for this task and target (of the current protocol)."""
    out = {}
    for r in records:
        if r.get("protocol") == PROTOCOL and r.get("env_id") == env_id and r.get("target") == kind:
            out[r["step"]] = r
    return out


#: How the medium snapshot is chosen among the candidates inside the band (``--prefer``):
#: ``replay-size`` (the recipe's): the one whose medium-replay buffer (the run's rows up to it, i.e.
#: its step) is closest to D4RL v2's medium-replay size, so that medium-replay is matched as well;
#: ``return``: the one whose return is closest to D4RL v2's. Both are data statistics only.
PREFER = ("replay-size", "return")
CRITERIA = {"return": "stochastic return closest to D4RL v2's data return inside the band (D4RL's scale)",
            "replay-size": "inside the band (stochastic return, D4RL's scale), the replay buffer closest to D4RL "
                           "v2's medium-replay size; then the return closest to D4RL v2's"}


def pick(records: list[dict], env: str, kind: str, prefer: str = "replay-size") -> tuple[dict, bool]:
    """The record inside the band that ``prefer`` ranks first (:data:`PREFER`; the expert is
    always chosen by its return), ties going to the return closest to the target, then the earlier
    step; when none is inside the band, the one closest to the target, with False."""
    if not records:
        raise DataError(f"no measured {kind} candidates to choose from")
    if prefer not in PREFER:
        raise ConfigError(f"--prefer {prefer}: expected one of {', '.join(PREFER)}")
    t = recipes.target(env, kind)
    lo, hi = recipes.band(env, kind)
    inside = [r for r in records if lo <= r["d4rl_score"] <= hi]
    by_return = lambda r: (abs(r["d4rl_score"] - t), r["step"])  # noqa: E731
    if inside and kind == "medium" and prefer == "replay-size":
        rows = D4RL_V2[(env, "medium-replay")]["rows"]
        return min(inside, key=lambda r: (abs(r["step"] - rows), *by_return(r))), True
    return min(inside or records, key=by_return), bool(inside)


def measure(run_dir: Path, env_id: str, kind: str, steps: list[int], se_target: float = 0.5,
            max_episodes: int = 500, out: Optional[Path] = None, log=print) -> list[dict]:
    """Measure each candidate step (resuming from ``out``); returns their latest records."""
    env = recipes.env_name(env_id)
    out = Path(out or Path(run_dir) / CANDIDATES_FILE)
    done = latest(read_records(out), env_id, kind)
    results = []
    for step in steps:
        path = snapshot_path(run_dir, step)
        if not path.exists():
            raise DataError(f"{path}: file not found (no snapshot at step {step} in {run_dir})")
        digest = sha256(path)
        prev = done.get(step)
        returns = np.asarray(prev["returns"]) if prev and prev.get("sha256") == digest else np.zeros(0)
        s = summarise(env, kind, returns) if len(returns) else None
        t0 = time.process_time()
        measured = 0
        while s is None or stop_reason(s, se_target, max_episodes) is None:
            more = stochastic_returns(env_id, path.read_bytes(), len(returns), batch_plan(len(returns)))
            returns = np.concatenate([returns, more])
            measured += len(more)
            s = summarise(env, kind, returns)
        rec = {"protocol": PROTOCOL, "env_id": env_id, "target": kind, "run": str(run_dir), "step": step,
               "sha256": digest, "policy": "stochastic", **s, "stopped": stop_reason(s, se_target, max_episodes),
               "se_target": se_target, "max_episodes": max_episodes,
               "seeds": f"{CHOOSE_SEED_BASE}..{CHOOSE_SEED_BASE + len(returns) - 1}",
               "cpu_s": round(time.process_time() - t0 + (prev or {}).get("cpu_s", 0.0) * (measured < len(returns)), 1),
               "returns": [round(float(x), 3) for x in returns]}
        if measured:
            out.parent.mkdir(parents=True, exist_ok=True)
            with open(out, "a") as f:
                f.write(json.dumps(rec) + "\n")
        log(f"{env_id} {kind} step {step}: {rec['episodes']} episodes, return {rec['return_mean']:.1f} ± "
            f"{rec['return_se']:.1f}, D4RL score {rec['d4rl_score']:.2f} ± {rec['d4rl_se']:.2f} "
            f"(band {rec['band'][0]:.1f}..{rec['band'][1]:.1f}{', in band' if rec['in_band'] else ''}; "
            f"{rec['stopped']}{'' if measured else ', measured before'})")
        results.append(rec)
    return results


def _summary(rec: dict) -> dict:
    keys = ("step", "run", "sha256", "episodes", "return_mean", "return_std", "return_se", "d4rl_score",
            "d4rl_se", "target_score", "band", "in_band", "stopped", "seeds")
    return {k: rec[k] for k in keys}


def ship_choice(run_dir: Path, env_id: str, kind: str, rec: dict, in_band: bool,
                root: Path = shipped.POLICY_ROOT, candidates: Optional[Path] = None,
                reference_episodes: int = shipped.REFERENCE_EPISODES, log=print, prefer: str = "replay-size") -> dict:
    """Copy the chosen snapshot into ``root/<env_id>/d4rl/`` and record it in ``policies.json``."""
    run_dir = Path(run_dir)
    folder = shipped.policy_dir(env_id, root, "d4rl")
    folder.mkdir(parents=True, exist_ok=True)
    src = snapshot_path(run_dir, rec["step"])
    if sha256(src) != rec["sha256"]:
        raise DataError(f"{src}: the snapshot changed since it was measured (sha256 differs); measure it again")
    meta = shipped.shipped(env_id, root, "d4rl") or {"env_id": env_id, "recipe": "d4rl",
                                                      "algorithm": "SAC (qdot.behaviour.sac)"}
    entry = {**_summary(rec), "in_band": in_band, "candidates_file": str(candidates or run_dir / CANDIDATES_FILE),
             "criterion": CRITERIA["replay-size" if kind == "medium" and prefer == "replay-size" else "return"]}
    cfg_path = run_dir / "config.json"
    cfg = json.loads(cfg_path.read_text()) if cfg_path.exists() else {}
    if kind == "medium":
        actions_path = run_dir / "actions.npy"
        if not actions_path.exists():
            raise DataError(f"{actions_path}: file not found (medium-replay needs the run's actions up to step "
                            f"{rec['step']})")
        actions = np.load(actions_path, mmap_mode="r")
        if len(actions) < rec["step"]:
            raise DataError(f"{actions_path}: {len(actions)} actions, fewer than the medium step {rec['step']}")
        np.savez_compressed(folder / "replay_actions.npz", actions=np.asarray(actions[: rec["step"]]))
        meta["medium_step"] = rec["step"]
        meta["replay_seed"] = cfg.get("seed", 0)
        meta["training"] = cfg
    else:
        det = deterministic_returns(env_id, src.read_bytes(), reference_episodes)
        entry.update(return_deterministic=float(det.mean()), reference_episodes=reference_episodes,
                     reference_seeds=f"{REFERENCE_SEED_BASE}..{REFERENCE_SEED_BASE + reference_episodes - 1}")
        meta["expert_step"] = rec["step"]
        meta["expert_return_deterministic"] = float(det.mean())
        log(f"{env_id} expert step {rec['step']}: deterministic return {det.mean():.1f} over {reference_episodes} "
            f"episodes (qdot's own reference)")
    shutil.copyfile(src, folder / f"{kind}.msgpack")
    meta[kind] = entry
    third = shipped.shipped(env_id, root) or {}
    if "random_return" not in meta and third.get("random_return") is not None:
        meta["random_return"] = third["random_return"]
        meta["random_source"] = (f"uniform random policy, {third.get('reference_episodes', 100)} episodes "
                                 f"(measured when the third recipe was shipped)")
    meta["reference_episodes"] = reference_episodes
    (folder / "policies.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def _parse_steps(spec: str, available: list[int]) -> list[int]:
    m = re.fullmatch(r"(\d+)?:(\d+)?", spec)
    if m:
        lo = int(m.group(1) or 0)
        hi = int(m.group(2)) if m.group(2) else max(available, default=0)
        return [s for s in available if lo <= s <= hi]
    try:
        return [int(x) for x in spec.split(",") if x]
    except ValueError:
        raise ConfigError(f"--steps {spec}: expected LO:HI or a comma-separated list of steps") from None


@dataclasses.dataclass
class Args:
    run_dir: str
    env_id: str
    target: str
    steps: Optional[str]
    last: Optional[int]
    se: float
    max_episodes: int
    out: Optional[str]
    prefer: str
    ship: bool


def main(argv=None) -> None:
    """``python -m qdot.behaviour.choose RUN_DIR ENV_ID --target {medium,expert}``: see the module docstring."""
    import argparse

    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    ap = argparse.ArgumentParser(prog="python -m qdot.behaviour.choose", description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", help="a SAC behaviour run (qdot.behaviour.train's output folder)")
    ap.add_argument("env_id", help="its Gymnasium task, e.g. Hopper-v5")
    ap.add_argument("--target", required=True, choices=("medium", "expert"))
    ap.add_argument("--steps", default=None, help="candidate steps: LO:HI (inclusive) or S1,S2,... (default: "
                                                  "medium: the recipe's plausible range; expert: the last 3)")
    ap.add_argument("--last", type=int, default=None, help="the last K snapshots as candidates")
    ap.add_argument("--se", type=float, default=0.5, help="target standard error, normalised points (D4RL's scale)")
    ap.add_argument("--max-episodes", type=int, default=500)
    ap.add_argument("--out", default=None, help=f"measurements file (default RUN_DIR/{CANDIDATES_FILE})")
    ap.add_argument("--prefer", default="replay-size", choices=PREFER,
                    help="medium: among the candidates inside the band, the one whose replay buffer is closest "
                         "to D4RL's medium-replay size (default) or whose return is closest to D4RL's")
    ap.add_argument("--ship", action="store_true", help="ship the choice into qdot/behaviour/policies/<env>/d4rl/")
    a = Args(**vars(ap.parse_args(argv)))
    run_dir = Path(a.run_dir)
    env = recipes.env_name(a.env_id)
    if env not in recipes.ENVS:
        raise ConfigError(f"{a.env_id}: expected one of Hopper-v5, HalfCheetah-v5, Walker2d-v5")
    available = snapshot_steps(run_dir)
    if not available:
        raise DataError(f"{run_dir / 'policies'}: no step_<N>.msgpack snapshots")
    if a.steps:
        steps = _parse_steps(a.steps, available)
    elif a.last or a.target == "expert":
        steps = available[-(a.last or 3):]
    else:
        lo, hi = recipes.MEDIUM_CANDIDATE_STEPS[env]
        steps = [s for s in available if lo <= s <= hi]
    log = lambda m: print(m, flush=True)  # noqa: E731
    records = measure(run_dir, a.env_id, a.target, steps, a.se, a.max_episodes,
                      Path(a.out) if a.out else None, log)
    best, in_band = pick(records, env, a.target, a.prefer)
    log(f"choice: {a.target} = step {best['step']} (D4RL score {best['d4rl_score']:.2f} ± {best['d4rl_se']:.2f}, "
        f"target {best['target_score']}, band {best['band'][0]:.1f}..{best['band'][1]:.1f})"
        + ("" if in_band else "  WARNING: no candidate inside the band; the closest is shown"))
    if a.ship:
        ship_choice(run_dir, a.env_id, a.target, best, in_band,
                    candidates=Path(a.out) if a.out else None, log=log, prefer=a.prefer)
        log(f"shipped into {shipped.policy_dir(a.env_id, shipped.POLICY_ROOT, 'd4rl')}")


if __name__ == "__main__":
    try:
        main()
    except (ConfigError, DataError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
