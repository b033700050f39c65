"""Reference scores: d3rlpy's TD3+BC, IQL, CQL or Decision Transformer (PyTorch) on one of qdot's
D4RL-layout HDF5 files, evaluated in the same Gymnasium MuJoCo environment, so that qdot's columns can
be checked against an independent implementation on the same data at the same budget.

    .venv-d3rlpy/bin/python benchmarks/peers/d3rlpy_scores.py --algo iql \\
        --dataset ~/.qdot/data/generated/walker2d-medium-expert-v5.hdf5 --steps 100000 --seed 0 \\
        --out results/table1/reference/iql-d3rlpy/walker2d-medium-expert-v5-s0.jsonl

Hyperparameters. ``td3bc`` and ``iql`` are d3rlpy's reproductions of the papers':

- ``td3bc``: batch 256, learning rates 3e-4, alpha 2.5, target smoothing 0.2 clipped at 0.5, actor
  every 2 steps, tau 0.005, 2 x 256 networks, observations standardised with the dataset's
  statistics, raw rewards (no reward scaler: TD3+BC's code, and qdot's ``--reward-transform
  default`` since 2026-12-24; qdot's earlier TD3+BC runs record ``auto``, IQL's scaling).
- ``iql`` (the IQL paper's locomotion settings): batch 256, learning rates 3e-4, the actor's
  cosine-decayed to 0 over ``--steps``, expectile 0.7, inverse temperature 3.0, weights clipped at
  100, tau 0.005, 2 x 256 networks, rewards scaled by 1000 / (max return - min return) over the
  dataset's episodes, observations as they are.

``cql`` and ``dt`` take qdot's own locomotion settings wherever d3rlpy exposes them, so that the two
implementations differ only where d3rlpy has no setting. ``cql``: qdot's ``CQLConfig`` with the
locomotion preset (``qdot/agents/cql.py``) and ``--warmup-steps 0``, as qdot's table runs use it:

=============================  =====================  =================================================
qdot (CQLConfig / run)         value                  d3rlpy ``CQLConfig``
=============================  =====================  =================================================
hidden_dims                    (256, 256, 256)        actor_encoder_factory, critic_encoder_factory =
                                                      VectorEncoderFactory([256, 256, 256])
twin Q                         2 networks             n_critics=2
actor_lr                       1e-4                   actor_learning_rate=1e-4
actor_lr (temperature's)       1e-4                   temp_learning_rate=1e-4
critic_lr                      3e-4                   critic_learning_rate=3e-4
--batch-size                   256                    batch_size=256
discount                       0.99                   gamma=0.99
target_update_rate             0.005                  tau=0.005
alpha (conservative weight)    5.0                    conservative_weight=5.0
n_actions                      10                     n_action_samples=10
lagrange                       False                  alpha_learning_rate=0.0 (no dual step), with
                                                      initial_alpha=1.0, so the multiplier stays 1
target_action_gap              5.0 (Lagrange only)    alpha_threshold=0.0 (without the dual step it is
                                                      a constant offset of the loss, no gradient)
automatic_entropy_tuning       True                   temp_learning_rate > 0
init_temperature               1.0                    initial_temperature=1.0
backup_entropy                 False                  soft_q_backup=False (and max_q_backup=False)
--reward-transform default    cql: raw rewards on    no reward_scaler
                               locomotion (CQL's
                               code)
observations                   not normalised         no observation_scaler
warmup_steps                   0 (table runs)         d3rlpy has no behaviour-cloning warm start, so
                                                      only 0 can be matched (qdot's default 40,000
                                                      cannot)
=============================  =====================  =================================================

Not exposed by d3rlpy (fixed in its code): ``lse_temperature`` (d3rlpy's log-sum-exp has
temperature 1, qdot's value), ``importance_sample`` (d3rlpy is always CQL(H), importance-sampled over
uniform, pi(.|s) and pi(.|s') actions scored at s, qdot's default), ``target_entropy`` (d3rlpy's
is -|A|, qdot's default). Differences of implementation with no setting on either side: d3rlpy's
TD target without entropy takes the policy's mean action tanh(mu(s')), qdot (as the CQL authors'
code) a sampled a' ~ pi(.|s'); d3rlpy steps the critic first and then the actor and temperature on
the updated critic, qdot computes every loss from the parameters the step starts with; d3rlpy's
temperature loss is on alpha_ent, qdot's on log alpha_ent; the initialisation is PyTorch's default
(qdot: orthogonal); d3rlpy finds the episodes of the reward scale at terminals and time-outs, qdot at
its ``dones_float`` (also observation discontinuities).

``dt``: qdot's ``DTConfig`` with the locomotion preset (``qdot/agents/dt.py``: DT's Gym settings):

=============================  =====================  =================================================
qdot (DTConfig / run)          value                  d3rlpy ``DecisionTransformerConfig``
=============================  =====================  =================================================
context_len                    20                     context_size=20
n_layers                       3                      num_layers=3
n_heads                        1                      num_heads=1
embed_dim                      128                    encoder_factory=VectorEncoderFactory([128],
                                                      exclude_last_activation=True) (one linear
                                                      state embedding of width 128; d3rlpy takes
                                                      the token width from it)
dropout_rate                   0.1 (embeddings,       embed_dropout=0.1, attn_dropout=0.1,
                               attention, residual)   resid_dropout=0.1
MLP width                      4 x embed_dim, ReLU    4 x embed size (fixed), activation_type="relu"
learning_rate                  1e-4                   learning_rate=1e-4
AdamW, weight_decay            1e-4, every parameter  optim_factory=AdamWFactory(weight_decay=1e-4)
                                                      (every parameter too)
warmup_steps                   10,000                 AdamWFactory(lr_scheduler_factory=
                                                      WarmupSchedulerFactory(warmup_steps=10000)),
                                                      the same min((k + 1) / 10000, 1)
grad_clip                      0.25                   AdamWFactory(clip_grad_norm=0.25)
--batch-size                   64 windows             batch_size=64
return_scale                   1000 (RTG / 1000)      reward_scaler=MultiplyRewardScaler(0.001)
normalize_observations         True, std + 1e-6       observation_scaler=
                                                      StandardObservationScaler(eps=1e-6)
max_timestep                   1000                   max_timestep=1000
position information           learned timestep       position_encoding_type=
                               embedding              PositionEncodingType.SIMPLE
action_tanh                    True                   (fixed: d3rlpy's head has tanh)
target_return                  Hopper 3600,           as_stateful_wrapper(target_return=...), the
                               HalfCheetah 6000,      same table (qdot.agents.dt.TARGET_RETURNS);
                               Walker2d 5000; else    other environments: the highest episode
                               the data's best        return of the file (``--target-return``
                               trajectory return      overrides)
=============================  =====================  =================================================

Not exposed, or differing with no setting: d3rlpy's action loss is sum over action dimensions of
(a_hat - a)^2 times the mask, averaged over all B x K positions (padded ones included), qdot's the
mean over the real steps and the action dimensions (a scale difference, which matters through the
gradient-norm clip); d3rlpy samples a step uniformly and takes the window that ends there
(left-padded near an episode's start), qdot (as DT's code) a window that starts there (padded when
it reaches the episode's end); d3rlpy's timesteps start at 1, qdot's at 0. Evaluation keeps each
episode's context: d3rlpy's stateful wrapper, reset at every episode, with the return-to-go
decreased by each reward, as qdot's ``step_context`` does.

Episodes end at ``terminals`` or ``timeouts``, as d3rlpy reads D4RL. Every ``--eval-interval``
steps the greedy policy plays ``--episodes`` episodes (seeds 0, 1, ...); one JSON line per
evaluation gives the step, the mean return and the normalised score 100 * (R - min) / (max - min),
as qdot reports it; for td3bc, iql and cql also ``q_data``, the critics' mean Q at the data's actions over a
fixed probe of 2,048 of the file's transitions (qdot's runs log ``q``, the same mean over a training batch), and
``train_metrics``, d3rlpy's mean losses over the interval. ``--ref-scale`` chooses min and max: ``d4rl``, D4RL's reference returns (the
file's ``d4rl_ref_min_score`` / ``d4rl_ref_max_score``, which qdot's d4rl-recipe files carry, else
D4RL's table for Hopper, HalfCheetah and Walker2d, as in ``qdot.data.registry.D4RL_REF``), or
``dataset``, the file's ``ref_min_score`` / ``ref_max_score``. Default: ``d4rl`` when the file has
the ``d4rl_ref_*`` attributes, else ``dataset``. The first JSON line (the header) records the scale,
the references, where they came from, the settings given to d3rlpy, and ``provenance``: the commit of
this checkout, the command, the machine (CPU model, count, the process's affinity, torch's threads)
and the time; a continued run adds one ``resumed`` entry (its step and the same facts) per restart.

Resume. After each evaluation line the run writes a checkpoint next to ``--out``
(``<out>.ckpt``, replaced atomically): the step, d3rlpy's modules with their optimisers and learning
rate schedules (``impl.save_model``), the gradient-step counter, and the global torch, NumPy and
Python random states (d3rlpy samples its batches from NumPy's and its policies' noise from torch's).
Run the same command again and it continues from the checkpoint: the lines after the checkpoint's step
are dropped, the scalers are fitted again from the file (deterministic), and the rest of the run is
bit-identical to an uninterrupted one (``tests/benchmarks/test_d3rlpy_scores.py``). A checkpoint whose
header differs from the command's (algorithm, file, seed, steps, interval, episodes, scale, settings)
is refused, exit status 2; ``--fresh`` starts over. A file that ends at ``--steps`` is complete: the
command says so and exits 0. ``--stop-after STEP`` trains up to STEP (a multiple of the interval),
checkpoints and exits, so that a long run (CQL, DT: hours per 100k steps on a CPU) can be split into
pieces that each fit a session.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import sys
import time
from pathlib import Path

d3rlpy = gym = h5py = np = torch = None  # imported by _import_heavy, once the arguments are checked


def _import_heavy() -> None:
    """Import d3rlpy, Gymnasium, h5py, NumPy and torch (seconds): after the command line is checked, so
    that a refused argument answers at once."""
    global d3rlpy, gym, h5py, np, torch
    if d3rlpy is not None:
        return
    with contextlib.redirect_stderr(io.StringIO()):  # d3rlpy imports the old gym, which prints a banner
        import d3rlpy as _d3rlpy
    import gymnasium as _gym
    import h5py as _h5py
    import numpy as _np
    import torch as _torch

    d3rlpy, gym, h5py, np, torch = _d3rlpy, _gym, _h5py, _np, _torch

#: D4RL's reference returns (d4rl/infos.py), as qdot.data.registry.D4RL_REF.
D4RL_REF = {"hopper": (-20.272305, 3234.3), "halfcheetah": (-280.178953, 12135.0),
            "walker2d": (1.629008, 4592.3)}
#: DT's evaluation targets by the environment id's name before the version (qdot.agents.dt.TARGET_RETURNS).
DT_TARGET_RETURNS = {"Hopper": 3600.0, "HalfCheetah": 6000.0, "Walker2d": 5000.0}
#: The settings given to d3rlpy for cql and dt (see the module docstring for qdot's side).
CQL_SETTINGS = dict(hidden_units=[256, 256, 256], n_critics=2, actor_learning_rate=1e-4,
                    temp_learning_rate=1e-4, critic_learning_rate=3e-4, batch_size=256, gamma=0.99, tau=0.005,
                    conservative_weight=5.0, n_action_samples=10, alpha_learning_rate=0.0, initial_alpha=1.0,
                    alpha_threshold=0.0, initial_temperature=1.0, soft_q_backup=False, max_q_backup=False,
                    reward_scaler=None, observation_scaler=None)
DT_SETTINGS = dict(context_size=20, num_layers=3, num_heads=1, embed_size=128, embed_dropout=0.1,
                   attn_dropout=0.1, resid_dropout=0.1, activation_type="relu", learning_rate=1e-4,
                   optim="AdamW", weight_decay=1e-4, warmup_steps=10_000, clip_grad_norm=0.25, batch_size=64,
                   reward_scaler="MultiplyRewardScaler(0.001)",
                   observation_scaler="StandardObservationScaler(eps=1e-6)",
                   max_timestep=1000, position_encoding_type="SIMPLE")
#: The probe of data transitions whose mean Q each evaluation line records (``q_data``), and its seed.
PROBE_SIZE, PROBE_SEED = 2048, 0
#: The default batch size of each algorithm (qdot's: 256, DT 64 windows).
BATCH_SIZES = {"td3bc": 256, "iql": 256, "cql": CQL_SETTINGS["batch_size"], "dt": DT_SETTINGS["batch_size"]}


def make_algo(name: str, steps: int, batch_size: int = None, device: str = "cpu:0"):
    """The d3rlpy algorithm of ``name`` with the settings above; ``batch_size`` overrides the default."""
    _import_heavy()
    batch = batch_size or BATCH_SIZES[name]
    if name == "td3bc":
        return d3rlpy.algos.TD3PlusBCConfig(
            batch_size=batch, actor_learning_rate=3e-4, critic_learning_rate=3e-4, alpha=2.5,
            target_smoothing_sigma=0.2, target_smoothing_clip=0.5, update_actor_interval=2, tau=0.005,
            observation_scaler=d3rlpy.preprocessing.StandardObservationScaler()).create(device=device)
    if name == "iql":
        cosine = d3rlpy.optimizers.AdamFactory(
            lr_scheduler_factory=d3rlpy.optimizers.CosineAnnealingLRFactory(T_max=steps))
        return d3rlpy.algos.IQLConfig(
            batch_size=batch, actor_learning_rate=3e-4, critic_learning_rate=3e-4, actor_optim_factory=cosine,
            expectile=0.7, weight_temp=3.0, max_weight=100.0, tau=0.005,
            reward_scaler=d3rlpy.preprocessing.ReturnBasedRewardScaler(multiplier=1000.0)).create(device=device)
    if name == "cql":
        s = CQL_SETTINGS
        enc = d3rlpy.models.encoders.VectorEncoderFactory(hidden_units=list(s["hidden_units"]))
        return d3rlpy.algos.CQLConfig(
            actor_encoder_factory=enc, critic_encoder_factory=enc, n_critics=s["n_critics"],
            actor_learning_rate=s["actor_learning_rate"], temp_learning_rate=s["temp_learning_rate"],
            critic_learning_rate=s["critic_learning_rate"], batch_size=batch, gamma=s["gamma"], tau=s["tau"],
            conservative_weight=s["conservative_weight"], n_action_samples=s["n_action_samples"],
            alpha_learning_rate=s["alpha_learning_rate"], initial_alpha=s["initial_alpha"],
            alpha_threshold=s["alpha_threshold"], initial_temperature=s["initial_temperature"],
            soft_q_backup=s["soft_q_backup"], max_q_backup=s["max_q_backup"]).create(device=device)
    if name == "dt":
        s = DT_SETTINGS
        optim = d3rlpy.optimizers.AdamWFactory(
            weight_decay=s["weight_decay"], clip_grad_norm=s["clip_grad_norm"],
            lr_scheduler_factory=d3rlpy.optimizers.WarmupSchedulerFactory(warmup_steps=s["warmup_steps"]))
        return d3rlpy.algos.DecisionTransformerConfig(
            context_size=s["context_size"], num_layers=s["num_layers"], num_heads=s["num_heads"],
            encoder_factory=d3rlpy.models.encoders.VectorEncoderFactory(
                hidden_units=[s["embed_size"]], exclude_last_activation=True),
            embed_dropout=s["embed_dropout"], attn_dropout=s["attn_dropout"], resid_dropout=s["resid_dropout"],
            activation_type=s["activation_type"], learning_rate=s["learning_rate"], optim_factory=optim,
            batch_size=batch, max_timestep=s["max_timestep"],
            position_encoding_type=d3rlpy.PositionEncodingType.SIMPLE,
            reward_scaler=d3rlpy.preprocessing.MultiplyRewardScaler(0.001),
            observation_scaler=d3rlpy.preprocessing.StandardObservationScaler(eps=1e-6)).create(device=device)
    raise ValueError(f"unknown algorithm {name!r}")


def settings(name: str) -> dict:
    return {"cql": CQL_SETTINGS, "dt": DT_SETTINGS}.get(name, {})


def _task(env_id: str) -> str:
    return env_id.rsplit("/", 1)[-1].split("-v", 1)[0].lower()


def references(attrs, env_id: str, scale) -> dict:
    """The normalisation's scale, min and max returns and their source (see the module docstring)."""
    has_d4rl = "d4rl_ref_min_score" in attrs and "d4rl_ref_max_score" in attrs
    if scale is None:
        scale = "d4rl" if has_d4rl else "dataset"
    if scale == "d4rl":
        if has_d4rl:
            lo, hi = float(attrs["d4rl_ref_min_score"]), float(attrs["d4rl_ref_max_score"])
            source = "file attrs d4rl_ref_min_score / d4rl_ref_max_score"
        elif _task(env_id) in D4RL_REF:
            lo, hi = D4RL_REF[_task(env_id)]
            source = f"D4RL's reference returns for {_task(env_id)} (d4rl/infos.py)"
        else:
            raise SystemExit(f"--ref-scale d4rl: the file has no d4rl_ref_* attrs and D4RL has no reference "
                             f"returns for {env_id}")
    else:
        if "ref_min_score" not in attrs or "ref_max_score" not in attrs:
            raise SystemExit("--ref-scale dataset: the file has no ref_min_score / ref_max_score attrs")
        lo, hi = float(attrs["ref_min_score"]), float(attrs["ref_max_score"])
        source = "file attrs ref_min_score / ref_max_score"
    return {"ref_scale": scale, "ref_min": lo, "ref_max": hi, "ref_source": source}


