"""The d4rl recipe: its ids, the lockstep maker against Gymnasium, reproducible bytes, the choice of
snapshot by the behaviour policy's own returns, and the dataset card."""

import json
import re

import h5py
import numpy as np
import pytest

from tests.conftest import write_d4rl


# ---- ids and the list -------------------------------------------------------------------------

@pytest.mark.fast
def test_the_d4rl_ids_resolve_and_name_their_recipe(tmp_path):
    from qdot.data import registry
    from qdot.errors import DataError

    spec = registry.resolve("hopper-medium-expert-d4rl-v5", tmp_path)
    assert spec.generated and spec.env_id == "Hopper-v5" and spec.format == "d4rl"
    assert spec.path == tmp_path / "generated" / "hopper-medium-expert-d4rl-v5.hdf5"
    assert registry.recipe_of("walker2d-medium-replay-d4rl-v5") == "d4rl"
    assert registry.recipe_of("walker2d-medium-replay-v5") == "third"
    assert registry.recipe_of("walker2d-medium-replay-v2") is None
    d4rl_ids = registry.generated_ids("d4rl")
    assert len(d4rl_ids) == 15 and set(d4rl_ids) <= set(registry.known_ids())
    assert registry.generated_ids("third") == [f"{e}-{k}-v5" for e in ("hopper", "halfcheetah", "walker2d")
                                               for k in registry.LOCOMOTION_KINDS]
    with pytest.raises(DataError, match="hopper-medium-d4rl-v2: not a known dataset id"):
        registry.resolve("hopper-medium-d4rl-v2", tmp_path)


@pytest.mark.fast
def test_data_list_says_which_recipe_each_id_uses(tmp_path, capsys):
    from qdot.cli import main

    main(["data", "list", "--data-dir", str(tmp_path)])
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()[1:]}
    assert "recipe d4rl" in lines["hopper-medium-d4rl-v5"]
    assert "recipe third" in lines["hopper-medium-v5"]
    assert "D4RL v2 file" in lines["hopper-medium-v2"]
    assert lines["hopper-random-d4rl-v5"].endswith("can be made (qdot data make)")


@pytest.mark.fast
def test_a_d4rl_dataset_without_its_shipped_policy_is_one_clear_error(tmp_path):
    from qdot.behaviour import make
    from qdot.data import registry
    from qdot.errors import DataError

    assert not make.can_make(registry.resolve("hopper-expert-d4rl-v5", tmp_path), policy_root=tmp_path)
    assert make.can_make(registry.resolve("hopper-random-d4rl-v5", tmp_path), policy_root=tmp_path)
    with pytest.raises(DataError, match=r"Hopper-v5/d4rl/expert\.msgpack: file not found .*qdot\.behaviour\.choose"):
        make.make_dataset("hopper-expert-d4rl-v5", tmp_path / "data", size=10, policy_root=tmp_path)
    assert not (tmp_path / "data" / "generated").exists() or not any((tmp_path / "data" / "generated").iterdir())



@pytest.mark.fast
def test_medium_expert_without_the_expert_is_refused_before_the_medium_half_is_made(tmp_path):
    """A policy folder with the d4rl medium and without the expert (Walker2d today):
    making medium-expert must fail at once, naming the missing expert, not after simulating the medium
    half (minutes at full size)."""
    import shutil
    import time

    from qdot.behaviour import make, shipped
    from qdot.data import registry
    from qdot.errors import DataError

    root = tmp_path / "policies"
    src = shipped.policy_dir("Hopper-v5", shipped.POLICY_ROOT, "d4rl")
    dst = shipped.policy_dir("Hopper-v5", root, "d4rl")
    dst.mkdir(parents=True)
    for f in ("policies.json", "medium.msgpack", "replay_actions.npz"):
        shutil.copy(src / f, dst / f)
    spec = registry.resolve("hopper-medium-expert-d4rl-v5", tmp_path / "data")
    assert not make.can_make(spec, policy_root=root)
    t0 = time.perf_counter()
    with pytest.raises(DataError, match=r"Hopper-v5/d4rl/expert\.msgpack: file not found .*--target expert"):
        make.make_dataset("hopper-medium-expert-d4rl-v5", tmp_path / "data", size=100_000, policy_root=root)
    assert time.perf_counter() - t0 < 5  # no 100k-step medium rollout before the refusal
    gen = tmp_path / "data" / "generated"
    assert not gen.exists() or not any(gen.iterdir())  # the medium half was not made either

