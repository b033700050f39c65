"""Options and commands the README shows, each checked for its effect (not only accepted):
the per-domain presets and evaluation protocol, ``qdot train --help`` showing the preset,
``qdot data info`` / ``qdot data list``, the preprocessing flags of ``qdot train``, and
``qdot data make --format minari-arrow`` with its default output folder."""

import json
import re

import h5py
import numpy as np
import pytest

from conftest import write_d4rl
from qdot.cli import main, parse_train


# The paper's appendix A (Q-DOT) and IQL's appendix B, written out here rather than read from the code.
EXPECTED = {
    ("qdot", "hopper-medium-v5"): dict(expectile=0.7, alpha=20.0, beta=3.0),
    ("qdot", "antmaze-umaze-v2"): dict(expectile=0.9, alpha=20.0, beta=20.0),
    ("qdot", "kitchen-complete-v0"): dict(expectile=0.7, alpha=400.0, beta=0.5, dropout_rate=0.1),
    ("iql", "hopper-medium-v5"): dict(expectile=0.7, beta=3.0),
    ("iql", "antmaze-umaze-v2"): dict(expectile=0.9, beta=10.0),
    ("iql", "kitchen-complete-v0"): dict(expectile=0.7, beta=0.5, dropout_rate=0.1),
}


@pytest.mark.fast
@pytest.mark.parametrize("algo,dataset", sorted(EXPECTED))
def test_the_domain_preset_is_the_papers(algo, dataset, data_dir):
    _, agent, _ = parse_train(["--algo", algo, "--dataset", dataset])
    for key, value in EXPECTED[algo, dataset].items():
        assert getattr(agent, key) == value, (algo, dataset, key)
    if "kitchen" not in dataset:
        assert agent.dropout_rate in (None, 0.0)


@pytest.mark.fast
def test_an_explicit_option_overrides_the_preset(data_dir):
    _, agent, _ = parse_train(["--algo", "qdot", "--dataset", "kitchen-complete-v0", "--beta", "7", "--alpha", "3"])
    assert (agent.beta, agent.alpha, agent.dropout_rate) == (7.0, 3.0, 0.1)


@pytest.mark.fast
def test_a_file_is_given_the_preset_of_its_environment(tmp_path, data_dir):
    """A file that is not a known id takes its domain from its env_id attribute, or from --env-id."""
    p = tmp_path / "maze.hdf5"
    write_d4rl(p, n=60, obs_dim=29, act_dim=8, attrs={"env_id": "AntMaze_UMaze-v4"})
    _, agent, _ = parse_train(["--algo", "qdot", "--dataset", str(p)])
    assert (agent.expectile, agent.beta) == (0.9, 20.0)
    plain = tmp_path / "plain.hdf5"
    write_d4rl(plain, n=60)
    _, agent, _ = parse_train(["--algo", "qdot", "--dataset", str(plain), "--env-id", "FrankaKitchen-v1"])
    assert (agent.alpha, agent.beta) == (400.0, 0.5)
    _, agent, _ = parse_train(["--algo", "qdot", "--dataset", str(plain)])
    assert (agent.alpha, agent.beta) == (20.0, 3.0)


@pytest.mark.fast
def test_antmaze_evaluation_protocol_unless_given():
    from qdot.training.config import RunConfig

    r = RunConfig(dataset="antmaze-umaze-v2").resolved("antmaze")
    assert (r.eval_interval, r.eval_episodes) == (100_000, 100)
    r = RunConfig().resolved("locomotion")
    assert (r.eval_interval, r.eval_episodes) == (5000, 10)
    r = RunConfig(eval_interval=2000, eval_episodes=3, steps_per_call=5000).resolved("antmaze")
    assert (r.eval_interval, r.eval_episodes, r.steps_per_call) == (2000, 3, 2000)


@pytest.mark.fast
def test_train_help_shows_the_presets_defaults(capsys, data_dir):
    with pytest.raises(SystemExit) as e:
        main(["train", "--algo", "qdot", "--dataset", "kitchen-complete-v0", "--help"])
    assert e.value.code == 0
    out = re.sub(r"\s+", " ", capsys.readouterr().out)
    assert "kitchen preset" in out
    alpha = re.search(r"--alpha FLOAT .*?\(default: ([0-9.]+)\)", out)
    assert alpha and float(alpha.group(1)) == 400.0