def episode_returns(rewards, terminals, timeouts) -> np.ndarray:
    ends = np.flatnonzero(np.logical_or(terminals > 0.5, timeouts > 0.5)) + 1
    if ends.size == 0 or ends[-1] != rewards.shape[0]:
        ends = np.append(ends, rewards.shape[0])
    c = np.concatenate([[0.0], np.cumsum(rewards.astype(np.float64))])
    return c[ends] - c[np.concatenate([[0], ends[:-1]])]


def dt_target_return(env_id: str, rewards, terminals, timeouts) -> tuple:
    family = env_id.rsplit("/", 1)[-1].split("-")[0]
    if family in DT_TARGET_RETURNS:
        return DT_TARGET_RETURNS[family], f"DT's target for {family} (qdot.agents.dt.TARGET_RETURNS)"
    return float(episode_returns(rewards, terminals, timeouts).max()), "highest episode return of the file"


def evaluate(algo, name: str, env, episodes: int, target_return) -> float:
    """Mean return of ``episodes`` greedy episodes (seeds 0, 1, ...); DT keeps each episode's context."""
    wrapper = algo.as_stateful_wrapper(target_return=target_return) if name == "dt" else None
    returns = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        total, end, reward = 0.0, False, 0.0
        if wrapper is not None:
            wrapper.reset()
        while not end:
            o = np.asarray(obs, np.float32)
            act = wrapper.predict(o, reward) if wrapper is not None else algo.predict(o[None])[0]
            obs, r, term, trunc, _ = env.step(act)
            reward = float(r)
            total += reward
            end = term or trunc
        returns.append(total)
    return float(np.mean(returns))