# ---- the choice -------------------------------------------------------------------------------

def _rec(step, score, env="hopper"):
    from qdot.behaviour import recipes

    return {"step": step, "d4rl_score": score, "return_mean": recipes.d4rl_return(env, score)}


@pytest.mark.fast
def test_the_choice_is_the_closest_candidate_inside_the_band():
    from qdot.behaviour import choose

    # hopper medium: target 44.3, band 41.3 .. 47.3
    recs = [_rec(100_000, 30.0), _rec(120_000, 41.5), _rec(140_000, 46.0), _rec(160_000, 44.0 + 6.0)]
    best, in_band = choose.pick(recs, "hopper", "medium", prefer="return")
    assert (best["step"], in_band) == (140_000, True)  # |46.0 - 44.3| = 1.7 < |41.5 - 44.3| = 2.8
    # the recipe's default: inside the band, the replay buffer closest to D4RL's (hopper 402,000 rows),
    # whatever the return; outside the band a candidate never wins on its size
    recs += [_rec(380_000, 47.2), _rec(400_000, 47.4), _rec(430_000, 41.4)]
    best, in_band = choose.pick(recs, "hopper", "medium")
    assert (best["step"], in_band) == (380_000, True)  # |380k - 402k| = 22k < |430k - 402k| = 28k; 400k is out
    # equally close in size: the return decides (target 44.3)
    best, _ = choose.pick([_rec(392_000, 46.0), _rec(412_000, 43.0)], "hopper", "medium")
    assert best["step"] == 412_000
    # halfcheetah (202,000 rows) and walker2d (302,000): their shipped mediums, 120k and 320k, are the
    # choice under both rules (measured in behaviour/<env>/d4rl_candidates.jsonl)
    assert choose.pick([_rec(100_000, 38.9, "halfcheetah"), _rec(120_000, 41.2, "halfcheetah")],
                       "halfcheetah", "medium")[0]["step"] == 120_000
    assert choose.pick([_rec(320_000, 62.0, "walker2d"), _rec(380_000, 64.7, "walker2d"),
                        _rec(460_000, 63.6, "walker2d")], "walker2d", "medium")[0]["step"] == 320_000
    with pytest.raises(Exception, match="--prefer size: expected one of replay-size, return"):
        choose.pick(recs, "hopper", "medium", prefer="size")
    # nothing inside: the closest, flagged
    best, in_band = choose.pick([_rec(1, 30.0), _rec(2, 52.0)], "hopper", "medium")
    assert (best["step"], in_band) == (2, False)  # 7.7 from the target against 14.3
    # equally close: the earlier snapshot
    best, _ = choose.pick([_rec(3, 43.3), _rec(2, 45.3)], "hopper", "medium", prefer="return")
    assert best["step"] == 2
    # expert: target 108.5 ± 5
    best, in_band = choose.pick([_rec(1, 103.0), _rec(2, 103.9)], "hopper", "expert")
    assert (best["step"], in_band) == (2, True)


@pytest.mark.fast
def test_the_measurement_stops_on_its_standard_error_or_outside_the_band():
    from qdot.behaviour import choose, recipes

    lo, hi = recipes.registry.D4RL_REF["hopper"]
    scale = (hi - lo) / 100.0  # one normalised point, in return
    rng = np.random.default_rng(0)
    # 100 episodes around the target with a standard error of ~0.3 points: stops on it
    returns = recipes.d4rl_return("hopper", 44.3) + rng.normal(0, 3.0 * scale, 100)
    s = choose.summarise("hopper", "medium", returns)
    assert s["d4rl_se"] == pytest.approx(np.std(returns, ddof=1) / 10 / scale)
    assert choose.stop_reason(s, 0.5, 500) == "standard error"
    # 20 episodes near the target: not enough to stop on the standard error
    s = choose.summarise("hopper", "medium", returns[:20])
    assert choose.stop_reason(s, 0.5, 500) is None
    # 20 episodes far outside: stops
    s = choose.summarise("hopper", "medium", returns[:20] - 15 * scale)
    assert choose.stop_reason(s, 0.5, 500) == "outside the band"
    assert choose.batch_plan(0) == 20 and choose.batch_plan(20) == 80 and choose.batch_plan(100) == choose.BATCH