@pytest.mark.fast
def test_data_info_reports_the_file_as_stored(tmp_path, capsys, data_dir):
    p = tmp_path / "h.hdf5"
    d = write_d4rl(p, n=400, episode_len=50, terminal_every=4, attrs={"env_id": "Hopper-v5"})
    main(["data", "info", str(p)])
    out = capsys.readouterr().out
    rows = dict(re.findall(r"│\s*(\w+)\s*│\s*(\S+)\s*│", out))
    # By hand, as D4RL's qlearning_dataset: row i pairs with row i+1; time-out rows and the last row go.
    keep = [i for i in range(399) if not d["timeouts"][i]]
    ends = np.flatnonzero(d["terminals"] | d["timeouts"])
    returns = [d["rewards"][[i for i in keep if lo <= i <= hi]].sum() for lo, hi in
               zip(np.r_[0, ends[:-1] + 1], ends)]
    assert int(rows["transitions"]) == len(keep) == 393
    assert int(rows["episodes"]) == 8
    assert int(rows["terminals"]) == int(d["terminals"].sum()) == 2
    assert int(rows["timeouts"]) == int(d["timeouts"].sum()) == 6
    assert float(rows["return_mean"]) == pytest.approx(np.mean(returns), rel=1e-3)
    assert float(rows["act_max"]) == pytest.approx(d["actions"].max(), rel=1e-3)  # not clipped


@pytest.mark.fast
def test_data_list_says_which_files_are_here(tmp_path, capsys):
    root = tmp_path / "root"
    (root / "generated").mkdir(parents=True)
    write_d4rl(root / "generated" / "hopper-medium-v5.hdf5", n=20)
    main(["data", "list", "--data-dir", str(root)])
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"data folder: {root}"
    state = {ln.split()[0]: ln for ln in out.splitlines()[1:]}
    assert state["hopper-medium-v5"].endswith("local")
    assert state["hopper-random-v5"].endswith("can be made (qdot data make)")
    assert state["antmaze-umaze-v2"].endswith("absent (download the D4RL file)")
    assert "Hopper-v5" in state["hopper-medium-v5"]


@pytest.mark.fast
def test_preprocessing_flags_reach_the_training_data(tmp_path, data_dir):
    from qdot.training.run import open_dataset

    p = tmp_path / "h.hdf5"
    d = write_d4rl(p, n=200, episode_len=50, attrs={"env_id": "Hopper-v5"})
    base = ["--dataset", str(p)]
    t = open_dataset(parse_train(base)[0]).transitions
    assert len(t) == 199 - 3  # time-outs at rows 49, 99, 149 dropped, the last row has no successor

    # kept time-outs pair with the next episode's first row, so the rows form one trajectory: no scaling
    run = parse_train(base + ["--no-drop-timeouts", "--reward-transform", "none"])[0]
    np.testing.assert_array_equal(open_dataset(run).transitions.rewards, d["rewards"][:199])

    raw = open_dataset(parse_train(base + ["--reward-transform", "none"])[0]).transitions
    keep = [i for i in range(199) if not d["timeouts"][i]]
    np.testing.assert_array_equal(raw.rewards, d["rewards"][keep])
    # the locomotion default: r * 1000 / (max return - min return) over the trajectories (IQL)
    rets = [raw.rewards[a:b].sum() for a, b in ((0, 49), (49, 98), (98, 147), (147, 196))]
    np.testing.assert_allclose(t.rewards, raw.rewards * 1000 / (max(rets) - min(rets)), rtol=1e-5)

    clipped = open_dataset(parse_train(base + ["--clip-actions", "0.5"])[0]).transitions
    np.testing.assert_array_equal(clipped.actions, np.clip(d["actions"][keep], -0.5, 0.5))
    unclipped = open_dataset(parse_train(base + ["--clip-actions", "None"])[0]).transitions
    np.testing.assert_array_equal(unclipped.actions, d["actions"][keep])

    stored = open_dataset(parse_train(base + ["--no-next-obs-from-next-row"])[0]).transitions
    np.testing.assert_array_equal(stored.next_observations, d["next_observations"][keep])
    np.testing.assert_array_equal(t.next_observations, d["observations"][[i + 1 for i in keep]])


