"""The ``qdot`` command: a thin layer over the importable API.

    qdot train --algo {qdot,iql,advw,bc,pbc,td3bc,cql,dt} --dataset ID_OR_PATH --seed S --steps N --workdir DIR [hyperparameters]
    qdot train --resume DIR
    qdot eval DIR [--episodes N]
    qdot data make ID [--size N] [--seed S] [--data-dir D] [--no-portable]
    qdot data info ID_OR_PATH
    qdot data list
    qdot sweep --algos qdot,iql --datasets ID,... --seeds 0,1,2 --grid alpha=1,5,20 --steps N [--ray-address A] [-- TRAIN ARGS]
    qdot table RUNS... [--out results/table]
    qdot plot {transport RUNS... | alpha SWEEP | curves RUNS... | profile RUNS...} [--out FILE.png]
    qdot export RUN [--format onnx|npz] [--out FILE]
    qdot check RUN [--convexity-tol X --hessian-tol X --ot-tol X --max-outside-frac X]

Bad input (a missing or malformed dataset, a wrong run directory) prints one ``qdot: error:`` line
naming the file, the key and what was expected, and exits with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import shlex
import sys
from pathlib import Path
from typing import Optional

import tyro

from qdot.errors import (ConfigError, DataError, QdotError, is_out_of_memory, out_of_memory_error, refuse_file_in_the_way,
                         require)

USAGE = __doc__.split("\n\n")[1]


def _tyro_message(text: str) -> str:
    """The message of a tyro usage error. tyro prints a box: a title, the message (wrapped over one
    or more lines), a rule, then help text; the message is the lines between the title and the rule."""
    rows = [ln.strip().strip("│").strip() for ln in text.splitlines()]
    rows = [r for r in rows if r]
    body: list[str] = []
    for r in rows[1:]:
        if set(r) <= set("─-╰╯╭╮ "):  # a rule (or the box's bottom edge)
            if body:
                break
            continue
        body.append(r)
    return " ".join(body) or (rows[0].strip("╭╮─- ") if rows else "invalid arguments")


def _cli(cls, args: list[str], prog: str, **kw):
    """``tyro.cli``, with a usage error (an unknown option, a value of the wrong type, a missing value)
    raised as one :class:`ConfigError` line like every other refusal, instead of tyro's multi-line box.
    ``--help`` is left to tyro."""
    if any(a in ("-h", "--help") for a in args):
        return tyro.cli(cls, args=args, prog=prog, **kw)
    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf):
            out = tyro.cli(cls, args=args, prog=prog, **kw)
    except SystemExit as err:
        if err.code in (0, None):
            sys.stderr.write(buf.getvalue())
            raise
        raise ConfigError(f"{prog}: {_tyro_message(buf.getvalue())} (see {prog} --help)") from None
    sys.stderr.write(buf.getvalue())
    return out



def _sweep_config(argv: list[str]):
    """``qdot sweep``'s config; everything after a bare ``--`` is passed to every ``qdot train``
    (tyro cannot take values that start with a dash): ``qdot sweep ... -- --eval-interval 1000``."""
    from qdot.experiments.sweep import SweepConfig

    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    cfg = _cli(SweepConfig, argv, "qdot sweep")
    cfg.train_args = tuple(cfg.train_args) + tuple(extra)
    return cfg

class _PeekParser(argparse.ArgumentParser):
    def error(self, message):  # argparse prints a usage line, then exits: one ConfigError line instead
        raise ConfigError(message.replace("argument ", "", 1))


def _peek(argv: list[str], *names: str) -> dict:
    p = _PeekParser(add_help=False)
    for n in names:
        p.add_argument(n)
    known, _ = p.parse_known_args(argv)
    return vars(known)


def _guess_domain(dataset: str, data_dir: Optional[str], env_id: Optional[str] = None) -> str:
    from qdot.data import d4rl, minari, registry

    spec = registry.resolve(dataset, data_dir)
    if dataset in registry.known_ids():  # an id; a path (even one named like an id) follows its env
        return spec.domain
    if env_id:
        return registry.domain_of_env(env_id)
    try:
        env = (d4rl.read_attrs(spec.path).get("env_id") if spec.format == "d4rl"
               else minari.read_metadata(spec.path).get("env_id"))
    except DataError:
        env = None
    # an attribute that is not a string is the loader's to refuse, naming the file and the key
    return registry.domain_of_env(env if isinstance(env, str) else None)


def parse_train(argv: list[str]):
    """Parse and validate ``qdot train`` arguments (not ``--resume``) without making anything:
    the run and agent configs and the seeds. Raises :class:`QdotError` on any bad option."""
    from qdot import agents
    from qdot.training import validate
    from qdot.training.config import DEFAULT_DATASET, RunConfig
    from qdot.training.loggers import check_backends
    from qdot.training.run import preset_config

    peek = _peek(argv, "--algo", "--dataset", "--data-dir", "--env-id")
    algo = peek["algo"] or "qdot"
    if algo not in agents.ALGORITHMS:
        raise ConfigError(f"--algo {algo}: unknown algorithm (expected one of {', '.join(agents.ALGORITHMS)})")
    dataset = peek["dataset"] or DEFAULT_DATASET
    wants_help = any(a in ("-h", "--help") for a in argv)
    domain = "locomotion" if wants_help and not peek["dataset"] else _guess_domain(dataset, peek["data_dir"],
                                                                                   peek["env_id"])
    agent_default = preset_config(algo, domain)
    args_t = dataclasses.make_dataclass("TrainArgs", [("run", RunConfig), ("agent", type(agent_default))])
    parsed = _cli(tyro.conf.OmitArgPrefixes[args_t], argv, "qdot train",
                  default=args_t(run=RunConfig(algo=algo, dataset=dataset), agent=agent_default),
                  description=f"Train an agent ({algo} hyperparameters shown, with the {domain} preset). "
                              f"`qdot train --resume DIR` continues a killed run.")
    seeds = parsed.run.seed_list()
    validate.validate_run(parsed.run, seeds)
    # the domain's evaluation protocol fills in the defaults: check them now, before a missing
    # generated dataset is made (minutes), not after
    validate.validate_resolved(parsed.run.resolved(domain))
    if domain in ("antmaze", "kitchen"):  # scored by their protocol: refuse --ref-scale dataset now
        from qdot.data import registry

        registry.scoring(domain, None, ref_scale=parsed.run.ref_scale)
    validate.validate_agent(parsed.agent)
    check_backends(parsed.run.log)
    return parsed.run, parsed.agent, seeds


def _resume_alone(argv: list[str], workdir: str) -> None:
    """``--resume DIR`` continues with the options DIR/config.json records: any other argument is
    refused rather than silently ignored."""
    others = [a for a in argv if a not in ("--resume", workdir, f"--resume={workdir}")]
    if others:
        raise ConfigError(f"--resume {workdir}: cannot be combined with {' '.join(others)} (a resumed run continues "
                          f"with the options recorded in its config.json; expected `qdot train --resume DIR` alone, "
                          f"or a new run for other options)")


def cmd_train(argv: list[str]) -> None:
    from qdot.behaviour import make
    from qdot.training.run import resume_run, train_seeds

    command = "qdot train " + " ".join(shlex.quote(a) for a in argv)
    peek = _peek(argv, "--resume")
    if peek["resume"]:
        _resume_alone(argv, peek["resume"])
        for final in resume_run(peek["resume"], command=command):
            _print_final(final)
        return
    # refuse bad options before anything is made; then make a missing generated dataset (first use)
    run, agent, seeds = parse_train(argv)
    make.ensure_dataset(run.dataset, run.data_dir, progress=run.progress)
    finals = train_seeds(run, seeds, agent, command=command, seed_layout=run.seed_layout)
    for final in finals:
        _print_final(final)
    scores = [f["normalized_score"] for f in finals if f["normalized_score"] is not None]
    if len(scores) > 1:
        import numpy as np

        print(f"mean normalized score over {len(scores)} seeds: {np.mean(scores):.1f} "
              f"± {np.std(scores, ddof=1) / np.sqrt(len(scores)):.1f} (standard error)")


def _scoring_phrase(score: Optional[dict]) -> str:
    """How a score was computed, in words: the protocol and, for locomotion, the reference scale."""
    from qdot.data import registry

    return registry.describe_scoring(score) if isinstance(score, dict) else ""


def _print_final(final: dict) -> None:
    score = final["normalized_score"]
    needs = (final.get("score") or {}).get("needs")
    score_s = (f"n/a (needs {needs})" if needs else "n/a (no reference returns)") if score is None else f"{score:.1f}"
    if score is not None and final.get("data_normalized_return") is not None:
        score_s += f" (the data's own: {final['data_normalized_return']:.1f})"
    how = _scoring_phrase(final.get("score"))
    print(f"{final['algo']} on {final['dataset']} (seed {final['seed']}, {final['steps']} steps): "
          f"normalized score {score_s}, return {final['return']:.1f}" + (f" [{how}]" if how else ""))


@dataclasses.dataclass
class EvalArgs:
    workdir: tyro.conf.Positional[str]
    """Run directory to re-evaluate."""
    episodes: Optional[int] = None
    """Episodes (default: the run's eval_episodes)."""


def cmd_eval(argv: list[str]) -> None:
    from qdot.training.api import evaluate_run

    a = _cli(EvalArgs, argv, "qdot eval")
    out = evaluate_run(a.workdir, a.episodes)
    score = out.get("normalized_score")
    print(json.dumps(out))
    how = _scoring_phrase(out.get("score"))
    if score is not None:
        print(f"step {out['step']}: normalized score {score:.1f} ± {out['normalized_score_stderr']:.1f} "
              f"over {out['episodes']} episodes (return {out['return']:.1f})" + (f" [{how}]" if how else ""))


@dataclasses.dataclass
class MakeArgs:
    dataset: tyro.conf.Positional[str]
    """Generated dataset id: <env>-<kind>-v5 (recipe third, e.g. hopper-random-v5) or <env>-<kind>-d4rl-v5
    (recipe d4rl, matched to D4RL v2's statistics, e.g. hopper-medium-d4rl-v5); `qdot data list` shows them."""
    size: Optional[int] = None
    """Transitions (default: 1M, D4RL's size; at most 50M). Another size writes <id>-n<size>.hdf5."""
    seed: int = 0
    """Seed of the environment and the behaviour policy."""
    data_dir: Optional[str] = None
    """Data folder (default: $QDOT_DATA_DIR, else ~/.qdot/data)."""
    force: bool = False
    """Remake the file even if it exists."""
    format: str = "d4rl"
    """d4rl (one HDF5 file in D4RL's layout) or minari (a native Minari dataset qdot/<env>/<kind>-v0
    under $MINARI_DATASETS_PATH, else <data_dir>/minari; train on it by that id). minari-arrow: the
    same in Minari's Arrow data format (needs pyarrow)."""
    portable: bool = True
    """The d4rl recipe's medium and expert (and medium-expert) come out byte for byte the same on every
    x86-64 CPU class: its batched policy call is compiled without XLA's YNNPACK fusions, which round
    differently on AVX-512. --no-portable: what an AVX-512 machine made before (Table 1's
    halfcheetah-medium row); the same bytes elsewhere. Other recipes and kinds: the same either way.
    A cached file made the other way is refused (its note <id>.make.json says how; none: the default's):
    --force remakes it."""


@dataclasses.dataclass
class InfoArgs:
    dataset: tyro.conf.Positional[str]
    """Dataset id or path."""
    data_dir: Optional[str] = None
    """Data folder (default: $QDOT_DATA_DIR, else ~/.qdot/data)."""


#: The most transitions ``qdot data make`` collects (50x D4RL's 1M): the arrays are held in memory
#: until the file is written, and a larger size would run for days before it ran out of memory.
MAX_MAKE_SIZE = 50_000_000


def _parse_make(argv: list[str]) -> MakeArgs:
    from qdot.training.validate import MAX_SEED, check_int

    a = _cli(MakeArgs, argv, "qdot data make")
    check_int("size", a.size, 2, MAX_MAKE_SIZE, optional=True)  # s' comes from the next row: at least 2 rows
    check_int("seed", a.seed, 0, MAX_SEED)
    if a.format not in ("d4rl", "minari", "minari-arrow"):
        raise DataError(f"--format {a.format!r}: expected d4rl, minari or minari-arrow")
    return a


def cmd_data(argv: list[str]) -> None:
    from qdot.behaviour import make
    from qdot.data import registry
    from qdot.data.info import dataset_info, format_info

    if not argv or argv[0] not in ("make", "info", "list"):
        raise DataError("usage: qdot data {make ID | info ID_OR_PATH | list}")
    sub, rest = argv[0], argv[1:]
    if sub == "make":
        a = _parse_make(rest)
        if a.format == "d4rl":
            print(make.make_dataset(a.dataset, a.data_dir, seed=a.seed, size=a.size, force=a.force,
                                    portable=a.portable))
        else:
            print(make.make_minari_dataset(a.dataset, a.data_dir, seed=a.seed, size=a.size, force=a.force,
                                           data_format="arrow" if a.format == "minari-arrow" else "hdf5",
                                           portable=a.portable))
    elif sub == "info":
        a = _cli(InfoArgs, rest, "qdot data info")
        print(format_info(dataset_info(a.dataset, a.data_dir)))
    else:
        root = registry.data_dir(_peek(rest, "--data-dir")["data_dir"])
        print(f"data folder: {root}")
        for ds in registry.known_ids():
            spec = registry.resolve(ds, root)
            makeable = make.can_make(spec)
            here = "local" if spec.path.exists() else ("can be made (qdot data make)" if makeable else
                                                       ("needs a shipped behaviour policy" if spec.generated
                                                        else "absent (download the D4RL file)"))
            recipe = registry.recipe_of(ds)
            origin = f"recipe {recipe}" if recipe else ("D4RL v2 file" if ds.endswith("-v2") else "D4RL file")
            print(f"  {ds:32s} {spec.env_id or '-':24s} {origin:14s} {here}")


def cmd_sweep(argv: list[str]) -> None:
    from qdot.experiments.sweep import run_sweep

    cfg = _sweep_config(argv)

    loaded: set = set()

    def check(train_argv: list[str]) -> None:
        # every new run's arguments through qdot train's own parser and checks, and every dataset
        # that exists read once as its runs will read it, before any run starts
        from qdot.data import registry
        from qdot.data.loader import load_dataset

        workdir = train_argv[train_argv.index("--workdir") + 1]
        try:
            run, _, _ = parse_train(train_argv)
            key = (run.dataset, run.data_dir, repr(run.preprocessing), run.env_id)
            if key not in loaded and registry.resolve(run.dataset, run.data_dir).path.exists():
                load_dataset(run.dataset, run.preprocessing, run.data_dir, run.env_id, ref_scale=run.ref_scale)
            loaded.add(key)
        except QdotError as err:
            raise ConfigError(f"qdot sweep: run {workdir}: {err}") from None

    if cfg.ray_address:
        require("ray", "experiments", "qdot sweep --ray-address")
    out = run_sweep(cfg, check=check)
    print(json.dumps(out))
    if out["failed"]:
        sys.exit(1)


@dataclasses.dataclass
class TableArgs:
    runs: tyro.conf.Positional[tuple[str, ...]]
    """Run directories, or folders holding them."""
    out: str = "results/table"
    """Output path without suffix: writes .md and .tex (and <out>_rliable.md/.json)."""
    rliable: bool = True
    """Also write rliable's IQM, mean, median, optimality gap (95% stratified-bootstrap CIs) and
    P(Q-DOT > baseline) to <out>_rliable.md and <out>_rliable.json (needs qdot[experiments])."""
    reps: int = 2000
    """Bootstrap resamples of the rliable CIs."""
    bootstrap_seed: int = 0
    """Seed of the bootstrap."""


#: The most bootstrap resamples ``qdot table --reps`` takes (rliable's examples use 2,000 to 50,000).
MAX_REPS = 1_000_000


def _parse_table(argv: list[str]) -> TableArgs:
    from qdot.training.validate import check_int

    a = _cli(TableArgs, argv, "qdot table")
    check_int("reps", a.reps, 1, MAX_REPS)
    check_int("bootstrap_seed", a.bootstrap_seed, 0, 2**32 - 1)  # numpy's legacy seed range
    if Path(a.out).is_dir():
        raise ConfigError(f"--out {a.out}: is a directory (expected an output path without suffix, e.g. "
                          f"{Path(a.out) / 'table'}, which writes {Path(a.out) / 'table.md'} and .tex)")
    refuse_file_in_the_way(Path(a.out).parent, f"--out {a.out}", "a folder for the tables")
    return a


def cmd_table(argv: list[str]) -> None:
    from qdot.experiments.table import write_table

    a = _parse_table(argv)
    if a.rliable:  # before anything is written
        from qdot.experiments.stats import require_rliable

        try:
            require_rliable()
        except QdotError as err:
            raise QdotError(f"{err}; or pass --no-rliable for the tables alone") from None
    md, tex = write_table(a.runs, a.out)
    print(md.read_text())
    print(f"wrote {md} and {tex}")
    if a.rliable:
        from qdot.experiments.stats import write_rliable

        smd, sjs = write_rliable(a.runs, a.out, a.reps, a.bootstrap_seed)
        print(smd.read_text())
        print(f"wrote {smd} and {sjs}")


@dataclasses.dataclass
class PlotArgs:
    kind: tyro.conf.Positional[str]
    """transport (Q-DOT runs, one panel each), alpha (a sweep folder), curves (runs, one panel per
    dataset) or profile (rliable performance profiles over runs x datasets)."""
    runs: tyro.conf.Positional[tuple[str, ...]]
    """Run directories or folders holding them."""
    out: Optional[str] = None
    """PNG path (default: results/<kind>.png)."""


FIGURES = ("transport", "alpha", "curves", "profile")
#: What ``qdot plot --out`` may end in (matplotlib's own writers, without its optional backends).
FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff", ".webp")


def _parse_plot(argv: list[str]) -> PlotArgs:
    a = _cli(PlotArgs, argv, "qdot plot")
    if a.kind not in FIGURES:
        raise DataError(f"qdot plot {a.kind}: unknown figure (expected transport, alpha, curves or profile)")
    a.out = a.out or f"results/{a.kind}.png"  # its folder is made when the figure is written
    _check_out_file(a.out, FIGURE_SUFFIXES, "a figure file")
    return a


def _check_out_file(out: str, suffixes, what: str) -> None:
    """An ``--out`` file path: not a directory, not under a file, ending in one of ``suffixes``
    (a writer that appends its own suffix, or refuses one it does not know, would write elsewhere)."""
    path = Path(out)
    if path.is_dir():
        raise ConfigError(f"--out {out}: is a directory (expected {what} ending in {' or '.join(suffixes[:3])}"
                          f"{', ...' if len(suffixes) > 3 else ''})")
    if path.suffix.lower() not in suffixes:
        raise ConfigError(f"--out {out}: expected {what} ending in {', '.join(suffixes)}"
                          f" (found {path.suffix or 'no suffix'})")
    refuse_file_in_the_way(path.parent, f"--out {out}", "a folder for the file")


def cmd_plot(argv: list[str]) -> None:
    from qdot.experiments import plots

    a = _parse_plot(argv)
    require("matplotlib", "experiments", "qdot plot")
    figure = {"transport": plots.plot_transport, "alpha": plots.plot_alpha, "curves": plots.plot_curves,
              "profile": plots.plot_profile}[a.kind]
    path = figure(a.runs, a.out)
    print(f"wrote {path}")


@dataclasses.dataclass
class ExportArgs:
    workdir: tyro.conf.Positional[str]
    """Run directory."""
    format: str = "onnx"
    """onnx (through jax2onnx; needs qdot[export]) or npz (weights for qdot.export.numpy_policy)."""
    out: Optional[str] = None
    """Output file (default: <run>/policy.<format>)."""


def _parse_export(argv: list[str]) -> ExportArgs:
    from qdot.export import FORMATS

    a = _cli(ExportArgs, argv, "qdot export")
    if a.format not in FORMATS:
        raise DataError(f"--format {a.format}: unknown export format (expected one of {', '.join(FORMATS)})")
    if a.out is not None:  # np.savez would append .npz to another name, and print a path it did not write
        _check_out_file(a.out, (f".{a.format}",), f"a --format {a.format} file")
    return a


def cmd_export(argv: list[str]) -> None:
    from qdot.export import export_run

    a = _parse_export(argv)
    print(f"wrote {export_run(a.workdir, a.format, a.out)}")


def cmd_check(argv: list[str]) -> None:
    from qdot.check import CheckConfig, check_run, format_report

    if not argv or argv[0].startswith("-"):
        if any(x in ("-h", "--help") for x in argv):
            tyro.cli(CheckConfig, args=["--help"], prog="qdot check RUN",
                     description="Certify a Q-DOT map on its dataset (convexity, Hessian, exact OT); exit 1 on failure.")
        raise DataError("usage: qdot check RUN [options] (qdot check --help)")
    cfg = _cli(CheckConfig, argv[1:], "qdot check RUN")
    out = check_run(argv[0], cfg)
    print(format_report(out))
    if not out["passed"]:
        sys.exit(1)


# ---------------------------------------------------------------- dry parse (the docs' CLI examples)

#: A known id per domain, parsed in place of a dataset that is not on this machine (dry_parse only).
_STAND_IN_DATASET = {"locomotion": "hopper-medium-v5", "antmaze": "antmaze-umaze-v2", "kitchen": "kitchen-partial-v0"}


def _dry_train(argv: list[str]):
    """``qdot train`` arguments through :func:`parse_train`. A ``--dataset`` that does not resolve here
    (a Minari path on another machine) is parsed as a known id of the domain its name or ``--env-id``
    suggests, and put back into the result."""
    from qdot.data import registry

    resume = _peek(argv, "--resume")["resume"]
    if resume:
        _resume_alone(argv, resume)
        return {"resume": resume}
    peek = _peek(argv, "--dataset", "--data-dir", "--env-id")
    dataset = peek["dataset"]
    if dataset is None:
        return parse_train(argv)
    try:
        registry.resolve(dataset, peek["data_dir"])
        return parse_train(argv)
    except DataError:
        pass
    stand_in = _STAND_IN_DATASET[registry.domain_of_env(peek["env_id"] or dataset)]
    swapped = [stand_in if a == dataset and i and argv[i - 1] == "--dataset" else
               (f"--dataset={stand_in}" if a == f"--dataset={dataset}" else a) for i, a in enumerate(argv)]
    run, agent, seeds = parse_train(swapped)
    return dataclasses.replace(run, dataset=dataset), agent, seeds


def dry_parse(argv: list[str]):
    """Parse a whole ``qdot`` command line (``["train", "--algo", "iql", ...]``) with the parser and
    the option checks of that command, and run nothing: no dataset is made, no run directory or
    output file written, no training, evaluation, figure or export. Used by the docs' tests to check
    every ``qdot ...`` example. ``-h`` / ``--help`` are dropped (the rest of the line is still parsed).

    Returns the parsed options (``qdot train``: ``(RunConfig, agent config, seeds)``); raises the
    command's own :class:`QdotError` (one line naming the option) for a line the command would refuse
    before it starts."""
    argv = list(argv)
    commands = ("train", "eval", "data", "sweep", "table", "plot", "export", "check")
    if not argv or argv[0] in ("-h", "--help"):
        return "usage"
    if argv[0] not in commands:
        raise ConfigError(f"unknown command {argv[0]!r} (expected one of {', '.join(commands)})")
    name, rest = argv[0], [a for a in argv[1:] if a not in ("-h", "--help")]
    if len(rest) < len(argv) - 1 and not rest:
        return "help"
    if name == "train":
        return _dry_train(rest)
    from qdot.training.validate import check_int

    if name == "eval":
        a = _cli(EvalArgs, rest, "qdot eval")
        check_int("episodes", a.episodes, 1, optional=True)
        return a
    if name == "data":
        if not rest or rest[0] not in ("make", "info", "list"):
            raise DataError("usage: qdot data {make ID | info ID_OR_PATH | list}")
        if rest[0] == "make":
            return _parse_make(rest[1:])
        if rest[0] == "info":
            return _cli(InfoArgs, rest[1:], "qdot data info")
        p = argparse.ArgumentParser(prog="qdot data list", add_help=False)
        p.add_argument("--data-dir")
        known, unknown = p.parse_known_args(rest[1:])
        if unknown:
            raise ConfigError(f"qdot data list: unexpected arguments {' '.join(unknown)} (expected [--data-dir D])")
        return vars(known)
    if name == "sweep":
        from qdot.experiments.sweep import jobs, validate_sweep

        cfg = _sweep_config(rest)
        validate_sweep(cfg)
        for job in jobs(cfg):
            try:
                _dry_train(job.fresh_argv[1:])
            except QdotError as err:
                raise ConfigError(f"qdot sweep: run {job.workdir}: {err}") from None
        return cfg
    if name == "table":
        return _parse_table(rest)
    if name == "plot":
        return _parse_plot(rest)
    if name == "export":
        return _parse_export(rest)
    from qdot.check import CheckConfig

    if not rest or rest[0].startswith("-"):
        raise DataError("usage: qdot check RUN [options] (qdot check --help)")
    return rest[0], _cli(CheckConfig, rest[1:], "qdot check RUN")


def main(argv: Optional[list[str]] = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"train": cmd_train, "eval": cmd_eval, "data": cmd_data, "sweep": cmd_sweep,
                "table": cmd_table, "plot": cmd_plot, "export": cmd_export, "check": cmd_check}
    if argv and argv[0] in ("-h", "--help"):
        print(USAGE)
        sys.exit(0)
    if not argv or argv[0] not in commands:
        print(USAGE)
        got = f"unknown command {argv[0]!r}" if argv else "no command given"
        print(f"qdot: error: {got} (expected one of {', '.join(commands)}; qdot --help shows the usage)",
              file=sys.stderr)
        sys.exit(2)
    try:
        try:
            commands[argv[0]](argv[1:])
        except Exception as err:  # an allocation failure outside training's own handling: one line too
            if is_out_of_memory(err):
                raise out_of_memory_error(err, f"qdot {argv[0]}", "the sizes it was given") from None
            raise
    except QdotError as err:
        print("qdot: error: " + " ".join(ln.strip() for ln in str(err).splitlines() if ln.strip()),
              file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("qdot: interrupted; continue with `qdot train --resume DIR`", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