# ---- the card ---------------------------------------------------------------------------------

@pytest.mark.fast
def test_the_card_counts_and_near_bound_fractions_by_hand(tmp_path, data_dir):
    from qdot.data.info import dataset_info

    p = tmp_path / "h.hdf5"
    d = write_d4rl(p, n=300, episode_len=40, terminal_every=3,
                   attrs={"env_id": "Hopper-v5", "ref_min_score": 10.0, "ref_max_score": 3010.0})
    rng = np.random.default_rng(1)
    qpos = np.zeros((300, 6), np.float32)
    qpos[:, 1] = rng.uniform(0.6, 1.4, 300)   # height; Hopper-v5's bound: z > 0.7
    qpos[:, 2] = rng.uniform(-0.25, 0.25, 300)  # torso angle; bound |angle| < 0.2
    with h5py.File(p, "a") as f:
        f["infos/qpos"][...] = qpos
    card = dataset_info(str(p))["card"]
    ends = np.flatnonzero(d["terminals"] | d["timeouts"])
    assert ends[-1] == 299
    starts = np.r_[0, ends[:-1] + 1]
    returns = np.array([d["rewards"][s:e + 1].astype(np.float64).sum() for s, e in zip(starts, ends)])
    assert card["rows"] == 300 and card["episodes"] == len(ends) == 8
    assert card["mean_episode_length"] == pytest.approx(300 / 8)
    assert card["terminals"] == int(d["terminals"].sum()) == 2 and card["timeouts"] == 6
    assert card["return_mean"] == pytest.approx(returns.mean())
    assert card["return_max"] == pytest.approx(returns.max())
    assert card["d4rl_score_mean"] == pytest.approx(100 * (returns.mean() + 20.272305) / (3234.3 + 20.272305))
    assert card["own_score_min"] == pytest.approx(100 * (returns.min() - 10.0) / 3000.0)
    z, a = qpos[:, 1].astype(np.float64), qpos[:, 2].astype(np.float64)
    near_z = z <= 0.7 * 1.1
    near_a = (a <= -0.2 + 0.02) | (a >= 0.2 - 0.02)
    assert card["near_height_bound"] == pytest.approx(near_z.mean())
    assert card["near_angle_bound"] == pytest.approx(near_a.mean())
    assert card["near_any_bound"] == pytest.approx((near_z | near_a).mean())
    assert 0 < near_z.mean() < 1 and 0 < near_a.mean() < 1


@pytest.mark.fast
def test_the_card_shows_d4rl_v2s_figures_with_their_sources(tmp_path, capsys):
    from qdot.cli import main
    from qdot.data.info import D4RL_V2, D4RL_V2_SOURCES

    root = tmp_path / "root"
    (root / "generated").mkdir(parents=True)
    write_d4rl(root / "generated" / "hopper-medium-d4rl-v5.hdf5", n=120, episode_len=30,
               attrs={"env_id": "Hopper-v5", "recipe": "d4rl", "ref_min_score": 10.0, "ref_max_score": 3000.0})
    main(["data", "info", "hopper-medium-d4rl-v5", "--data-dir", str(root)])
    out = capsys.readouterr().out
    assert "recipe d4rl" in out and "D4RL v2 (hopper-medium-v2)" in out
    fig = D4RL_V2[("hopper", "medium")]
    assert (fig["rows"], fig["episodes"], fig["return"]) == (1_000_000, 2_187, 44.3)
    row = next(ln for ln in out.splitlines() if "D4RL-scale score" in ln)
    assert "44.3 [literature]" in row
    assert "2,187 [tfds]" in next(ln for ln in out.splitlines() if "│ episodes" in ln)
    for key in ("literature", "tfds", "rows", "infos"):
        assert f"[{key}] {D4RL_V2_SOURCES[key][:30]}" in re.sub(r"\s+", " ", out)


# ---- the lockstep maker (simulator: slow) -----------------------------------------------------