@pytest.mark.fast
def test_the_reward_transform_defaults_to_each_algorithms_own(tmp_path, data_dir, capsys):
    """--reward-transform default is the algorithm's reference code's: TD3+BC and CQL train on raw
    locomotion rewards, the IQL family on IQL's scaled ones. config.json records the recipe, and a run
    recorded with ``auto`` (before the default existed) reads back ``auto``."""
    from qdot.training.config import RunConfig
    from qdot.training.rundir import run_config_from_dict
    from qdot.training.run import open_dataset

    p = tmp_path / "h.hdf5"
    d = write_d4rl(p, n=200, episode_len=50, attrs={"env_id": "Hopper-v5"})
    keep = [i for i in range(199) if not d["timeouts"][i]]
    raw = d["rewards"][keep]
    rets = [raw[a:b].sum() for a, b in ((0, 49), (49, 98), (98, 147), (147, 196))]
    scaled = raw * 1000 / (max(rets) - min(rets))
    expected = {"td3bc": ("td3bc", raw), "cql": ("cql", raw), "iql": ("auto", scaled), "qdot": ("auto", scaled),
                "advw": ("auto", scaled)}
    for algo, (recipe, rewards) in expected.items():
        run = parse_train(["--algo", algo, "--dataset", str(p)])[0]
        assert run.preprocessing.reward_transform == recipe, algo
        np.testing.assert_allclose(open_dataset(run).transitions.rewards, rewards, rtol=1e-5, err_msg=algo)
        assert RunConfig(algo=algo).preprocessing.reward_transform == recipe  # the Python API: the same
    forced = parse_train(["--algo", "cql", "--dataset", str(p), "--reward-transform", "auto"])[0]
    np.testing.assert_allclose(open_dataset(forced).transitions.rewards, scaled, rtol=1e-5)
    named = parse_train(["--algo", "cql", "--dataset", str(p), "--reward-transform", "default"])[0]
    assert named.preprocessing.reward_transform == "cql"
    with pytest.raises(SystemExit):  # `qdot train --help` shows the algorithm's recipe as the default
        main(["train", "--algo", "cql", "--dataset", str(p), "--help"])
    assert re.search(r"\(default:\s+cql\)", capsys.readouterr().out)
    old = run_config_from_dict({"algo": "td3bc", "dataset": str(p), "preprocessing": {"reward_transform": "auto"}})
    assert old.preprocessing.reward_transform == "auto"
    np.testing.assert_allclose(open_dataset(old).transitions.rewards, scaled, rtol=1e-5)


@pytest.mark.slow
def test_data_make_minari_arrow_into_the_data_folder(tmp_path, monkeypatch, capsys):
    """--format minari-arrow writes Minari's Arrow format; with no $MINARI_DATASETS_PATH the dataset
    goes to <data_dir>/minari, where `qdot train` finds it by id."""
    pytest.importorskip("pyarrow")
    from minari.dataset.minari_storage import MinariStorage

    from qdot.data import load_dataset

    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    data = tmp_path / "data"
    main(["data", "make", "hopper-random-v5", "--size", "300", "--data-dir", str(data), "--format", "minari-arrow"])
    path = data / "minari" / "qdot" / "hopper" / "random-n300-v0"
    assert capsys.readouterr().out.strip() == str(path)
    meta = json.loads((path / "data" / "metadata.json").read_text())
    assert meta["data_format"] == "arrow"
    # the evaluation environment is stored as the collecting one (Minari's D4RL ports do the same)
    assert meta["eval_env_spec"] == meta["env_spec"] and json.loads(meta["env_spec"])["id"] == "Hopper-v5"
    storage = MinariStorage.read(path / "data")
    actions = np.concatenate([ep["actions"] for ep in storage.get_episodes(range(storage.total_episodes))])
    with h5py.File(data / "generated" / "hopper-random-v5-n300.hdf5", "r") as f:
        np.testing.assert_array_equal(actions, f["actions"][()])
    ds = load_dataset("qdot/hopper/random-n300-v0", data_dir=str(data), check_env=False)
    assert ds.env_id == "Hopper-v5" and len(ds.transitions) > 0


