"""The run-level configuration (what to train on, for how long, how to evaluate and log)."""

from __future__ import annotations

import dataclasses
from typing import Optional

from qdot.data.transitions import Preprocessing

#: The dataset the README's main job trains on: qdot's own hopper-medium data (Hopper-v5, 1M steps of
#: the shipped SAC medium policy), made on first use; a run on it shows learning within 20k steps.
DEFAULT_DATASET = "hopper-medium-v5"
#: Evaluation protocol per domain (interval in steps, episodes): locomotion and kitchen every
#: 5000 steps over 10 episodes, AntMaze (noisier: a 0/1 score) every 100,000 steps over 100.
EVAL_PROTOCOL = {"locomotion": (5000, 10), "kitchen": (5000, 10), "antmaze": (100_000, 100)}


@dataclasses.dataclass
class RunConfig:
    """What one training run does. Hyperparameters of the algorithm live in its own config."""

    algo: str = "qdot"
    """Algorithm: qdot, iql, advw, bc, pbc (10%BC), td3bc, cql or dt (Decision Transformer)."""
    dataset: str = DEFAULT_DATASET
    """Dataset id (``qdot data list``) or path to a D4RL .hdf5 file or a Minari dataset directory."""
    seed: int = 0
    """Seed of network initialisation, minibatch sampling and evaluation episodes."""
    seeds: Optional[str] = None
    """Several seeds in one compiled program, e.g. ``0,1,2`` (overrides --seed; at most 64). Each seed gets its
    own run directory: <workdir>/s<seed> when --workdir is given, else the single-seed default."""
    seed_layout: str = "unroll"
    """How --seeds share the program: ``unroll`` (side by side; bit-identical to single-seed runs)
    or ``vmap`` (vectorised over the seed axis; equal to round-off; the layout for GPUs)."""
    steps: int = 1_000_000
    """Total gradient steps (paper: 1M)."""
    workdir: Optional[str] = None
    """Run directory (default: runs/<algo>-<dataset>-s<seed>)."""
    batch_size: Optional[int] = None
    """Minibatch size (default: the algorithm's: 256, IQL's; dt: 64 windows, DT's)."""
    eval_interval: Optional[int] = None
    """Steps between evaluations and checkpoints (default: 5000, antmaze 100000)."""
    eval_episodes: Optional[int] = None
    """Episodes per evaluation (default: 10, antmaze 100; at most 1000, the stride of the evaluation
    seeds between run seeds)."""
    eval_workers: int = 0
    """Evaluate on this many CPU worker processes while training goes on (0: in the training
    process, between compiled calls). For an accelerator that trains faster than one core simulates.
    A single seed scores as inline; a checkpoint is written once its step is evaluated, so a killed
    run resumes from its last evaluated step (qdot/training/async_eval.py)."""
    steps_per_call: int = 1000
    """Updates per compiled call; also the metrics logging interval. Must divide eval_interval."""
    data_dir: Optional[str] = None
    """Data folder (default: $QDOT_DATA_DIR, else ~/.qdot/data)."""
    env_id: Optional[str] = None
    """Override the Gymnasium environment that evaluates the dataset."""
    ref_scale: Optional[str] = None
    """Reference returns of a locomotion score: d4rl (D4RL's, d4rl/infos.py) or dataset (the dataset's
    own: a generated file's measured ones, a Minari dataset's metadata). Default: d4rl for Hopper,
    HalfCheetah and Walker2d (any Gymnasium version), else the dataset's own. AntMaze (success rate
    x 100) and Kitchen (tasks x 25) need none (docs/scoring.md)."""
    progress: bool = True
    """Show a progress bar with steps/s, the ETA and the latest score."""
    log: str = "jsonl"
    """Logging backends, comma-separated: jsonl (always on), tensorboard (<workdir>/tensorboard),
    wandb (<workdir>/wandb, offline unless WANDB_MODE is set); see qdot/training/loggers.py."""
    preprocessing: Preprocessing = dataclasses.field(default_factory=Preprocessing)
    """Dataset preprocessing (D4RL qlearning_dataset and IQL defaults; the reward transform the
    algorithm's own, filled in here)."""

    def __post_init__(self):
        # ``--reward-transform default`` becomes the algorithm's recipe at once, so that config.json
        # records it and a resumed run reads it back unchanged (an unknown --algo is refused later)
        if self.preprocessing.reward_transform == "default":
            from qdot import agents

            if self.algo in agents.ALGORITHMS:
                self.preprocessing = dataclasses.replace(
                    self.preprocessing, reward_transform=agents.get(self.algo).reward_transform)

    def resolved(self, domain: str) -> "RunConfig":
        interval, episodes = EVAL_PROTOCOL.get(domain, EVAL_PROTOCOL["locomotion"])
        out = dataclasses.replace(
            self,
            eval_interval=interval if self.eval_interval is None else self.eval_interval,
            eval_episodes=episodes if self.eval_episodes is None else self.eval_episodes,
            workdir=self.workdir or f"runs/{self.algo}-{self.dataset.replace('/', '_')}-s{self.seed}",
            batch_size=self._default_batch_size() if self.batch_size is None else self.batch_size,
        )
        out.steps_per_call = min(out.steps_per_call, out.eval_interval)
        return out

    def _default_batch_size(self) -> int:
        from qdot import agents

        return agents.get(self.algo).batch_size

    def seed_list(self) -> list[int]:
        if self.seeds is None:
            return [self.seed]
        from qdot.training.validate import parse_seeds

        return parse_seeds(self.seeds)