def _by_hand(env_id, size, seed, action_of, limit):
    """Episodes one after the other through gym.make's environment, episode j reset with seed + j."""
    import gymnasium as gym

    env = gym.make(env_id, max_episode_steps=limit)
    out = {k: [] for k in ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts",
                           "infos/qpos", "infos/qvel")}
    j = 0
    while len(out["rewards"]) < size:
        obs, _ = env.reset(seed=seed + j)
        t, end = 0, False
        while not end and len(out["rewards"]) < size:
            a = action_of(j, t, np.asarray(obs, np.float32))
            out["infos/qpos"].append(env.unwrapped.data.qpos.copy())
            out["infos/qvel"].append(env.unwrapped.data.qvel.copy())
            nxt, r, term, trunc, _ = env.step(a)
            for k, v in (("observations", obs), ("actions", a), ("next_observations", nxt), ("rewards", r),
                         ("terminals", term), ("timeouts", trunc and not term)):
                out[k].append(v)
            obs, t, end = nxt, t + 1, term or trunc
        j += 1
    types = {"terminals": bool, "timeouts": bool}
    return {k: np.asarray(v, types.get(k, np.float32)) for k, v in out.items()}


@pytest.mark.slow
@pytest.mark.parametrize("env_id,limit,n_envs", [("Hopper-v5", 60, 3), ("Walker2d-v5", 70, 5),
                                                 ("HalfCheetah-v5", 50, 4)])
def test_lockstep_transitions_equal_gymnasiums(env_id, limit, n_envs):
    """A few hundred steps, several episodes each (terminations and time-outs), the last one cut:
    the lockstep maker (MuJoCo's unwrapped step, its own time limit) equals gym.make's environment."""
    import gymnasium as gym

    from qdot.envs import rollout

    space = gym.make(env_id).action_space
    W = np.random.default_rng(0).normal(size=(space.shape[0], space.shape[0])).astype(np.float32)

    def table(j, steps):  # a noise table per episode, as the recipe's
        return np.random.default_rng([j, 7]).uniform(-1, 1, (steps, space.shape[0])).astype(np.float32)

    # a policy that uses the observation and the noise row-wise (no batch-size dependent reduction)
    def batched(obs, z):
        return np.tanh(0.3 * obs[:, :space.shape[0]] + np.sum(z[:, :, None] * W[None], axis=1)).astype(np.float32)

    got = rollout.lockstep_transitions(env_id, batched, 300, 11, n_envs, lambda j, L: table(11 + j, L),
                                       max_episode_steps=limit)
    ref = _by_hand(env_id, 300, 11, lambda j, t, o: batched(o[None], table(11 + j, limit)[t][None])[0], limit)
    assert int(ref["terminals"].sum() + ref["timeouts"].sum()) >= 3
    for k in rollout.D4RL_KEYS:
        assert got[k].dtype == ref[k].dtype and got[k].shape == ref[k].shape, k
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
    # uniform random actions straight from the tables (policy None)
    got = rollout.lockstep_transitions(env_id, None, 200, 3, n_envs, lambda j, L: table(3 + j, L),
                                       max_episode_steps=limit)
    ref = _by_hand(env_id, 200, 3, lambda j, t, o: table(3 + j, limit)[t], limit)
    for k in rollout.D4RL_KEYS:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
    # whole episodes instead of a row budget: the first 4 episodes
    got = rollout.lockstep_transitions(env_id, None, None, 3, n_envs, lambda j, L: table(3 + j, L),
                                       max_episode_steps=limit, episodes=4)
    ends = np.flatnonzero(ref["terminals"] | ref["timeouts"])
    np.testing.assert_array_equal(got["rewards"], ref["rewards"][:ends[3] + 1])


def _fake_d4rl_policies(root, env_id="Hopper-v5"):
    """A d4rl policy folder with an untrained actor as medium and expert (for the making code only)."""
    import jax
    import jax.numpy as jnp
    from flax import serialization

    from qdot.behaviour import shipped

    actor, _ = shipped._template(env_id)
    params = actor.init(jax.random.PRNGKey(3), jnp.zeros((1, 11)))
    folder = shipped.policy_dir(env_id, root, "d4rl")
    folder.mkdir(parents=True)
    for kind in ("medium", "expert"):
        (folder / f"{kind}.msgpack").write_bytes(serialization.to_bytes(params))
    np.savez_compressed(folder / "replay_actions.npz",
                        actions=np.random.default_rng(0).uniform(-1, 1, (150, 3)).astype(np.float32))
    (folder / "policies.json").write_text(json.dumps({
        "env_id": env_id, "recipe": "d4rl", "medium_step": 20, "expert_step": 40, "replay_seed": 0,
        "random_return": 18.0, "reference_episodes": 100,
        "expert": {"step": 40, "return_deterministic": 3000.0, "reference_episodes": 100}}))
    return root


