"""Checks of a run's options and an algorithm's hyperparameters, done before anything is loaded or
written: a refused run leaves no run directory behind. Each refusal is a :class:`ConfigError` whose
message names the option (as ``qdot train`` spells it), the value and what was expected."""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

from qdot.envs.rollout import EVAL_SEED_STRIDE
from qdot.data.registry import REF_SCALES
from qdot.errors import ConfigError

#: Limits that keep a run within what one machine can hold (a larger value is a typo, not a plan).
MAX_BATCH_SIZE = 1 << 20
#: ``qdot train --seeds``: seeds compiled into one program (``unroll`` compiles a copy per seed).
MAX_SEEDS_PER_PROGRAM = 64
MAX_STEPS_PER_CALL = 1_000_000
#: An evaluation's reset seeds are EVAL_SEED_BASE + run_seed * EVAL_SEED_STRIDE + i
#: (:func:`qdot.envs.rollout.episode_seeds`): more episodes than the stride would reuse the next run
#: seed's start states, so the count is bounded by the stride.
MAX_EVAL_EPISODES = EVAL_SEED_STRIDE
MAX_SEED = (1 << 31) - 1
#: Optax's step counts (the learning-rate schedules) are int32 when JAX runs without x64
MAX_STEPS = (1 << 31) - 1
MAX_WIDTH = 1 << 16
#: Evaluation worker processes (--eval-workers): more than any machine here has cores.
MAX_EVAL_WORKERS = 1024

# (lower, lower inclusive, upper, upper inclusive) per hyperparameter name, for every algorithm.
_UNIT_OPEN = (0.0, False, 1.0, False)
_UNIT_RIGHT = (0.0, False, 1.0, True)
_UNIT_LEFT = (0.0, True, 1.0, False)
_UNIT_CLOSED = (0.0, True, 1.0, True)
_POSITIVE = (0.0, False, math.inf, False)
_NONNEGATIVE = (0.0, True, math.inf, False)
FLOAT_RANGES = {
    "expectile": _UNIT_OPEN,
    "discount": _UNIT_RIGHT,
    "target_update_rate": _UNIT_RIGHT,
    "top_fraction": _UNIT_RIGHT,
    "dropout_rate": _UNIT_LEFT,
    "warmup_fraction": _UNIT_CLOSED,
    "max_weight": _POSITIVE,
    "alpha": _NONNEGATIVE,
    "beta": _NONNEGATIVE,
    "gp_weight": _NONNEGATIVE,
    "policy_noise": _NONNEGATIVE,
    "noise_clip": _NONNEGATIVE,
    # Decision Transformer
    "learning_rate": _POSITIVE,
    "weight_decay": _NONNEGATIVE,
    "grad_clip": _POSITIVE,
    "return_scale": _POSITIVE,
    # CQL
    "lse_temperature": _POSITIVE,
    "init_temperature": _POSITIVE,
    "target_action_gap": _NONNEGATIVE,
}
#: Integer hyperparameters: minimum value (None allowed where the default is None).
INT_MINIMA = {"disc_steps": 1, "policy_delay": 1, "warmup_steps": 0,
              "context_len": 1, "n_layers": 1, "n_heads": 1, "embed_dim": 1, "max_timestep": 1,  # DT
              "n_actions": 1}  # CQL


def option(name: str) -> str:
    return "--" + name.replace("_", "-")


def _interval(lo, lo_in, hi, hi_in) -> str:
    if hi == math.inf:
        return "a finite number >= 0" if lo_in else "a finite number > 0"
    return f"a number in {'[' if lo_in else '('}{lo:g}, {hi:g}{']' if hi_in else ')'}"


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def check_int(name: str, value, lo: int = 1, hi: Optional[int] = None, optional: bool = False) -> None:
    if value is None and optional:
        return
    if not _is_int(value) or value < lo or (hi is not None and value > hi):
        want = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"
        raise ConfigError(f"{option(name)} {value}: expected {want}")


def check_eval_episodes(name: str, value, optional: bool = False) -> None:
    """Episodes of one evaluation: an integer in [1, MAX_EVAL_EPISODES] (the seeds' stride)."""
    if value is None and optional:
        return
    if not _is_int(value) or not 1 <= value <= MAX_EVAL_EPISODES:
        raise ConfigError(f"{option(name)} {value}: expected an integer in [1, {MAX_EVAL_EPISODES}] (an "
                          f"evaluation's reset seeds are spaced {EVAL_SEED_STRIDE} apart per run seed, so more "
                          f"episodes would reuse another run seed's start states)")


