"""The malformed-input corpus, through the installed ``qdot`` command: every case ends in exactly one
``qdot: error:`` line on stderr that names the file or option and the key, exit status 2, no
traceback, and no run directory left behind.

All cases run in one subprocess (``cli_driver.py`` runs the installed console script once per case,
so jax is imported once); the cases that need a process of their own (a missing optional package, a
run that trains) start the ``qdot`` executable itself. tyro's usage errors (an unknown option, a
value of the wrong type) are one ``qdot: error:`` line too, and so are bad ``qdot sweep`` arguments,
refused before any run directory is made."""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import write_d4rl

QDOT = str(Path(sys.executable).with_name("qdot"))
DRIVER = str(Path(__file__).with_name("cli_driver.py"))
TIMEOUT = 900


def _rewrite(path: Path, **changes):
    """Rewrite a D4RL file with some arrays replaced (value None deletes the key)."""
    with h5py.File(path, "r+") as f:
        for key, value in changes.items():
            if key in f:
                del f[key]
            if value is not None:
                if callable(value):
                    value(f, key)
                else:
                    f.create_dataset(key, data=value)


def _file(tmp: Path, name: str, n: int = 100, **changes) -> Path:
    p = tmp / f"{name}.hdf5"
    write_d4rl(p, n=n)
    _rewrite(p, **changes)
    return p


def _damaged_header(tmp: Path) -> Path:
    """A file that opens, whose 'observations' object header fails its checksum."""
    src = tmp / "hdr-src.hdf5"
    data = write_d4rl(src, n=100)
    p = tmp / "damaged-header.hdf5"
    with h5py.File(p, "w", libver="latest") as f:  # v2 object headers: "OHDR" + checksum
        for k in ("observations", "actions", "rewards", "terminals", "timeouts"):
            f.create_dataset(k, data=data[k])
    b = bytearray(p.read_bytes())
    headers = [i for i in range(len(b) - 4) if b[i:i + 4] == b"OHDR"]
    off = headers[1]  # headers[0] is the root group; then the datasets in creation order
    b[off + 8:off + 12] = b"\xff\xff\xff\xff"
    p.write_bytes(bytes(b))
    return p


def _fake_run(tmp: Path, dataset: Path) -> Path:
    """A run directory as `qdot train` writes it (config.json, a step-0 checkpoint), made in-process."""
    from qdot.data.loader import load_dataset
    from qdot.training import checkpoint, run as run_mod
    from qdot.training.config import RunConfig

    rc = RunConfig(algo="iql", dataset=str(dataset), env_id="Hopper-v5", steps=10, eval_interval=10,
                   eval_episodes=1, steps_per_call=10, progress=False, workdir=str(tmp / "run"))
    ds = load_dataset(str(dataset), rc.preprocessing, env_id="Hopper-v5")
    cfg = run_mod.preset_config("iql", "locomotion", hidden_dims=(8, 8))
    rc = rc.resolved(ds.domain)
    w = run_mod._prepare_workdir(rc, cfg, ds, False, "test")
    checkpoint.save(w, run_mod._make_run_state(rc, cfg, ds, ds.transitions))
    return w


def _copy_run(src: Path, dst: Path, **files) -> Path:
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    for name, content in files.items():
        (dst / name.replace("_", ".")).write_bytes(content)
    return dst


def _train(dataset, workdir, *extra, algo="iql"):
    return ["train", "--algo", algo, "--dataset", str(dataset), "--env-id", "Hopper-v5", "--steps", "10",
            "--eval-interval", "10", "--steps-per-call", "10", "--eval-episodes", "1", "--no-progress",
            "--hidden-dims", "8", "8", "--workdir", str(workdir), *extra]