@pytest.mark.slow
def test_d4rl_datasets_are_byte_reproducible(tmp_path, monkeypatch):
    from qdot.behaviour import make, recipes

    monkeypatch.setattr(recipes, "LOCKSTEP_ENVS", 6)  # the recipe's 64 make the same kind of file, slower
    root = _fake_d4rl_policies(tmp_path / "policies")
    paths = {}
    for kind in ("random", "medium", "medium-replay", "medium-expert"):
        paths[kind] = make.make_dataset(f"hopper-{kind}-d4rl-v5", tmp_path / "a", size=250, policy_root=root)
    for kind in ("random", "medium"):  # the lockstep kinds (the others are replayed or concatenated)
        again = make.make_dataset(f"hopper-{kind}-d4rl-v5", tmp_path / "b", size=250, policy_root=root)
        assert again.read_bytes() == paths[kind].read_bytes(), kind
    with h5py.File(paths["medium"], "r") as f:
        assert len(f["rewards"]) == 250 and f.attrs["recipe"] == "d4rl" and f.attrs["lockstep_envs"] == 6
        assert bool(f["terminals"][-1] or f["timeouts"][-1])  # the last row closes its episode
        assert f.attrs["ref_min_score"] == 18.0 and f.attrs["ref_max_score"] == 3000.0
        medium = f["observations"][()]
    with h5py.File(paths["medium-expert"], "r") as f:
        assert len(f["rewards"]) == 500
        np.testing.assert_array_equal(f["observations"][:250], medium)
    with h5py.File(paths["medium-replay"], "r") as f:
        assert len(f["rewards"]) == 150  # the replayed actions, all of them
    with h5py.File(paths["random"], "r") as f:
        assert f.attrs["behaviour_policy"] == "uniform random actions"
        assert np.abs(f["actions"][()]).max() <= 1.0


@pytest.mark.fast
def test_the_portable_policy_call_is_compiled_without_ynnpack_fusions():
    """``portable`` (the default) compiles the d4rl recipe's batched policy call without XLA's YNNPACK
    fusions, which round differently on AVX-512 (so the medium and expert files differ between CPU
    classes without it). On an x86_64-avx512 machine the non-portable call has them: the option is what
    removes them there."""
    import flax.linen as nn
    import jax

    from qdot.behaviour import make
    from qdot.training.provenance import cpu_class

    class Actor(nn.Module):  # the shipped SAC actor's shape: two 256-wide layers, (mu, log_std)
        @nn.compact
        def __call__(self, obs):
            h = nn.relu(nn.Dense(256)(nn.relu(nn.Dense(256)(obs))))
            return nn.Dense(3)(h), nn.Dense(3)(h)

    obs, z = np.zeros((64, 11), np.float32), np.zeros((64, 3), np.float32)
    actor = Actor()
    params = actor.init(jax.random.PRNGKey(0), obs)

    def compiled(portable):
        return make.lockstep_act(actor, params, portable).lower(obs, z).compile().as_text().lower()

    assert "ynn_fusion" not in compiled(True)
    if cpu_class() == "x86_64-avx512":
        assert "ynn_fusion" in compiled(False)
    a, b = (np.asarray(make.lockstep_act(actor, params, p)(obs + 0.3, z + 0.1)) for p in (True, False))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)  # the same policy, rounded one way