def check_float(name: str, value, rng) -> None:
    lo, lo_in, hi, hi_in = rng
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
          and (value >= lo if lo_in else value > lo) and (value <= hi if hi_in else value < hi))
    if not ok:
        raise ConfigError(f"{option(name)} {value}: expected {_interval(*rng)}")


def check_seeds(seeds: list[int], text: Optional[str] = None) -> None:
    shown = text if text is not None else ",".join(map(str, seeds))
    if not seeds:
        raise ConfigError(f"--seeds {shown!r}: expected comma-separated integers like 0,1,2, found none")
    for s in seeds:
        if not _is_int(s) or not 0 <= s <= MAX_SEED:
            raise ConfigError(f"--seeds {shown}: seed {s}: expected an integer in [0, {MAX_SEED}]")
    dup = sorted({s for s in seeds if seeds.count(s) > 1})
    if dup:
        raise ConfigError(f"--seeds {shown}: seed {dup[0]} appears more than once (expected distinct seeds; "
                          f"each seed writes its own run directory)")


def parse_seeds(text) -> list[int]:
    """``--seeds`` text (``0,1,2``) as distinct seeds, refused with the option named."""
    try:
        seeds = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--seeds {text!r}: expected comma-separated integers like 0,1,2") from None
    check_seeds(seeds, str(text))
    return seeds


def validate_run(run, seeds: list[int]) -> None:
    """The run options that do not depend on the dataset."""
    from qdot import agents

    if run.algo not in agents.ALGORITHMS:
        raise ConfigError(f"--algo {run.algo}: unknown algorithm (expected one of {', '.join(agents.ALGORITHMS)})")
    if run.seed_layout not in ("unroll", "vmap"):
        raise ConfigError(f"--seed-layout {run.seed_layout}: expected unroll or vmap")
    if len(seeds) == 1 and run.seeds is None:
        check_int("seed", seeds[0], 0, MAX_SEED)
    else:
        check_seeds(list(seeds), run.seeds)
        if len(seeds) > MAX_SEEDS_PER_PROGRAM:
            raise ConfigError(f"--seeds: {len(seeds)} seeds; expected at most {MAX_SEEDS_PER_PROGRAM} in one program "
                              f"(each is compiled into it: run more as several commands, or `qdot sweep`)")
    check_int("steps", run.steps, 1, MAX_STEPS)
    check_int("batch_size", run.batch_size, 1, MAX_BATCH_SIZE, optional=True)
    check_int("eval_interval", run.eval_interval, 1, optional=True)
    check_eval_episodes("eval_episodes", run.eval_episodes, optional=True)
    check_int("steps_per_call", run.steps_per_call, 1, MAX_STEPS_PER_CALL)
    check_int("eval_workers", run.eval_workers, 0, MAX_EVAL_WORKERS)
    clip = run.preprocessing.clip_actions
    if clip is not None:
        check_float("clip_actions", clip, _POSITIVE)
    if run.ref_scale is not None and run.ref_scale not in REF_SCALES:
        raise ConfigError(f"--ref-scale {run.ref_scale}: expected one of {', '.join(REF_SCALES)} (D4RL's "
                          f"reference returns, or the dataset's own)")
    for name in ("workdir", "env_id", "dataset"):
        value = getattr(run, name)
        if value is not None and not str(value).strip():
            raise ConfigError(f"{option(name)} {value!r}: expected a non-empty value")


def validate_resolved(run) -> None:
    """After the domain's evaluation protocol filled in the defaults."""
    if run.eval_interval % run.steps_per_call:
        raise ConfigError(f"--eval-interval {run.eval_interval}: expected a multiple of --steps-per-call "
                          f"{run.steps_per_call} (evaluations and checkpoints happen between compiled calls)")


def validate_agent(config) -> None:
    """Every hyperparameter of an algorithm config, by name (learning rates > 0, expectile in (0, 1), ...)."""
    for f in dataclasses.fields(config):
        name, value = f.name, getattr(config, f.name)
        if name.endswith("_lr"):
            check_float(name, value, _POSITIVE)
        elif name in FLOAT_RANGES:
            check_float(name, value, FLOAT_RANGES[name])
        elif name in INT_MINIMA:
            check_int(name, value, INT_MINIMA[name], optional=True)
        elif name.endswith("hidden_dims"):
            dims = tuple(value) if isinstance(value, (tuple, list)) else (value,)
            if not dims or not all(_is_int(d) and 1 <= d <= MAX_WIDTH for d in dims):
                raise ConfigError(f"{option(name)} {' '.join(map(str, dims)) or '(none)'}: expected one or "
                                  f"more layer widths, integers in [1, {MAX_WIDTH}]")
        elif isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{option(name)} {value}: expected a finite number")