def provenance(argv) -> dict:
    """Where the run came from, as qdot's runs record it (qdot.training.provenance, which the peer's
    environment cannot import): the commit of this script's checkout, the command and the machine."""
    import platform
    import subprocess

    here = str(Path(__file__).resolve().parent)
    try:
        commit = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10).stdout.strip() or "unknown"
        dirty = bool(subprocess.run(["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
                                    capture_output=True, text=True, timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = "unknown", False
    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                   if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"commit": commit + ("-dirty" if dirty else ""),
            "command": " ".join(["benchmarks/peers/d3rlpy_scores.py", *(argv if argv is not None else sys.argv[1:])]),
            "machine": {"host": platform.node(), "processor": cpu, "cpus": os.cpu_count(),
                        "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
                        "torch_threads": torch.get_num_threads()},
            "at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def checkpoint_path(out: Path) -> Path:
    """Where the run of ``out`` keeps its checkpoint."""
    return out.with_name(out.name + ".ckpt")


def save_checkpoint(path: Path, algo, step: int, header: dict) -> None:
    """The state that continues the run bit-identically after ``step``, written atomically."""
    buf = io.BytesIO()
    algo.impl.save_model(buf)
    state = {"step": step, "header": header, "grad_step": algo.grad_step, "model": buf.getvalue(),
             "torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state(), "python_rng": random.getstate()}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict:
    return torch.load(path, weights_only=False)


def restore(algo, name: str, dataset, state: dict) -> None:
    """Rebuild ``algo`` as d3rlpy's fit builds it (scalers, then modules), then load ``state``."""
    from d3rlpy.algos.utility import build_scalers_with_trajectory_slicer, build_scalers_with_transition_picker
    (build_scalers_with_trajectory_slicer if name == "dt" else build_scalers_with_transition_picker)(algo, dataset)
    algo.build_with_dataset(dataset)
    algo.impl.load_model(io.BytesIO(state["model"]))
    algo.set_grad_step(state["grad_step"])
    torch.set_rng_state(state["torch_rng"])
    np.random.set_state(state["numpy_rng"])
    random.setstate(state["python_rng"])


def refuse(msg: str):
    print(f"d3rlpy_scores.py: {msg}", file=sys.stderr)
    raise SystemExit(2)


#: The header keys a checkpoint must share with the command that resumes it.
RESUME_KEYS = ("algo", "dataset", "env_id", "seed", "steps", "eval_interval", "episodes", "ref_scale", "ref_min",
               "ref_max", "target_return", "settings")


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--algo", choices=("td3bc", "iql", "cql", "dt"), required=True)
    p.add_argument("--dataset", type=Path, required=True)
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--eval-interval", type=int, default=5_000)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ref-scale", choices=("d4rl", "dataset"), default=None,
                   help="reference returns of the normalised score (default: d4rl when the file has "
                        "d4rl_ref_min_score / d4rl_ref_max_score, else dataset)")
    p.add_argument("--target-return", type=float, default=None,
                   help="dt: the evaluation's target return (default: DT's for the environment)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--stop-after", type=int, default=None,
                   help="train up to this step (a multiple of --eval-interval), checkpoint and exit; "
                        "the same command without it (or with a later one) continues")
    p.add_argument("--fresh", action="store_true", help="start over, ignoring an existing checkpoint")
    a = p.parse_args(argv)
    if a.steps <= 0 or a.eval_interval <= 0 or a.steps % a.eval_interval:
        refuse(f"--steps {a.steps} must be a positive multiple of --eval-interval {a.eval_interval}")
    if a.stop_after is not None and not (0 < a.stop_after <= a.steps and a.stop_after % a.eval_interval == 0):
        refuse(f"--stop-after {a.stop_after}: expected a multiple of --eval-interval {a.eval_interval} "
               f"in 1..{a.steps}")
    if not a.dataset.expanduser().is_file():
        refuse(f"--dataset {a.dataset}: no such file")
    _import_heavy()
    torch.set_num_threads(1)
    d3rlpy.seed(a.seed)
    with h5py.File(a.dataset.expanduser(), "r") as f:
        env_id = str(f.attrs["env_id"])
        refs = references(f.attrs, env_id, a.ref_scale)
        arrays = {k: f[k][:].astype(np.float32) for k in ("observations", "actions", "rewards", "terminals",
                                                          "timeouts")}
    dataset = d3rlpy.dataset.MDPDataset(**arrays)
    # a fixed probe of the data's transitions for the critic's mean Q (its own generator: the global
    # random states, which a resume restores, are untouched)
    probe = np.random.default_rng(PROBE_SEED).choice(len(arrays["rewards"]), min(PROBE_SIZE, len(arrays["rewards"])),
                                                      replace=False)
    probe_obs, probe_act = arrays["observations"][probe], arrays["actions"][probe]
    target = None
    header = {"algo": a.algo, "dataset": str(a.dataset.name), "env_id": env_id, "seed": a.seed, "steps": a.steps,
              "eval_interval": a.eval_interval, "episodes": a.episodes,
              "d3rlpy": d3rlpy.__version__, "torch": torch.__version__, "gymnasium": gym.__version__, **refs}
    if a.algo == "dt":
        if a.target_return is not None:
            target, how = a.target_return, "--target-return"
        else:
            target, how = dt_target_return(env_id, arrays["rewards"], arrays["terminals"], arrays["timeouts"])
        header |= {"target_return": target, "target_return_source": how}
    if a.algo in ("cql", "dt"):
        header["settings"] = settings(a.algo)
    origin = provenance(argv)
    header["provenance"] = origin
    lo, hi = refs["ref_min"], refs["ref_max"]
    algo = make_algo(a.algo, a.steps)
    env = gym.make(env_id)
    ckpt = checkpoint_path(a.out)
    start, kept = 0, []
    if ckpt.exists() and not a.fresh:
        state = load_checkpoint(ckpt)
        diff = [k for k in RESUME_KEYS if state["header"].get(k) != header.get(k)]
        if diff:
            k = diff[0]
            refuse(f"{ckpt}: checkpoint key {k!r} is {state['header'].get(k)!r}, the command's {header.get(k)!r} "
                   f"(pass --fresh to start over)")
        start = state["step"]
        lines = a.out.read_text().splitlines() if a.out.exists() else []
        kept = [ln for ln in lines[1:] if json.loads(ln).get("step", 0) <= start]
        if len(kept) != start // a.eval_interval:
            refuse(f"{a.out}: expected the {start // a.eval_interval} evaluations up to the checkpoint's step {start}, "
                   f"found {len(kept)} (pass --fresh to start over)")
        restore(algo, a.algo, dataset, state)
        header = state["header"]  # the first command's, with each continuation's provenance added
        header["resumed"] = [*header.get("resumed", []), {"step": start, **origin}]
    stop = a.stop_after or a.steps
    if start >= stop:
        print(f"d3rlpy_scores.py: {a.out} is at step {start}: nothing to train up to {stop}")
        return
    a.out.parent.mkdir(parents=True, exist_ok=True)
    kw = dict(show_progress=False, logger_adapter=d3rlpy.logging.NoopAdapterFactory())
    with a.out.open("w") as out:
        out.write(json.dumps(header) + "\n")
        for ln in kept:
            out.write(ln + "\n")
        out.flush()

        def record(done: int, metrics=None):
            t0 = time.perf_counter()
            ret = evaluate(algo, a.algo, env, a.episodes, target)
            line = {"step": done, "return": ret, "normalized": 100 * (ret - lo) / (hi - lo),
                    "eval_s": time.perf_counter() - t0}
            if a.algo != "dt":  # the critic's mean Q at the probe's data actions, over its critics
                line["q_data"] = float(np.mean(algo.predict_value(probe_obs, probe_act)))
            if metrics:
                line["train_metrics"] = {k: float(v) for k, v in metrics.items()
                                         if isinstance(v, (int, float)) and not k.startswith("time_")}
            out.write(json.dumps(line) + "\n")
            out.flush()
            save_checkpoint(ckpt, algo, done, header)

        n = stop - start
        if a.algo == "dt":  # transformers have fit (with a per-step callback), no fitter
            def callback(_algo, _epoch, total_step):
                if total_step % a.eval_interval == 0:
                    record(start + total_step)

            algo.fit(dataset, n_steps=n, n_steps_per_epoch=a.eval_interval, callback=callback, **kw)
        else:
            done = start
            for _, metrics in algo.fitter(dataset, n_steps=n, n_steps_per_epoch=a.eval_interval, **kw):
                done += a.eval_interval
                record(done, metrics)


if __name__ == "__main__":
    main()