@pytest.mark.fast
def test_data_make_no_portable_reaches_the_maker(tmp_path, monkeypatch, capsys):
    from qdot.behaviour import make
    from qdot.cli import main

    seen = []
    monkeypatch.setattr(make, "make_dataset", lambda *a, **kw: seen.append(("d4rl", kw["portable"])) or "f")
    monkeypatch.setattr(make, "make_minari_dataset", lambda *a, **kw: seen.append(("minari", kw["portable"])) or "m")
    for extra in ([], ["--no-portable"], ["--format", "minari"], ["--format", "minari", "--no-portable"]):
        main(["data", "make", "hopper-medium-d4rl-v5", "--data-dir", str(tmp_path)] + extra)
    assert seen == [("d4rl", True), ("d4rl", False), ("minari", True), ("minari", False)]


@pytest.mark.fast
def test_a_cached_file_is_not_handed_back_for_the_other_portable_mode(tmp_path, monkeypatch, capsys):
    """``make_dataset`` keeps an existing file, but not one made the other way than ``portable`` asks: the
    note beside a d4rl-recipe medium/expert file (``<file>.make.json``) says how it was made, and a file
    without one counts as the default's (``--no-portable`` then needs ``--force``). The note leaves the
    file's bytes alone, and medium-replay (the same bytes either way) gets none."""
    from qdot.behaviour import make
    from qdot.cli import main
    from qdot.errors import DataError

    root = _fake_d4rl_policies(tmp_path / "policies")
    calls = []

    def fake_collect(kind, env_id, size, seed, policy_root, progress=None, portable=True):
        calls.append((kind, portable))
        rng = np.random.default_rng(int(portable))  # the two modes give other rows, as on AVX-512
        n = 12
        obs = rng.normal(size=(n + 1, 11)).astype(np.float32)
        arrays = {"observations": obs[:-1], "next_observations": obs[1:],
                  "actions": rng.uniform(-1, 1, (n, 3)).astype(np.float32),
                  "rewards": rng.normal(size=n).astype(np.float32), "terminals": np.zeros(n, bool),
                  "timeouts": np.eye(1, n, n - 1, dtype=bool)[0],
                  "infos/qpos": np.zeros((n, 6)), "infos/qvel": np.zeros((n, 6))}
        return arrays, {"behaviour_policy": kind, "behaviour_policy_step": 0}

    monkeypatch.setattr(make, "_collect_d4rl", fake_collect)
    data = tmp_path / "data"
    path = make.make_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root)
    note = make.made_as_path(path)
    assert json.loads(note.read_text())["portable"] is True
    first = path.read_bytes()
    assert make.make_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root) == path  # cached
    assert calls == [("medium", True)]
    with pytest.raises(DataError, match=r"made with --portable .*not --no-portable; pass --force"):
        make.make_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root, portable=False)
    make.make_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root, portable=False, force=True)
    assert calls[-1] == ("medium", False) and path.read_bytes() != first
    assert json.loads(note.read_text())["portable"] is False
    with pytest.raises(DataError, match=r"made with --no-portable .*not --portable"):
        make.make_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root)
    # medium-expert asks its halves the same way: the medium half refuses
    with pytest.raises(DataError, match=r"hopper-medium-d4rl-v5-n12\.hdf5: was made with --no-portable"):
        make.make_dataset("hopper-medium-expert-d4rl-v5", data, size=12, policy_root=root)
    note.unlink()  # a file from before the notes: the default's
    assert make.make_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root) == path
    with pytest.raises(DataError, match=r"does not say how it was made.*--force"):
        make.make_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root, portable=False)
    # the command line: one line, exit status 2 (refused before any policy is read)
    with pytest.raises(SystemExit) as exit_:
        main(["data", "make", "hopper-medium-d4rl-v5", "--data-dir", str(data), "--size", "12", "--no-portable"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not say how it was made" in err[0] and "Traceback" not in err[0]
    replay = make.make_dataset("hopper-medium-replay-d4rl-v5", data, size=12, policy_root=root, portable=False)
    assert not make.made_as_path(replay).exists()
    # a Minari copy keeps the mode in its metadata, and a cached copy of the other mode is refused too
    from qdot.data import minari as minari_io

    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    make.make_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root, force=True)
    copy = make.make_minari_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root)
    assert minari_io.read_metadata(copy)["qdot_portable"] is True
    make.make_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root, portable=False, force=True)
    with pytest.raises(DataError, match=r"qdot_portable\), not --no-portable; pass --force"):
        make.make_minari_dataset("hopper-medium-d4rl-v5", data, size=12, policy_root=root, portable=False)