def _corpus(tmp: Path) -> dict:
    """name -> (class, argv, needles that the error line must contain, paths that must not appear)."""
    cases = {}
    ok = tmp / "ok.hdf5"
    write_d4rl(ok, n=200)

    def data_case(cls, name, path, needles, **kw):
        w = tmp / f"w-{name}"
        cases[name] = (cls, _train(path, w), [str(path), *needles], [w])

    def arg_case(cls, name, extra, needles, algo="iql"):
        w = tmp / f"w-{name}"
        cases[name] = (cls, _train(ok, w, *extra, algo=algo), needles, [w])

    rng = np.random.default_rng(0)
    # -- wrong dtypes (accepted silently before) --
    data_case("dtype", "int_observations", _file(tmp, "int-obs", observations=rng.integers(0, 5, (100, 11))),
              ["'observations'", "floating-point", "int"])
    data_case("dtype", "byte_rewards", _file(tmp, "byte-rewards", rewards=np.array([b"1.0"] * 100)),
              ["'rewards'", "floating-point", "byte strings"])
    data_case("dtype", "string_terminals", _file(tmp, "str-terminals", terminals=np.array([b"no"] * 100)),
              ["'terminals'", "0/1"])
    # -- flags that are not exactly 0/1 --
    for name, value in (("half", 0.5), ("two", 2), ("minus_one", -1)):
        t = np.zeros(100, np.float32 if name == "half" else np.int64)
        t[7] = value
        data_case("flags", f"terminals_{name}", _file(tmp, f"term-{name}", terminals=t), ["'terminals'", "0/1", "row 7"])
    t = np.zeros(100)
    t[3] = np.nan
    data_case("flags", "timeouts_nan", _file(tmp, "timeouts-nan", timeouts=t), ["'timeouts'", "0/1"])
    # -- actions outside the action box --
    a = rng.uniform(-1, 1, (100, 3)).astype(np.float32)
    a[5, 1] = 50.0
    data_case("actions", "actions_50", _file(tmp, "act-50", actions=a), ["'actions'", "action box", "Hopper-v5", "50"])
    a = rng.uniform(-1, 1, (100, 3)).astype(np.float32)
    a[9, 0] = -50.0
    data_case("actions", "actions_minus_50", _file(tmp, "act-m50", actions=a), ["'actions'", "action box", "-50"])
    # -- damaged or implausible files (tracebacks before) --
    data_case("damaged", "damaged_header", _damaged_header(tmp), ["'observations'", "damaged"])
    data_case("damaged", "declared_2_40_rows", _file(
        tmp, "huge", observations=lambda f, k: f.create_dataset(k, shape=(2 ** 40, 11), dtype="f4")),
        ["'observations'", "declares shape", "stored"])
    p = tmp / "truncated.hdf5"
    write_d4rl(p, n=3000)
    p.write_bytes(p.read_bytes()[: p.stat().st_size * 2 // 3])
    data_case("damaged", "truncated", p, ["truncated"])
    p = tmp / "not-hdf5.hdf5"
    p.write_text("observations,actions\n1,2\n")
    data_case("damaged", "not_hdf5", p, ["not a readable HDF5 file"])
    p = tmp / "a-directory.hdf5"
    p.mkdir()
    data_case("damaged", "directory", p, ["is a directory"])
    # -- shapes, lengths, keys, values --
    data_case("shape", "rewards_2d", _file(tmp, "rew-2d", rewards=np.zeros((100, 2), np.float32)),
              ["'rewards'", "1-d", "(100, 2)"])
    data_case("shape", "observations_1d", _file(tmp, "obs-1d", observations=np.zeros(100, np.float32)),
              ["'observations'", "2-d"])
    data_case("shape", "timeouts_short", _file(tmp, "to-short", timeouts=np.zeros(90, bool)),
              ["'timeouts'", "expected 100 rows", "found 90"])
    data_case("shape", "actions_no_columns", _file(tmp, "act-0", actions=np.zeros((100, 0), np.float32)),
              ["'actions'", "at least 1 column"])
    data_case("shape", "missing_terminals", _file(tmp, "no-term", terminals=None), ["'terminals'", "missing"])
    data_case("shape", "group_observations", _file(
        tmp, "grp", observations=lambda f, k: f.create_group(k)), ["'observations'", "group"])
    data_case("shape", "one_row", _file(tmp, "one-row", n=1), ["'observations'", "at least 2", "next row"])
    p = tmp / "empty.hdf5"
    with h5py.File(p, "w") as f:
        for k, shape in {"observations": (0, 11), "actions": (0, 3), "rewards": (0,), "terminals": (0,)}.items():
            f.create_dataset(k, data=np.zeros(shape, np.float32))
    data_case("shape", "empty", p, ["'observations'", "empty"])
    nxt = rng.normal(size=(100, 11)).astype(np.float32)
    nxt[4, 4] = np.nan
    data_case("values", "nan_next_observations", _file(tmp, "nan-next", next_observations=nxt),
              ["'next_observations'", "finite", "row 4"])
    data_case("values", "float64_beyond_float32", _file(
        tmp, "big-obs", observations=np.full((100, 11), 1e300)), ["'observations'", "float32"])
    # -- options (accepted silently or tracebacks before) --
    arg_case("options", "steps_0", ["--steps", "0"], ["--steps 0", "integer in [1, 2147483647]"])
    arg_case("options", "steps_minus_5", ["--steps=-5"], ["--steps -5", "integer in [1, 2147483647]"])
    # past int32 (optax's step counts) and past int64: refused, not started
    arg_case("options", "steps_2_31", ["--steps", "2147483648"], ["--steps 2147483648", "integer in [1, 2147483647]"])
    arg_case("options", "steps_1e20", ["--steps", "99999999999999999999"], ["--steps 99999999999999999999"])
    arg_case("options", "batch_size_0", ["--batch-size", "0"], ["--batch-size 0"])
    arg_case("options", "seeds_comma", ["--seeds", ","], ["--seeds", "comma-separated integers"])
    arg_case("options", "seeds_duplicate", ["--seeds", "0,0"], ["--seeds 0,0", "seed 0", "more than once"])
    # 3,000 seeds compiled into one program: no end in sight before
    arg_case("options", "seeds_too_many", ["--seeds", ",".join(map(str, range(65)))], ["--seeds: 65 seeds", "at most 64"])
    arg_case("options", "eval_episodes_0", ["--eval-episodes", "0"], ["--eval-episodes 0"])
    assert "eval_episodes_0" in cases
    arg_case("options", "alpha_negative", ["--alpha=-1"], ["--alpha -1", ">= 0"], algo="qdot")
    arg_case("options", "expectile_1", ["--expectile", "1"], ["--expectile 1", "(0, 1)"])
    arg_case("options", "discount_0", ["--discount", "0"], ["--discount 0", "(0, 1]"])
    arg_case("options", "actor_lr_nan", ["--actor-lr", "nan"], ["--actor-lr nan", "> 0"])
    arg_case("options", "eval_interval_not_multiple", ["--eval-interval", "15", "--steps-per-call", "10"],
             ["--eval-interval 15", "--steps-per-call 10", "multiple"])
    arg_case("options", "steps_per_call_0", ["--steps-per-call", "0"], ["--steps-per-call 0"])
    arg_case("options", "eval_workers_negative", ["--eval-workers=-1"], ["--eval-workers -1", "[0, 1024]"])
    arg_case("options", "hidden_dims_0", ["--hidden-dims", "0"], ["--hidden-dims 0"])
    arg_case("options", "unknown_env", ["--env-id", "NoSuchEnv-v0"],
             ["--env-id: environment 'NoSuchEnv-v0' cannot be created"])
    p = _file(tmp, "env-attr-unknown")
    with h5py.File(p, "r+") as f:
        f.attrs["env_id"] = "NoSuchEnv-v9"
    w = tmp / "w-env-attr"
    argv = _train(p, w)
    del argv[argv.index("--env-id"):argv.index("--env-id") + 2]  # the id comes from the file
    cases["env_id_attribute_unknown"] = (
        "values", argv, [f"{p}: root attribute 'env_id': environment 'NoSuchEnv-v9' cannot be created"], [w])
    for name, value in (("int", 5), ("array", np.array([1, 2]))):  # not a string: a traceback before
        p = _file(tmp, f"env-attr-{name}")
        with h5py.File(p, "r+") as f:
            f.attrs["env_id"] = value
        w = tmp / f"w-env-attr-{name}"
        argv = _train(p, w)
        del argv[argv.index("--env-id"):argv.index("--env-id") + 2]
        cases[f"env_id_attribute_{name}"] = (
            "values", argv, [f"{p}: root attribute 'env_id': expected a Gymnasium environment id (a string)"], [w])
    arg_case("options", "unknown_algo", ["--algo", "nope"], ["--algo nope", "unknown algorithm"])
    arg_case("options", "log_unknown_backend", ["--log", "jsonl,bogus"], ["--log jsonl,bogus", "unknown backend bogus"])
    # -- run directories --
    afile = tmp / "a-file"
    afile.write_text("x")
    cases["workdir_is_file"] = ("rundir", _train(ok, afile), ["--workdir", str(afile), "is a file"], [])
    cases["workdir_under_file"] = ("rundir", _train(ok, afile / "sub"), ["--workdir", str(afile), "is a file"],
                                   [afile / "sub"])
    notrun = tmp / "not-a-run"
    notrun.mkdir()
    cases["resume_not_a_run"] = ("rundir", ["train", "--resume", str(notrun)],
                                 [str(notrun / "config.json"), "file not found"], [])
    run = _fake_run(tmp, ok)
    ckpt = (run / "checkpoint.msgpack").read_bytes()
    bad_json = _copy_run(run, tmp / "bad-json", config_json=b'{"algo": "iql", "run": ')
    cases["resume_config_not_json"] = ("rundir", ["train", "--resume", str(bad_json)],
                                       [str(bad_json / "config.json"), "not valid JSON"], [])
    no_key = _copy_run(run, tmp / "no-key", config_json=b'{"algo": "iql"}')
    cases["eval_config_missing_key"] = ("rundir", ["eval", str(no_key)],
                                        [str(no_key / "config.json"), "'run'", "missing"], [])
    cfg = json.loads((run / "config.json").read_text())
    cfg["run"]["steps"] = "abc"
    bad_value = _copy_run(run, tmp / "bad-value", config_json=json.dumps(cfg).encode())
    cases["eval_config_bad_value"] = ("rundir", ["eval", str(bad_value)],
                                      [str(bad_value / "config.json"), "--steps abc"], [])
    cfg = json.loads((run / "config.json").read_text())
    cfg["data"]["env_id"] = "NoSuchEnv-v9"
    bad_env = _copy_run(run, tmp / "bad-env", config_json=json.dumps(cfg).encode())
    cases["eval_config_unknown_env"] = ("rundir", ["eval", str(bad_env)],
                                        [f"{bad_env / 'config.json'}: key 'data.env_id': environment 'NoSuchEnv-v9'"
                                         " cannot be created"], [])
    bad_final = _copy_run(run, tmp / "bad-final", final_json=b'{"normalized_score": ')
    cases["table_final_not_json"] = ("rundir", ["table", str(bad_final), "--out", str(tmp / "tab2" / "t")],
                                     [str(bad_final / "final.json"), "not valid JSON"], [tmp / "tab2"])
    bad_evals = _copy_run(run, tmp / "bad-evals", final_json=b"{}", evaluations_jsonl=b'{"step": 10}\nnot json\n')
    cases["plot_evaluations_damaged"] = ("rundir", ["plot", "curves", str(bad_evals), "--out", str(tmp / "f2" / "c.png")],
                                         [str(bad_evals / "evaluations.jsonl"), "line 2"], [tmp / "f2"])
    trunc = _copy_run(run, tmp / "trunc", checkpoint_msgpack=ckpt[: len(ckpt) // 2])
    cases["resume_truncated_checkpoint"] = ("checkpoint", ["train", "--resume", str(trunc)],
                                            [str(trunc / "checkpoint.msgpack"), "truncated"], [])
    cases["eval_truncated_checkpoint"] = ("checkpoint", ["eval", str(trunc)],
                                          [str(trunc / "checkpoint.msgpack"), "truncated"], [])
    cases["eval_cmd_episodes_0"] = ("checkpoint", ["eval", str(run), "--episodes", "0"], ["--episodes 0"], [])
    # --resume takes the run's recorded options: another option was silently ignored before
    cases["resume_with_other_options"] = ("rundir", ["train", "--resume", str(run), "--steps", "20"],
                                          [f"--resume {run}", "cannot be combined with --steps 20"], [])
    cases["resume_without_a_value"] = ("rundir", ["train", "--resume"], ["--resume", "expected one argument"], [])
    # -- tyro's usage errors: one line too (a box of several lines before) --
    arg_case("usage", "steps_not_a_number", ["--steps", "abc"], ["qdot train", "--steps", "abc"])
    arg_case("usage", "unknown_option", ["--no-such-option", "1"], ["qdot train", "--no-such-option"])
    arg_case("usage", "alpha_for_iql", ["--alpha", "5"], ["qdot train", "--alpha"])
    arg_case("usage", "invalid_choice", ["--reward-transform", "bogus"],
             ["--reward-transform", "'bogus'", "Expected one of", "locomotion"])
    cases["eval_episodes_not_a_number"] = ("usage", ["eval", str(tmp / "run"), "--episodes", "x"],
                                           ["qdot eval", "--episodes"], [])

    # -- sweeps: refused before any run directory is made (accepted, or one failure per run, before) --
    def sweep_case(name, extra, needles, dataset=ok, root=None):
        r = root or tmp / f"sweep-{name}"
        cases[name] = ("sweep", ["sweep", "--algos", "qdot", "--datasets", str(dataset), "--seeds", "0", "--steps",
                                 "10", "--root", str(r), *extra], needles, [r])

    sweep_case("sweep_seeds_not_int", ["--seeds", "a"], ["--seeds 'a'", "integers"])
    sweep_case("sweep_seeds_duplicate", ["--seeds", "1,1"], ["--seeds 1,1", "more than once"])
    sweep_case("sweep_steps_0", ["--steps", "0"], ["--steps 0", "integer in [1, 2147483647]"])
    sweep_case("sweep_steps_2_31", ["--steps", "2147483648"], ["--steps 2147483648", "integer in [1, 2147483647]"])
    sweep_case("sweep_unknown_algo", ["--algos", "nope"], ["--algos nope", "unknown algorithm"])
    sweep_case("sweep_bad_layout", ["--layout", "fast"], ["--layout fast", "per_core"])
    sweep_case("sweep_workers_0", ["--workers", "0"], ["--workers 0"])
    sweep_case("sweep_cores_not_int", ["--cores", "x"], ["--cores 'x'", "CPU ids"])
    sweep_case("sweep_cores_absent", ["--cores", "4096"], ["--cores 4096", "not available"])
    sweep_case("sweep_grid_no_values", ["--grid", "alpha"], ["--grid 'alpha'", "NAME=V1,V2"])
    sweep_case("sweep_grid_sets_seed", ["--grid", "seed=1,2"], ["--grid 'seed=1,2'", "set by the sweep"])
    sweep_case("sweep_grid_bad_value", ["--grid", "alpha=-1"], ["--alpha -1", ">= 0"])
    sweep_case("sweep_grid_not_a_number", ["--grid", "beta=abc"], ["--beta", "abc"])
    sweep_case("sweep_grid_unknown_option", ["--grid", "alphaa=1"], ["--alphaa"])
    sweep_case("sweep_train_arg_unknown", ["--", "--no-such-option"], ["--no-such-option"])
    sweep_case("sweep_train_arg_workdir", ["--", "--workdir", str(tmp)], ["--workdir", "set by the sweep"])
    sweep_case("sweep_unknown_dataset", [], ["no-such-dataset-v9", "not a known dataset"], dataset="no-such-dataset-v9")
    bad_file = tmp / "sweep-not-hdf5.hdf5"
    bad_file.write_text("not hdf5")
    sweep_case("sweep_unreadable_dataset", [], [str(bad_file), "not a readable HDF5 file"], dataset=bad_file)
    sweep_case("sweep_root_under_file", [], ["--root", str(afile), "is a file"], root=afile / "sweep")
    # ray.init retried an unreachable head for minutes before
    sweep_case("sweep_ray_unreachable", ["--ray-address", "127.0.0.1:1"],
               ["--ray-address 127.0.0.1:1", "nothing answers there", "ray start --head"])
    sweep_case("sweep_ray_not_an_address", ["--ray-address", "bogus"], ["--ray-address bogus", "HOST:PORT"])
    # -- the other commands (an empty figure, a silently ignored --size 0, a traceback, before) --
    cases["plot_curves_no_runs"] = ("commands", ["plot", "curves", str(tmp / "nowhere"), "--out",
                                                 str(tmp / "figs" / "c.png")], ["nowhere", "nothing to plot"],
                                    [tmp / "figs"])
    cases["plot_alpha_no_qdot_runs"] = ("commands", ["plot", "alpha", str(notrun), "--out", str(tmp / "figs" / "a.png")],
                                        ["not-a-run", "Q-DOT"], [tmp / "figs"])
    cases["data_make_size_0"] = ("commands", ["data", "make", "hopper-random-v5", "--size", "0", "--data-dir",
                                              str(tmp / "made")], ["--size 0", "[2, 50000000]"], [tmp / "made"])
    cases["data_make_seed_negative"] = ("commands", ["data", "make", "hopper-random-v5", "--seed=-1", "--data-dir",
                                                     str(tmp / "made")], ["--seed -1"], [tmp / "made"])
    cases["table_reps_0"] = ("commands", ["table", str(run), "--reps", "0", "--out", str(tmp / "tab" / "t")],
                             ["--reps 0"], [tmp / "tab"])
    # bootstrap arrays of 10^10 rows (a numpy MemoryError before)
    cases["table_reps_10_10"] = ("commands", ["table", str(run), "--reps", "10000000000", "--out",
                                              str(tmp / "tab" / "t")], ["--reps 10000000000", "[1, 1000000]"],
                                 [tmp / "tab"])
    # a folder as --out: tables written beside it, as <folder>.md, before
    cases["table_out_is_a_directory"] = ("commands", ["table", str(run), "--out", str(notrun)],
                                         [f"--out {notrun}", "is a directory", "without suffix"], [])
    # a suffix matplotlib has no writer for (a traceback and an empty folder before), none (it wrote
    # c.png and printed c), a folder
    for name, out, needle in (("xyz", tmp / "fig-xyz" / "c.xyz", "found .xyz"),
                              ("none", tmp / "fig-none" / "c", "found no suffix"),
                              ("dir", notrun, "is a directory")):
        cases[f"plot_out_{name}"] = ("commands", ["plot", "curves", str(run), "--out", str(out)],
                                     [f"--out {out}", needle], [] if name == "dir" else [out.parent])
    cases["plot_transport_not_qdot"] = ("commands", ["plot", "transport", str(run), "--out",
                                                     str(tmp / "fig-t" / "t.png")],
                                        [str(run), "iql runs have no transport map", "Q-DOT"], [tmp / "fig-t"])
    # np.savez appends .npz to another name, and the path printed was not the one written
    cases["export_out_directory"] = ("commands", ["export", str(run), "--format", "npz", "--out", str(notrun)],
                                     [f"--out {notrun}", "is a directory"], [])
    cases["export_out_wrong_suffix"] = ("commands", ["export", str(run), "--format", "npz", "--out",
                                                     str(tmp / "exp" / "policy.onnx")],
                                        ["--out", "policy.onnx", "ending in .npz"], [tmp / "exp"])
    # folders the OS refuses to make (/proc takes no new entries, even for root): tracebacks before, and
    # data make only failed after simulating the whole dataset
    done = _copy_run(run, tmp / "finished", final_json=json.dumps({"normalized_score": 1.0, "steps": 10}).encode(),
                     evaluations_jsonl=b'{"step": 10, "normalized_score": 1.0}\n')
    cases["data_make_folder_refused"] = ("commands", ["data", "make", "hopper-random-v5", "--size", "100",
                                                      "--data-dir", "/proc/qdot-test"],
                                         ["--data-dir /proc/qdot-test", "cannot be written"], [])
    cases["table_out_folder_refused"] = ("commands", ["table", str(done), "--out", "/proc/qdot-test/t", "--no-rliable"],
                                         ["--out /proc/qdot-test/t: cannot be written"], [])
    cases["plot_out_folder_refused"] = ("commands", ["plot", "curves", str(done), "--out", "/proc/qdot-test/c.png"],
                                        ["--out /proc/qdot-test/c.png: cannot be written"], [])
    # collecting 10^12 transitions in memory ran for hours before
    cases["data_make_size_10_12"] = ("commands", ["data", "make", "hopper-random-v5", "--size", "1000000000000",
                                                  "--data-dir", str(tmp / "made")],
                                     ["--size 1000000000000", "[2, 50000000]"], [tmp / "made"])
    cases["check_negative_tolerance"] = ("commands", ["check", str(run), "--ot-tol=-1"], ["--ot-tol -1", ">= 0"], [])
    cases["check_nan_tolerance"] = ("commands", ["check", str(run), "--hessian-tol", "nan"], ["--hessian-tol nan"], [])
    cases["check_outside_frac_2"] = ("commands", ["check", str(run), "--max-outside-frac", "2"],
                                     ["--max-outside-frac 2", "[0, 1]"], [])
    cases["export_out_under_file"] = ("commands", ["export", str(run), "--format", "npz", "--out",
                                                   str(afile / "policy.npz")], ["--out", f"{afile} is a file"], [])
    w = tmp / "w-data-dir-file"
    cases["train_data_dir_is_file"] = ("commands", ["train", "--dataset", "hopper-random-v5", "--data-dir", str(afile),
                                                    "--steps", "10", "--workdir", str(w)],
                                       ["--data-dir", str(afile), "is a file"], [w])
    cases["data_make_data_dir_under_file"] = ("commands", ["data", "make", "hopper-random-v5", "--size", "100",
                                                           "--data-dir", str(afile / "sub")],
                                              ["--data-dir", "is a file"], [])
    cases["unknown_command"] = ("commands", ["tarin", "--steps", "10"], ["unknown command 'tarin'", "train"], [])
    # -- optional packages --
    cases["plot_without_matplotlib"] = ("extras", ["plot", "curves", str(run)], ["matplotlib", "qdot[experiments]"],
                                        [])
    cases["sweep_ray_without_ray"] = ("extras", ["sweep", "--algos", "iql", "--datasets", str(ok), "--seeds", "0",
                                                 "--steps", "10", "--root", str(tmp / "sweep"), "--ray-address",
                                                 "local"], ["ray", "qdot[experiments]"], [tmp / "sweep"])
    w = tmp / "w-log-tensorboard"
    cases["log_tensorboard_without_package"] = ("extras", _train(ok, w, "--log", "tensorboard"),
                                                ["--log tensorboard", "tensorboardX", "qdot[logging]"], [w])
    return cases


BLOCK = {"plot_without_matplotlib": ["matplotlib"], "sweep_ray_without_ray": ["ray"],
         "log_tensorboard_without_package": ["tensorboardX"]}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad")
    cases = _corpus(tmp)
    spec = {name: {"argv": argv, "block": BLOCK.get(name, [])} for name, (_, argv, _, _) in cases.items()}
    (tmp / "cases.json").write_text(json.dumps(spec))
    proc = subprocess.run([sys.executable, DRIVER, str(tmp / "cases.json"), str(tmp / "results.json")],
                          capture_output=True, text=True, timeout=TIMEOUT, cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return cases, json.loads((tmp / "results.json").read_text()), tmp


def _assert_refused(name, result, needles, absent):
    err = result["stderr"]
    assert "Traceback" not in err + result["stdout"], (name, err)
    assert result["code"] == 2, (name, result)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("qdot: error: "), (name, err)
    for needle in needles:
        assert needle in lines[0], (name, needle, lines[0])
    for p in absent:
        assert not Path(p).exists(), (name, f"{p} was created")


CLASSES = ["dtype", "flags", "actions", "damaged", "shape", "values", "options", "usage", "rundir", "checkpoint",
           "sweep", "commands", "extras"]


@pytest.mark.slow
@pytest.mark.parametrize("cls", CLASSES)
def test_malformed_input_is_one_clear_error(corpus, cls):
    cases, results, _ = corpus
    names = [n for n, c in cases.items() if c[0] == cls]
    assert names
    for name in names:
        _, _, needles, absent = cases[name]
        _assert_refused(name, results[name], needles, absent)


@pytest.mark.slow
def test_refused_run_leaves_existing_files_alone(corpus):
    """A workdir that is a file is neither replaced nor written to; a refused resume keeps its files."""
    cases, results, tmp = corpus
    assert (tmp / "a-file").read_text() == "x"
    assert (tmp / "trunc" / "config.json").read_bytes() == (tmp / "run" / "config.json").read_bytes()
    assert not (tmp / "trunc" / "metrics.jsonl").exists()


def _qdot(args, tmp, env=None):
    return subprocess.run([QDOT, *args], capture_output=True, text=True, timeout=TIMEOUT, cwd=tmp,
                          env={**os.environ, **(env or {})})


@pytest.mark.slow
def test_tyro_usage_errors_have_no_traceback(tmp_path):
    ok = tmp_path / "ok.hdf5"
    write_d4rl(ok, n=100)
    proc = _qdot(_train(ok, tmp_path / "w", "--steps", "abc"), tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr + proc.stdout
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("qdot: error: qdot train: Error parsing --steps"), proc.stderr
    assert not (tmp_path / "w").exists()


@pytest.mark.slow
def test_bad_file_from_the_installed_executable(tmp_path):
    """The same refusal from the real executable (its own process), without the driver."""
    p = _file(tmp_path, "int-obs", observations=np.ones((100, 11), np.int32))
    proc = _qdot(_train(p, tmp_path / "w"), tmp_path)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr
    assert lines[0].startswith(f"qdot: error: {p}: key 'observations': expected floating-point numbers")
    assert not (tmp_path / "w").exists()


@pytest.mark.slow
def test_env_id_is_used_for_a_file_without_one(tmp_path):
    """--env-id on a file with no env_id attribute: the run trains and evaluates on that environment
    (before, the option was never read and the run was refused with 'pass --env-id')."""
    p = tmp_path / "plain.hdf5"
    write_d4rl(p, n=300)
    with h5py.File(p, "r") as f:
        assert "env_id" not in f.attrs
    w = tmp_path / "run"
    proc = _qdot(_train(p, w, "--steps", "20", "--eval-interval", "20", "--steps-per-call", "20"), tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    cfg = json.loads((w / "config.json").read_text())
    final = json.loads((w / "final.json").read_text())
    assert cfg["data"]["env_id"] == final["env_id"] == "Hopper-v5"
    evals = [json.loads(x) for x in (w / "evaluations.jsonl").read_text().splitlines()]
    assert [e["step"] for e in evals] == [20] and len(evals[0]["returns"]) == 1
    assert final["steps"] == 20 and np.isfinite(final["return"])


@pytest.mark.fast
def test_env_id_overrides_the_file_and_the_registry(tmp_path, data_dir):
    from qdot.data import load_dataset

    p = tmp_path / "x.hdf5"
    write_d4rl(p, n=100, attrs={"env_id": "Walker2d-v5"})
    assert load_dataset(str(p), check_env=False).env_id == "Walker2d-v5"
    assert load_dataset(str(p), env_id="Hopper-v5", check_env=False).env_id == "Hopper-v5"
    (data_dir / "d4rl").mkdir(parents=True)
    write_d4rl(data_dir / "d4rl" / "hopper-medium-v2.hdf5", n=100)
    assert load_dataset("hopper-medium-v2", check_env=False).env_id == "Hopper-v4"
    assert load_dataset("hopper-medium-v2", env_id="Hopper-v5", check_env=False).env_id == "Hopper-v5"