@pytest.mark.slow
def test_batch_size_is_the_minibatch_the_update_sees(tmp_path, monkeypatch, data_dir):
    from qdot.training import loop

    seen = []
    sample = loop.sample_batch

    def spy(data, key, batch_size):
        batch = sample(data, key, batch_size)
        seen.append({k: v.shape[0] for k, v in batch.items()})
        return batch

    monkeypatch.setattr(loop, "sample_batch", spy)
    p = tmp_path / "h.hdf5"
    write_d4rl(p, n=300, attrs={"env_id": "Hopper-v5"})
    main(["train", "--algo", "bc", "--dataset", str(p), "--batch-size", "24", "--steps", "10", "--eval-interval", "10",
          "--steps-per-call", "10", "--eval-episodes", "1", "--hidden-dims", "8", "8", "--workdir", str(tmp_path / "w"),
          "--no-progress"])
    assert seen and all(set(s.values()) == {24} for s in seen)
    assert json.loads((tmp_path / "w" / "config.json").read_text())["run"]["batch_size"] == 24


@pytest.mark.fast
@pytest.mark.parametrize("flag,kind", [([], "icnn"), (["--psi", "picnn"], "picnn")])
def test_psi_option_chooses_the_potential_that_is_built(flag, kind, monkeypatch, data_dir):
    """--psi reaches the agent's constructor: the potential built is the one asked for (the
    potentials themselves are tested in tests/networks/test_potentials.py)."""
    from qdot import agents
    from qdot.agents import qdot as qdot_agent
    from qdot.networks.potentials import ICNNPotential, PICNNPotential, make_potential

    built = []

    class Stop(Exception):
        pass

    def spy(*a, **k):
        built.append(make_potential(*a, **k))
        raise Stop

    monkeypatch.setattr(qdot_agent, "make_potential", spy)
    _, cfg, _ = parse_train(["--algo", "qdot", *flag, "--psi-hidden-dims", "8", "8"])
    with pytest.raises(Stop):
        agents.get("qdot").create(cfg, 11, 3, 0, 10)
    assert isinstance(built[0], {"icnn": ICNNPotential, "picnn": PICNNPotential}[kind])


@pytest.mark.fast
def test_eval_interval_is_checked_before_a_dataset_is_made(tmp_path, data_dir, monkeypatch, capsys):
    """--eval-interval must be a multiple of --steps-per-call, with the domain's default interval
    filled in; `qdot train` refuses it before making a missing generated dataset (minutes), not after."""
    from qdot.behaviour import make
    from qdot.errors import ConfigError

    made = []
    monkeypatch.setattr(make, "ensure_dataset", lambda *a, **k: made.append(a))
    with pytest.raises(SystemExit) as e:
        main(["train", "--steps", "10", "--eval-interval", "3", "--steps-per-call", "2", "--workdir", str(tmp_path / "w")])
    assert e.value.code == 2
    assert "--eval-interval 3: expected a multiple of --steps-per-call 2" in capsys.readouterr().err
    # the defaults: 5,000 on locomotion and 100,000 on antmaze; 4,000 divides the second only after min()
    with pytest.raises(ConfigError, match="--eval-interval 5000: expected a multiple of --steps-per-call 3000"):
        parse_train(["--steps-per-call", "3000"])
    with pytest.raises(ConfigError, match="--eval-interval 100000: expected a multiple of --steps-per-call 3000"):
        parse_train(["--dataset", "antmaze-umaze-v2", "--steps-per-call", "3000"])
    parse_train(["--dataset", "antmaze-umaze-v2", "--steps-per-call", "4000"])
    parse_train(["--steps-per-call", "7000"])  # more than the interval: one call per evaluation
    assert not made and not (tmp_path / "w").exists()


@pytest.mark.fast
def test_minari_arrow_without_pyarrow_is_one_error_before_anything_is_made(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow now raises ImportError
    with pytest.raises(SystemExit) as e:
        main(["data", "make", "hopper-random-v5", "--size", "300", "--data-dir", str(tmp_path / "d"),
              "--format", "minari-arrow"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("qdot: error: --format minari-arrow: Minari's Arrow data format needs the 'pyarrow' package")
    assert len(err.splitlines()) == 1 and not (tmp_path / "d").exists()


@pytest.mark.fast
def test_table_without_rliable_says_so_before_writing(tmp_path, monkeypatch, capsys):
    import sys

    run = tmp_path / "runs" / "bc" / "s0"
    run.mkdir(parents=True)
    monkeypatch.setitem(sys.modules, "rliable", None)
    monkeypatch.setitem(sys.modules, "rliable.library", None)
    with pytest.raises(SystemExit) as e:
        main(["table", str(tmp_path / "runs"), "--out", str(tmp_path / "out" / "t")])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "the Python package 'rliable'" in err and err.endswith("or pass --no-rliable for the tables alone")
    assert not (tmp_path / "out").exists()
